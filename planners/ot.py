"""Exact discrete optimal transport between normalised height maps (paper Sec. III-B, eqs. 1-5).

The transport map ``T*`` solves the LP (eq. 2)::

    min_T  sum_ij T_ij c_ij   s.t.  T >= 0,  sum_j T_ij = h~_S,i,  sum_i T_ij = h~_T,j

with the Euclidean ground cost ``c_ij = ||X_S,i - X_T,j||`` in metres, so ``OT = W1`` (eq. 4, p = 1),
the earth mover's distance. Only cells holding mass take part (``N_S`` sources, ``N_T`` targets).

Exact solvers (``SOLVERS``): ``"pot"`` (POT's network simplex ``ot.emd``, exact vertex with at most
``N_S + N_T - 1`` non-zeros), ``"highs"`` (scipy's HiGHS LP) and ``"clarabel"`` (interior point;
its plan is not a vertex and is thresholded at ``clarabel_threshold`` of the largest entry).

Fast solvers for large maps: ``"stencil"`` (16 neighbours) and ``"stencil32"`` solve the uncapacitated
min-cost flow from the excess map ``max(h~S - h~T, 0)`` to the lack map ``max(h~T - h~S, 0)`` on the
grid graph whose arcs join each cell to its stencil neighbours (primitive steps ``(dx, dy)`` with
``max(|dx|, |dy|) <= 2`` or ``3``) at cost ``||(dx, dy)|| * resolution``, with POT's network
simplex on a sparse cost matrix (the transshipment problem reduced to a bipartite one) or, above
100 x 100 cells when the mass moves only locally, OR-tools' cost scaling ``SimpleMinCostFlow``
(:func:`stencil_flow`), and decompose the flow into source-to-target paths; each path becomes one plan
entry ``(X_S,i, X_T,j, mass)``. The flow's cost is an upper bound on W1 at most 2.68 % (16) or
1.29 % (32 neighbours) above it (Bassetti, Gualandi and Veneroni, SIAM J. Optim. 30(3), 2020), and
the plan's cost ``sum T_ij c_ij`` (straight lines instead of stencil paths) lies between W1 and it.
``"auto"`` (``DEFAULT_SOLVER``: the default of :func:`transport_plan` and of every planner) is
``"pot"`` on grids of at most ``AUTO_STENCIL_ABOVE_CELLS`` (2500, 50 x 50) cells and ``"stencil"``
above.

``mode="excess"`` solves the same W1 cost between ``max(h~S - h~T, 0)`` and ``max(h~T - h~S, 0)``
(for a metric cost the mass both maps share need not move), a smaller problem with a different,
equally optimal plan; the paper's method is ``mode="full"``.
"""

from __future__ import annotations

import os
import sys
import threading
from dataclasses import dataclass

import numpy as np

from planners.heightmap import EmptyHeightMapError, HeightMap

__all__ = ["TransportPlan", "transport_plan", "emd_m", "SOLVERS", "CHOICES", "DEFAULT_SOLVER",
           "STENCIL_WORST_CASE_ERROR", "AUTO_STENCIL_ABOVE_CELLS", "resolve_solver", "ot_memory_bytes",
           "DENSE_BYTES_PER_PAIR", "STENCIL_BYTES_PER_ARC"]

SOLVERS = ("pot", "highs", "clarabel")  # exact
STENCIL_SOLVERS = {"stencil": 16, "stencil32": 32}
CHOICES = SOLVERS + tuple(STENCIL_SOLVERS) + ("auto",)
#: the solver :func:`transport_plan` and the planners (``solver=``) use unless told otherwise
DEFAULT_SOLVER = "auto"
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
        solver: which solver produced it (``"auto"`` resolved).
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


def check_solver(solver: str, mode: str = "full", solver_key: str = "solver", mode_key: str = "mode") -> None:
    """Raise ``ValueError`` naming the setting (``solver_key``, ``mode_key``: e.g. the config keys
    ``planner.solver``, ``planner.ot_mode``) and the valid choices for an unknown solver or mode."""
    if solver not in CHOICES:
        raise ValueError(f"unknown OT solver {solver_key}={solver!r}; valid: {', '.join(CHOICES)}")
    if mode not in MODES:
        raise ValueError(f"unknown OT mode {mode_key}={mode!r}; valid: {', '.join(MODES)}")


