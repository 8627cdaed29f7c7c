"""Time the W1 solvers and one OURS planning step on grids of 25 to 200 cells a side (issues 2, 13).

``--table solvers`` (default, issue 13): for each size (``--sizes``, default 25 50 100 200 cells over
the 0.5 m workspace) and two map pairs (seeded random maps with 30 % empty cells, and a blob1 start
against a level target, i.e. the same volume spread evenly over the workspace), it times the
planners' default solver (``solver="auto"``: POT up to 2500 cells, the 16-neighbour stencil above),
the stencil solvers, POT's exact ``ot.emd`` where it finishes (``--pot-max-cells``, default 100 x 100;
one run at 100 x 100, skipped at 200 x 200) and one OURS step with ``conf/planner/ours.yaml``'s
settings, all through :func:`planners.ot.transport_plan` on the excess/lack maps (what OURS solves),
and reports each plan's cost against POT's exact W1.

``--table ours`` (issue 2):

For each grid size (25x25 and 50x50 cells over the 0.5 m workspace, i.e. 2 cm and 1 cm cells) and
each map pair (a seeded blob1 start against a gather target, a uniform start against a letter E
target, and two seeded random maps with 30 % empty cells, the case of the planner notes; each pair
holds one volume), it reports the median wall time over ``--repeats`` runs of

* ``ot.emd``: POT's network simplex on exactly the problem OURS solves (the normalised maps restricted
  to cells holding mass, Euclidean cost in metres), cost-matrix construction excluded;
* ``ot.emd + cost``: the same including building the cost matrix;
* ``OURS step``: one full call ``OursPlanner(...)(current, target, rng)`` (input checks, cost matrix,
  OT solve, edge sampling, candidate generation and scoring), for the paper's configuration and for
  any options given with ``--set key=value``.

Usage::

    .venv/bin/python benchmarks/speed/bench_planner.py [--sizes 25 50 100 200] [--repeats 3]
    .venv/bin/python benchmarks/speed/bench_planner.py --table ours --sizes 25 50 [--repeats 15]
        [--set back_offsets_m=0,0.04]

The machine is shared: the callables are timed in turn (interleaved) so load hits them alike, both
wall-clock and CPU (thread) time are reported, and ``uptime`` is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import Grid, HeightMap, OursPlanner  # noqa: E402
import planners.ot  # noqa: E402
from planners.ot import _cost_matrix  # noqa: E402


def maps(n_cells: int, seed: int = 0):
    """The two benchmark pairs on an ``n_cells x n_cells`` grid over the 0.5 m workspace."""
    from sandsim.tasks.inits import InitialDistribution
    from sandsim.tasks import Gather, Letter

    grid = Grid.for_workspace((0.5, 0.5), 0.5 / n_cells)
    ws = grid.extent_m
    out = {}
    for name, init, task in (("blob1->gather", "blob1", Gather()), ("uniform->letter E", "uniform", Letter("E"))):
        cur = InitialDistribution(name=init, seed=seed, workspace_m=ws).heightmap(grid, 1e-3)
        tgt = task.target(cur, np.random.default_rng([seed, 1]))
        out[name] = (cur, tgt)
    # The notes' reference case: seeded random heights with 30 % of the cells empty in both maps.
    rng = np.random.default_rng([seed, 30])
    pair = []
    for _ in range(2):
        h = rng.random(grid.shape) * (rng.random(grid.shape) >= 0.3)
        pair.append(HeightMap(h * (1e-3 / (h.sum() * grid.cell_area_m2)), grid))
    out["random, 30% empty"] = tuple(pair)
    return out


def interleaved_ms(fns: dict, repeats: int) -> dict:
    """Median wall, median CPU (thread) and minimum CPU milliseconds of each callable, run in turn
    ``repeats`` times so that the load of a shared machine hits them alike (the minimum is the least
    disturbed by other processes)."""
    for fn in fns.values():
        fn()  # warm-up (imports, caches)
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            c0, t0 = time.thread_time(), time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.thread_time() - c0)
    return {k: (1000.0 * float(np.median(wall[k])), 1000.0 * float(np.median(cpu[k])), 1000.0 * float(np.min(cpu[k])))
            for k in fns}


def bare_emd(cur, tgt):
    import ot

    a, b = cur.normalised(), tgt.normalised()
    si, ti = np.flatnonzero(a > 0), np.flatnonzero(b > 0)
    xy = cur.centres_m()
    av, bv = a[si], b[ti] * (a[si].sum() / b[ti].sum())
    cost = _cost_matrix(xy[si], xy[ti])
    return (lambda: ot.emd(av, bv, cost, check_marginals=False),
            lambda: ot.emd(av, bv, _cost_matrix(xy[si], xy[ti]), check_marginals=False),
            (si.size, ti.size))


def parse_set(items):
    kw = {}
    for it in items:
        key, _, val = it.partition("=")
        if not val:
            raise SystemExit(f"--set expects key=value, got {it!r}")
        if "," in val:
            kw[key] = tuple(float(v) for v in val.split(","))
        else:
            try:
                kw[key] = float(val) if any(c in val for c in ".e") else int(val)
            except ValueError:
                kw[key] = val
    return kw


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return "uptime unavailable"


SHIPPED_OURS = dict(delta_min_m=0.03, ot_mode="excess", back_offsets_m=(0.0, 0.04, 0.08, 0.16, 0.32))


def solver_maps(n_cells: int, seed: int = 0):
    """The issue-13 pairs on an ``n_cells x n_cells`` grid over the 0.5 m workspace: random maps with
    30 % empty cells, and blob1 against a level target holding the same volume."""
    from sandsim.tasks.inits import InitialDistribution

    out = {"random, 30% empty": maps_random(n_cells, seed)}
    grid = Grid.for_workspace((0.5, 0.5), 0.5 / n_cells)
    cur = InitialDistribution(name="blob1", seed=seed, workspace_m=grid.extent_m).heightmap(grid, 1e-3)
    out["blob1 -> level"] = (cur, HeightMap(np.full(grid.shape, cur.volume_m3 / (0.5 * 0.5)), grid))
    return out


def maps_random(n_cells: int, seed: int = 0):
    grid = Grid.for_workspace((0.5, 0.5), 0.5 / n_cells)
    rng = np.random.default_rng([seed, 30])
    pair = []
    for _ in range(2):
        h = rng.random(grid.shape) * (rng.random(grid.shape) >= 0.3)
        pair.append(HeightMap(h * (1e-3 / (h.sum() * grid.cell_area_m2)), grid))
    return tuple(pair)


def timed(fn, repeats: int):
    """``(median wall s, min wall s, last result)`` of ``repeats`` calls."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), float(np.min(times)), out


