"""Ranking quality: does OURS's proxy score or LOOKAHEAD's sweep model order candidate sweeps better?

    python benchmarks/lookahead/bench_ranking.py [--task gather_uniform] [--seeds 0 1] [--at 5 15 25 35 45]
        [--n 8] [--material sand] [--out ranking.json]

Runs LOOKAHEAD simulator episodes composed as ``python -m sandsim +la_task=<task> seed=<s>
planner=lookahead backend=sim material=<m>`` would. Before the sweeps numbered ``--at`` it stops,
takes ``--n`` of that step's candidates (OURS's proxy-best, LOOKAHEAD's lowest predicted value, the
one it chose, and others spread evenly over the predicted order) and executes each of them in the
simulator from the same particle state (positions and velocities saved and restored;
:meth:`sandsim.world.sim.scene.Scene.place_particles`), measuring the true EMD to the target after each,
``W1(h~_after, h~_T)`` (mm). Then it restores the state and the episode goes on with the planner's
choice. (A restored state has every particle awake, so the episode is not bit-identical to one run
without stops.)

Per stop it reports the Spearman rank correlation between the true EMD and (a) the proxy score
``-g(T, a)`` (OURS, Sec. III-E), (b) the predicted value (LOOKAHEAD's predicted EMD plus its wall-band
term), and the regret ``EMD(chosen) - min EMD`` over the executed candidates of three choices: OURS's
(the proxy-best), LOOKAHEAD's (as shipped, with its margin) and the plain argmin of the predicted
value (``margin_mm=0``). Medians over stops are printed; ``--out`` keeps every stop.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import Sweep, emd_mm  # noqa: E402


def _pick(value: np.ndarray, chosen: int, n: int) -> list[int]:
    """Candidate indices: 0 (the proxy-best), the argmin of ``value``, ``chosen``, then ranks spread
    evenly over ``value``'s order until there are ``n >= 3`` (or all)."""
    order = np.argsort(value, kind="stable")
    spread = order[np.linspace(0, len(order) - 1, n).round().astype(int)]
    return list(dict.fromkeys([0, int(order[0]), int(chosen), *map(int, spread)]))[:n]


def run(task: str, seed: int, at: set[int], n: int, material: str) -> list[dict]:
    from sandsim.envs import compose_config
    from sandsim.experiment.episode import build, run_episode

    ep = build(compose_config([f"+la_task={task}", f"seed={seed}", "planner=lookahead", "backend=sim",
                               f"material={material}", "progress=false", "rerun.enabled=false"]))
    planner, world = ep.planner, ep.world
    plan, stops, calls = planner._plan, [], [0]

    def stopping_plan(current, target, rng):
        sweep = plan(current, target, rng)
        calls[0] += 1
        if calls[0] not in at:
            return sweep
        info = planner.last_info
        value, proxy = np.asarray(info["value_mm"]), np.asarray(info["scores"])
        picks = _pick(value, int(info["best"]), n)
        scene = world.scene
        pos, vel = scene.solver.positions(), scene.solver.velocities()
        true = []
        for k in picks:
            scene.place_particles(pos, vel)
            world.execute(Sweep(info["candidate_starts_m"][k], info["candidate_ends_m"][k], planner.width_m))
            true.append(emd_mm(world.observe(), target))
        scene.place_particles(pos, vel)
        true = np.array(true)
        argmin = picks.index(int(np.argmin(value)))
        stops.append({"task": task, "seed": seed, "material": material, "step": calls[0],
                      "emd_now_mm": emd_mm(current, target), "n": len(picks),
                      "true_emd_mm": true.tolist(), "predicted_value_mm": value[picks].tolist(),
                      "proxy_score": proxy[picks].tolist(),
                      "rho_proxy": float(spearmanr(true, -proxy[picks]).statistic),
                      "rho_model": float(spearmanr(true, value[picks]).statistic),
                      "regret_ours_mm": float(true[0] - true.min()),
                      "regret_lookahead_mm": float(true[picks.index(int(info["best"]))] - true.min()),
                      "regret_argmin_mm": float(true[argmin] - true.min()),
                      "spread_mm": float(true.max() - true.min())})
        s = stops[-1]
        print(f"{task} seed {seed} step {s['step']}: rho proxy {s['rho_proxy']:+.2f} model {s['rho_model']:+.2f}; "
              f"regret OURS {s['regret_ours_mm']:.2f} LA {s['regret_lookahead_mm']:.2f} argmin "
              f"{s['regret_argmin_mm']:.2f} mm (spread {s['spread_mm']:.2f})", file=sys.stderr, flush=True)
        return sweep

    planner._plan = stopping_plan
    with tempfile.TemporaryDirectory() as out:
        run_episode(ep, out)
    return stops


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="gather_uniform", help="a conf/la_task bundle")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--at", nargs="+", type=int, default=[5, 15, 25, 35, 45], help="sweep numbers to stop at")
    ap.add_argument("--n", type=int, default=8, help="candidates executed per stop (at least 3)")
    ap.add_argument("--material", default="sand")
    ap.add_argument("--out", help="write every stop to this JSON file")
    args = ap.parse_args(argv)
    if args.n < 3:
        ap.error(f"--n must be at least 3 candidates, got {args.n}")
    t0 = time.perf_counter()
    stops = []
    for s in args.seeds:
        stops += run(args.task, s, set(args.at), args.n, args.material)
    if args.out:
        tmp = Path(args.out).with_suffix(".tmp")
        tmp.write_text(json.dumps(stops, indent=1))
        tmp.replace(args.out)
    keys = ["rho_proxy", "rho_model", "regret_ours_mm", "regret_lookahead_mm", "regret_argmin_mm", "spread_mm"]
    print(f"| task | material | stops | " + " | ".join(f"median {k}" for k in keys) + " |")
    print("|---|---|---|" + "---|" * len(keys))
    print(f"| {args.task} | {args.material} | {len(stops)} | "
          + " | ".join(f"{np.nanmedian([s[k] for s in stops]):.2f}" for k in keys) + " |")
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
