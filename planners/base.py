"""The planner interface shared by OURS and the baselines.

A planner is called as ``planner(current, target, rng) -> Sweep`` with the current and target
:class:`~planners.heightmap.HeightMap` on the same grid. It raises :class:`TargetReached` when the
current map already equals the target (rather than inventing a sweep) and
:class:`~planners.heightmap.EmptyHeightMapError` when the current map holds no material. After a call,
``planner.last_info`` holds diagnostics for logging (candidates, scores, the transport plan).
Sweeps are clamped into the reachable workspace; when nothing of positive length is left the
planner raises :class:`NoReachableSweep`.
"""

from __future__ import annotations

import numpy as np

from tabletop.heightmap import DEFAULT_SPATULA_WIDTH_M, EmptyHeightMapError, HeightMap, Sweep

__all__ = ["Planner", "TargetReached", "PlannerError", "NoReachableSweep", "LENGTH_TOL_M"]

#: Slack for comparing a sweep or edge length with ``delta_min`` (metres): cell centres computed as
#: ``x0 + (i + 1/2) * res`` can lie a few 1e-17 m closer than ``res``, which must not make a
#: one-cell edge "shorter than one cell".
LENGTH_TOL_M = 1e-9


class PlannerError(RuntimeError):
    """A planner could not produce a sweep."""


class TargetReached(PlannerError):
    """The current height map already matches the target: there is no sweep worth making."""


class NoReachableSweep(PlannerError):
    """Every sweep the planner would make lies outside the reachable workspace (``workspace_m``
    smaller than the height map): material is left where no sweep can reach it."""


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
    #: True while the sweeps it plans are executed as grading sweeps (the blade held at the target
    #: surface, :attr:`planners.heightmap.Sweep.blade_height_m`); the episode sets it from the task
    #: (``+task=level``, :attr:`sandsim.tasks.Task.grades`). Planners may score sweeps differently then.
    grading: bool = False
    #: While grading, the blade height rule of the task, ``blade_for(sweep, target) -> metres``
    #: (:meth:`sandsim.tasks.Task.blade_height_m`); the episode sets it with :attr:`grading`, so a
    #: planner can predict a grading sweep as it will be executed. ``None`` otherwise.
    blade_for = None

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

    def observe(self, before: HeightMap, sweep: Sweep, after: HeightMap) -> None:
        """Called by the episode after every executed ``sweep`` with the observed maps before and
        after it. A no-op here; planners that learn from what they see (LOOKAHEAD) override it."""

    def ot_problems(self) -> list[tuple[str, str]]:
        """The transport problems one planning step solves, as ``(solver, mode)`` pairs of
        :func:`planners.ot.transport_plan` (none here); the episode sizes its memory check by them
        (:func:`planners.ot.ot_memory_bytes`)."""
        return []

    def workspace_for(self, current: HeightMap) -> tuple[float, float, float, float]:
        return self.workspace_m if self.workspace_m is not None else current.grid.extent_m

    def clip_points(self, points_m: np.ndarray, current: HeightMap) -> np.ndarray:
        """Points ``(..., 2)`` clamped into the reachable workspace (coordinate-wise), metres."""
        x0, x1, y0, y1 = self.workspace_for(current)
        return np.clip(points_m, np.array([x0, y0]), np.array([x1, y1]))

    def _clip(self, sweep: Sweep, current: HeightMap) -> Sweep:
        start = self.clip_points(sweep.start_m, current)
        end = self.clip_points(sweep.end_m, current)
        if np.array_equal(start, sweep.start_m) and np.array_equal(end, sweep.end_m):
            return sweep
        if np.linalg.norm(end - start) <= LENGTH_TOL_M:
            raise NoReachableSweep(f"{self.name}: the planned sweep shrinks to a point inside the reachable "
                                   f"workspace {self.workspace_for(current)}")
        return Sweep(start, end, sweep.width_m, sweep.meta, sweep.blade_height_m)
