"""LOOKAHEAD: choose the sweep whose *predicted* outcome is closest to the target.

OURS (:mod:`planners.ours`) ranks candidate sweeps by the proxy score ``g(T, a)`` on the transport
map and never checks what a sweep would do to the EMD. LOOKAHEAD keeps OURS's candidates and adds
others, predicts the next height map of each with the adaptive :class:`~planners.sweep_model.SweepModel`
(fitted online to the sweeps it has seen executed, through :meth:`LookaheadPlanner.observe`), and
returns the candidate with the lowest predicted value ``W1(h~_pred, h~_T) + trap(h~_pred)``
(:func:`planners.metrics.emd_mm`; ``trap`` below).

Candidates, per call:

1. OURS's: ``n_samples`` edges sampled from ``T*`` (``ot_mode``), ends every ``delta_refine_m``,
   starts backed off by ``back_offsets_m``; the ``n_candidates`` with the highest ``g(T, a)``;
2. ``n_excess_candidates`` DIFF-MAP-style pairs: a start drawn from the excess map
   ``max(h~_S - h~_T, 0)``, an end from the lack map ``max(h~_T - h~_S, 0)``, each also with its start
   backed off along the pair's direction by ``back_offsets_m`` (cut at the workspace).

``trap`` prices what a sweep is predicted to pile against the walls, where a blade cannot follow:
``trap_weight * sum_{i in B} (h~_pred,i - h~_i)^+ * D_i`` (mm), over the cells ``B`` within
``wall_band_m`` of the grid's edge, with ``D_i`` the distance to the nearest cell the target fills.
Material there is never collected again (the simulator keeps the blade off the walls), so its
transport distance stays in every later EMD, while the next map's EMD counts it once like any other
material. On OURS's gather-from-uniform episodes such material made 44 % of the final EMD.

The choice is conservative by default (``margin_mm="auto"``): the candidate with the best proxy score
(OURS's choice) is kept unless another one is predicted to end at least ``margin_mm`` lower, with
``"auto"`` the median of the model's own recent errors ``W1(h~_pred, h~_observed)`` on the sweeps it
saw executed (0 before the first one); ``margin_mm=0`` is the plain argmin of the predicted EMD.

With ``horizon=2`` the ``beam`` best first sweeps are each followed by the best second sweep from
the candidates of their predicted map, and the first sweep of the best pair is returned (a two-step
receding horizon; about ``beam + 1`` times the cost of ``horizon=1``).

It learns only from the height maps it observes, never from material parameters. On a grading
task (:attr:`~planners.base.Planner.grading`, ``+task=level``) the proxy score uses OURS's
``alpha_minus_grade``; the sweep model still predicts a blade at the table (it has no blade height).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from planners.base import LENGTH_TOL_M, NoReachableSweep, Planner
from planners.metrics import emd_mm
from planners.ot import DEFAULT_SOLVER, transport_plan
from planners.ours import OursPlanner, score_sweeps
from planners.sweep_model import DEFAULT_GRID, WEDGE_GRID, SweepModel, SweepModelParams
from tabletop.heightmap import HeightMap, Sweep

__all__ = ["LookaheadPlanner"]

#: ``planner.heap``: the sweep model's fitted grid (where a sweep's arriving load lands)
HEAPS = {"ahead": DEFAULT_GRID, "wedge": WEDGE_GRID}


class LookaheadPlanner(Planner):
    """Model-predictive next-best sweep (see the module docstring).

    Args:
        n_candidates: OURS candidates kept (highest proxy score first).
        n_excess_candidates: excess-to-lack candidate pairs drawn per call.
        horizon: 1 (greedy on the predicted EMD) or 2 (two-step receding horizon).
        margin_mm: ``"auto"``, or a predicted EMD advantage (mm, >= 0) a candidate needs over the
            proxy-best one to be chosen instead.
        beam: first sweeps expanded when ``horizon=2``.
        adaptive: fit the sweep model online (``False``: the prior throughout).
        memory: observed sweeps the fit uses.
        prior: the sweep model's parameters before any observation (a dict of
            :class:`~planners.sweep_model.SweepModelParams` fields; ``None``: its default prior).
        alpha_plus: OURS's candidate generation (:class:`~planners.ours.OursPlanner`), with
            ``alpha_minus``, ``n_samples``, ``delta_refine_m``, ``delta_min_m``, ``ot_mode``,
            ``back_offsets_m`` and ``solver``.
        wall_band_m: cells whose centre lies this close to the grid's edge count as against a wall (m).
        trap_weight: weight of the wall-band term ``trap`` (0: off; the value is the plain predicted EMD).
        heap: where the model puts a sweep's arriving load: ``"ahead"``, at the end line or ``ahead_m``
            (0 or 0.02 m, fitted) beyond it (:data:`~planners.sweep_model.DEFAULT_GRID`); ``"wedge"``, at
            the end line or as the wedge a blade pushes (fitted;
            :data:`~planners.sweep_model.WEDGE_GRID`). 600 parameter sets either way.
    """

    name = "lookahead"
    solver_keys = (("solver",),)

    def __init__(self, n_candidates: int = 40, n_excess_candidates: int = 10, horizon: int = 1, beam: int = 4,
                 margin_mm="auto", adaptive: bool = True, memory: int = 20, prior: dict | None = None,
                 alpha_plus: float = 1.0, alpha_minus: float = 100.0, n_samples: int = 10,
                 delta_refine_m: float = 0.02, delta_min_m: float | None = 0.03, ot_mode: str = "excess",
                 back_offsets_m=(0.0, 0.04, 0.08, 0.16, 0.32), solver: str = DEFAULT_SOLVER, wall_band_m: float = 0.02,
                 trap_weight: float = 10.0, heap: str = "ahead", **kw):
        super().__init__(**kw)
        for key, value in (("wall_band_m", wall_band_m), ("trap_weight", trap_weight)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"planner.{key} must be a non-negative number, got {value!r}")
        self.wall_band_m, self.trap_weight = float(wall_band_m), float(trap_weight)
        for key, value, low in (("n_candidates", n_candidates, 1), ("n_excess_candidates", n_excess_candidates, 0),
                                ("beam", beam, 1), ("memory", memory, 1)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise ValueError(f"planner.{key} must be an integer >= {low}, got {value!r}")
        if horizon not in (1, 2):
            raise ValueError(f"planner.horizon must be 1 or 2 sweeps, got {horizon!r}")
        if not (margin_mm == "auto" or (isinstance(margin_mm, (int, float)) and not isinstance(margin_mm, bool)
                                        and np.isfinite(margin_mm) and margin_mm >= 0)):
            raise ValueError(f"planner.margin_mm must be 'auto' or a non-negative number of mm, got {margin_mm!r}")
        self.margin_mm = margin_mm if margin_mm == "auto" else float(margin_mm)
        if not isinstance(adaptive, bool):
            raise ValueError(f"planner.adaptive must be true or false, got {adaptive!r}")
        try:
            prior_params = SweepModelParams(**prior) if prior else None
        except TypeError:
            raise ValueError(f"planner.prior: unknown keys in {dict(prior)!r}; valid: "
                             f"{', '.join(SweepModelParams.__dataclass_fields__)}") from None
        self.n_candidates, self.n_excess_candidates = int(n_candidates), int(n_excess_candidates)
        self.horizon, self.beam = int(horizon), int(beam)
        self.ours = OursPlanner(alpha_plus=alpha_plus, alpha_minus=alpha_minus, n_samples=n_samples,
                                delta_refine_m=delta_refine_m, delta_min_m=delta_min_m, solver=solver,
                                ot_mode=ot_mode, back_offsets_m=back_offsets_m, width_m=self.width_m,
                                workspace_m=self.workspace_m)
        if not isinstance(heap, str) or heap not in HEAPS:
            raise ValueError(f"planner.heap must be one of {', '.join(HEAPS)}, got {heap!r}")
        self.heap = heap
        self.model = SweepModel(prior=prior_params, adaptive=adaptive, memory=memory, grid=HEAPS[heap])
        self.errors_mm: deque[float] = deque(maxlen=int(memory))   # the model's errors on executed sweeps

    # -- the planner interface ----------------------------------------------------------------------

    def ot_problems(self) -> list[tuple[str, str]]:
        # OURS's plan, and the predicted maps' EMD (planners.metrics.emd_mm: POT on the excess maps)
        return [*self.ours.ot_problems(), ("pot", "excess")]

    def observe(self, before: HeightMap, sweep: Sweep, after: HeightMap) -> None:
        """Record the model's error on one executed sweep, then fit it to what was observed."""
        if not (before.is_empty or after.is_empty) and sweep.length_m > 0:
            self.errors_mm.append(emd_mm(self.model.predict(before, sweep), after))
        self.model.observe(before, sweep, after)

    @property
    def margin(self) -> float:
        """The predicted EMD advantage (mm) a candidate needs over the proxy-best one."""
        if self.margin_mm != "auto":
            return self.margin_mm
        return float(np.median(self.errors_mm)) if self.errors_mm else 0.0

    def _plan(self, current: HeightMap, target: HeightMap, rng: np.random.Generator) -> Sweep:
        starts, ends, proxy, n_ours = self._candidates(current, target, rng)
        preds = [self.model.predict(current, Sweep(a, b, self.width_m)) for a, b in zip(starts, ends)]
        trap = self._trap_cost(current, target)
        predicted_emd = np.array([emd_mm(p, target) for p in preds])
        trap_mm = np.array([trap(p) for p in preds])
        value = predicted_emd + trap_mm
        first_value = value.copy()
        if self.horizon == 2:
            for k in np.argsort(value, kind="stable")[: self.beam]:
                if preds[k].is_empty:
                    continue
                s2, e2, _, _ = self._candidates(preds[k], target, rng)
                second = []
                for a, b in zip(s2, e2):
                    p2 = self.model.predict(preds[k], Sweep(a, b, self.width_m))
                    second.append(emd_mm(p2, target) + trap(p2))
                value[k] = min(value[k], min(second))
            keep = np.argsort(first_value, kind="stable")[: self.beam]
            mask = np.full(value.shape, np.inf)
            mask[keep] = value[keep]
            value = mask
        best = int(np.argmin(value))           # ties: the earlier candidate (higher proxy score)
        margin = self.margin
        if n_ours and value[0] - value[best] <= margin:   # candidate 0 is the proxy-best (OURS's choice)
            best = 0
        self.last_info = {"candidate_starts_m": starts, "candidate_ends_m": ends, "scores": proxy,
                          "predicted_emd_mm": predicted_emd, "trap_mm": trap_mm, "value_mm": first_value,
                          "best": best, "margin_mm": margin,
                          "model": self.model.describe()}
        return Sweep(starts[best], ends[best], self.width_m,
                     meta={"predicted_emd_mm": float(predicted_emd[best]), "trap_mm": float(trap_mm[best]),
                           "n_candidates": int(len(starts)),
                           "model": self.model.describe()})

    def _trap_cost(self, current: HeightMap, target: HeightMap):
        """``trap(pred)``, mm: ``trap_weight * sum_{i in B} (p~_i - c~_i)^+ * D_i``, the new share of the
        material in the wall band ``B`` (cells whose centre lies within ``wall_band_m`` of the grid's
        edge) times its distance ``D_i`` to the nearest cell the target fills. A blade cannot get between
        a wall and the grains against it, so what a sweep piles into the band stays there (its transport
        distance is paid in every later EMD); the EMD of the next map alone counts it like any other
        material at that distance."""
        if self.trap_weight == 0 or self.wall_band_m == 0:
            return lambda pred: 0.0
        grid = current.grid
        xy = grid.centres_m()
        x0, x1, y0, y1 = grid.extent_m
        edge = np.min(np.stack([xy[:, 0] - x0, x1 - xy[:, 0], xy[:, 1] - y0, y1 - xy[:, 1]]), axis=0)
        band = np.flatnonzero(edge <= self.wall_band_m + LENGTH_TOL_M)
        tgt = target.normalised()
        filled = xy[tgt > 1e-3 * tgt.max()]
        dist_mm = 1000.0 * np.min(np.linalg.norm(xy[band, None, :] - filled[None, :, :], axis=2), axis=1)
        if not dist_mm.any():
            return lambda pred: 0.0
        now = current.normalised()[band]
        weight = self.trap_weight

        def trap(pred: HeightMap) -> float:
            return weight * float(np.maximum(pred.normalised()[band] - now, 0.0) @ dist_mm)
        return trap

    # -- candidates ---------------------------------------------------------------------------------

    def _candidates(self, current: HeightMap, target: HeightMap, rng: np.random.Generator):
        """``(starts (C, 2), ends (C, 2), proxy scores (C,), n_ours)``: OURS's ``n_ours`` best (highest
        proxy score first), then the excess-to-lack pairs."""
        ours = self.ours
        plan = transport_plan(current, target, solver=ours.solver, mode=ours.ot_mode)
        delta_min = current.resolution_m if ours.delta_min_m is None else ours.delta_min_m
        workspace = self.workspace_for(current)
        try:
            s, e = ours.candidates(plan, delta_min, rng, workspace)
        except NoReachableSweep:
            s, e = np.zeros((0, 2)), np.zeros((0, 2))
        s2, e2 = self._excess_pairs(current, target, rng, workspace, delta_min)
        starts = self.clip_points(np.concatenate([s, s2]), current)
        ends = self.clip_points(np.concatenate([e, e2]), current)
        from_ours = np.arange(len(starts)) < len(s)
        keep = np.linalg.norm(ends - starts, axis=1) > max(delta_min - LENGTH_TOL_M, LENGTH_TOL_M)
        starts, ends, from_ours = starts[keep], ends[keep], from_ours[keep]
        if len(starts) == 0:
            raise NoReachableSweep(f"{self.name}: no candidate sweep lies in the workspace {workspace}")
        _, first = np.unique(np.round(np.hstack([starts, ends]), 9), axis=0, return_index=True)
        order = np.sort(first)                                   # distinct sweeps, first occurrence kept
        starts, ends, from_ours = starts[order], ends[order], from_ours[order]
        proxy = score_sweeps(starts, ends, self.width_m, plan.src_xy_m, plan.tgt_xy_m, plan.mass,
                             ours.alpha_plus, ours.alpha_minus_grade if self.grading else ours.alpha_minus)
        idx = np.flatnonzero(from_ours)
        top = idx[np.argsort(-proxy[idx], kind="stable")[: self.n_candidates]]
        chosen = np.concatenate([top, np.flatnonzero(~from_ours)])
        return starts[chosen], ends[chosen], proxy[chosen], len(top)

    def _excess_pairs(self, current: HeightMap, target: HeightMap, rng: np.random.Generator, workspace,
                      delta_min: float):
        if self.n_excess_candidates == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        diff = current.normalised() - target.normalised()
        excess, lack = np.maximum(diff, 0).ravel(), np.maximum(-diff, 0).ravel()
        if excess.sum() <= 0 or lack.sum() <= 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        xy = current.grid.centres_m().reshape(-1, 2)
        a = xy[rng.choice(xy.shape[0], size=self.n_excess_candidates, p=excess / excess.sum())]
        b = xy[rng.choice(xy.shape[0], size=self.n_excess_candidates, p=lack / lack.sum())]
        starts, ends = [], []
        for x0, x1 in zip(a, b):
            length = float(np.linalg.norm(x1 - x0))
            if length < delta_min:
                continue
            u = (x1 - x0) / length
            for back in self.ours._backs(x0, u, workspace):
                starts.append(x0 - back * u)
                ends.append(x1)
        if not starts:
            return np.zeros((0, 2)), np.zeros((0, 2))
        return np.array(starts), np.array(ends)
