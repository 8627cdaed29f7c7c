"""LOOKAHEAD: choose the sweep whose *predicted* outcome is closest to the target.

OURS (:mod:`planners.ours`) ranks candidate sweeps by the proxy score ``g(T, a)`` on the transport
map and never checks what a sweep would do to the EMD. LOOKAHEAD keeps OURS's candidates and adds
others, predicts the next height map of each with the adaptive :class:`~planners.sweep_model.SweepModel`
(fitted online to the sweeps it has seen executed, through :meth:`LookaheadPlanner.observe`), and
returns the candidate with the lowest predicted value ``W1(h~_pred, h~_T) + trap(h~_pred)``
(:func:`planners.metrics.emd_mm`; ``trap`` below).

LOOKAHEAD is built on an :class:`~planners.ours.OursPlanner` (``ours``; in the config the node
``planner.ours``, which is ``planner=ours``'s config, conf/planner/ours.yaml): its candidates, proxy
score, blade width and workspace are that OURS's (:meth:`OursPlanner.candidate_set
<planners.ours.OursPlanner.candidate_set>`, :meth:`~planners.ours.OursPlanner.proxy_scores`,
:meth:`~planners.ours.OursPlanner.back_offsets`). Candidates, per call:

1. OURS's: ``n_samples`` edges sampled from ``T*`` (``ot_mode``), ends every ``delta_refine_m``,
   starts backed off by ``back_offsets_m``; the ``n_candidates`` with the highest ``g(T, a)``;
2. ``n_excess_candidates`` DIFF-MAP-style pairs: a start drawn from the excess map
   ``max(h~_S - h~_T, 0)``, an end from the lack map ``max(h~_T - h~_S, 0)``, each also with its start
   backed off along the pair's direction by OURS's ``back_offsets_m`` (cut at the workspace).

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
task (:meth:`~planners.base.Planner.set_task`, ``+task=level``) the proxy score uses OURS's
``alpha_minus_grade``, and the chosen sweep is carried on as OURS carries its own when OURS's
``carry_through`` is on (:meth:`~planners.ours.OursPlanner.carried`; ``planner=lookahead`` sets
``planner.ours.carry_through: false``, its behaviour since it exists); the sweep model still predicts a
blade at the table (it has no blade height).
"""

from __future__ import annotations

import inspect
from collections import deque

import numpy as np

from planners.base import LENGTH_TOL_M, NoReachableSweep, Planner
from planners.metrics import emd_mm
from planners.ours import OursPlanner
from planners.sweep_model import DEFAULT_GRID, WEDGE_GRID, SweepModel, SweepModelParams
from tabletop.heightmap import HeightMap, Sweep

__all__ = ["LookaheadPlanner"]

#: ``planner.heap``: the sweep model's fitted grid (where a sweep's arriving load lands)
HEAPS = {"ahead": DEFAULT_GRID, "wedge": WEDGE_GRID}

#: OURS's settings, which LOOKAHEAD's config node held flat (``planner.n_samples``) before they moved
#: into ``planner.ours``: a stored run of that layout is read as the same run (:meth:`LookaheadPlanner.resolved_config`)
FLAT_OURS_KEYS = ("alpha_plus", "alpha_minus", "n_samples", "delta_refine_m", "delta_min_m", "ot_mode",
                  "back_offsets_m", "solver", "width_m")


def _ours_settings() -> list[str]:
    """The settings of an :class:`OursPlanner` (its constructor's and :class:`Planner`'s)."""
    names = []
    for klass in (OursPlanner, Planner):
        names += [p for p in inspect.signature(klass.__init__).parameters if p not in ("self", "kw", "name")]
    return names


