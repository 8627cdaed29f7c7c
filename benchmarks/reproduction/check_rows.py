"""Re-run rows of the reproduction record and compare their final EMD with the recorded one.

    python benchmarks/reproduction/check_rows.py [--per-group 1] [--seed 2026] [--tol-mm 0.5]
        [--runs benchmarks/reproduction/runs.csv] [--out /tmp/check_rows] [--md check.md]

Draws ``--per-group`` rows (with ``random.Random(--seed)``) from every (experiment, planner) group of
``runs.csv``, re-runs each with ``python -m sandsim <its overrides>`` (one episode at a time, in the
working tree this script belongs to, run folders under ``--out``), and prints one line per row: the
recorded and the re-run final EMD (mm) and their difference. The issue's check is that a re-run ends
within ``--tol-mm`` (0.5 mm) of the record; the script exits 1 when a row does not, or fails.
``--md`` also writes the table as markdown, with the commit and the machine.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import random
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tabletop.io import atomic_write_text  # noqa: E402


def pick_rows(rows: list[dict], per_group: int, seed: int) -> list[dict]:
    """``per_group`` rows of every (experiment, planner) group, drawn without replacement."""
    rng = random.Random(seed)
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        if r.get("state", "finished") == "finished":
            groups.setdefault((r["experiment"], r["planner"]), []).append(r)
    return [r for key in sorted(groups) for r in rng.sample(groups[key], min(per_group, len(groups[key])))]


def rerun(row: dict, out: Path) -> tuple[float | None, float, str]:
    """Re-run one row; returns (final EMD in mm or None on failure, wall seconds, stderr tail)."""
    run_dir = out / row["experiment"] / row["run"]
    cmd = [sys.executable, "-m", "sandsim", *shlex.split(row["overrides"]), f"hydra.run.dir={run_dir}",
           "resume=false"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    try:
        return float(json.loads((run_dir / "summary.json").read_text())["final_emd_mm"]), wall, ""
    except (OSError, ValueError, KeyError):
        return None, wall, p.stderr[-1500:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default=str(ROOT / "benchmarks/reproduction/runs.csv"))
    ap.add_argument("--per-group", type=int, default=1)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--tol-mm", type=float, default=0.5)
    ap.add_argument("--out", default="/tmp/sandsim_check_rows")
    ap.add_argument("--md", default=None, help="also write the table here (markdown)")
    a = ap.parse_args(argv)
    if a.per_group < 1:
        ap.error(f"--per-group must be at least 1, got {a.per_group}")
    try:
        rows = list(csv.DictReader(open(a.runs, encoding="utf-8")))
    except OSError as exc:
        ap.error(f"--runs {a.runs}: {exc.strerror}")
    need = {"experiment", "planner", "run", "overrides", "final_emd_mm"}
    if not rows or not need <= set(rows[0]):
        ap.error(f"--runs {a.runs}: not a reproduction runs.csv (needs the columns {', '.join(sorted(need))})")
    picked = pick_rows(rows, a.per_group, a.seed)
    lines = ["| experiment | planner | run | recorded final EMD (mm) | re-run (mm) | difference (mm) | wall (s) |",
             "|---|---|---|---|---|---|---|"]
    bad = 0
    for row in picked:
        got, wall, err = rerun(row, Path(a.out))
        want = float(row["final_emd_mm"])
        if got is None:
            bad += 1
            print(f"FAILED {row['run']}: {err}", file=sys.stderr)
            lines.append(f"| {row['experiment']} | {row['planner']} | {row['run']} | {want:.9f} | failed | | {wall:.0f} |")
        else:
            bad += abs(got - want) > a.tol_mm
            lines.append(f"| {row['experiment']} | {row['planner']} | {row['run']} | {want:.9f} | {got:.9f} | "
                         f"{abs(got - want):.1e} | {wall:.0f} |")
        print(lines[-1], flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    verdict = (f"{len(picked) - bad} of {len(picked)} rows within {a.tol_mm} mm of the record "
               f"(commit {commit}, {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()})")
    print(verdict)
    if a.md:
        shown = Path(a.runs).resolve()
        shown = shown.relative_to(ROOT) if shown.is_relative_to(ROOT) else shown
        text = "\n".join([f"# Re-run check of `{shown}`", "",
                          f"`python benchmarks/reproduction/check_rows.py --per-group {a.per_group} --seed {a.seed}`: "
                          f"{verdict}.", "", *lines, ""])
        atomic_write_text(a.md, text)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
