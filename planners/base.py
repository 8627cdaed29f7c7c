"""The planner interface shared by OURS and the baselines.

A planner is called as ``planner(current, target, rng) -> Sweep`` with the current and target
:class:`~planners.heightmap.HeightMap` on the same grid. It raises :class:`TargetReached` when the
current map already equals the target (rather than inventing a sweep) and
:class:`~planners.heightmap.EmptyHeightMapError` when the current map holds no material. After a call,
``planner.last_info`` holds diagnostics for logging (candidates, scores, the transport plan).
"""

from __future__ import annotations

import numpy as np

from planners.heightmap import DEFAULT_SPATULA_WIDTH_M, EmptyHeightMapError, HeightMap, Sweep

__all__ = ["Planner", "TargetReached", "PlannerError"]


class PlannerError(RuntimeError):
    """A planner could not produce a sweep."""


class TargetReached(PlannerError):
    """The current height map already matches the target: there is no sweep worth making."""


class Planner:
    """Base class: input checks, the reachable workspace and the ``last_info`` diagnostics.

    Args:
        name: the planner's name in run folders and reports.
        width_m: spatula width ``w_spatula`` of the sweeps it plans, metres.
        workspace_m: reachable ``(x_min, x_max, y_min, y_max)`` in metres; ``None`` means the height
            map's own extent. Sweep ends are always inside it.
        match_tol: the current map equals the target when ``max |h~_S - h~_T| <= match_tol``.
    """

    name = "planner"

    def __init__(self, name: str | None = None, width_m: float = DEFAULT_SPATULA_WIDTH_M,
                 workspace_m=None, match_tol: float = 1e-9):
        if name is not None:
            self.name = str(name)
        if not width_m > 0:
            raise ValueError(f"planner.width_m must be a positive width in metres, got {width_m!r}")
        self.width_m = float(width_m)
        if workspace_m is not None:
            workspace_m = tuple(float(v) for v in workspace_m)
            if len(workspace_m) != 4 or workspace_m[1] <= workspace_m[0] or workspace_m[3] <= workspace_m[2]:
                raise ValueError(f"planner.workspace_m must be (x_min, x_max, y_min, y_max), got {workspace_m!r}")
        self.workspace_m = workspace_m
        self.match_tol = float(match_tol)
        self.last_info: dict = {}

    def __call__(self, current: HeightMap, target: HeightMap, rng: np.random.Generator | None = None) -> Sweep:
        if not isinstance(current, HeightMap) or not isinstance(target, HeightMap):
            raise TypeError("a planner takes (current: HeightMap, target: HeightMap, rng)")
        if not current.same_grid(target):
            raise ValueError(f"current and target are on different grids: {current.grid} vs {target.grid}")
        if current.is_empty:
            raise EmptyHeightMapError("the current height map holds no material: there is nothing to sweep")
        if target.is_empty:
            raise EmptyHeightMapError("the target height map holds no material")
        if np.max(np.abs(current.normalised() - target.normalised())) <= self.match_tol:
            raise TargetReached("the current height map already equals the target")
        rng = rng if rng is not None else np.random.default_rng()
        self.last_info = {}
        sweep = self._plan(current, target, rng)
        return self._clip(sweep, current)

    def _plan(self, current: HeightMap, target: HeightMap, rng: np.random.Generator) -> Sweep:
        raise NotImplementedError

    def workspace_for(self, current: HeightMap) -> tuple[float, float, float, float]:
        return self.workspace_m if self.workspace_m is not None else current.grid.extent_m

    def _clip(self, sweep: Sweep, current: HeightMap) -> Sweep:
        x0, x1, y0, y1 = self.workspace_for(current)
        lo, hi = np.array([x0, y0]), np.array([x1, y1])
        start = np.clip(sweep.start_m, lo, hi)
        end = np.clip(sweep.end_m, lo, hi)
        if np.array_equal(start, sweep.start_m) and np.array_equal(end, sweep.end_m):
            return sweep
        return Sweep(start, end, sweep.width_m, sweep.meta)