def _check_pair(source: HeightMap, target: HeightMap) -> None:
    if not source.same_grid(target):
        raise ValueError(f"source and target height maps are on different grids: {source.grid} vs {target.grid}")


def _pot():
    """POT's ``ot`` module, imported without running ``ot.datasets`` (toy data generators, which alone
    pull in ``scipy.stats``: about 1 s, half of ``import ot``): the package's ``__init__`` imports it,
    but nothing in POT uses it. Here it is a stand-in module that runs the real ``ot/datasets.py`` in
    place on the first attribute looked up in it, so ``ot.datasets`` still works for whoever uses it.
    The solvers are POT's own, unchanged."""
    ot = sys.modules.get("ot")
    if ot is not None:
        return ot
    stand_in = None
    if "ot.datasets" not in sys.modules:
        import importlib.util

        root = importlib.util.find_spec("ot")
        locations = list(root.submodule_search_locations or []) if root is not None else []
        path = os.path.join(locations[0], "datasets.py") if locations else ""
        if os.path.isfile(path):
            spec = importlib.util.spec_from_file_location("ot.datasets", path)
            datasets = importlib.util.module_from_spec(spec)

            def load_on_first_use(name, module=datasets, spec=spec):
                del module.__dict__["__getattr__"]
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    module.__dict__["__getattr__"] = load_on_first_use  # try again next time
                    raise
                return getattr(module, name)

            datasets.__getattr__ = load_on_first_use
            sys.modules["ot.datasets"] = stand_in = datasets
    try:
        import ot
    except BaseException:  # POT missing or broken: leave no stand-in behind
        if stand_in is not None and sys.modules.get("ot.datasets") is stand_in:
            del sys.modules["ot.datasets"]
        raise
    return ot


def _cost_matrix(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """Euclidean ground cost ``c_ij = ||a_i - b_j||`` (metres), C-ordered float64 as ot.emd wants."""
    from scipy.spatial.distance import cdist

    return cdist(a_xy, b_xy, "euclidean")


def transport_plan(
    source: HeightMap,
    target: HeightMap,
    solver: str = DEFAULT_SOLVER,
    mode: str = "full",
    clarabel_threshold: float = 1e-7,
    num_iter_max: int = 1_000_000,
) -> TransportPlan:
    """The optimal transport map between the normalised ``source`` and ``target`` maps: exact for
    the solvers in ``SOLVERS``, within the stencil's bound for ``"stencil"`` and ``"stencil32"``
    (``"auto"``, the default: exact POT up to 50 x 50 cells, the 16-neighbour stencil above; see the
    module docstring).

    Raises :class:`~planners.heightmap.EmptyHeightMapError` if either map holds no material, and
    ``ValueError`` for an unknown ``solver`` or ``mode``.

    The last :data:`PLAN_MEMO_SIZE` plans of the deterministic solvers are kept: asked again for the
    same maps (equal heights, grid), solver and settings, it returns a copy of the same plan without
    solving again (an episode's metric and its planner's next step solve the same problem).
    """
    check_solver(solver, mode)
    _check_pair(source, target)
    resolved = resolve_solver(solver, source.grid.n_cells)
    key = None
    if PLAN_MEMO_SIZE > 0 and resolved in _MEMO_SOLVERS:
        key = (resolved, mode, float(clarabel_threshold), int(num_iter_max), source.grid,
               source.heights_m.tobytes(), target.heights_m.tobytes())
        with _memo_lock:
            for k, plan in _plan_memo:
                if k == key:
                    return _copy_plan(plan)
    plan = _transport_plan(source, target, solver, mode, clarabel_threshold, num_iter_max)
    if key is not None:
        with _memo_lock:
            _plan_memo.insert(0, (key, _copy_plan(plan)))
            del _plan_memo[PLAN_MEMO_SIZE:]
    return plan


#: how many plans :func:`transport_plan` keeps (0: none)
PLAN_MEMO_SIZE = 2
_MEMO_SOLVERS = ("pot", "stencil", "stencil32")  # same input, same plan (single-threaded, no randomness)
_plan_memo: list = []
_memo_lock = threading.Lock()  # the planner solves several problems at once (OursPlanner.model_choice)


def _copy_plan(plan: TransportPlan) -> TransportPlan:
    return TransportPlan(plan.src.copy(), plan.tgt.copy(), plan.mass.copy(), plan.src_xy_m.copy(),
                         plan.tgt_xy_m.copy(), plan.cost_m, plan.solver)


def _transport_plan(source, target, solver, mode, clarabel_threshold, num_iter_max) -> TransportPlan:
    try:
        a_full = source.normalised()
    except EmptyHeightMapError as exc:
        raise EmptyHeightMapError(f"current/source height map: {exc}") from None
    try:
        b_full = target.normalised()
    except EmptyHeightMapError as exc:
        raise EmptyHeightMapError(f"target height map: {exc}") from None
    solver = resolve_solver(solver, source.grid.n_cells)
    xy = source.centres_m()
    if solver in STENCIL_SOLVERS:
        return _stencil_plan(a_full, b_full, source, xy, solver, mode)
    if mode == "excess":
        a_full, b_full = np.maximum(a_full - b_full, 0.0), np.maximum(b_full - a_full, 0.0)
    si = np.flatnonzero(a_full > 0)
    ti = np.flatnonzero(b_full > 0)
    if si.size == 0 or ti.size == 0:  # identical maps in excess mode: nothing to move
        return _empty_plan(solver)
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


def _empty_plan(solver: str) -> TransportPlan:
    empty = np.zeros(0, dtype=int)
    return TransportPlan(empty, empty, np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), 0.0, solver)


