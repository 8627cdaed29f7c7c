"""Resumable headroom study: planner variants x seeds, two episodes at a time (issue 25).

    python benchmarks/headroom/study.py OUT_DIR --variants base wall:hug=false ... --seeds 10 11 12 \
        [--jobs 2] -- <episode overrides shared by every run>

Each run is ``benchmarks/headroom/trace.py`` into ``OUT_DIR/<variant>/s<seed>/`` (its run folder and
``trace.jsonl``); ``base`` is the configured planner itself. A run whose folder holds ``summary.json``
is skipped, so the same command finishes an interrupted study. Then
``python benchmarks/headroom/measure.py OUT_DIR --by variant`` tabulates it (the variant is the run
folder's parent's name).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    k = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--variants", nargs="+", default=["base"])
    ap.add_argument("--seeds", nargs="+", type=int, required=True)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv[:k])
    overrides = argv[k + 1:]
    jobs = []
    for seed in a.seeds:
        for v in a.variants:
            run = a.out / v.replace("/", "_") / f"s{seed}"
            if (run / "summary.json").exists():
                continue
            cmd = [sys.executable, str(ROOT / "benchmarks/headroom/trace.py"), str(run / "trace.jsonl"),
                   "--run-dir", str(run)] + ([] if v == "base" else ["--variant", v]) + ["--", *overrides,
                                                                                     f"seed={seed}"]
            jobs.append((run, cmd))
    env = {**os.environ, "SANDSIM_TAICHI_THREADS": "1"}

    def go(job):
        run, cmd = job
        run.mkdir(parents=True, exist_ok=True)
        with open(run / "study.log", "w") as log:
            rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        print(f"{run}: rc {rc}", flush=True)
        return rc

    with ThreadPoolExecutor(a.jobs) as pool:
        rcs = list(pool.map(go, jobs))
    print(f"{len(jobs)} run(s), {sum(rc != 0 for rc in rcs)} failed")
    return int(any(rcs))


if __name__ == "__main__":
    sys.exit(main())
