"""Headroom of a greedy next-best-sweep planner: choose each sweep by its *true* outcome.

    python benchmarks/oracle/bench_oracle.py [--planner ours|lookahead] [--task gather_uniform]
        [--seeds 0 1 2 3] [--k 10] [--value emd|emd+trap] [--rollout 0] [--material sand]
        [--override sweeps=5 ...] --out DIR

An upper bound for any one-sweep-ahead planner over a planner's candidate set: it runs the episode
``python -m sandsim +la_task=<task> seed=<s> planner=<planner> backend=sim`` would, but before every
sweep it executes ``--k`` of that step's candidates in the simulator from the same particle state
(positions and velocities saved and restored, as ``benchmarks/lookahead/bench_ranking.py`` does),
measures each outcome, and executes the best. It is the planner with a perfect forward model, and it
is **not material-agnostic**: it reads the simulator. Nothing ships it; it measures how far choosing
well one sweep ahead can take the EMD on these tasks.

``--planner ours`` (the shipped default, ``planner=ours``: its candidate set with the wall rule, issue 25)
executes, of each of the ``k`` best (sampled edge, back-off) pairs by proxy score ``g(T, a)``, the length
that scores best (:func:`distinct_starts`; OURS's own choice first), each as OURS would run it (carried through, :meth:`~planners.ours.OursPlanner.carried`). ``--planner lookahead``
(the record of issue 12) executes OURS's proxy-best (candidate 0), the one LOOKAHEAD chose, then
alternately the next-best by LOOKAHEAD's predicted value and by the proxy score, until there are ``k``.
``--value emd`` picks the lowest ``W1(h~_after, h~_T)`` (mm); ``--value emd+trap`` (LOOKAHEAD only)
adds LOOKAHEAD's wall-band term ``trap(h~_after)`` computed on the executed outcome. With ``--rollout
N`` each candidate is valued after ``N`` more executed sweeps, each the proxy-best of OURS's candidates
planned on the map observed before it: a rollout of the base policy, the cheapest multi-sweep
lookahead (``k (N + 1)`` simulated sweeps a step).

Each episode writes the episode CLI's outputs to ``DIR/<task>_s<seed>/`` (``metrics.csv``,
``summary.json``, ...) and ``oracle.jsonl`` (one line per sweep: the executed candidates' outcomes,
which was chosen, and the EMD of the planner's own choice from the same state). Finished episodes (a
``summary.json``) are skipped when the command is re-run. A restored state has every particle awake,
so an episode is not bit-identical to one run without restores. At the end a Markdown table prints
per task the median final EMD over the seeds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners import Sweep, emd_mm  # noqa: E402
from planners.base import PlannerError  # noqa: E402
from planners.ours import distinct_starts  # noqa: E402,F401  (the oracle's pick of OURS's candidates)

VALUES = ("emd", "emd+trap")
PLANNERS = ("ours", "lookahead")


def pick(value: np.ndarray, proxy_order: np.ndarray, chosen: int, k: int) -> list[int]:
    """Candidate indices to execute: 0 (the proxy-best), ``chosen``, then alternately the next by
    ``value`` (ascending) and by ``proxy_order``, distinct, until there are ``k`` (or all)."""
    by_value = np.argsort(value, kind="stable")
    out = list(dict.fromkeys([0, int(chosen)]))
    for a, b in zip(by_value, proxy_order):
        for c in (int(a), int(b)):
            if len(out) >= k:
                return out
            if c not in out:
                out.append(c)
    return out[:k]


def run(task: str, seed: int, k: int, value_kind: str, material: str, out_dir: Path,
        overrides: tuple[str, ...] = (), rollout: int = 0, planner_name: str = "lookahead") -> dict:
    from sandsim.envs import compose_config
    from sandsim.experiment.episode import build, run_episode

    cfg = compose_config([f"+la_task={task}", f"seed={seed}", f"planner={planner_name}", "backend=sim",
                          f"material={material}", "progress=false", "rerun.enabled=false", *overrides])
    ep = build(cfg)
    planner, world = ep.planner, ep.world
    ours = planner if planner_name == "ours" else planner.ours
    plan, calls = planner._plan, [0]
    out_dir.mkdir(parents=True, exist_ok=True)
    log = (out_dir / "oracle.jsonl").open("w")

    def oracle_plan(current, target, rng):
        plan(current, target, rng)               # the planner's candidates and its choice, in last_info
        info = planner.last_info
        proxy_order = np.argsort(-np.asarray(info["scores"]), kind="stable")
        if planner_name == "ours":
            picks = distinct_starts(proxy_order, np.asarray(info["candidate_starts_m"]), k)
            trap = lambda h: 0.0  # noqa: E731
        else:
            picks = pick(np.asarray(info["value_mm"]), proxy_order, int(info["best"]), k)
            trap = planner._trap_cost(current, target) if value_kind == "emd+trap" else (lambda h: 0.0)

        def sweep_of(c: int) -> Sweep:          # as the planner runs its choice: carried through
            return ours.carried(Sweep(info["candidate_starts_m"][c], info["candidate_ends_m"][c], ours.width_m),
                                current, target)
        scene = world.scene
        pos, vel = scene.solver.positions(), scene.solver.velocities()
        emd, score = [], []
        for c in picks:
            scene.place_particles(pos, vel)
            world.execute(sweep_of(c))
            after = world.observe()
            emd.append(emd_mm(after, target))
            roll_rng = np.random.default_rng([seed, calls[0], c])   # the episode's own stream untouched
            for _ in range(rollout):        # then OURS's proxy-best sweeps from what was observed
                try:
                    cands = ours.candidate_set(after, target, roll_rng)
                except PlannerError:
                    break
                b = int(np.argmax(cands.scores))
                world.execute(ours.carried(Sweep(cands.starts_m[b], cands.ends_m[b], ours.width_m), after, target))
                after = world.observe()
            score.append((emd_mm(after, target) if rollout else emd[-1]) + trap(after))
        scene.place_particles(pos, vel)
        calls[0] += 1
        best = picks[int(np.argmin(score))]
        log.write(json.dumps({"value": value_kind, "rollout": rollout, "picks": picks, "emd_mm": emd,
                              "value_mm": score, "chosen": best, "ours_emd_mm": emd[0],
                              f"{planner_name}_emd_mm": emd[picks.index(int(info["best"]))],
                              "emd_now_mm": emd_mm(current, target)}) + "\n")
        log.flush()
        chosen = sweep_of(best)
        return Sweep(chosen.start_m, chosen.end_m, chosen.width_m,
                     meta={**chosen.meta, "oracle_emd_mm": float(min(emd)), "executed": len(picks)})

    planner._plan = oracle_plan
    try:
        summary = run_episode(ep, out_dir)
    finally:
        log.close()
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planner", default="ours", help=f"whose candidate set: {', '.join(PLANNERS)}")
    ap.add_argument("--task", nargs="+", default=["gather_uniform"], help="conf/la_task bundles")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3])
    ap.add_argument("--k", type=int, default=10, help="candidates executed per sweep (at least 2)")
    ap.add_argument("--value", default="emd", help=f"what the choice minimises: {', '.join(VALUES)}")
    ap.add_argument("--rollout", type=int, default=0,
                    help="sweeps of OURS's proxy-best choice run after each candidate before it is valued")
    ap.add_argument("--material", default="sand")
    ap.add_argument("--override", nargs="*", default=[], help="more episode overrides (e.g. sweeps=5)")
    ap.add_argument("--out", required=True, help="folder for the episodes' outputs")
    args = ap.parse_args(argv)
    if args.k < 2:
        ap.error(f"--k must be at least 2 candidates, got {args.k}")
    if args.rollout < 0:
        ap.error(f"--rollout must be a number of sweeps >= 0, got {args.rollout}")
    if args.planner not in PLANNERS:
        ap.error(f"--planner must be one of {', '.join(PLANNERS)}, got {args.planner!r}")
    if args.planner == "ours" and args.value != "emd":
        ap.error("--value emd+trap needs --planner lookahead (the trap term is LOOKAHEAD's)")
    if args.value not in VALUES:
        ap.error(f"--value must be one of {', '.join(VALUES)}, got {args.value!r}")
    root = Path(args.out)
    finals: dict[str, list[float]] = {}
    for task in args.task:
        for s in args.seeds:
            d = root / f"{task}_s{s}"
            if (d / "summary.json").exists():
                summary = json.loads((d / "summary.json").read_text())
            else:
                t0 = time.perf_counter()
                summary = run(task, s, args.k, args.value, args.material, d, tuple(args.override), args.rollout,
                              args.planner)
                print(f"{task} seed {s}: final EMD {summary['final_emd_mm']:.2f} mm "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
            finals.setdefault(task, []).append(float(summary["final_emd_mm"]))
    print("| task | planner | material | k | value | seeds | final EMD per seed (mm) | median |")
    print("|---|---|---|---|---|---|---|---|")
    for task, e in finals.items():
        print(f"| {task} | {args.planner} | {args.material} | {args.k} | {args.value} | {len(e)} | "
              f"{' / '.join(f'{x:.2f}' for x in e)} | {np.median(e):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