def _stencil_plan(a_full, b_full, source: HeightMap, xy, solver: str, mode: str) -> TransportPlan:
    excess, lack = np.maximum(a_full - b_full, 0.0), np.maximum(b_full - a_full, 0.0)
    if excess.sum() > 0 and lack.sum() > 0:
        src, tgt, mass = _solve_stencil(excess, lack, source.grid.shape, STENCIL_SOLVERS[solver])
    else:
        src = tgt = np.zeros(0, dtype=np.int64)
        mass = np.zeros(0)
    if mode == "full":  # the shared mass stays where it is: zero-length edges, as the exact solvers give
        stay = np.flatnonzero(np.minimum(a_full, b_full) > 0)
        src, tgt = np.concatenate([stay, src]), np.concatenate([stay, tgt])
        mass = np.concatenate([np.minimum(a_full, b_full)[stay], mass])
    if src.size == 0:
        return _empty_plan(solver)
    order = np.lexsort((tgt, src))  # edges by (source, target) cell, the exact solvers' order
    src, tgt, mass = src[order], tgt[order], mass[order]
    cost = float(np.sum(mass * np.linalg.norm(xy[tgt] - xy[src], axis=1)))
    return TransportPlan(src, tgt, mass, xy[src], xy[tgt], cost, solver)


def _solve_pot(a, b, cost, num_iter_max):
    ot = _pot()

    plan = ot.emd(a, b, cost, numItermax=num_iter_max, check_marginals=False)
    rows, cols = np.nonzero(plan > 0)
    return rows, cols, plan[rows, cols]


def _equality_matrix(n: int, m: int) -> "sp.csc_matrix":
    import scipy.sparse as sp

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
    import scipy.sparse as sp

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
    """The earth mover's distance W1 between the normalised maps (eq. 4, p = 1), metres (exact with
    the default ``"pot"``; an upper bound within the stencil's bound for the stencil solvers)."""
    return transport_plan(source, target, solver=solver, mode="excess").cost_m


# --- the fast W1 solver: min-cost flow on the grid graph with a neighbour stencil -----------------

