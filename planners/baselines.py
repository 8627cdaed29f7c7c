"""The paper's two baselines (Sec. IV-C).

* MAX-OT: the strongest non-trivial edge of ``T*``: ``a = (X_S,i, X_T,j)`` with
  ``T_ij = max T`` over ``X_S,i != X_T,j``; a naive use of OT that ignores what a sweep can do.
* DIFF-MAP (after Jud et al. 2017, no OT): ``h~_excess = max(h~_S - h~_T, 0)`` and
  ``h~_lack = max(h~_T - h~_S, 0)``; the start is sampled from ``h~_excess``, the end from ``h~_lack``.
"""

from __future__ import annotations

import numpy as np

from planners.base import LENGTH_TOL_M, NoReachableSweep, Planner, TargetReached
from planners.heightmap import HeightMap, Sweep
from planners.ot import DEFAULT_SOLVER, check_solver, transport_plan

__all__ = ["MaxOTPlanner", "DiffMapPlanner"]


class MaxOTPlanner(Planner):
    """MAX-OT: sweep along the largest non-trivial transport edge."""

    name = "max_ot"
    solver_keys = (("solver",),)

    def __init__(self, solver: str = DEFAULT_SOLVER, **kw):
        super().__init__(**kw)
        self.solver = solver
        check_solver(solver, solver_key="planner.solver")

    def ot_problems(self) -> list[tuple[str, str]]:
        return [(self.solver, "full")]

    def _plan(self, current: HeightMap, target: HeightMap, rng: np.random.Generator) -> Sweep:
        plan = transport_plan(current, target, solver=self.solver, mode="full")
        nontrivial = np.flatnonzero(plan.src != plan.tgt)
        if nontrivial.size == 0:
            raise TargetReached("the transport map moves no mass between distinct cells")
        # Strongest edge first (stable order for ties); with a workspace smaller than the map, the
        # strongest edge whose clamped sweep still has a length.
        order = nontrivial[np.argsort(-plan.mass[nontrivial], kind="stable")]
        if self.workspace_m is not None:
            starts = self.clip_points(plan.src_xy_m[order], current)
            ends = self.clip_points(plan.tgt_xy_m[order], current)
            ok = np.flatnonzero(np.linalg.norm(ends - starts, axis=1) > LENGTH_TOL_M)
            if ok.size == 0:
                raise NoReachableSweep(f"max_ot: no transport edge lies in the workspace {self.workspace_m}")
            order = order[ok]
        k = order[0]
        self.last_info = {"plan": plan, "edge": int(k)}
        return Sweep(plan.src_xy_m[k], plan.tgt_xy_m[k], self.width_m, meta={"mass": float(plan.mass[k])})


class DiffMapPlanner(Planner):
    """DIFF-MAP: start ~ excess map, end ~ lack map (distinct cells, at least ``delta_min_m`` apart)."""

    name = "diff_map"

    def __init__(self, delta_min_m: float | None = None, max_tries: int = 100, **kw):
        super().__init__(**kw)
        if delta_min_m is not None and not delta_min_m >= 0:
            raise ValueError(f"planner.delta_min_m must be non-negative metres or null, got {delta_min_m!r}")
        if int(max_tries) < 1:
            raise ValueError(f"planner.max_tries must be at least 1, got {max_tries!r}")
        self.delta_min_m = delta_min_m
        self.max_tries = int(max_tries)

    def _plan(self, current: HeightMap, target: HeightMap, rng: np.random.Generator) -> Sweep:
        hs, ht = current.normalised(), target.normalised()
        excess = np.maximum(hs - ht, 0.0)
        lack = np.maximum(ht - hs, 0.0)
        if not (excess.sum() > 0 and lack.sum() > 0):
            raise TargetReached("no cell holds excess material")
        xy = current.centres_m()
        delta_min = current.resolution_m if self.delta_min_m is None else float(self.delta_min_m)
        pe, pl = excess / excess.sum(), lack / lack.sum()
        unreachable = 0
        for _ in range(self.max_tries):
            i = rng.choice(xy.shape[0], p=pe)
            j = rng.choice(xy.shape[0], p=pl)
            if np.linalg.norm(xy[j] - xy[i]) >= max(delta_min - LENGTH_TOL_M, 1e-12):
                if self.workspace_m is not None and np.linalg.norm(
                        self.clip_points(xy[j], current) - self.clip_points(xy[i], current)) <= LENGTH_TOL_M:
                    unreachable += 1
                    continue
                self.last_info = {"excess": excess, "lack": lack}
                return Sweep(xy[i], xy[j], self.width_m)
        if unreachable:
            raise NoReachableSweep(f"diff_map: {unreachable} of {self.max_tries} sampled sweeps lay outside the "
                                   f"workspace {self.workspace_m} and the rest were too short")
        raise TargetReached(f"no excess and lack cells at least {delta_min} m apart were found")
