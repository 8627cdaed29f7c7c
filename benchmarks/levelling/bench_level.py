"""Levelling on the push-model world (issue 13): RMS height error before and after each planner.

For each init (``--inits``, default blob4 and gaussian), planner (``--planners``, default OURS,
MAX-OT, DIFF-MAP) and seed (``--seeds``), one ``+task=level`` episode on ``backend=push_model`` over a
1 m x 1 m workspace at 2 cm (50 x 50 cells), ``--volume-m3`` of material (default 4 litres: the
paper's 1 litre per 0.25 m^2, a 4 mm level) and the init's sweep budget (``--sweeps`` to change it).
It prints one row per init and planner: median initial and final RMS height error (mm), the median
RMS reduction, the fraction of cells within ``metrics.grade_tolerance_m`` (1 cm), final EMD.

``--repose-deg A`` replaces the push-model world by the push model followed by an avalanche of every
slope steeper than ``A`` degrees (:func:`planners.sweep_model.relax`, mass conserving): a world in
which piles slump, run by a plain loop here (observe, plan, push, relax; EMD and grading as the
episode computes them), not a ``backend``.

``--loop`` runs the push-model world by that loop too, without the avalanche: the same sweeps and
final maps as the episode (tested), without its per-sweep metrics (an exact EMD every sweep, 0.5-1 s
at 50 x 50 once the maps hold tall piles), so an episode takes seconds. ``--jobs N`` runs N episodes
at a time (processes).

Usage::

    .venv/bin/python benchmarks/levelling/bench_level.py [--seeds 0 1 2] [--inits blob4 gaussian] [--json out.json]
    .venv/bin/python benchmarks/levelling/bench_level.py --repose-deg 32
    .venv/bin/python benchmarks/levelling/bench_level.py --loop --seeds 0 1 2 3 4 5 6 7 8 9 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchmarks.comparison.eval_push_model import compose  # noqa: E402

KEYS = ("planner", "init", "seed", "sweeps_done", "status", "initial_rms_mm", "final_rms_mm",
        "initial_max_abs_mm", "final_max_abs_mm", "initial_within_tol", "final_within_tol",
        "initial_emd_mm", "final_emd_mm", "wall_s")


def level_overrides(init: str, planner: str, seed: int, volume_m3: float, sweeps: int | None,
                    extra: list[str]) -> list[str]:
    """The CLI overrides of one levelling episode: 1 m x 1 m at 2 cm on the push model."""
    overrides = ["+task=level", f"init={init}", f"planner={planner}", f"seed={seed}", "backend=push_model",
                 "progress=false", "workspace.size_m=[1.0,1.0]", "workspace.resolution_m=0.02",
                 f"volume_m3={volume_m3}", *extra]
    return overrides if sweeps is None else [*overrides, f"sweeps={sweeps}"]


def run_one(init: str, planner: str, seed: int, volume_m3: float, sweeps: int | None, extra: list[str]) -> dict:
    from sandsim.experiment.episode import build, run_episode

    episode = build(compose(level_overrides(init, planner, seed, volume_m3, sweeps, extra)))
    with tempfile.TemporaryDirectory(prefix="sandsim_level_") as out:
        summary = run_episode(episode, out)
    return {k: summary[k] for k in KEYS}


def run_slumping(init: str, planner: str, seed: int, volume_m3: float, sweeps: int | None, extra: list[str],
                  repose_deg: float | None) -> dict:
    """The same episode in a push-model world whose piles avalanche at ``repose_deg`` after each sweep
    (``None``: no avalanche, the push-model world itself)."""
    import time

    from planners import HeightMap, PlannerError, emd_mm, grade_errors, push
    from planners.sweep_model import relax
    from sandsim.experiment.episode import build, episode_rngs

    ep = build(compose(level_overrides(init, planner, seed, volume_m3, sweeps, extra)))
    rng_target, rng_plan = episode_rngs(seed)
    t0 = time.perf_counter()
    current = ep.init.heightmap(ep.grid, volume_m3)
    target = ep.task.target(current, rng_target)
    g0, e0 = grade_errors(current, target, ep.grade_tolerance_m), emd_mm(current, target)
    done, status = 0, "finished"
    for _ in range(ep.sweeps):
        try:
            sweep = ep.planner(current, target, rng_plan)
        except PlannerError:
            status = "planner_stopped"
            break
        sweep = ep.task.grade(sweep, target)   # as the episode does: a grading task raises the blade
        current = push(current, sweep)
        if repose_deg is not None:
            current = HeightMap(relax(current.heights_m, ep.grid.resolution_m, repose_deg), ep.grid)
        done += 1
    g1 = grade_errors(current, target, ep.grade_tolerance_m)
    return {"planner": planner, "init": init, "seed": seed, "sweeps_done": done, "status": status,
            **{f"initial_{k}": v for k, v in g0.items()}, **{f"final_{k}": v for k, v in g1.items()},
            "initial_emd_mm": e0, "final_emd_mm": emd_mm(current, target), "wall_s": time.perf_counter() - t0}


def _call(job):
    fn, args = job
    return fn(*args)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inits", nargs="*", default=["blob4", "gaussian"])
    ap.add_argument("--planners", nargs="*", default=["ours", "max_ot", "diff_map"])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--volume-m3", type=float, default=4e-3)
    ap.add_argument("--sweeps", type=int, default=None)
    ap.add_argument("--set", nargs="*", default=[], help="extra overrides, e.g. task.slope_deg=0.1")
    ap.add_argument("--repose-deg", type=float, default=None, help="piles avalanche at this angle (see above)")
    ap.add_argument("--loop", action="store_true", help="the push-model world by the plain loop (see above)")
    ap.add_argument("--jobs", type=int, default=1, help="episodes at a time")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs must be at least 1, got {args.jobs}")
    runs = []
    print("| init | planner | seeds | sweeps | RMS mm initial -> final (median) | RMS reduction (median, min-max) | "
          "within 1 cm final | max abs mm final | EMD mm final |\n|---|---|---|---|---|---|---|---|---|", flush=True)
    for init in args.inits:
        for planner in args.planners:
            if args.repose_deg is None and not args.loop:
                jobs = [(run_one, (init, planner, s, args.volume_m3, args.sweeps, args.set)) for s in args.seeds]
            else:
                jobs = [(run_slumping, (init, planner, s, args.volume_m3, args.sweeps, args.set, args.repose_deg))
                        for s in args.seeds]
            if args.jobs == 1:
                mine = [fn(*a) for fn, a in jobs]
            else:
                with ProcessPoolExecutor(args.jobs) as pool:
                    mine = list(pool.map(_call, jobs))
            runs += mine
            red = np.array([1 - r["final_rms_mm"] / r["initial_rms_mm"] for r in mine])
            med = {k: float(np.median([r[k] for r in mine])) for k in KEYS if isinstance(mine[0][k], float)}
            print(f"| {init} | {planner} | {len(mine)} | {mine[0]['sweeps_done']} | {med['initial_rms_mm']:.2f} -> "
                  f"{med['final_rms_mm']:.2f} | {100 * np.median(red):.1f} % ({100 * red.min():.1f} to "
                  f"{100 * red.max():.1f} %) | {med['final_within_tol']:.3f} | {med['final_max_abs_mm']:.1f} | "
                  f"{med['final_emd_mm']:.1f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