#: Published worst-case relative error (upper bound minus W1, over W1) of a flow restricted to the
#: primitive directions with ``max(|dx|, |dy|) <= L`` (Bassetti, Gualandi and Veneroni, "On the
#: computation of Kantorovich-Wasserstein distances between two-dimensional histograms by
#: uncapacitated minimum cost flows", SIAM J. Optim. 30(3), 2020, Table 1).
STENCIL_WORST_CASE_ERROR = {16: 0.0268, 32: 0.0129}
_STENCIL_L = {16: 2, 32: 3}
#: ``solver="auto"`` uses POT's exact ``ot.emd`` on grids of at most this many cells and the
#: 16-neighbour stencil above: at 50 x 50 both took 0.14-0.20 s on the excess maps (POT 0.63 s on the
#: full maps), at 40 x 40 POT was faster or equal (benchmarks/RESULTS.md, "Fast W1 solver").
AUTO_STENCIL_ABOVE_CELLS = 2500
_SUPPLY_UNITS = 1_000_000    # integer mass units of the moved mass (an integral flow decomposes exactly)
_COST_UNITS = 1_000          # cost scaling: integer cost units per cell length
#: ``stencil_flow(engine="auto")`` uses POT's network simplex up to this many cells ...
SIMPLEX_MAX_CELLS = 100 * 100
#: ... and above it when the mass travels at least this many cells on average (cost scaling below).
SIMPLEX_MIN_MEAN_CELLS = 4.0


def resolve_solver(solver: str, n_cells: int) -> str:
    """The solver that ``solver`` stands for on a grid of ``n_cells`` cells (``"auto"`` resolved)."""
    if solver == "auto":
        return "stencil" if n_cells > AUTO_STENCIL_ABOVE_CELLS else "pot"
    return solver


#: Peak memory of the dense solvers per (source cell, target cell) pair, bytes, measured (peak RSS
#: growth of one solve on random n x n problems, this machine): POT 41 (the float64 cost matrix, the
#: dense plan ``ot.emd`` returns and its network simplex's arc arrays), HiGHS about 1000 and Clarabel
#: about 1150 (the LP over all n x m variables); rounded up.
DENSE_BYTES_PER_PAIR = {"pot": 48, "highs": 1100, "clarabel": 1300}
#: Peak memory of the stencil solvers per arc (cell x neighbour), bytes: the arc arrays and the flow
#: engine's graph (measured 121-141 with OR-tools on 50 x 50 and 100 x 100 random maps; 71-120 with
#: POT's network simplex and 22-71 with OR-tools on 200 x 200 blob -> level, 16 and 32 neighbours),
#: rounded up.
STENCIL_BYTES_PER_ARC = 200