class LookaheadPlanner(Planner):
    """Model-predictive next-best sweep (see the module docstring).

    Args:
        ours: the OURS whose candidates it starts from (its settings, blade width and workspace are
            LOOKAHEAD's too); default ``OursPlanner()``, the paper's. ``planner=lookahead`` builds it from
            ``planner.ours`` (conf/planner/ours.yaml, with ``carry_through: false``).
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
        wall_band_m: cells whose centre lies this close to the grid's edge count as against a wall (m).
        trap_weight: weight of the wall-band term ``trap`` (0: off; the value is the plain predicted EMD).
        heap: where the model puts a sweep's arriving load: ``"ahead"``, at the end line or ``ahead_m``
            (0 or 0.02 m, fitted) beyond it (:data:`~planners.sweep_model.DEFAULT_GRID`); ``"wedge"``, at
            the end line or as the wedge a blade pushes (fitted;
            :data:`~planners.sweep_model.WEDGE_GRID`). 600 parameter sets either way.
        name: as :class:`~planners.base.Planner`.
        match_tol: as :class:`~planners.base.Planner`.

    OURS's settings go with ``ours`` (``planner.ours.n_samples``); one given here instead
    (``n_samples=...``, ``planner.n_samples``) is refused with a :class:`ValueError` naming its key.
    """

    name = "lookahead"
    solver_keys = (("ours", "solver"),)
    added_settings = tuple((("ours", *path), before) for path, before in OursPlanner.added_settings)

    def __init__(self, ours: OursPlanner | None = None, n_candidates: int = 40, n_excess_candidates: int = 10,
                 horizon: int = 1, beam: int = 4, margin_mm="auto", adaptive: bool = True, memory: int = 20,
                 prior: dict | None = None, wall_band_m: float = 0.02, trap_weight: float = 10.0,
                 heap: str = "ahead", name: str | None = None, match_tol: float = 1e-9, **moved):
        for key in moved:
            if key in _ours_settings():
                raise ValueError(f"planner.{key} is a setting of LOOKAHEAD's OURS: set planner.ours.{key} "
                                 f"(LookaheadPlanner(ours=OursPlanner({key}=...)))")
            raise TypeError(f"LookaheadPlanner.__init__() got an unexpected keyword argument '{key}'")
        ours = OursPlanner() if ours is None else ours
        if not isinstance(ours, OursPlanner):
            raise ValueError(f"planner.ours must be an OURS planner (planners.OursPlanner), got {type(ours).__name__}")
        super().__init__(name=name, width_m=ours.width_m, workspace_m=ours.workspace_m, match_tol=match_tol)
        self.ours = ours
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
        if not isinstance(heap, str) or heap not in HEAPS:
            raise ValueError(f"planner.heap must be one of {', '.join(HEAPS)}, got {heap!r}")
        self.heap = heap
        self.model = SweepModel(prior=prior_params, adaptive=adaptive, memory=memory, grid=HEAPS[heap])
        self.errors_mm: deque[float] = deque(maxlen=int(memory))   # the model's errors on executed sweeps

    # -- the planner interface ----------------------------------------------------------------------

    def ot_problems(self) -> list[tuple[str, str]]:
        # OURS's plan, and the predicted maps' EMD (planners.metrics.emd_mm: POT on the excess maps)
        return [*self.ours.ot_problems(), ("pot", "excess")]

    def set_task(self, grading: bool, blade_for=None) -> None:
        """As :meth:`Planner.set_task`, for LOOKAHEAD and its OURS."""
        super().set_task(grading, blade_for)
        self.ours.set_task(grading, blade_for)

    def reset(self) -> None:
        """As :meth:`Planner.reset`, for LOOKAHEAD's OURS (its own observed sweeps are kept: the
        model learns across episodes only in the same object, as before)."""
        super().reset()
        self.ours.reset()

    @classmethod
    def result_irrelevant_keys(cls, grading: bool) -> tuple[tuple[str, ...], ...]:
        """Its OURS's name, and its OURS's (:meth:`OursPlanner.result_irrelevant_keys`) under ``ours``."""
        return (("ours", "name"), *(("ours", *k) for k in OursPlanner.result_irrelevant_keys(grading)))

    @classmethod
    def resolved_config(cls, node: dict, n_cells: int | None) -> dict:
        """:meth:`Planner.resolved_config`, its OURS's node as OURS resolves it
        (:meth:`OursPlanner.without_inert`)."""
        node = super().resolved_config(node, n_cells)
        if isinstance(node.get("ours"), dict):
            OursPlanner.without_inert(node["ours"])
        return node

    @classmethod
    def current_layout(cls, node: dict) -> dict:
        """A node of the layout before ``planner.ours`` (OURS's settings flat in LOOKAHEAD's node,
        :data:`FLAT_OURS_KEYS`) with them under ``ours``, the OURS that layout built; so such a stored
        run compares as the same run (:meth:`Planner.resolved_config`: ``ours.solver: auto`` resolved)."""
        if "ours" not in node and any(k in node for k in FLAT_OURS_KEYS):
            node["ours"] = {"_target_": "planners.OursPlanner", **{k: node.pop(k) for k in FLAT_OURS_KEYS if k in node}}
        return node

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
                s2, e2, _, _ = self._candidates(preds[k], target, rng, observed=False)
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
        sweep = Sweep(starts[best], ends[best], self.width_m,
                      meta={"predicted_emd_mm": float(predicted_emd[best]), "trap_mm": float(trap_mm[best]),
                            "n_candidates": int(len(starts)),
                            "model": self.model.describe()})
        return self.ours.carried(sweep, current, target)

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

    def _candidates(self, current: HeightMap, target: HeightMap, rng: np.random.Generator, observed: bool = True):
        """``(starts (C, 2), ends (C, 2), proxy scores (C,), n_ours)``: OURS's ``n_ours`` best (highest
        proxy score first), then the excess-to-lack pairs."""
        sampled = self.ours.candidate_set(current, target, rng, score=False, observed=observed)   # OURS's, unscored
        delta_min, workspace = sampled.delta_min_m, self.workspace_for(current)
        s2, e2 = self.ours.along_walls(*self._excess_pairs(current, target, rng, workspace, delta_min), workspace)
        starts = self.clip_points(np.concatenate([sampled.starts_m, s2]), current)
        ends = self.clip_points(np.concatenate([sampled.ends_m, e2]), current)
        from_ours = np.arange(len(starts)) < len(sampled)
        keep = np.linalg.norm(ends - starts, axis=1) > max(delta_min - LENGTH_TOL_M, LENGTH_TOL_M)
        starts, ends, from_ours = starts[keep], ends[keep], from_ours[keep]
        if len(starts) == 0:
            raise NoReachableSweep(f"{self.name}: no candidate sweep lies in the workspace {workspace}")
        _, first = np.unique(np.round(np.hstack([starts, ends]), 9), axis=0, return_index=True)
        order = np.sort(first)                                   # distinct sweeps, first occurrence kept
        starts, ends, from_ours = starts[order], ends[order], from_ours[order]
        # against every edge of T* (and, with planner.ours.proxy=gain, the material in place)
        proxy = self.ours.proxy_scores(starts, ends, self.ours.scored_plan(sampled.plan, current, target))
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
            for back in self.ours.back_offsets(x0, u, workspace):
                starts.append(x0 - back * u)
                ends.append(x1)
        if not starts:
            return np.zeros((0, 2)), np.zeros((0, 2))
        return np.array(starts), np.array(ends)