def solver_table(sizes, repeats: int, pot_max_cells: int, extra: dict) -> None:
    from planners.ot import resolve_solver, transport_plan

    warm = maps_random(10)
    for s in ("pot", "stencil"):  # imports (POT, OR-tools) out of the timings
        transport_plan(*warm, s, "excess")
    print("| grid | maps | what | median wall s | min wall s | plan cost mm | vs exact W1 | ot.emd / this | "
          "this / default solve |\n|---|---|---|---|---|---|---|---|---|", flush=True)
    for n in sizes:
        for name, (cur, tgt) in solver_maps(n).items():
            rows = {}
            reps = repeats if n <= 50 else 1
            if n * n <= pot_max_cells:
                rows["POT ot.emd (exact)"] = timed(lambda: transport_plan(cur, tgt, "pot", "excess"), reps)
            auto = resolve_solver("auto", n * n)
            rows[f"default (auto = {auto})"] = timed(lambda: transport_plan(cur, tgt, "auto", "excess"), repeats)
            for s in ("stencil", "stencil32"):
                if s != auto and (s == "stencil" or n <= 100):
                    rows[s] = timed(lambda s=s: transport_plan(cur, tgt, s, "excess"), repeats if n <= 100 else 1)
            planners = {"OURS step (conf/planner/ours.yaml)": OursPlanner(**SHIPPED_OURS)}
            for label, kw in extra.items():
                planners[label] = OursPlanner(**kw)
            for label, pl in planners.items():
                rows[label] = timed(lambda pl=pl: pl(cur, tgt, np.random.default_rng(0)), repeats if n <= 100 else 1)
            exact = rows.get("POT ot.emd (exact)")
            default = rows[f"default (auto = {auto})"][0]
            for what, (med, mn, res) in rows.items():
                cost = getattr(res, "cost_m", None)
                rel = f"{100 * (cost / exact[2].cost_m - 1):+.3f} %" if cost is not None and exact else "-"
                speed = f"{exact[0] / med:.1f}" if exact and not what.startswith("POT") else "-"
                cost_s = f"{1000 * cost:.4f}" if cost is not None else "-"
                print(f"| {n}x{n} | {name} | {what} | {med:.3f} | {mn:.3f} | {cost_s} | {rel} | {speed} | "
                      f"{med / default:.2f} |", flush=True)


def main(argv=None) -> int:
    planners.ot.PLAN_MEMO_SIZE = 0  # every repeat solves: no plan kept from the run before
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--table", choices=("solvers", "ours"), default="solvers")
    ap.add_argument("--repeats", type=int, default=None, help="solvers: 3, ours: 15")
    ap.add_argument("--sizes", type=int, nargs="*", default=None, help="solvers: 25 50 100 200, ours: 25 50")
    ap.add_argument("--pot-max-cells", type=int, default=100 * 100, help="solvers: largest grid POT runs on")
    ap.add_argument("--set", nargs="*", default=[], help="OursPlanner options for an extra row")
    args = ap.parse_args(argv)
    configs = {"OURS step (paper defaults)": {}}
    if args.set:
        configs[f"OURS step ({' '.join(args.set)})"] = parse_set(args.set)
    print(f"# machine: {platform.machine()}, {os.cpu_count()} cores; before: {uptime()}")
    if args.table == "solvers":
        extra = {k: {**SHIPPED_OURS, **v} for k, v in configs.items() if v}
        solver_table(args.sizes or [25, 50, 100, 200], args.repeats or 3, args.pot_max_cells, extra)
        print(f"# after: {uptime()}")
        return 0
    args.sizes = args.sizes or [25, 50]
    args.repeats = args.repeats or 15
    print("| grid | maps | N_S x N_T | what | median wall ms | median CPU ms | min CPU ms | "
          "median CPU / ot.emd | min CPU / ot.emd |\n|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        for name, (cur, tgt) in maps(n).items():
            emd_only, emd_cost, dims = bare_emd(cur, tgt)
            reps = args.repeats if n <= 25 else max(3, args.repeats // 3)
            fns = {"ot.emd": emd_only, "ot.emd + cost matrix": emd_cost}
            for label, kw in configs.items():
                planner = OursPlanner(**kw)
                fns[label] = (lambda pl: (lambda: pl(cur, tgt, np.random.default_rng(0))))(planner)
            res = interleaved_ms(fns, reps)
            ref, ref_min = res["ot.emd"][1], res["ot.emd"][2]
            for what, (wall, cpu, cpu_min) in res.items():
                print(f"| {n}x{n} | {name} | {dims[0]} x {dims[1]} | {what} | {wall:.1f} | {cpu:.1f} | "
                      f"{cpu_min:.1f} | {cpu / ref:.2f} | {cpu_min / ref_min:.2f} |", flush=True)
    print(f"# after: {uptime()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
