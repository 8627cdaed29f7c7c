"""Exact discrete optimal transport between normalised height maps (paper Sec. III-B, eqs. 1-5).

The transport map ``T*`` solves the LP (eq. 2)::

    min_T  sum_ij T_ij c_ij   s.t.  T >= 0,  sum_j T_ij = h~_S,i,  sum_i T_ij = h~_T,j

with the Euclidean ground cost ``c_ij = ||X_S,i - X_T,j||`` in metres, so ``OT = W1`` (eq. 4, p = 1),
the earth mover's distance. Only cells holding mass take part (``N_S`` sources, ``N_T`` targets).

Solvers: ``"pot"`` (POT's network simplex ``ot.emd``, default, exact vertex with at most
``N_S + N_T - 1`` non-zeros), ``"highs"`` (scipy's HiGHS LP) and ``"clarabel"`` (interior point;
its plan is not a vertex and is thresholded at ``clarabel_threshold`` of the largest entry).

``mode="excess"`` solves the same W1 cost between ``max(h~S - h~T, 0)`` and ``max(h~T - h~S, 0)``
(for a metric cost the mass both maps share need not move), a smaller problem with a different,
equally optimal plan; the paper's method is ``mode="full"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from planners.heightmap import EmptyHeightMapError, HeightMap

__all__ = ["TransportPlan", "transport_plan", "emd_m", "SOLVERS"]

SOLVERS = ("pot", "highs", "clarabel")
MODES = ("full", "excess")


@dataclass(frozen=True)
class TransportPlan:
    """A sparse transport map: edge ``k`` carries ``mass[k]`` from source cell ``src[k]`` to target
    cell ``tgt[k]`` (flat C-order cell indices of the height maps' grid).

    Attributes:
        src, tgt: ``(E,)`` int cell indices.
        mass: ``(E,)`` transported normalised mass ``T_ij > 0`` (sums to 1 in ``mode="full"``).
        src_xy_m, tgt_xy_m: ``(E, 2)`` cell centres ``X_S,i`` and ``X_T,j``, metres.
        cost_m: the optimal cost ``sum T_ij c_ij`` = W1 in metres.
        solver: which solver produced it.
    """

    src: np.ndarray
    tgt: np.ndarray
    mass: np.ndarray
    src_xy_m: np.ndarray
    tgt_xy_m: np.ndarray
    cost_m: float
    solver: str

    @property
    def edge_vectors_m(self) -> np.ndarray:
        """``t_edge = X_T,j - X_S,i`` per edge, metres."""
        return self.tgt_xy_m - self.src_xy_m

    @property
    def edge_lengths_m(self) -> np.ndarray:
        return np.linalg.norm(self.edge_vectors_m, axis=1)

    def dense(self, n_cells: int) -> np.ndarray:
        out = np.zeros((n_cells, n_cells))
        np.add.at(out, (self.src, self.tgt), self.mass)
        return out


def check_solver(solver: str, mode: str = "full") -> None:
    """Raise ``ValueError`` naming the valid choices for an unknown solver or mode."""
    if solver not in SOLVERS:
        raise ValueError(f"unknown OT solver {solver!r}; valid: {', '.join(SOLVERS)}")
    if mode not in MODES:
        raise ValueError(f"unknown OT mode {mode!r}; valid: {', '.join(MODES)}")


def _check_pair(source: HeightMap, target: HeightMap) -> None:
    if not source.same_grid(target):
        raise ValueError(f"source and target height maps are on different grids: {source.grid} vs {target.grid}")


def _cost_matrix(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """Euclidean ground cost ``c_ij = ||a_i - b_j||`` (metres), C-ordered float64 as ot.emd wants."""
    from scipy.spatial.distance import cdist

    return cdist(a_xy, b_xy, "euclidean")


def transport_plan(
    source: HeightMap,
    target: HeightMap,
    solver: str = "pot",
    mode: str = "full",
    clarabel_threshold: float = 1e-7,
    num_iter_max: int = 1_000_000,
) -> TransportPlan:
    """The exact optimal transport map between the normalised ``source`` and ``target`` maps.

    Raises :class:`~planners.heightmap.EmptyHeightMapError` if either map holds no material, and
    ``ValueError`` for an unknown ``solver`` or ``mode``.
    """
    check_solver(solver, mode)
    _check_pair(source, target)
    try:
        a_full = source.normalised()
    except EmptyHeightMapError as exc:
        raise EmptyHeightMapError(f"current/source height map: {exc}") from None
    try:
        b_full = target.normalised()
    except EmptyHeightMapError as exc:
        raise EmptyHeightMapError(f"target height map: {exc}") from None
    if mode == "excess":
        a_full, b_full = np.maximum(a_full - b_full, 0.0), np.maximum(b_full - a_full, 0.0)
    xy = source.centres_m()
    si = np.flatnonzero(a_full > 0)
    ti = np.flatnonzero(b_full > 0)
    if si.size == 0 or ti.size == 0:  # identical maps in excess mode: nothing to move
        empty = np.zeros(0, dtype=int)
        return TransportPlan(empty, empty, np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), 0.0, solver)
    a = a_full[si]
    b = b_full[ti]
    # Rebalance rounding so both marginals sum to exactly the same total (needed by ot.emd).
    b = b * (a.sum() / b.sum())
    cost = _cost_matrix(xy[si], xy[ti])
    if solver == "pot":
        plan_rows, plan_cols, plan_mass = _solve_pot(a, b, cost, num_iter_max)
    elif solver == "highs":
        plan_rows, plan_cols, plan_mass = _solve_lp_highs(a, b, cost)
    else:
        plan_rows, plan_cols, plan_mass = _solve_lp_clarabel(a, b, cost, clarabel_threshold)
    total_cost = float(np.sum(plan_mass * cost[plan_rows, plan_cols]))
    src = si[plan_rows]
    tgt = ti[plan_cols]
    return TransportPlan(src, tgt, plan_mass, xy[src], xy[tgt], total_cost, solver)


def _solve_pot(a, b, cost, num_iter_max):
    import ot

    plan = ot.emd(a, b, cost, numItermax=num_iter_max, check_marginals=False)
    rows, cols = np.nonzero(plan > 0)
    return rows, cols, plan[rows, cols]


def _equality_matrix(n: int, m: int) -> sp.csc_matrix:
    # Row sums (n constraints) then column sums (m constraints) of the flattened n x m plan.
    rows_sum = sp.kron(sp.eye(n), np.ones((1, m)))
    cols_sum = sp.kron(np.ones((1, n)), sp.eye(m))
    return sp.vstack([rows_sum, cols_sum]).tocsc()


def _solve_lp_highs(a, b, cost):
    from scipy.optimize import linprog

    n, m = cost.shape
    A = _equality_matrix(n, m)
    res = linprog(cost.ravel(), A_eq=A, b_eq=np.concatenate([a, b]), bounds=(0, None), method="highs")
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on the OT LP: {res.message}")
    x = res.x.reshape(n, m)
    rows, cols = np.nonzero(x > 1e-15)
    return rows, cols, x[rows, cols]


def _solve_lp_clarabel(a, b, cost, threshold):
    import clarabel

    n, m = cost.shape
    A_eq = _equality_matrix(n, m)
    nv = n * m
    # Clarabel's form: A x + s = b, s in cones. Equalities (zero cone) and -x + s = 0, s >= 0.
    A = sp.vstack([A_eq, -sp.eye(nv)]).tocsc()
    rhs = np.concatenate([a, b, np.zeros(nv)])
    P = sp.csc_matrix((nv, nv))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = 1e-12
    settings.tol_gap_rel = 1e-12
    settings.tol_feas = 1e-12
    solver = clarabel.DefaultSolver(
        P, cost.ravel(), A, rhs, [clarabel.ZeroConeT(n + m), clarabel.NonnegativeConeT(nv)], settings)
    sol = solver.solve()
    status = str(sol.status)
    if "Solved" not in status:
        raise RuntimeError(f"Clarabel failed on the OT LP: {status}")
    x = np.maximum(np.asarray(sol.x), 0.0).reshape(n, m)
    keep = x > threshold * x.max()
    rows, cols = np.nonzero(keep)
    return rows, cols, x[rows, cols]


def emd_m(source: HeightMap, target: HeightMap, solver: str = "pot") -> float:
    """The earth mover's distance W1 between the normalised maps (eq. 4, p = 1), metres."""
    return transport_plan(source, target, solver=solver, mode="excess").cost_m
