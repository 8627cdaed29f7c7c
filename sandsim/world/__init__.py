"""The world interface every backend implements (``backend=push_model | sim | hardware``).

An episode drives a world one way: ``reset`` with the initial distribution, then repeatedly
``observe`` (a :class:`~tabletop.heightmap.HeightMap` on the observation grid), plan, ``execute``
a sweep. Backends never call back into the planner or the episode loop.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from sandsim.tasks.inits import InitialDistribution
from tabletop.errors import WorldError
from tabletop.heightmap import Grid, HeightMap, Sweep

__all__ = ["World", "WorldError"]


class World(ABC):
    """A place where sweeps happen.

    Args:
        grid: the observation grid (the 2 cm height map over the workspace).
        volume_m3: how much material ``reset`` lays out, cubic metres (bulk volume).
    """

    name = "world"

    def __init__(self, grid: Grid, volume_m3: float):
        if not volume_m3 > 0:
            raise ValueError(f"volume_m3 must be a positive volume in m^3, got {volume_m3!r}")
        self.grid = grid
        self.volume_m3 = float(volume_m3)

    @abstractmethod
    def reset(self, init: InitialDistribution) -> None:
        """Lay out the initial distribution (and let it settle, where that means something)."""

    @abstractmethod
    def observe(self) -> HeightMap:
        """The current height map on :attr:`grid`."""

    @abstractmethod
    def execute(self, sweep: Sweep) -> dict:
        """Carry out one sweep; returns step info for the metrics (e.g. ``lost_volume_m3``)."""

    def check_initial(self, init: InitialDistribution) -> None:
        """Raise ``ValueError`` (naming the setting) when this world cannot hold ``init`` with its
        :attr:`volume_m3`; called before the episode runs. Every world accepts anything by default."""

    def particles_m(self, spawn_order: bool = True):
        """Particle positions ``(N, 3)`` in the table frame, metres, for worlds that have particles
        (the simulator); ``None`` otherwise. Row ``i`` is the ``i``-th particle placed; with
        ``spawn_order=False`` the rows may come in any order (cheaper: a logger's point cloud)."""
        return None

    #: :meth:`restore` continues exactly where :meth:`state` was taken (simulated worlds); ``False``
    #: for a real cell, which a resumed episode observes afresh (:mod:`sandsim.experiment.checkpoint`)
    resumes_exactly = False

    def state(self):
        """What :meth:`restore` needs to continue from here (picklable; ``None``: nothing)."""
        return None

    def restore(self, state) -> None:
        """Continue from a :meth:`state` of a world built with the same settings, instead of
        :meth:`reset` (an interrupted episode resumed from its checkpoint)."""

    def observation_info(self) -> dict:
        """Step info of the last :meth:`observe` for ``steps.jsonl`` (e.g. the faults a hardware
        world met and recovered from while sensing); nothing by default."""
        return {}

    def stats(self) -> dict:
        """The world's share of ``summary.json``'s ``timing_s`` (the simulator: launches, kernel time)."""
        return {}

    def summary_info(self) -> dict:
        """What this world adds to the episode's ``summary.json`` (e.g. a hardware world's fault
        counts); nothing by default."""
        return {}

    def close(self) -> None:
        """Release resources (robot connections, Taichi fields)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
