"""``backend=push_model``: the paper's forward push model applied to the height map itself.

Fast and deterministic: the world for tests, quick experiments and for comparing the planner's
model against the simulator. See :mod:`planners.push_model` for the model.
"""

from __future__ import annotations

from planners.heightmap import Grid, HeightMap, Sweep
from planners.push_model import push
from sandsim.tasks.inits import InitialDistribution
from sandsim.world import World

__all__ = ["PushModelWorld"]


class PushModelWorld(World):
    """Height-map world: ``execute`` applies :func:`planners.push_model.push` (mass conserved).

    Args:
        keep_lateral: pushed cells keep their lateral offset (True) or all end at ``X_end``.
        max_height_m: the initial distribution may pile the material at most this high (metres;
            the simulator's domain is 0.6 m tall): ``volume_m3=1e9`` is a typo, not an experiment.
    """

    name = "push_model"

    def __init__(self, grid: Grid, volume_m3: float, keep_lateral: bool = True, max_height_m: float = 0.6,
                 **_ignored):
        super().__init__(grid, volume_m3)
        if not max_height_m > 0:
            raise ValueError(f"backend.max_height_m={max_height_m!r} must be a positive height in metres")
        self.keep_lateral = bool(keep_lateral)
        self.max_height_m = float(max_height_m)
        self._map: HeightMap | None = None

    def check_initial(self, init: InitialDistribution) -> None:
        peak = float(init.heightmap(self.grid, self.volume_m3).heights_m.max())
        if not peak <= self.max_height_m:
            raise ValueError(f"volume_m3={self.volume_m3:g} piles up to {peak:.3g} m high with init={init.name}, "
                             f"above backend.max_height_m={self.max_height_m:g} m; use a smaller volume_m3 "
                             f"(the default is 1 litre, 1.0e-3)")

    def reset(self, init: InitialDistribution) -> None:
        self._map = init.heightmap(self.grid, self.volume_m3)

    def set_heightmap(self, heightmap: HeightMap) -> None:
        """Replace the world's state (used by fake hardware and tests)."""
        if heightmap.grid != self.grid:
            raise ValueError("set_heightmap: the height map is not on the world's grid")
        self._map = heightmap

    resumes_exactly = True

    def state(self):
        """The current height map (all the push model carries)."""
        return {"map": self._map}

    def restore(self, state) -> None:
        if state is None:
            raise ValueError("PushModelWorld.restore: the push model needs its saved map")
        self._map = state["map"]

    def observe(self) -> HeightMap:
        if self._map is None:
            raise RuntimeError("PushModelWorld.observe() before reset()")
        return self._map

    def execute(self, sweep: Sweep) -> dict:
        if self._map is None:
            raise RuntimeError("PushModelWorld.execute() before reset()")
        self._map = push(self._map, sweep, self.keep_lateral)
        return {"lost_volume_m3": 0.0}
