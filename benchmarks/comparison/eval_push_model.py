"""Planners on the push-model world: median final/initial EMD over seeds (issue 2's measurement).

Every episode is composed from ``conf/`` exactly as the CLI would compose
``python -m sandsim +task=<task> init=<init> planner=<planner> seed=<s> sweeps=<n> backend=push_model``
and run with :func:`sandsim.experiment.episode.run_episode`, so the same seeds give every planner the same initial
map and the same target. Reported per row: the median over seeds of the final/initial EMD ratio, the
median final EMD (mm, W1 on normalised maps, Euclidean ground cost) and the median final IoU
(occupancy threshold ``metrics.iou_threshold_m``, 2 mm by default).

Usage::

    .venv/bin/python benchmarks/comparison/eval_push_model.py                # all tables, 10 seeds
    .venv/bin/python benchmarks/comparison/eval_push_model.py --seeds 3 --only gather_uniform
    .venv/bin/python benchmarks/comparison/eval_push_model.py --planners ours --planner-set planner.ot_mode=excess
        planner.delta_min_m=0.03 'planner.back_offsets_m=[0,0.04,0.08,0.16,0.32]'   # (one line)
    .venv/bin/python benchmarks/comparison/eval_push_model.py --first-seed 10 --no-alpha   # held-out seeds 10..19

``--planner-set`` adds Hydra overrides to every OURS run (e.g. to compare an option against the
paper's defaults). Prints Markdown tables; ``--json PATH`` also writes the per-episode results.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

#: (row id, task, init, sweeps or None for the paper's budget, task overrides)
SCENARIOS = {
    "gather_uniform": ("gather", "uniform", 30, []),
    "sep2_blob1": ("sep2", "blob1", None, []),
    "sep4_blob1": ("sep4", "blob1", None, []),
    "letterE_blob1": ("letter", "blob1", None, ["task.letter=E"]),
}
PLANNERS = ("ours", "max_ot", "diff_map")
ALPHA_MINUS = (1.0, 10.0, 100.0)


def compose(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=overrides)


def run_one(task: str, init: str, planner: str, seed: int, sweeps: int | None, extra: list[str]) -> dict:
    """One episode on the push-model world; returns its summary (without the config)."""
    from sandsim.experiment.episode import build, run_episode

    overrides = [f"+task={task}", f"init={init}", f"planner={planner}", f"seed={seed}",
                 "backend=push_model", "progress=false", *extra]
    if sweeps is not None:
        overrides.append(f"sweeps={sweeps}")
    cfg = compose(overrides)
    episode = build(cfg)
    with tempfile.TemporaryDirectory(prefix="sandsim_eval_") as out:
        summary = run_episode(episode, out)
    return {k: summary[k] for k in ("task", "planner", "init", "seed", "sweeps", "sweeps_done", "status",
                                    "initial_emd_mm", "final_emd_mm", "final_iou", "emd_ratio", "wall_s")}


def evaluate(scenario: str, planner: str, seeds: int, extra: list[str], first_seed: int = 0) -> dict:
    task, init, sweeps, task_over = SCENARIOS[scenario]
    runs = [run_one(task, init, planner, s, sweeps, task_over + extra)
            for s in range(first_seed, first_seed + seeds)]
    ratio = np.array([r["emd_ratio"] for r in runs])
    return {
        "scenario": scenario, "planner": planner, "overrides": extra, "sweeps": runs[0]["sweeps"],
        "median_ratio": float(np.median(ratio)),
        "q25_ratio": float(np.quantile(ratio, 0.25)), "q75_ratio": float(np.quantile(ratio, 0.75)),
        "median_initial_emd_mm": float(np.median([r["initial_emd_mm"] for r in runs])),
        "median_final_emd_mm": float(np.median([r["final_emd_mm"] for r in runs])),
        "median_final_iou": float(np.median([r["final_iou"] for r in runs])),
        "wall_s": float(sum(r["wall_s"] for r in runs)),
        "runs": runs,
    }


def row(res: dict, label: str) -> str:
    return (f"| {res['scenario']} | {res['sweeps']} | {label} | {res['median_ratio']:.3f} "
            f"[{res['q25_ratio']:.2f}, {res['q75_ratio']:.2f}] | {res['median_initial_emd_mm']:.1f} | "
            f"{res['median_final_emd_mm']:.1f} | {res['median_final_iou']:.2f} |")


HEADER = ("| task (init) | sweeps | planner | median final/initial EMD [IQR] | median initial EMD mm | "
          "median final EMD mm | median final IoU |\n|---|---|---|---|---|---|---|")


def machine() -> str:
    try:
        load = subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        load = "uptime unavailable"
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; {load}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="number of seeds (default 10)")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (default 0; e.g. 10 for held-out seeds)")
    ap.add_argument("--only", nargs="*", choices=sorted(SCENARIOS), help="scenarios to run (default all)")
    ap.add_argument("--planners", nargs="*", default=list(PLANNERS), choices=PLANNERS)
    ap.add_argument("--no-alpha", action="store_true", help="skip the alpha_minus study")
    ap.add_argument("--planner-set", nargs="*", default=[], help="Hydra overrides for OURS runs")
    ap.add_argument("--json", help="write all per-episode results to this JSON file")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be at least 1")
    if args.first_seed < 0:
        ap.error("--first-seed must be non-negative")
    scenarios = args.only or list(SCENARIOS)
    t0 = time.perf_counter()
    results = []
    print(f"# push-model world, seeds {args.first_seed}..{args.first_seed + args.seeds - 1}; machine: {machine()}")
    print(HEADER)
    for sc in scenarios:
        for p in args.planners:
            extra = list(args.planner_set) if p == "ours" else []
            res = evaluate(sc, p, args.seeds, extra, args.first_seed)
            results.append(res)
            label = p if not extra else f"{p} ({' '.join(extra)})"
            print(row(res, label), flush=True)
    if not args.no_alpha:
        print("\n## OURS vs alpha_minus\n" + HEADER)
        for sc in scenarios:
            for am in ALPHA_MINUS:
                extra = [*args.planner_set, f"planner.alpha_minus={am:g}"]
                res = evaluate(sc, "ours", args.seeds, extra, args.first_seed)
                results.append(res)
                print(row(res, f"ours alpha_minus={am:g}"), flush=True)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    if args.json:
        from tabletop.io import atomic_write_json

        atomic_write_json(Path(args.json), {"machine": machine(), "seeds": args.seeds, "results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
