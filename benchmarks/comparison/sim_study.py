"""OURS vs MAX-OT vs DIFF-MAP on the simulator: aggregate the episode CLI's run folders.

Run the episodes first (each line one Hydra multirun of the episode CLI; 3 planners x 10 seeds, two
jobs at a time, the paper's budgets: 30 sweeps for sep2 from blob1, 50 for gathering from uniform;
about 15 minutes for both on a 2-core machine):

    export SANDSIM_TAICHI_THREADS=1   # two one-thread jobs on a 2-core machine (results do not depend on it)
    python -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +task=sep2 init=blob1 \
        planner=ours,max_ot,diff_map seed=0,1,2,3,4,5,6,7,8,9 sweeps=30 backend=sim progress=false rerun.enabled=false \
        hydra.sweep.dir=outputs/sim_study/sep2_blob1
    python -m sandsim -m hydra/launcher=joblib hydra.launcher.n_jobs=2 +task=gather init=uniform \
        planner=ours,max_ot,diff_map seed=0,1,2,3,4,5,6,7,8,9 sweeps=50 backend=sim progress=false rerun.enabled=false \
        hydra.sweep.dir=outputs/sim_study/gather_uniform

then ``python benchmarks/comparison/sim_study.py [outputs/sim_study]`` prints a Markdown table: per task and
planner the median final EMD (mm) over the seeds, its 25-75 % range, the median final/initial EMD
ratio and the number of finished runs; and whether OURS has the lowest median.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def collect(root: Path) -> dict:
    runs = defaultdict(list)
    for f in sorted(root.glob("*/*/summary.json")):
        s = json.loads(f.read_text())
        if s.get("backend") != "sim":
            continue
        runs[(s["task"], s["init"], s["planner"])].append(s)
    return runs


def table(runs: dict) -> str:
    lines = ["| task / init | planner | runs | seeds | median final EMD (mm) | 25-75 % | median final/initial |",
             "|---|---|---|---|---|---|---|"]
    verdicts = []
    for task, init in sorted({(t, i) for t, i, _ in runs}):
        med = {}
        for planner in ("ours", "max_ot", "diff_map"):
            rs = runs.get((task, init, planner), [])
            if not rs:
                continue
            e = np.array([r["final_emd_mm"] for r in rs])
            ratio = np.array([r["emd_ratio"] for r in rs])
            med[planner] = float(np.median(e))
            seeds = ",".join(str(r["seed"]) for r in sorted(rs, key=lambda r: r["seed"]))
            q = np.quantile(e, [0.25, 0.75])
            lines.append(f"| {task} / {init} | {planner} | {len(rs)} | {seeds} | {med[planner]:.1f} | "
                         f"{q[0]:.1f}-{q[1]:.1f} | {np.median(ratio):.2f} |")
        if "ours" in med and len(med) > 1:
            best = min(med, key=med.get)
            verdicts.append(f"{task} / {init}: lowest median final EMD: {best}"
                            + (" (OURS wins)" if best == "ours" else " (OURS does not win)"))
    return "\n".join(lines + [""] + verdicts)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", nargs="?", type=Path, default=Path("outputs/sim_study"),
                    help="the folder holding the multiruns' sweep folders (default outputs/sim_study)")
    root = ap.parse_args(argv).root
    runs = collect(root)
    if not runs:
        sys.exit(f"no finished backend=sim runs under {root}")
    print(table(runs))


if __name__ == "__main__":
    main()
