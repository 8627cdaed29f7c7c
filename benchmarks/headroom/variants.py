"""Planner variants tried in the headroom study (issue 25), built around a configured OURS.

``python benchmarks/headroom/trace.py OUT.jsonl --variant NAME[:k=v,...] -- <overrides>`` runs one.
"""

from __future__ import annotations

import numpy as np

from planners.ours import OursPlanner
from planners.walls import along_walls, footprint_gaps_m, wall_gaps_m
from tabletop.heightmap import keep_blade_inside


def executed(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, walls_m, clearance_m: float,
             face_clearance_m: float | None = None, thickness_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The candidates as the tool runs them: each ``(start, end)`` through
    :func:`~planners.heightmap.keep_blade_inside` with the walls ``walls_m = (x0, x1, y0, y1)``."""
    s_out, e_out = np.empty_like(starts_m, dtype=float), np.empty_like(ends_m, dtype=float)
    for k, (s, e) in enumerate(zip(starts_m, ends_m)):
        s_out[k], e_out[k] = keep_blade_inside(s, e, width_m, walls_m, clearance_m, thickness_m,
                                               face_keep_off_m=face_clearance_m)
    return s_out, e_out


def wall_hugging(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, walls_m, snap_m: float,
                 clearance_m: float, min_along: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Wall-hugging variants ``(starts (K, 2), ends (K, 2))`` of the candidates: each translated
    sideways until its blade side runs ``clearance_m`` off the wall (tried, not kept; README).

    A candidate gets one for each wall that its footprint's side comes within ``(clearance_m,
    snap_m]`` of while it runs along that wall (``|n . t| >= min_along`` for the wall's tangent ``t``,
    so a sweep straight at a wall is not moved sideways): the candidate translated along the wall's
    normal until that side runs ``clearance_m`` from it. Variants that would then leave the walls'
    box on the other side are dropped (a workspace narrower than the move)."""
    if snap_m <= clearance_m or len(starts_m) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    gaps = footprint_gaps_m(starts_m, ends_m, width_m, walls_m)
    d = ends_m - starts_m
    n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    out_s, out_e = [], []
    for w, (axis, sign) in enumerate(((0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0))):
        along = np.abs(n[:, 1 - axis])              # the wall's tangent is the other axis
        pick = (gaps[:, w] > clearance_m + 1e-9) & (gaps[:, w] <= snap_m) & (along >= min_along)
        if not pick.any():
            continue
        shift = np.zeros((int(pick.sum()), 2))
        shift[:, axis] = sign * (gaps[pick, w] - clearance_m)
        s, e = starts_m[pick] + shift, ends_m[pick] + shift
        other = footprint_gaps_m(s, e, width_m, walls_m)
        ok = np.all(other >= clearance_m - 1e-9, axis=1)
        out_s.append(s[ok])
        out_e.append(e[ok])
    if not out_s:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(out_s), np.concatenate(out_e)


class WallOurs(OursPlanner):
    """OURS whose candidates are scored as executed (kept ``clearance_m`` off the walls) plus
    wall-hugging variants within ``snap_m``."""

    def __init__(self, base: OursPlanner, clearance_m=0.002, face_m=0.01, snap_m=0.03, hug=True, execd=True,
                 along=False, min_along=0.9, n=None):
        self.__dict__.update(base.__dict__)
        if n is not None:
            self.n_samples = int(n)
        self.clearance_m, self.face_m, self.snap_m, self.hug, self.execd = clearance_m, face_m, snap_m, hug, execd
        self.along, self.min_along = along, min_along

    def candidates(self, plan, delta_min, rng, workspace_m=None):
        s, e = super().candidates(plan, delta_min, rng, workspace_m)
        walls = workspace_m
        if self.along:
            s, e = along_walls(s, e, self.width_m, walls, self.snap_m, self.clearance_m, self.min_along)
        if self.hug:
            hs, he = wall_hugging(s, e, self.width_m, walls, self.snap_m, self.clearance_m)
            s, e = np.concatenate([s, hs]), np.concatenate([e, he])
        if self.execd:
            s, e = executed(s, e, self.width_m, walls, self.clearance_m, self.face_m)
        return s, e


class _Reweighted:
    """A transport plan whose edges are sampled by ``mass * length`` (their share of W1)."""

    def __init__(self, plan):
        self._plan = plan
        self.mass = plan.mass * plan.edge_lengths_m

    def __getattr__(self, name):
        return getattr(self._plan, name)


class CostOurs(WallOurs):
    """WallOurs with the edges sampled in proportion to their share of the transport cost; with
    ``mix`` > 0, that many extra edges so sampled on top of OURS's own ``n_samples`` by mass."""

    def __init__(self, base, mix=0, **kw):
        super().__init__(base, **kw)
        self.mix = int(mix)

    def candidates(self, plan, delta_min, rng, workspace_m=None):
        if not self.mix:
            return super().candidates(_Reweighted(plan), delta_min, rng, workspace_m)
        s, e = super().candidates(plan, delta_min, rng, workspace_m)
        n = self.n_samples
        self.n_samples = self.mix
        try:
            s2, e2 = super().candidates(_Reweighted(plan), delta_min, rng, workspace_m)
        finally:
            self.n_samples = n
        return np.concatenate([s, s2]), np.concatenate([e, e2])


class _Wrapped:
    """A planner variant that hands everything it does not define to ``base``, the planner."""

    def __getattr__(self, name):
        return getattr(self.base, name)

    def __call__(self, current, target, rng=None):
        return self.base(current, target, rng)


class EarlyModel(_Wrapped):
    """A configured LOOKAHEAD that trusts its model fully (``margin_mm=0``) for its first ``k`` sweeps,
    then plans as ``after``: ``"auto"`` (LOOKAHEAD's own margin) or ``"ours"`` (its OURS alone)."""

    def __init__(self, base, k=3, after="ours", prior=False):
        self.base, self.k, self.after, self.calls, self.prior = base, int(k), after, 0, bool(prior)

    def __call__(self, current, target, rng=None):
        self.calls += 1
        if self.calls <= self.k:
            self.base.margin_mm = 0.0
            return self.base(current, target, rng)
        self.base.margin_mm = "auto"
        if self.after == "ours":
            return self.base.ours(current, target, rng)
        return self.base(current, target, rng)

    def observe(self, before, sweep, after):
        if self.prior and self.calls < self.k:   # the early choices use the prior model only
            return
        if self.after == "ours" and self.calls >= self.k:   # the model is not used again
            return
        self.base.observe(before, sweep, after)


class ArbitratedOurs(_Wrapped):
    """OURS whose sweep, while the gain proxy is active (``always``: at every step), is the one of
    least push-model W1 among the ``k`` best distinct-start candidates of each proxy (``G`` and
    ``g``), instead of the active proxy's best alone: the push model (:mod:`planners.push_model`)
    predicts each one's map and :func:`planners.ot.emd_m` scores it against the target."""

    def __init__(self, base, k=3, always=False, kp=None):
        self.base, self.k, self.always = base, int(k), bool(always)
        self.kp = self.k if kp is None else int(kp)    # the other proxy's candidates
        base._plan = self._plan

    @staticmethod
    def _top(scores, starts, k):
        """Indices of the best candidate of each of the ``k`` best-scoring distinct starts."""
        from planners.ours import distinct_starts
        return distinct_starts(np.argsort(-scores, kind="stable"), starts, k)

    def _plan(self, current, target, rng):
        from planners.heightmap import Sweep
        from planners.ot import emd_m
        from planners.push_model import push
        b = self.base
        cands = b.candidate_set(current, target, rng)
        scores = cands.scores
        best = int(np.argmax(scores))
        if b.active_proxy == "gain" or self.always:
            active = b.active_proxy
            b.active_proxy = "paper" if active == "gain" else "gain"
            other = b.proxy_scores(cands.starts_m, cands.ends_m, b.scored_plan(cands.plan, current, target))
            b.active_proxy = active
            pool = self._top(scores, cands.starts_m, self.k)
            pool += [i for i in self._top(other, cands.starts_m, self.kp) if i not in pool]
            w1 = [emd_m(push(current, Sweep(cands.starts_m[i], cands.ends_m[i], b.width_m)), target, b.solver)
                  for i in pool]
            best = pool[int(np.argmin(w1))]
        return b.chosen(cands, best, current, target)


class ModelPick(_Wrapped):
    """OURS whose first ``steps`` sweeps (``steps=0``: every sweep) are each the one of least predicted
    W1 among the ``k`` best distinct-start candidates of its active proxy, the map after each predicted
    by ``model``: ``learned`` (:class:`planners.learned_model.LearnedSweepModel`, ``weights`` its file),
    ``sweep`` (the adaptive :class:`planners.sweep_model.SweepModel`, fitted to the sweeps observed so
    far) or ``push`` (the paper's push model); ``during="gain"``: only while the gain proxy scores."""

    def __init__(self, base, k=10, steps=3, model="learned", weights=None, during="all"):
        from planners.learned_model import LearnedSweepModel
        from planners.push_model import push
        from planners.sweep_model import SweepModel
        self.base, self.k, self.steps, self.model_name = base, int(k), int(steps), str(model)
        if self.model_name == "learned":
            self.model = LearnedSweepModel(weights)
        elif self.model_name == "sweep":
            self.model = SweepModel()
        elif self.model_name == "push":
            self.model = None
            self._push = push
        else:
            raise SystemExit(f"variants: pick model must be learned, sweep or push, got {model!r}")
        if during not in ("all", "gain"):
            raise SystemExit(f"variants: pick during must be all or gain, got {during!r}")
        self.during = during
        self.done = 0
        base._plan = self._plan

    def predict(self, current, sweep):
        return self._push(current, sweep) if self.model is None else self.model.predict(current, sweep)

    def reset(self):
        self.done = 0
        if self.model_name == "sweep":
            self.model.reset()
        self.base.reset()

    def observe(self, before, sweep, after):
        if self.model_name == "sweep":
            self.model.observe(before, sweep, after)
        self.base.observe(before, sweep, after)

    def _plan(self, current, target, rng):
        b = self.base
        cands = b.candidate_set(current, target, rng)
        scores = cands.scores
        best = int(np.argmax(scores))
        pred = None
        if (self.steps <= 0 or self.done < self.steps) and (self.during == "all" or b.active_proxy == "gain"):
            best, pred = b.model_choice(cands, current, target, self.k,
                                        lambda cur, sweep: self.predict(cur, b.carried(sweep, cur, target)))
        self.done += 1
        return b.chosen(cands, best, current, target, **({} if pred is None else {"predicted_emd_mm": pred}))


class RingPick(_Wrapped):
    """OURS with the learned pick also offered sweeps out of the outer cell ring: ``n`` more edges of
    the transport map sampled by mass among those whose source cell touches a wall (made into
    candidates as OURS's own: every ``delta_refine_m`` along, every back-off, the wall rule), and the
    ``r`` best-scoring distinct starts among the candidates that start within one cell of a wall added
    to the model's pool of the ``k`` best; the model's choice runs where its predicted W1 is below
    ``1 - margin`` times the proxy's best's (``margin``: the planner's ``model_margin`` unless given)."""

    def __init__(self, base, n=10, r=3, k=None, margin=None):
        if base._model is None:
            raise SystemExit("variants: ring needs planner.model_pick > 0")
        self.base, self.n, self.r = base, int(n), int(r)
        self.k = base.model_pick if k is None else int(k)
        self.margin = base.model_margin if margin is None else float(margin)
        self._candidates = base.candidates
        base.candidates = self.candidates
        base._plan = self._plan

    def candidates(self, plan, delta_min, rng, workspace_m=None):
        b = self.base
        starts, ends = self._candidates(plan, delta_min, rng, workspace_m)
        if self.n <= 0 or workspace_m is None:
            return starts, ends
        ring = np.flatnonzero((wall_gaps_m(plan.src_xy_m, workspace_m) < self._res)
                              & (plan.edge_lengths_m >= delta_min))
        if ring.size == 0:
            return starts, ends
        p = plan.mass[ring] / plan.mass[ring].sum()
        s2, e2 = b.edge_sweeps(plan, ring[rng.choice(ring.size, size=self.n, p=p)], delta_min, workspace_m)
        return np.concatenate([starts, s2]), np.concatenate([ends, e2])

    def _plan(self, current, target, rng):
        from planners.ours import distinct_starts
        b = self.base
        self._res = current.resolution_m
        cands = b.candidate_set(current, target, rng)
        scores = cands.scores
        order = np.argsort(-scores, kind="stable")
        pool = distinct_starts(order, cands.starts_m, self.k)
        st = cands.starts_m
        gap = wall_gaps_m(st, b.workspace_for(current))
        at_wall = order[gap[order] < current.resolution_m + b.width_m / 2]
        for i in distinct_starts(at_wall, st, self.r):
            if i not in pool:
                pool.append(i)
        best, pred = b.model_choice(cands, current, target, margin=self.margin, pool=pool)
        ring_pick = pool.index(best) >= min(self.k, len(pool)) or gap[best] < current.resolution_m + b.width_m / 2
        return b.chosen(cands, best, current, target, predicted_emd_mm=pred, ring_pick=bool(ring_pick))


class EndOffWall(_Wrapped):
    """OURS (with its learned pick, if on) without the candidates that start and end within ``m`` of a
    wall where the target holds nothing within ``m`` of the end (the sweeps that fill the outer cells
    on gather from uniform, session h29's traces); all kept where that would leave none."""

    def __init__(self, base, m=0.06):
        self.base, self.m = base, float(m)
        base._plan = self._plan

    def _plan(self, current, target, rng):
        from dataclasses import replace
        b = self.base
        cands = b.candidate_set(current, target, rng)
        walls = b.workspace_for(current)
        full = target.centres_m()[target.heights_m.ravel() > 0]
        near_target = np.array([bool(np.any(np.linalg.norm(full - e, axis=1) <= self.m)) for e in cands.ends_m])
        bad = (wall_gaps_m(cands.starts_m, walls) <= self.m) & (wall_gaps_m(cands.ends_m, walls) <= self.m) \
            & ~near_target
        if bad.all():
            bad[:] = False
        scores = np.where(bad, -np.inf, cands.scores)
        kept = replace(cands, scores=scores)
        best, meta = int(np.argmax(scores)), {}
        if b._model is not None:
            best, meta["predicted_emd_mm"] = b.model_choice(kept, current, target)
        return b.chosen(cands, best, current, target, scores=scores, dropped=int(bad.sum()), **meta)


class RatioHandover(_Wrapped):
    """OURS whose gain proxy also gives way to the paper's once the observed W1 has fallen to ``r``
    times the W1 of the episode's first planning step (the first call, or the first after the
    target changed), besides ``gain_overlap``."""

    def __init__(self, base, r=0.35):
        self.base, self.r, self.first, self.key = base, float(r), None, None
        self._choose = base.choose_proxy
        base.choose_proxy = self.choose_proxy

    def choose_proxy(self, current, target, w1_m=None):
        from planners.ot import transport_plan
        active = self._choose(current, target, w1_m)
        w1 = transport_plan(current, target, solver=self.base.solver, mode=self.base.ot_mode).cost_m
        key = hash(target.heights_m.tobytes())
        if self.key != key:
            self.key, self.first = key, w1
        if active == "gain" and w1 <= self.r * self.first:
            self.base.active_proxy = active = "paper"
        return active


class StallHandover(RatioHandover):
    """OURS whose gain proxy also gives way (for good) to the paper's once the observed W1 fell by
    less than ``eps`` (a fraction) over the last ``k`` sweeps, besides ``gain_overlap``: the tuning runs' form of
    what ships as ``planner.gain_stall_sweeps`` / ``gain_stall_drop`` (the same runs, bit for bit)."""

    def __init__(self, base, k=3, eps=0.05):
        super().__init__(base)
        self.k, self.eps, self.hist, self.latched = int(k), float(eps), [], False

    def choose_proxy(self, current, target, w1_m=None):
        from planners.ot import transport_plan
        active = self._choose(current, target, w1_m)
        w1 = transport_plan(current, target, solver=self.base.solver, mode=self.base.ot_mode).cost_m
        key = hash(target.heights_m.tobytes())
        if self.key != key:
            self.key, self.hist, self.latched = key, [], False
        self.hist.append(w1)
        if len(self.hist) > self.k and self.hist[-1] >= (1 - self.eps) * self.hist[-1 - self.k]:
            self.latched = True
        if active == "gain" and self.latched:
            self.base.active_proxy = active = "paper"
        return active


class GainSamples(_Wrapped):
    """OURS sampling ``n`` edges of the transport map (instead of ``n_samples``) while the gain proxy
    is the one scoring (``active_proxy == "gain"``: the early, large moves), ``n_samples`` after."""

    def __init__(self, base, n=20):
        self.base, self.n = base, int(n)
        self._candidates = base.candidates
        base.candidates = self.candidates

    def candidates(self, plan, delta_min, rng, workspace_m=None):
        keep = self.base.n_samples
        if self.base.active_proxy == "gain":
            self.base.n_samples = self.n
        try:
            return self._candidates(plan, delta_min, rng, workspace_m)
        finally:
            self.base.n_samples = keep


class CrossPairs(GainSamples):
    """OURS whose candidate set, while the gain proxy scores, also holds ``n`` DIFF-MAP-style pairs
    drawn from the transport map: a start at an edge's source and an end at the target of another
    edge (both drawn by mass), each at every ``delta_refine_m`` along the way and every back-off, as
    OURS's own edges are; the wall rule applied to all."""

    def candidates(self, plan, delta_min, rng, workspace_m=None):
        b = self.base
        starts, ends = self._candidates(plan, delta_min, rng, workspace_m)
        if b.active_proxy != "gain" or self.n <= 0:
            return starts, ends
        p = plan.mass / plan.mass.sum()
        i = rng.choice(p.size, size=self.n, p=p)
        j = rng.choice(p.size, size=self.n, p=p)
        s2, e2 = [], []
        for x0, x1 in zip(plan.src_xy_m[i], plan.tgt_xy_m[j]):
            length = float(np.linalg.norm(x1 - x0))
            if length < max(delta_min, 1e-9):
                continue
            d = np.arange(b.delta_refine_m, length, b.delta_refine_m)
            d = np.append(d[(d >= delta_min) & (d < length - 1e-9)], length)
            u = (x1 - x0) / length
            for back in b.back_offsets(x0, u, workspace_m):
                s2.append(np.broadcast_to(x0 - back * u, (d.size, 2)))
                e2.append(x0 + d[:, None] * u)
        if not s2:
            return starts, ends
        s2, e2 = b.along_walls(np.concatenate(s2), np.concatenate(e2), workspace_m)
        return np.concatenate([starts, s2]), np.concatenate([ends, e2])


def make(spec: str, base):
    name, _, args = spec.partition(":")
    kw = {}
    for item in filter(None, args.split(",")):
        k, v = item.split("=")
        if v.lower() in ("true", "false"):
            kw[k] = v.lower() == "true"
        else:
            try:
                kw[k] = float(v)
            except ValueError:
                kw[k] = v
    if name == "wall":
        return WallOurs(base, **kw)
    if name == "early":
        return EarlyModel(base, k=kw.get("k", 3), after=kw.get("after", "ours"), prior=kw.get("prior", False))
    if name == "ratio":
        return RatioHandover(base, r=kw.get("r", 0.35))
    if name == "stall":
        return StallHandover(base, k=kw.get("k", 3), eps=kw.get("eps", 0.05))
    if name == "gainl":
        return GainSamples(base, n=kw.get("n", 20))
    if name == "xpairs":
        return CrossPairs(base, n=kw.get("n", 10))
    if name == "arb":
        return ArbitratedOurs(base, k=kw.get("k", 3), always=kw.get("always", False), kp=kw.get("kp"))
    if name == "pick":
        return ModelPick(base, k=kw.get("k", 10), steps=kw.get("steps", 3), model=kw.get("model", "learned"),
                         weights=kw.get("weights"), during=kw.get("during", "all"))
    if name == "endwall":
        return EndOffWall(base, m=kw.get("m", 0.06))
    if name == "ring":
        return RingPick(base, n=kw.get("n", 10), r=kw.get("r", 3), k=kw.get("k"), margin=kw.get("margin"))
    if name == "cost":
        return CostOurs(base, **kw)
    raise SystemExit(f"variants: unknown variant {name!r}")
