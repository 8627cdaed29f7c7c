"""The planner interface shared by OURS and the baselines.

A planner is called as ``planner(current, target, rng) -> Sweep`` with the current and target
:class:`~planners.heightmap.HeightMap` on the same grid. It raises :class:`TargetReached` when the
current map already equals the target (rather than inventing a sweep) and
:class:`~planners.heightmap.EmptyHeightMapError` when the current map holds no material. After a call,
``planner.last_info`` holds diagnostics for logging (candidates, scores, the transport plan).
Sweeps are clamped into the reachable workspace; when nothing of positive length is left the
planner raises :class:`NoReachableSweep`.

What a planner declares, beside planning (a new planner overrides what applies to it):

* :meth:`Planner.set_task`: how the task executes its sweeps (grading, and the blade height rule);
  the episode calls it once, right after building the planner;
* :meth:`Planner.observe`: every executed sweep with the maps before and after it (planners that adapt);
* :meth:`Planner.ot_problems`: the transport problems one step solves (the episode's memory check);
* :meth:`Planner.result_irrelevant_keys` and :meth:`Planner.resolved_config`: which of its settings
  cannot change a task's result, and its config node as it reads it on a given grid (``solver: auto``
  resolved, older layouts of the node in the current one); :func:`sandsim.experiment.config_compare.comparable_config`
  asks them when it decides whether two runs are the same run.
"""

from __future__ import annotations

import copy

import numpy as np

from planners.ot import resolve_solver
from tabletop.heightmap import DEFAULT_SPATULA_WIDTH_M, EmptyHeightMapError, HeightMap, Sweep

__all__ = ["Planner", "TargetReached", "PlannerError", "NoReachableSweep", "LENGTH_TOL_M", "fill_absent", "key_parent"]

#: Slack for comparing a sweep or edge length with ``delta_min`` (metres): cell centres computed as
#: ``x0 + (i + 1/2) * res`` can lie a few 1e-17 m closer than ``res``, which must not make a
#: one-cell edge "shorter than one cell".
LENGTH_TOL_M = 1e-9


def key_parent(node, path: tuple[str, ...]) -> dict | None:
    """The dict inside the nested ``node`` that holds (or would hold) the last key of ``path``;
    ``None`` where the path's parent does not exist."""
    for key in path[:-1]:
        node = node.get(key) if isinstance(node, dict) else None
    return node if isinstance(node, dict) else None


def fill_absent(node: dict, settings) -> dict:
    """``node`` (changed in place and returned) with each ``(key path, value)`` of ``settings`` set
    where the path's parent exists and lacks the key (a setting added after the node was stored)."""
    for path, value in settings:
        parent = key_parent(node, path)
        if parent is not None and path[-1] not in parent:
            parent[path[-1]] = value
    return node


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
    #: surface, :attr:`planners.heightmap.Sweep.blade_height_m`); set by :meth:`set_task` from the task
    #: (``+task=level``, :attr:`sandsim.tasks.Task.grades`). Planners may score sweeps differently then.
    grading: bool = False
    #: While grading, the blade height rule of the task, ``blade_for(sweep, target) -> metres``
    #: (:meth:`sandsim.tasks.Task.blade_height_m`), set by :meth:`set_task`, so a planner can predict a
    #: grading sweep as it will be executed. ``None`` otherwise.
    blade_for = None
    #: The settings of the planner's config node that name a transport solver of
    #: :func:`planners.ot.transport_plan` (key paths inside the node, e.g. ``("solver",)``):
    #: :meth:`resolved_config` replaces ``auto`` there by the solver it resolves to.
    solver_keys: tuple[tuple[str, ...], ...] = ()
    #: Settings added after runs were stored, each ``(key path inside the node, the value that
    #: reproduces the runs made before it)``: :meth:`resolved_config` fills them into a node that
    #: lacks them, so such a stored run is the same run as one with that value.
    added_settings: tuple[tuple[tuple[str, ...], object], ...] = ()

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

    def set_task(self, grading: bool, blade_for=None) -> None:
        """How the task executes the sweeps this planner plans; the episode calls it once, after
        building the planner (:func:`sandsim.experiment.episode.build`), and so should any other caller that
        runs a task's sweeps (a planner is not grading until told).

        Args:
            grading: the task executes every sweep as a grading sweep, the blade held at the target
                surface (``+task=level``; :attr:`sandsim.tasks.Task.grades`). Sets :attr:`grading`.
            blade_for: the task's blade height rule ``blade_for(sweep, target) -> metres``
                (:meth:`sandsim.tasks.Task.blade_height_m`), kept as :attr:`blade_for` while grading
                and ignored otherwise.

        Planners built on another planner (LOOKAHEAD on OURS) pass it on."""
        self.grading = bool(grading)
        self.blade_for = blade_for if self.grading else None

    @classmethod
    def result_irrelevant_keys(cls, grading: bool) -> tuple[tuple[str, ...], ...]:
        """The settings of this planner's config node that cannot change the result of a task that
        grades (``grading=True``, ``+task=level``) or shapes (``False``), as key paths inside the node
        (``("alpha_minus_grade",)``, ``("ours", "name")``). :func:`sandsim.experiment.config_compare.comparable_config`
        leaves them out, so a run made before one of them existed is the same run. None here."""
        return ()

    @classmethod
    def current_layout(cls, node: dict) -> dict:
        """A stored config node of an older layout of this planner's settings mapped (in place) to the
        current one; the node itself here (no planner of this base changed its layout)."""
        return node

    @classmethod
    def resolved_config(cls, node: dict, n_cells: int | None) -> dict:
        """This planner's config node (a plain dict, as ``summary.json`` stores it) as the planner reads
        it on a grid of ``n_cells`` cells (``None``: unknown): a copy, with ``auto`` at every
        :attr:`solver_keys` path replaced by the solver it resolves to (:func:`planners.ot.resolve_solver`:
        POT up to 50 x 50 cells, so runs stored with ``solver: pot`` there are the same runs). A planner
        whose node changed its layout also maps older layouts to the current one here. Settings it
        lacks of :attr:`added_settings` are filled in with their value from before."""
        node = fill_absent(cls.current_layout(copy.deepcopy(node)), cls.added_settings)
        if n_cells is None:
            return node
        for path in cls.solver_keys:
            parent = key_parent(node, path)
            if parent is not None and parent.get(path[-1]) == "auto":
                parent[path[-1]] = resolve_solver("auto", n_cells)
        return node

    def reset(self) -> None:
        """Forget what an episode taught the planner before the next one with the same planner
        object (the episode calls it before its first step). Nothing to forget here."""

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