def ot_memory_bytes(n_cells: int, solver: str = "pot", mode: str = "full") -> int:
    """Worst-case peak memory (bytes) of one :func:`transport_plan` on a grid of ``n_cells`` cells.

    * Dense solvers (``"pot"``, ``"highs"``, ``"clarabel"``) work on the ``N_S x N_T`` pairs of the
      cells holding mass. ``mode="full"``: any cell may hold mass in both maps, so
      ``pairs <= n_cells**2``; ``mode="excess"``: a cell is in excess or in lack, never both, so
      ``N_S + N_T <= n_cells`` and ``pairs <= floor(n_cells / 2) * ceil(n_cells / 2)`` (about
      ``n_cells**2 / 4``). ``bytes = pairs * DENSE_BYTES_PER_PAIR[solver]`` (POT: 48, i.e. the
      ``pairs * 8``-byte cost matrix and about five times as much again).
    * Stencil solvers (``"stencil"``: 16 neighbours, ``"stencil32"``: 32) hold one arc per cell and
      neighbour: ``bytes = n_cells * neighbours * STENCIL_BYTES_PER_ARC`` (200), whatever the mode.
    * ``"auto"`` counts as the solver it resolves to on ``n_cells`` (:func:`resolve_solver`).

    E.g. 200 x 200 cells: POT in excess mode 19.2 GB, in full mode 76.8 GB, the 16-neighbour stencil
    0.13 GB. Raises ``ValueError`` for an unknown solver or mode.
    """
    check_solver(solver, mode)
    n = int(n_cells)
    solver = resolve_solver(solver, n)
    if solver in STENCIL_SOLVERS:
        return n * STENCIL_SOLVERS[solver] * STENCIL_BYTES_PER_ARC
    pairs = n * n if mode == "full" else (n // 2) * (n - n // 2)
    return pairs * DENSE_BYTES_PER_PAIR[solver]


def stencil_vectors(neighbours: int = 16) -> np.ndarray:
    """The stencil's ``(K, 2)`` integer steps: all ``(dx, dy) != 0`` with ``gcd(|dx|, |dy|) = 1`` and
    ``max(|dx|, |dy|) <= L`` (``L = 2``: 16 steps, ``L = 3``: 32)."""
    from math import gcd

    if neighbours not in _STENCIL_L:
        raise ValueError(f"stencil neighbours must be one of {sorted(_STENCIL_L)}, got {neighbours!r}")
    L = _STENCIL_L[neighbours]
    return np.array([(dx, dy) for dx in range(-L, L + 1) for dy in range(-L, L + 1)
                     if (dx or dy) and gcd(abs(dx), abs(dy)) == 1], dtype=np.int64)


def _grid_arcs(shape: tuple[int, int], neighbours: int):
    """Arcs ``(tails, heads, length in cells)`` of the stencil graph on a C-ordered ``shape`` grid."""
    nx, ny = shape
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    tails, heads, lengths = [], [], []
    for dx, dy in stencil_vectors(neighbours):
        i2, j2 = ii + dx, jj + dy
        ok = (i2 >= 0) & (i2 < nx) & (j2 >= 0) & (j2 < ny)
        tails.append((ii * ny + jj)[ok])
        heads.append((i2 * ny + j2)[ok])
        lengths.append(np.full(int(ok.sum()), np.hypot(dx, dy)))
    return np.concatenate(tails), np.concatenate(heads), np.concatenate(lengths)


def _integer_masses(x: np.ndarray, units: int) -> np.ndarray:
    """``x`` (non-negative, positive sum) as integers summing to ``units`` (largest remainders)."""
    y = x * (units / x.sum())
    out = np.floor(y).astype(np.int64)
    short = units - int(out.sum())
    if short > 0:
        out[np.argsort(out - y, kind="stable")[:short]] += 1
    return out


def stencil_flow(excess: np.ndarray, lack: np.ndarray, shape: tuple[int, int], neighbours: int = 16,
                 engine: str = "auto"):
    """Min-cost flow from ``excess`` to ``lack`` (flat C-order ``(n_cells,)`` masses of equal sum)
    along the stencil graph's arcs.

    ``engine``: ``"simplex"`` (POT's network simplex, :func:`_flow_network_simplex`), ``"cost_scaling"``
    (OR-tools' ``SimpleMinCostFlow``, :func:`_flow_cost_scaling`) or ``"auto"``: the simplex up to
    ``SIMPLEX_MAX_CELLS`` cells; above, the simplex when the mass travels far (mean transport distance
    of at least ``SIMPLEX_MIN_MEAN_CELLS`` cells, estimated by :func:`coarse_mean_distance_cells`) and
    cost scaling when it moves locally, the faster engine in each case (benchmarks/RESULTS.md, "Fast
    W1 solver": at 200 x 200, 2.8 s against 22.4 s from a blob to a level map, 8.9 s against 12.8 s
    between random maps). Both return an optimal flow of the same problem.

    Returns ``(tails, heads, flow_units, supply_units, demand_units)``: the arcs carrying flow (cell
    indices) with their integer flows, and the integer masses ``excess`` and ``lack`` were rounded to
    (``_SUPPLY_UNITS`` in all; a unit is ``excess.sum() / _SUPPLY_UNITS``)."""
    if engine == "auto":
        far = excess.size <= SIMPLEX_MAX_CELLS or coarse_mean_distance_cells(excess, lack, shape) >= SIMPLEX_MIN_MEAN_CELLS
        engine = "simplex" if far else "cost_scaling"
    if engine not in ("simplex", "cost_scaling"):
        raise ValueError(f"unknown stencil flow engine {engine!r}; valid: auto, simplex, cost_scaling")
    supply = _integer_masses(excess, _SUPPLY_UNITS)
    demand = _integer_masses(lack, _SUPPLY_UNITS)
    tails, heads, lengths = _grid_arcs(shape, neighbours)
    solve = _flow_network_simplex if engine == "simplex" else _flow_cost_scaling
    t_, h_, flows = solve(tails, heads, lengths, supply, demand)
    net = np.bincount(t_, flows, excess.size) - np.bincount(h_, flows, excess.size)
    if not np.array_equal(net, (supply - demand).astype(float)):
        raise RuntimeError(f"the stencil flow ({engine}) does not conserve mass")
    return t_, h_, flows, supply, demand


def coarse_mean_distance_cells(excess: np.ndarray, lack: np.ndarray, shape: tuple[int, int],
                               coarse_cells: int = 25) -> float:
    """An estimate of how far the mass travels, in cells: ``W1(E_c, L_c) / (m h)`` with ``E_c``, ``L_c``
    the excess and lack maps summed over blocks of ``b x b`` cells (``b = ceil(max(shape) /
    coarse_cells)``), ``W1`` solved exactly (POT) between the blocks' centres, ``m`` the fine moved
    mass and ``h`` the fine cell (= 1 here). Excess and lack that lie side by side cancel within a
    block, so the estimate is small for local rearrangements and close to the true mean distance for
    long-range transport. About 10 ms at 25 x 25 blocks."""
    ot = _pot()

    nx, ny = shape
    b = max(1, -(-max(nx, ny) // coarse_cells))
    ii, jj = np.divmod(np.arange(excess.size), ny)
    block = (ii // b) * (-(-ny // b)) + (jj // b)
    n_blocks = int(block.max()) + 1
    ce, cl = np.bincount(block, excess, n_blocks), np.bincount(block, lack, n_blocks)
    net_e, net_l = np.maximum(ce - cl, 0.0), np.maximum(cl - ce, 0.0)
    moved = float(excess.sum())
    if moved <= 0 or net_e.sum() <= 0:
        return 0.0
    centres = np.stack([np.bincount(block, ii, n_blocks), np.bincount(block, jj, n_blocks)], axis=1)
    centres /= np.maximum(np.bincount(block, minlength=n_blocks), 1)[:, None]
    src, tgt = np.flatnonzero(net_e > 0), np.flatnonzero(net_l > 0)
    cost = _cost_matrix(centres[src], centres[tgt])
    w1 = ot.emd2(net_e[src] / net_e.sum(), net_l[tgt] / net_l.sum(), cost, numItermax=1_000_000) * net_e.sum()
    return float(w1 / moved)


def _flow_network_simplex(tails, heads, lengths, supply, demand):
    """The stencil flow with POT's network simplex (``ot.emd`` on a sparse cost matrix).

    The transshipment problem on the grid graph is solved as a bipartite transport problem (the
    classical reduction): every cell ``i`` is a source of ``s_i + K`` units and a sink of
    ``d_i + K`` units, joined by the stencil arcs ``i -> j`` at cost ``||(dx, dy)||`` (cells) and by
    a zero-cost arc ``i -> i``. A bipartite flow ``x`` is a grid flow with ``out_i - in_i = s_i - d_i``
    (the ``x_ii`` absorb the rest), feasible whenever no cell passes more than ``K`` units on; with
    ``K`` the total supply that always holds, so both problems have the same optimum. The masses are
    integers, so the simplex's vertex flow is integral (a network matrix is totally unimodular).
    Returns ``(tails, heads, flow_units)`` of the arcs carrying flow."""
    import scipy.sparse as sp
    ot = _pot()

    n = supply.size
    cells = np.arange(n, dtype=np.int64)
    cost = sp.coo_array((np.concatenate([lengths, np.zeros(n)]),
                         (np.concatenate([tails, cells]), np.concatenate([heads, cells]))), shape=(n, n))
    K = float(supply.sum())
    plan, log = ot.emd((supply + K).astype(float), (demand + K).astype(float), cost,
                       numItermax=max(100_000, 200 * cost.nnz), log=True, check_marginals=False)
    if log.get("result_code", 1) != 1 or log.get("warning"):
        raise RuntimeError(f"POT's network simplex failed on the stencil graph: {log.get('warning')}")
    plan = sp.coo_array(plan)
    moving = (plan.row != plan.col) & (plan.data > 0.5)
    return (plan.row[moving].astype(np.int64), plan.col[moving].astype(np.int64),
            np.rint(plan.data[moving]).astype(np.int64))


def _flow_cost_scaling(tails, heads, lengths, supply, demand):
    """The stencil flow with OR-tools' ``SimpleMinCostFlow`` (cost scaling push-relabel), arc costs
    the steps' lengths rounded to ``1 / _COST_UNITS`` of a cell. Returns ``(tails, heads, flow_units)``
    of the arcs carrying flow."""
    from ortools.graph.python import min_cost_flow

    mcf = min_cost_flow.SimpleMinCostFlow()
    arcs = mcf.add_arcs_with_capacity_and_unit_cost(
        tails.astype(np.int32), heads.astype(np.int32), np.full(tails.size, int(supply.sum()), dtype=np.int64),
        np.round(lengths * _COST_UNITS).astype(np.int64))
    mcf.set_nodes_supplies(np.arange(supply.size, dtype=np.int32), supply - demand)
    status = mcf.solve()
    if status != mcf.OPTIMAL:
        raise RuntimeError(f"OR-tools min-cost flow failed on the stencil graph: {status}")
    flows = mcf.flows(arcs)
    used = flows > 0
    return tails[used], heads[used], flows[used]


def decompose_paths(tails, heads, flows, supply, demand):
    """Decompose an acyclic integer flow into source-to-sink paths: ``(src, tgt, units)``.

    Cells are visited in topological order of the flow's arcs; at each cell the arriving parcels
    (labelled by the source cell they left) and the cell's own supply are split, first in first out,
    over its own demand and its outgoing arcs, so every parcel that ends at a demand is one path. The
    result's row sums equal ``supply`` and its column sums ``demand`` exactly (integers). An optimal
    flow with positive arc costs has no cycles; a cycle (never seen) raises ``RuntimeError``."""
    n = supply.size
    order = np.argsort(tails, kind="stable")
    t_sorted, h_sorted, f_sorted = tails[order], heads[order], flows[order]
    start = np.searchsorted(t_sorted, np.arange(n + 1))
    indeg = np.bincount(heads, minlength=n)
    h_list, f_list = h_sorted.tolist(), f_sorted.tolist()
    start_l = start.tolist()
    indeg_l = indeg.tolist()
    sup_l, dem_l = supply.tolist(), demand.tolist()
    active = np.flatnonzero((supply > 0) | (demand > 0) | (indeg > 0) | (np.diff(start) > 0))
    inbox: dict[int, list] = {}
    stack = [int(u) for u in active if indeg_l[u] == 0]
    out_src, out_tgt, out_units = [], [], []
    visited = 0
    while stack:
        u = stack.pop()
        visited += 1
        parcels = inbox.pop(u, [])
        if sup_l[u] > 0:
            parcels.append([u, sup_l[u]])
        k = 0  # FIFO over parcels: give each outlet (own demand, then arcs) its units
        outlets = [(-1, dem_l[u])] if dem_l[u] > 0 else []
        outlets += [(h_list[e], f_list[e]) for e in range(start_l[u], start_l[u + 1])]
        for head, need in outlets:
            dest = None if head < 0 else inbox.setdefault(head, [])
            while need > 0:
                src, have = parcels[k]
                take = have if have <= need else need
                if dest is None:
                    out_src.append(src)
                    out_tgt.append(u)
                    out_units.append(take)
                else:
                    dest.append([src, take])
                need -= take
                if take == have:
                    k += 1
                else:
                    parcels[k][1] = have - take
            if head >= 0:
                indeg_l[head] -= 1
                if indeg_l[head] == 0:
                    stack.append(head)
    if visited != active.size:
        raise RuntimeError("the stencil flow has a cycle: it cannot be decomposed into paths")
    src = np.asarray(out_src, dtype=np.int64)
    tgt = np.asarray(out_tgt, dtype=np.int64)
    units = np.asarray(out_units, dtype=np.int64)
    # Parcels of one source cell may reach one target cell along several paths: merge them.
    key = src * n + tgt
    uniq, inv = np.unique(key, return_inverse=True)
    return uniq // n, uniq % n, np.bincount(inv, weights=units).astype(np.int64)


def _solve_stencil(excess: np.ndarray, lack: np.ndarray, shape, neighbours: int):
    """Plan ``(src, tgt, mass)`` (cell indices, normalised mass) moving ``excess`` onto ``lack``.

    Each source cell's masses are rescaled from integer units back to exactly ``excess`` at that cell,
    so the plan's row sums equal ``excess`` and its column sums equal ``lack`` to within one unit
    (``excess.sum() / _SUPPLY_UNITS``) per cell."""
    tails, heads, flows, supply, demand = stencil_flow(excess, lack, shape, neighbours)
    src, tgt, units = decompose_paths(tails, heads, flows, supply, demand)
    keep = supply[src] > 0
    src, tgt, units = src[keep], tgt[keep], units[keep]
    mass = units * (excess[src] / supply[src])
    return src, tgt, mass
