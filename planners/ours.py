"""OURS: the paper's OT next-best-sweep planner (Sec. III-E).

1. Solve ``T* = OT(h~_S, h~_T; C)`` exactly (:func:`planners.ot.transport_plan`).
2. Sample ``L`` edges ``(i, j) ~ T`` among the non-trivial ones (``||X_T,j - X_S,i|| >= delta_min``);
   each gives ``X_start = X_S,i``, ``X_end = X_T,j`` and further candidates whose ends are interpolated
   from ``X_start`` towards ``X_end`` every ``delta_refine`` metres.
3. Score every candidate ``a`` with the proxy score (Sec. III-E)::

       g(T, a) = sum_i 1_P(X_S,i) sum_j T_ij r(i, j)
       r(i, j) = alpha_plus * max(n_fw . t_edge, 0) + alpha_minus * min(n_fw . t_error, 0)

   with ``t_edge = X_T,j - X_S,i``, the push-model prediction ``X_S,i + t_fw`` where
   ``t_fw = (L_a - s_i) n_fw`` (:mod:`planners.push_model`), and ``t_error = X_T,j - (X_S,i + t_fw)``,
   so ``n_fw . t_error = n_fw . t_edge - (L_a - s_i)``: negative when the sweep would push mass past
   where the transport map sends it (overshoot, weighted by ``alpha_minus``).
4. Return the best-scoring candidate. All candidates are scored at once as a candidates x edges
   array (no Python loop over candidates).

Grading (``+task=level``, :attr:`planners.base.Planner.grading`), beyond the paper: with
``carry_through`` (default on) the chosen sweep is then carried on along its direction, past the end
the transport map gives it, as far as the predicted squared height error to the target keeps falling.
A grading blade drops its load into every cell below its edge it passes (:mod:`planners.push_model`),
so the end the map gives is where a scraping sweep would dump the whole load on one cell, not where a
grading blade runs empty: for each extension ``k * dx`` (``dx`` one cell, ``k = 0, 1, ...``, at most
``CARRY_STEPS_MAX`` steps up to the workspace boundary) the grading push model predicts the map ``h_k``
and the volume ``R_k`` the blade still carries at the end line; the extensions stop where the load is
spent (``R_k <= 1e-3 R_0``) and end at least ``carry_margin_m`` from the workspace boundary, and of
those the sweep of least ``sum_i (h_k,i - h*_i)^2`` is returned (``k = 0`` on ties). A sweep is carried
on only when its own end line would receive a pile: when the volume ``R_0`` the model predicts the
blade still carries there, spread over the end strip (blade width x one cell), stands higher than
the blade height ``b``. Smaller rests are left where the map sends them: carrying them on buys a
sub-millimetre gain in the model that grains of a few millimetres do not deliver, and runs the blade
to the walls, where what it carries piles up. The margin is for the heap a real blade pushes ahead
of itself, which the push model does not have: a carry that ends at the wall leaves it there
(benchmarks/RESULTS.md, "Levelling: carry-through").

Option beyond the paper (off by default): ``back_offsets_m`` adds, for every sampled edge, candidates
whose start lies that far *behind* ``X_S,i`` along the edge direction (never leaving the workspace),
with the same ends. They are scored by the same ``g(T, a)``, so the planner can choose a sweep that
also collects the material lying behind the sampled cell. The paper's candidate set is
``back_offsets_m = (0,)``.

The wall rule (beyond the paper, off by default, on in ``planner=ours``; issue 25): a blade that
starts beside a wall and leaves it at a small angle opens a wedge between its side and the wall, and
the heap it pushes spills sideways into it (one such sweep put 3.7 % of the material into the outer
cell ring at once; benchmarks/headroom/). With ``along_walls_m = a > 0`` every candidate whose blade
side starts within ``a`` of a wall and whose direction ``n`` runs along it (``|n . t| >=``
:data:`ALONG_WALL_COS`, ``t`` the wall's tangent) is run parallel to that wall with its side
``wall_clearance_m`` off it: the start is moved onto that line and the end given the same coordinate
across the wall (:func:`planners.walls.along_walls`), before it is scored.

The transport-gain proxy (beyond the paper, ``proxy="gain"``, off by default; issue 25): instead of
``g(T, a)`` every candidate is scored by the transport cost its push-model move saves on the map::

    G(T, a) = sum_i 1_P(X_S,i) sum_j T_ij (||t_edge|| - ||t_edge - d_i n_fw||),   d_i = L_a - s_i

i.e. every unit of mass in the patch moved to ``X_S,i + d_i n_fw`` (the push model) while keeping the
target ``X_T,j`` the map gave it. That assignment is still a feasible transport plan after the move,
so ``W1(after) <= W1(before) - G(T, a)`` under the push model (up to the model's snapping of moved
mass to cell centres): ``G`` is a lower bound on the W1 decrease, and the candidate of largest ``G``
is the one whose guaranteed decrease is largest. Per edge the term is ``d`` while the move stays
short of the target and along it, and falls at slope 1 past it (``g``'s overshoot weight
``alpha_minus = 100`` makes any overshoot prohibitive, so ``g`` prefers sweeps that end before any
of the material they collect would be carried past its target: on a blob to be split, short ones).
With ``ot_mode="excess"`` the plan has no edge for material already in place (``min(h~_S, h~_T)``
per cell); for this proxy it is added as zero-length edges (:meth:`OursPlanner.scored_plan`), so
moving it by ``d`` costs ``d``.

The learned pick (beyond the paper, ``model_pick = k > 0``, off by default; issue 25): of the ``k``
best-scoring candidates of distinct starts under the active proxy (the best length of each of the
``k`` best (edge, back-off) pairs, :func:`distinct_starts`), the planner runs the one whose map after
the sweep, predicted by the learned sweep model (:class:`planners.learned_model.LearnedSweepModel`,
a small network trained on simulated transitions, never given the material), is closest to the
target: ``argmin_a W1(h~_pred(a), h~_T)``. The proxy proposes, the model chooses. With a margin
``m = model_margin > 0`` the model overrules the proxy's own best candidate ``a_0`` only where it
predicts a clear gain, ``W1(h~_pred(a*)) < (1 - m) W1(h~_pred(a_0))``: late in an episode the
candidates' outcomes differ by about what a re-run of the same sweep varies (the headroom record's
jitter study), and there the proxy's choice stands.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass

import numpy as np

from planners.base import LENGTH_TOL_M, NoReachableSweep, Planner, TargetReached
from planners.heightmap import HeightMap, Sweep
from planners.ot import DEFAULT_SOLVER, TransportPlan, check_solver, transport_plan
from planners.push_model import grade_with_rest
from planners.walls import along_walls

__all__ = ["OursPlanner", "CandidateSet", "score_sweeps", "distinct_starts", "PROXIES", "DENSE_SCORE_MAX_PAIRS",
           "CARRY_STEPS_MAX", "ALONG_WALL_COS"]

#: The wall rule (``along_walls_m``) turns a sweep that runs within ``arccos(0.8)`` = 37 deg of a
#: wall's direction (tuned on gather from uniform, seeds 10-15: 0.9 and 0.7 were tried).
ALONG_WALL_COS = 0.8

#: ``planner.proxy``: the candidates' score, the paper's ``g(T, a)`` or the transport gain
PROXIES = ("paper", "gain")

#: The most extensions :meth:`OursPlanner.carry_through` tries beyond ``k = 0`` (spaced more widely
#: than a cell when the workspace boundary lies further away).
CARRY_STEPS_MAX = 64


#: Above this many candidate-edge pairs :func:`score_sweeps` scores the candidates that share a start
#: against only the edges whose source lies in their bounding box (large maps); at or below it, one
#: dense array.
DENSE_SCORE_MAX_PAIRS = 2_000_000


def score_sweeps(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, src_xy_m: np.ndarray,
                 tgt_xy_m: np.ndarray, mass: np.ndarray, alpha_plus: float, alpha_minus: float,
                 proxy: str = "paper") -> np.ndarray:
    """Proxy scores ``g(T, a)`` of ``C`` sweeps (``starts_m``, ``ends_m``: ``(C, 2)``) against the
    ``E`` transport edges (``src_xy_m``, ``tgt_xy_m``: ``(E, 2)``, ``mass``: ``(E,)``). Returns ``(C,)``.

    Up to ``DENSE_SCORE_MAX_PAIRS`` pairs ``C * E`` this is one ``C x E`` array; above, the candidates
    that share a start are scored against the edges whose source lies in their footprints' bounding
    box (the others add 0), which gives the same scores up to the order of the floating-point sum.

    ``proxy="gain"`` scores the transport gain :func:`_gain_dense` instead of ``g(T, a)`` (the alphas
    unused)."""
    if proxy not in PROXIES:
        raise ValueError(f"planner.proxy must be one of {', '.join(PROXIES)}, got {proxy!r}")
    dense = _score_dense if proxy == "paper" else _gain_dense
    if starts_m.shape[0] * src_xy_m.shape[0] <= DENSE_SCORE_MAX_PAIRS:
        return dense(starts_m, ends_m, width_m, src_xy_m, tgt_xy_m, mass, alpha_plus, alpha_minus)
    order = np.argsort(src_xy_m[:, 0], kind="stable")
    sx, sy = src_xy_m[order, 0], src_xy_m[order, 1]
    pad = width_m / 2 + 1e-6
    lo = np.minimum(starts_m, ends_m) - pad
    hi = np.maximum(starts_m, ends_m) + pad
    # Candidates sharing a start (one sampled edge and back-off, several ends) are scored together
    # against the edges in the union of their boxes: a few dense blocks instead of one per candidate.
    _, group = np.unique(starts_m, axis=0, return_inverse=True)
    group = group.ravel()
    scores = np.zeros(starts_m.shape[0])
    for g in range(int(group.max()) + 1):
        members = np.flatnonzero(group == g)
        glo, ghi = lo[members].min(axis=0), hi[members].max(axis=0)
        first, last = np.searchsorted(sx, glo[0], side="left"), np.searchsorted(sx, ghi[0], side="right")
        ys = sy[first:last]
        idx = order[first:last][(ys >= glo[1]) & (ys <= ghi[1])]
        if idx.size:
            scores[members] = dense(starts_m[members], ends_m[members], width_m, src_xy_m[idx],
                                    tgt_xy_m[idx], mass[idx], alpha_plus, alpha_minus)
    return scores


def _score_dense(starts_m, ends_m, width_m, src_xy_m, tgt_xy_m, mass, alpha_plus, alpha_minus) -> np.ndarray:
    """:func:`score_sweeps` as one ``C x E`` array."""
    vec = ends_m - starts_m
    length = np.linalg.norm(vec, axis=1)
    n = vec / np.maximum(length, 1e-12)[:, None]                       # n_fw, (C, 2)
    perp = np.stack([-n[:, 1], n[:, 0]], axis=1)
    rel_x = src_xy_m[None, :, 0] - starts_m[:, None, 0]                # (C, E)
    rel_y = src_xy_m[None, :, 1] - starts_m[:, None, 1]
    s = rel_x * n[:, None, 0] + rel_y * n[:, None, 1]                  # along-sweep coordinate of X_S,i
    lat = rel_x * perp[:, None, 0] + rel_y * perp[:, None, 1]
    eps = 1e-9
    inside = (s >= -eps) & (s <= length[:, None] + eps) & (np.abs(lat) <= width_m / 2 + eps)
    edge = tgt_xy_m - src_xy_m                                         # t_edge, (E, 2)
    proj = n[:, None, 0] * edge[None, :, 0] + n[:, None, 1] * edge[None, :, 1]  # n_fw . t_edge
    err = proj - (length[:, None] - s)                                 # n_fw . t_error
    r = alpha_plus * np.maximum(proj, 0.0) + alpha_minus * np.minimum(err, 0.0)
    return np.einsum("ce,e->c", inside * r, mass)


def _gain_dense(starts_m, ends_m, width_m, src_xy_m, tgt_xy_m, mass, alpha_plus=None, alpha_minus=0.0) -> np.ndarray:
    """The transport gain of ``C`` sweeps against ``E`` edges (``proxy="gain"``), one ``C x E`` array::

        G(T, a) = sum_i 1_P(X_S,i) sum_j T_ij [||t_edge|| - ||t_edge - d_i n_fw||
                                               + lambda min(n_fw . t_edge - d_i, 0)],  d_i = L_a - s_i

    the transport cost the push model's move of each source in the patch (to ``X_S,i + d_i n_fw``)
    saves if every moved unit keeps its target ``X_T,j``. Since that plan stays feasible after the
    move, ``W1(after) <= W1(before) - G``: ``G`` is a lower bound on the W1 decrease under the push
    model (up to the model putting moved material on cell centres, at most half a cell's diagonal
    per unit of mass moved). An edge carried past its target loses at slope 1 (not ``alpha_minus``),
    one pushed against its direction loses what it is moved. ``lambda`` (``alpha_minus`` here:
    ``gain_overshoot``, default 0) charges the push past the target along ``n_fw`` (``g``'s overshoot
    term) once more at that weight."""
    vec = ends_m - starts_m
    length = np.linalg.norm(vec, axis=1)
    n = vec / np.maximum(length, 1e-12)[:, None]
    perp = np.stack([-n[:, 1], n[:, 0]], axis=1)
    rel_x = src_xy_m[None, :, 0] - starts_m[:, None, 0]
    rel_y = src_xy_m[None, :, 1] - starts_m[:, None, 1]
    s = rel_x * n[:, None, 0] + rel_y * n[:, None, 1]
    lat = rel_x * perp[:, None, 0] + rel_y * perp[:, None, 1]
    eps = 1e-9
    inside = (s >= -eps) & (s <= length[:, None] + eps) & (np.abs(lat) <= width_m / 2 + eps)
    d = np.maximum(length[:, None] - s, 0.0)                          # how far the push moves X_S,i
    edge = tgt_xy_m - src_xy_m
    ex = edge[None, :, 0] - d * n[:, None, 0]
    ey = edge[None, :, 1] - d * n[:, None, 1]
    gain = np.linalg.norm(edge, axis=1)[None, :] - np.hypot(ex, ey)
    if alpha_minus:
        proj = n[:, None, 0] * edge[None, :, 0] + n[:, None, 1] * edge[None, :, 1]
        gain = gain + alpha_minus * np.minimum(proj - d, 0.0)
    return np.einsum("ce,e->c", inside * gain, mass)


_THREADS: tuple[int, object] | None = None


def _solver_threads():
    """A thread pool with one worker per core this process may use (made again after a fork)."""
    global _THREADS
    if _THREADS is None or _THREADS[0] != os.getpid():
        from concurrent.futures import ThreadPoolExecutor

        _THREADS = (os.getpid(), ThreadPoolExecutor(max_workers=len(os.sched_getaffinity(0)),
                                                    thread_name_prefix="sandsim-w1"))
    return _THREADS[1]


def distinct_starts(order: np.ndarray, starts_m: np.ndarray, k: int) -> list[int]:
    """The first ``k`` candidates in ``order`` with distinct starts (to 0.1 mm): OURS's candidates of one
    sampled edge and back-off share their start and differ in length, so this is the best-scoring
    length of each of the ``k`` best (edge, back-off) pairs, the best of all first."""
    out, seen = [], set()
    for c in order:
        key = tuple(np.round(starts_m[c] * 1e4).astype(int))
        if key not in seen:
            seen.add(key)
            out.append(int(c))
            if len(out) == k:
                break
    return out


def _ray_length_m(x0: np.ndarray, u: np.ndarray, workspace_m) -> float:
    """How far (metres, >= 0) the ray ``x0 + t u`` (``u`` a unit direction) runs before it leaves the
    rectangle ``workspace_m = (x_min, x_max, y_min, y_max)``."""
    x_min, x_max, y_min, y_max = workspace_m
    t_max = np.inf
    for k, (lo, hi) in enumerate(((x_min, x_max), (y_min, y_max))):
        if u[k] > 1e-12:
            t_max = min(t_max, (hi - x0[k]) / u[k])
        elif u[k] < -1e-12:
            t_max = min(t_max, (lo - x0[k]) / u[k])
    return max(float(t_max), 0.0)


@dataclass(frozen=True)
class CandidateSet:
    """OURS's candidate sweeps for one planning step (:meth:`OursPlanner.candidate_set`).

    Attributes:
        starts_m, ends_m: ``(C, 2)`` candidate sweep starts and ends, metres.
        plan: the transport map ``T*`` they were sampled from.
        delta_min_m: the shortest sweep considered on this map (``delta_min_m``, or one cell), metres.
        scores: ``(C,)`` proxy scores ``g(T, a)``; ``None`` for a set not scored yet.
    """

    starts_m: np.ndarray
    ends_m: np.ndarray
    plan: TransportPlan
    delta_min_m: float
    scores: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.starts_m.shape[0])


class OursPlanner(Planner):
    """The next-best-sweep planner; defaults are the paper's (Sec. IV-C).

    Args:
        alpha_plus: weight of the forward agreement ``max(n_fw . t_edge, 0)``.
        alpha_minus: weight of the overshoot penalty ``min(n_fw . t_error, 0)``.
        alpha_minus_grade: the overshoot weight used instead while the sweeps grade
            (:attr:`Planner.grading`, set by ``+task=level``). A grading blade drops what it carries
            into the cells below its edge as it passes them (:mod:`planners.push_model`), so mass
            pushed past an edge's end fills low spots instead of piling up at the end line, the
            overshoot the paper's weight of 100 guards against. Default 1 (benchmarks/RESULTS.md,
            "Levelling on the simulator").
        n_samples: ``L``, the number of edges sampled from ``T``.
        delta_refine_m: spacing of the interpolated sweep ends, metres.
        delta_min_m: shortest sweep considered, metres (``None``: one cell).
        solver: see :func:`planners.ot.transport_plan`.
        ot_mode: see :func:`planners.ot.transport_plan`.
        back_offsets_m: distances (metres, >= 0) by which every candidate's start is also moved back
            along its edge, each giving a scored candidate; starts stop at the workspace boundary.
            ``(0,)`` (default) is the paper's candidate set; keep 0 in the list to keep its candidates.
        carry_through: while grading, carry the chosen sweep on past its end while the grading push
            model's predicted squared height error keeps falling (module docstring,
            :meth:`carry_through`). No effect on the shaping tasks.
        carry_margin_m: the closest a carried sweep's end comes to the workspace boundary, metres.
        along_walls_m: the wall rule (module docstring, :meth:`along_walls`): a candidate whose blade
            side starts within this distance (m) of a wall and that runs along the wall is run parallel
            to it. ``0`` (the default here and the paper): off; ``planner=ours`` sets 0.03. Off while
            the sweeps grade (``+task=level``).
        wall_clearance_m: how far the tool keeps the blade's side off a wall (m), where the wall rule
            puts it: ``backend.spatula.wall_clearance_m`` of the simulator (2 mm).
        proxy: the candidates' score (:data:`PROXIES`): ``"paper"`` (default), ``g(T, a)``; ``"gain"``,
            the transport gain ``G(T, a)`` (module docstring).
        gain_overlap: with ``proxy="gain"``, score by ``G`` only while less than this share of the
            material is in place (``sum_i min(h~_S,i, h~_T,i)``), by ``g`` after (:meth:`choose_proxy`);
            ``1``: always ``G``. The gain is off while the sweeps grade (``+task=level``).
        gain_overshoot: ``lambda`` of ``G``: the extra weight of a push past the target along the sweep
            (0: ``G`` alone, slope 1 past the target).
        gain_stall_sweeps: with ``proxy="gain"``, ``k``: ``G`` also gives way to ``g`` for the rest of
            the episode once the observed ``W1`` fell by less than ``gain_stall_drop`` (a fraction)
            over the last ``k`` steps (:meth:`choose_proxy`); ``0``: off.
        gain_stall_drop: that fraction.
        model_pick: the learned pick (module docstring): the number ``k`` of distinct-start candidates
            whose outcomes the learned sweep model predicts, the closest to the target by predicted W1
            run; ``0`` (default, the paper): off. Off while the sweeps grade (``+task=level``).
        model_margin: the relative margin ``m`` by which the model's choice must be predicted closer
            than the proxy's own best candidate to run instead of it (module docstring); ``0``: any.
        model_weights: the learned model's weight file (``None``: the shipped
            :data:`planners.learned_model.DEFAULT_WEIGHTS`).
    """

    name = "ours"
    solver_keys = (("solver",),)
    #: the wall rule came later (issue 25): a stored run without it ran with it off
    added_settings = ((("along_walls_m",), 0.0), (("wall_clearance_m",), 0.002), (("proxy",), "paper"),
                      (("gain_overshoot",), 0.0), (("gain_overlap",), 1.0),
                      (("gain_stall_sweeps",), 0), (("gain_stall_drop",), 0.05), (("model_pick",), 0),
                      (("model_margin",), 0.0))
    #: the settings that act only while the sweeps grade (``+task=level``): on a shaping task they
    #: cannot change the result (:meth:`result_irrelevant_keys`)
    GRADING_ONLY = ("alpha_minus_grade", "carry_through", "carry_margin_m")
    #: the settings that act only on a shaping task: the wall rule and the gain proxy are off while the
    #: sweeps grade
    SHAPING_ONLY = ("along_walls_m", "wall_clearance_m", "proxy", "gain_overshoot", "gain_overlap",
                    "gain_stall_sweeps", "gain_stall_drop", "model_pick", "model_weights", "model_margin")
    #: the settings that act only with ``proxy="gain"``
    GAIN_ONLY = ("gain_overshoot", "gain_overlap", "gain_stall_sweeps", "gain_stall_drop")

    def __init__(self, alpha_plus: float = 1.0, alpha_minus: float = 100.0, n_samples: int = 10,
                 delta_refine_m: float = 0.02, delta_min_m: float | None = None, solver: str = DEFAULT_SOLVER,
                 ot_mode: str = "full", back_offsets_m=(0.0,), alpha_minus_grade: float = 1.0,
                 carry_through: bool = True, carry_margin_m: float = 0.02, along_walls_m: float = 0.0,
                 wall_clearance_m: float = 0.002, proxy: str = "paper",
                 gain_overlap: float = 1.0, gain_overshoot: float = 0.0, gain_stall_sweeps: int = 0,
                 gain_stall_drop: float = 0.05, model_pick: int = 0, model_weights: str | None = None,
                 model_margin: float = 0.0, **kw):
        super().__init__(**kw)
        if isinstance(model_pick, bool) or not isinstance(model_pick, (int, np.integer)) or model_pick < 0:
            raise ValueError(f"planner.model_pick must be a whole number of candidates >= 0 (0: off), got {model_pick!r}")
        self.model_pick = int(model_pick)
        if isinstance(model_margin, bool) or not isinstance(model_margin, (int, float)) \
                or not 0 <= model_margin < 1:
            raise ValueError(f"planner.model_margin must be a fraction in [0, 1), got {model_margin!r}")
        self.model_margin = float(model_margin)
        self.model_weights = None if model_weights is None else str(model_weights)
        self._model = None
        if self.model_pick:
            from planners.learned_model import LearnedSweepModel
            try:
                self._model = LearnedSweepModel(self.model_weights)
            except ValueError as exc:
                raise ValueError(f"planner.model_weights: {exc}") from None
        if proxy not in PROXIES:
            raise ValueError(f"planner.proxy must be one of {', '.join(PROXIES)}, got {proxy!r}")
        self.proxy = self.active_proxy = proxy
        if isinstance(gain_overlap, bool) or not isinstance(gain_overlap, (int, float)) or not 0 < gain_overlap <= 1:
            raise ValueError(f"planner.gain_overlap must be in (0, 1], got {gain_overlap!r}")
        self.gain_overlap = float(gain_overlap)
        if isinstance(gain_overshoot, bool) or not isinstance(gain_overshoot, (int, float)) or \
                not gain_overshoot >= 0:
            raise ValueError(f"planner.gain_overshoot must be a non-negative weight, got {gain_overshoot!r}")
        self.gain_overshoot = float(gain_overshoot)
        if isinstance(gain_stall_sweeps, bool) or not isinstance(gain_stall_sweeps, (int, np.integer)) or \
                gain_stall_sweeps < 0:
            raise ValueError(f"planner.gain_stall_sweeps must be a whole number of sweeps >= 0 (0: off), "
                             f"got {gain_stall_sweeps!r}")
        if isinstance(gain_stall_drop, bool) or not isinstance(gain_stall_drop, (int, float)) or \
                not 0 <= gain_stall_drop < 1:
            raise ValueError(f"planner.gain_stall_drop must be a fraction in [0, 1), got {gain_stall_drop!r}")
        self.gain_stall_sweeps, self.gain_stall_drop = int(gain_stall_sweeps), float(gain_stall_drop)
        self._stall = None   # (digest of the target's heights, observed W1s towards it in m, stalled)
        for key, value in (("along_walls_m", along_walls_m), ("wall_clearance_m", wall_clearance_m)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"planner.{key} must be a non-negative distance in metres, got {value!r}")
        self.along_walls_m, self.wall_clearance_m = float(along_walls_m), float(wall_clearance_m)
        if not isinstance(carry_through, (bool, np.bool_)):
            raise ValueError(f"planner.carry_through must be true or false, got {carry_through!r}")
        self.carry_through_on = bool(carry_through)
        try:
            self.carry_margin_m = float(carry_margin_m)
        except (TypeError, ValueError):
            self.carry_margin_m = float("nan")
        if not (np.isfinite(self.carry_margin_m) and self.carry_margin_m >= 0):
            raise ValueError(f"planner.carry_margin_m must be a non-negative distance in metres, got {carry_margin_m!r}")
        if alpha_plus < 0 or alpha_minus < 0 or alpha_minus_grade < 0:
            raise ValueError("planner.alpha_plus, planner.alpha_minus and planner.alpha_minus_grade must be "
                             "non-negative")
        self.alpha_minus_grade = float(alpha_minus_grade)
        if int(n_samples) < 1:
            raise ValueError(f"planner.n_samples must be at least 1, got {n_samples!r}")
        if not delta_refine_m > 0:
            raise ValueError(f"planner.delta_refine_m must be a positive step in metres, got {delta_refine_m!r}")
        if delta_min_m is not None and delta_min_m < 0:
            raise ValueError(f"planner.delta_min_m must be non-negative metres, got {delta_min_m!r}")
        self.alpha_plus = float(alpha_plus)
        self.alpha_minus = float(alpha_minus)
        self.n_samples = int(n_samples)
        self.delta_refine_m = float(delta_refine_m)
        self.delta_min_m = None if delta_min_m is None else float(delta_min_m)
        self.solver = solver
        self.ot_mode = ot_mode
        check_solver(solver, ot_mode, solver_key="planner.solver", mode_key="planner.ot_mode")
        try:
            backs = np.unique(np.asarray([float(b) for b in back_offsets_m], dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"planner.back_offsets_m must be a list of distances in metres, "
                             f"got {back_offsets_m!r}") from None
        if backs.size == 0 or not np.all(np.isfinite(backs)) or np.any(backs < 0):
            raise ValueError(f"planner.back_offsets_m must be a non-empty list of non-negative metres, "
                             f"got {back_offsets_m!r}")
        self.back_offsets_m = tuple(float(b) for b in backs)

    def ot_problems(self) -> list[tuple[str, str]]:
        return [(self.solver, self.ot_mode)]

    @classmethod
    def result_irrelevant_keys(cls, grading: bool) -> tuple[tuple[str, ...], ...]:
        """The grading-only settings (:attr:`GRADING_ONLY`) on a task that does not grade, the
        shaping-only ones (:attr:`SHAPING_ONLY`) on one that does."""
        return tuple((k,) for k in (cls.SHAPING_ONLY if grading else cls.GRADING_ONLY))

    @classmethod
    def resolved_config(cls, node: dict, n_cells: int | None) -> dict:
        """:meth:`Planner.resolved_config`, without the gain proxy's settings (:attr:`GAIN_ONLY`) under
        the paper's proxy, where they cannot act (:meth:`without_inert`)."""
        return cls.without_inert(super().resolved_config(node, n_cells))

    @classmethod
    def without_inert(cls, node: dict) -> dict:
        """``node`` (an OURS config node, changed in place) without :attr:`GAIN_ONLY` when its ``proxy``
        is ``paper``, without ``gain_stall_drop`` when ``gain_stall_sweeps`` is 0, and without
        ``model_weights`` and ``model_margin`` when ``model_pick`` is 0."""
        if node.get("proxy", "paper") == "paper":
            for key in cls.GAIN_ONLY:
                node.pop(key, None)
        if node.get("gain_stall_sweeps", 0) == 0:
            node.pop("gain_stall_drop", None)
        if node.get("model_pick", 0) == 0:
            node.pop("model_weights", None)
            node.pop("model_margin", None)
        return node

    @property
    def overshoot_weight(self) -> float:
        """The ``alpha_minus`` of the proxy score now: ``alpha_minus_grade`` while grading."""
        return self.alpha_minus_grade if self.grading else self.alpha_minus

    def proxy_scores(self, starts_m: np.ndarray, ends_m: np.ndarray, plan: TransportPlan, edges=None) -> np.ndarray:
        """``g(T, a)`` (:func:`score_sweeps`) of the sweeps ``starts_m``, ``ends_m`` (``(C, 2)``, this
        planner's blade width) against the edges of ``plan``, weighted with ``alpha_plus`` and
        :attr:`overshoot_weight`. ``edges`` (an index or mask) keeps only some edges: those left out
        must lie outside every candidate's footprint (they add 0)."""
        src, tgt, mass = plan.src_xy_m, plan.tgt_xy_m, plan.mass
        if edges is not None:
            src, tgt, mass = src[edges], tgt[edges], mass[edges]
        minus = self.gain_overshoot if self.active_proxy == "gain" else self.overshoot_weight
        return score_sweeps(starts_m, ends_m, self.width_m, src, tgt, mass, self.alpha_plus, minus, self.active_proxy)

    def choose_proxy(self, current: HeightMap, target: HeightMap, w1_m: float | None = None) -> str:
        """The proxy this step scores with (:attr:`active_proxy`): ``proxy``, except that ``"gain"``
        gives way to ``"paper"``

        * once the overlap ``sum_i min(h~_S,i, h~_T,i)`` of the current and target maps (the share of
          the material already in place) reaches ``gain_overlap``;
        * for the rest of the episode, once the gain stalled (:meth:`gain_stalled`; ``w1_m``, this
          observed step's ``W1``, is recorded there; ``None``: a predicted map, not recorded);
        * while the sweeps grade (``+task=level``: the gain is the plain push model's, not the
          grading one's)."""
        self.active_proxy = "paper" if self.grading else self.proxy
        if self.active_proxy == "gain" and self.gain_overlap < 1.0:
            if float(np.minimum(current.normalised(), target.normalised()).sum()) >= self.gain_overlap:
                self.active_proxy = "paper"
        if self.proxy == "gain" and not self.grading and self.gain_stall_sweeps > 0 and self.gain_stalled(target, w1_m):
            self.active_proxy = "paper"
        return self.active_proxy

    def gain_stalled(self, target: HeightMap, w1_m: float | None) -> bool:
        """Whether the gain has stalled in this episode: at some step ``t`` so far, with ``k =
        gain_stall_sweeps``, the observed ``W1_t >= (1 - gain_stall_drop) W1_{t-k}``. The large moves
        the gain chooses no longer pay once they stop lowering the ``W1`` the planner observes (on
        four heaps to regroup they stalled at about 20 mm, where ``g`` went on to 14-16;
        benchmarks/headroom/README.md). ``w1_m`` (m) is recorded as this step's; the record is kept
        per target (its heights' digest), with the planner (a checkpoint restores it), and
        :meth:`reset` forgets it."""
        key = hashlib.blake2b(np.ascontiguousarray(target.heights_m).tobytes(), digest_size=16).hexdigest()
        if self._stall is None or self._stall[0] != key:
            self._stall = (key, [], False)
        _, w1s, stalled = self._stall
        if w1_m is not None and not stalled:
            w1s.append(float(w1_m))
            k = self.gain_stall_sweeps
            if len(w1s) > k and w1s[-1] >= (1.0 - self.gain_stall_drop) * w1s[-1 - k]:
                stalled = True
                self._stall = (key, [], True)
        return stalled

    def reset(self) -> None:
        """Forget what the last episode set (:meth:`gain_stalled`'s record)."""
        super().reset()
        self._stall = None

    def scored_plan(self, plan: TransportPlan, current: HeightMap, target: HeightMap) -> TransportPlan:
        """The edges the candidates are scored against: ``plan``, and with ``proxy="gain"`` on an
        ``ot_mode="excess"`` plan also a zero-length edge of mass ``min(h~_S,i, h~_T,i)`` in every cell
        (the material already in place, which the excess map leaves out: the gain charges moving it
        by ``d`` as ``d``)."""
        if self.active_proxy != "gain" or self.ot_mode != "excess":
            return plan
        stay = np.minimum(current.normalised(), target.normalised()).ravel()
        cells = np.flatnonzero(stay > 0)
        xy = current.centres_m()[cells]
        return TransportPlan(np.concatenate([plan.src, cells]), np.concatenate([plan.tgt, cells]),
                             np.concatenate([plan.mass, stay[cells]]), np.concatenate([plan.src_xy_m, xy]),
                             np.concatenate([plan.tgt_xy_m, xy]), plan.cost_m, plan.solver)

    def candidate_set(self, current: HeightMap, target: HeightMap, rng: np.random.Generator,
                      score: bool = True, observed: bool = True) -> CandidateSet:
        """OURS's candidates for one step (steps 1-3 of the module docstring): the transport map
        ``T* = OT(h~_S, h~_T)``, ``L`` edges sampled from it, their ends every ``delta_refine_m``, their
        starts backed off by ``back_offsets_m`` (:meth:`candidates`), and, with ``score=True``, the
        sweeps clamped into the workspace and scored (:meth:`proxy_scores`).

        ``score=False`` returns the sweeps as sampled, unscored: for a planner that adds candidates
        of its own before scoring them all (LOOKAHEAD). ``observed=False``: ``current`` is a predicted
        map, not this step's (its ``W1`` is not recorded, :meth:`gain_stalled`). Draws ``rng`` as one
        OURS step does. Raises
        :class:`~planners.base.TargetReached` when every transport edge is shorter than
        ``delta_min``, :class:`~planners.base.NoReachableSweep` when no scored sweep lies in the
        workspace."""
        plan = transport_plan(current, target, solver=self.solver, mode=self.ot_mode)
        self.choose_proxy(current, target, plan.cost_m if observed else None)
        delta_min = current.resolution_m if self.delta_min_m is None else self.delta_min_m
        starts, ends = self.candidates(plan, delta_min, rng, self.workspace_for(current))
        if not score:
            return CandidateSet(starts, ends, plan, delta_min)
        if self.workspace_m is not None:  # score exactly the sweeps that can be executed
            starts, ends = self.clip_points(starts, current), self.clip_points(ends, current)
            keep = np.linalg.norm(ends - starts, axis=1) > LENGTH_TOL_M
            if not keep.any():
                raise NoReachableSweep(f"ours: no candidate sweep lies in the workspace {self.workspace_m}")
            starts, ends = starts[keep], ends[keep]
        # Only edges whose source lies in some candidate's patch contribute to g(T, a): drop those
        # outside the candidates' bounding box (grown by half a blade) before the C x E scoring.
        pad = self.width_m / 2 + 1e-6
        lo = np.minimum(starts.min(axis=0), ends.min(axis=0)) - pad
        hi = np.maximum(starts.max(axis=0), ends.max(axis=0)) + pad
        scored = self.scored_plan(plan, current, target)
        near = np.all((scored.src_xy_m >= lo) & (scored.src_xy_m <= hi), axis=1)
        return CandidateSet(starts, ends, plan, delta_min, self.proxy_scores(starts, ends, scored, near))

    def candidates(self, plan, delta_min: float, rng: np.random.Generator,
                   workspace_m=None) -> tuple[np.ndarray, np.ndarray]:
        """Sampled candidate sweeps ``(starts (C, 2), ends (C, 2))`` from the transport plan.

        ``workspace_m`` = ``(x_min, x_max, y_min, y_max)`` bounds the backed-off starts (needed only
        when ``back_offsets_m`` holds a positive distance)."""
        lengths = plan.edge_lengths_m
        nontrivial = np.flatnonzero(lengths >= max(delta_min - LENGTH_TOL_M, 1e-12))
        if nontrivial.size == 0:
            raise TargetReached(
                f"every remaining transport edge is shorter than delta_min = {delta_min} m: no sweep helps")
        p = plan.mass[nontrivial] / plan.mass[nontrivial].sum()
        picked = nontrivial[rng.choice(nontrivial.size, size=self.n_samples, p=p)]
        return self.edge_sweeps(plan, picked, delta_min, workspace_m)

    def edge_sweeps(self, plan, edges, delta_min: float, workspace_m=None) -> tuple[np.ndarray, np.ndarray]:
        """The candidates ``(starts (C, 2), ends (C, 2))`` of the transport ``edges`` (indices into
        ``plan``): for each, the sweep from its source along it, ending every ``delta_refine_m`` from
        ``delta_min`` on and at its target, from every back-off of the start, the wall rule applied."""
        lengths = plan.edge_lengths_m
        starts, ends = [], []
        for k in edges:
            x0, x1, length = plan.src_xy_m[k], plan.tgt_xy_m[k], lengths[k]
            d = np.arange(self.delta_refine_m, length, self.delta_refine_m)
            d = np.append(d[(d >= delta_min - LENGTH_TOL_M) & (d < length - LENGTH_TOL_M)], length)
            u = (x1 - x0) / length
            for back in self.back_offsets(x0, u, workspace_m):
                starts.append(np.broadcast_to(x0 - back * u, (d.size, 2)))
                ends.append(x0 + d[:, None] * u)
        return self.along_walls(np.concatenate(starts), np.concatenate(ends), workspace_m)

    def along_walls(self, starts_m: np.ndarray, ends_m: np.ndarray, workspace_m) -> tuple[np.ndarray, np.ndarray]:
        """The candidates with the wall rule applied (``along_walls_m > 0``; module docstring): every
        sweep whose blade side starts within ``along_walls_m`` of a wall of ``workspace_m`` and runs
        within ``arccos(ALONG_WALL_COS)`` of parallel to it is run parallel to that wall, its side
        ``wall_clearance_m`` off it (:func:`planners.walls.along_walls`). Unchanged when the rule is off
        or no workspace is given, and while the sweeps grade (``+task=level``: on the push-model world
        the rule raised the final RMS height error of blob4, seed 0, from 0.83 to 1.18 mm)."""
        if self.along_walls_m <= 0 or workspace_m is None or self.grading:
            return starts_m, ends_m
        return along_walls(starts_m, ends_m, self.width_m, workspace_m, self.along_walls_m, self.wall_clearance_m,
                           ALONG_WALL_COS)

    def back_offsets(self, x0: np.ndarray, u: np.ndarray, workspace_m) -> list[float]:
        """The distinct back-off distances (``back_offsets_m``, metres, ascending) for a start ``x0``
        and unit direction ``u``, each cut where the ray ``x0 - t u`` leaves the workspace
        ``(x_min, x_max, y_min, y_max)`` (needed only when ``back_offsets_m`` holds a positive distance)."""
        if self.back_offsets_m == (0.0,):
            return [0.0]
        if workspace_m is None:
            raise ValueError("OursPlanner.back_offsets: back_offsets_m needs the workspace bounds")
        t_max = _ray_length_m(x0, -u, workspace_m)
        return sorted({min(b, t_max) for b in self.back_offsets_m})

    def _plan(self, current: HeightMap, target: HeightMap, rng: np.random.Generator) -> Sweep:
        cands = self.candidate_set(current, target, rng)
        scores = cands.scores
        best = int(np.argmax(scores))
        meta = {}
        if self._model is not None and not self.grading:
            best, meta["predicted_emd_mm"] = self.model_choice(cands, current, target)
        return self.chosen(cands, best, current, target, **meta)

    def chosen(self, cands: CandidateSet, best: int, current: HeightMap, target: HeightMap, scores=None,
               **meta) -> Sweep:
        """The sweep of candidate ``best`` as this planner runs it (:meth:`carried`), its ``meta`` the
        candidate's score (of ``scores``, default ``cands.scores``), the number of candidates and
        ``meta``; :attr:`last_info` records the step's candidates."""
        scores = cands.scores if scores is None else scores
        self.last_info = {"plan": cands.plan, "candidate_starts_m": cands.starts_m, "candidate_ends_m": cands.ends_m,
                          "scores": scores, "best": best}
        meta = {"score": float(scores[best]), "n_candidates": int(scores.size), **meta}
        return self.carried(Sweep(cands.starts_m[best], cands.ends_m[best], self.width_m, meta=meta), current, target)

    def model_choice(self, cands: CandidateSet, current: HeightMap, target: HeightMap, k: int | None = None,
                     predict=None, margin: float | None = None, pool: list[int] | None = None) -> tuple[int, float]:
        """The learned pick (module docstring): ``(candidate index, its predicted W1 in mm)`` of least
        predicted ``W1(h~_pred, h~_T)`` among the ``k`` (default :attr:`model_pick`) best distinct-start
        candidates, each map predicted by ``predict(current, sweep)`` (default the learned model's);
        the proxy's best instead unless that W1 is below ``1 - margin`` (default :attr:`model_margin`)
        times the proxy's best's. ``pool``: the candidates to choose from instead (the proxy's best first)."""
        from planners.ot import emd_m
        predict = self._model.predict if predict is None else predict
        if pool is None:
            pool = distinct_starts(np.argsort(-cands.scores, kind="stable"), cands.starts_m,
                                   self.model_pick if k is None else k)
        maps = [predict(current, Sweep(cands.starts_m[i], cands.ends_m[i], self.width_m)) for i in pool]
        # the k exact W1 solves are independent (POT's solver runs without the GIL): on all cores at once
        w1 = list(_solver_threads().map(lambda m: emd_m(m, target, self.solver), maps))
        k = int(np.argmin(w1))
        if not w1[k] < (1.0 - (self.model_margin if margin is None else margin)) * w1[0]:
            k = 0
        return pool[k], 1e3 * float(w1[k])

    def carried(self, sweep: Sweep, current: HeightMap, target: HeightMap) -> Sweep:
        """``sweep`` as this planner executes it: carried on (:meth:`carry_through`) while grading
        with ``carry_through`` on and the task's blade rule known (:meth:`~planners.base.Planner.set_task`),
        else unchanged."""
        if self.grading and self.carry_through_on and self.blade_for is not None:
            return self.carry_through(sweep, current, target)
        return sweep

    def carry_through(self, sweep: Sweep, current: HeightMap, target: HeightMap) -> Sweep:
        """``sweep`` carried on along its direction ``n`` to the end ``X_end + k dx n`` whose grading
        push-model prediction ``h_k`` has the least ``sum_i (h_k,i - h*_i)^2``, up to where the load is
        spent and ``carry_margin_m`` short of the workspace boundary, when its own end line would
        receive a pile taller than the blade height (module docstring); the blade height of each
        length is :attr:`blade_for`'s. ``dx`` is one cell, or wider so that at most ``CARRY_STEPS_MAX``
        steps reach the margin. ``meta["carried_m"]`` says how far."""
        n = sweep.direction
        t_max = max(_ray_length_m(sweep.end_m, n, self.workspace_for(current)) - self.carry_margin_m, 0.0)
        steps = min(int(np.floor(t_max / current.resolution_m + 1e-9)), CARRY_STEPS_MAX)
        if steps == 0:
            return sweep
        want = target.heights_m
        best_t, best_loss = 0.0, np.inf
        for t in np.linspace(0.0, t_max if steps == CARRY_STEPS_MAX else steps * current.resolution_m, steps + 1):
            trial = Sweep(sweep.start_m, sweep.end_m + t * n, sweep.width_m)
            blade_m = self.blade_for(trial, target)
            if blade_m <= 0:  # the blade would scrape the table (the patch leaves the region): no carrying
                break
            predicted, rest_m3 = grade_with_rest(current, trial.with_blade_height(blade_m))
            if t == 0.0:
                if rest_m3 <= blade_m * sweep.width_m * current.resolution_m:
                    return sweep  # no pile at the end line: leave the sweep where the map sends it
                rest0_m3 = rest_m3
            loss = float(np.sum((predicted.heights_m - want) ** 2))
            if loss < best_loss * (1 - 1e-12):
                best_t, best_loss = float(t), loss
            if rest_m3 <= 1e-3 * rest0_m3:  # the load is spent: further on the blade only cuts
                break
        if best_t == 0.0:
            return sweep
        return Sweep(sweep.start_m, sweep.end_m + best_t * n, sweep.width_m, meta={**sweep.meta, "carried_m": best_t})
