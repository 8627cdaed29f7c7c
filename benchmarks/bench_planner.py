"""Time one OURS planning step next to POT's bare exact OT solve on the same maps (issue 2).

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

    .venv/bin/python benchmarks/bench_planner.py [--repeats 15] [--set back_offsets_m=0,0.04]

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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from planners import Grid, HeightMap, OursPlanner  # noqa: E402
from planners.ot import _cost_matrix  # noqa: E402


def maps(n_cells: int, seed: int = 0):
    """The two benchmark pairs on an ``n_cells x n_cells`` grid over the 0.5 m workspace."""
    from sandsim.inits import InitialDistribution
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--sizes", type=int, nargs="*", default=[25, 50])
    ap.add_argument("--set", nargs="*", default=[], help="OursPlanner options for an extra row")
    args = ap.parse_args(argv)
    configs = {"OURS step (paper defaults)": {}}
    if args.set:
        configs[f"OURS step ({' '.join(args.set)})"] = parse_set(args.set)
    print(f"# machine: {platform.machine()}, {os.cpu_count()} cores; before: {uptime()}")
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
