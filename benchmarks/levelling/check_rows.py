"""Re-run the first sweeps of rows of the levelling record and compare every step's metrics with the record.

    python benchmarks/levelling/check_rows.py [--per-group 1] [--seed 2026] [--sweeps 8]
        [--out /tmp/sandsim_level_check] [--md benchmarks/levelling/rerun_check.md]
        [--tree CHECKOUT] [--reference DIR]

The simulator rows of ``runs.csv`` (1 m x 1 m, 120-200 sweeps, 13-15 min each on one core) are too long
to re-run whole as a routine check, and their final EMD is the end of a chaotic process: a change
anywhere shows at once in the steps that follow it. So this draws ``--per-group`` rows (with
``random.Random(--seed)``) of every (init, planner) group, re-runs each for its first ``--sweeps`` sweeps
(``sweeps=N`` added to its overrides: no planner reads the budget) and compares each step's
``metrics.csv`` row (``emd_mm``, ``iou``, ``rms_mm``, ``max_abs_mm``, ``within_tol``; not ``plan_ms``)
with the record's (``runs_summary.tar.xz``). A row passes when every value is equal as written (to the
record's 9 decimals). Exits 1 when a row does not, or fails to run.

``--tree`` runs the episodes in another checkout (e.g. ``git worktree add /tmp/old <commit>``) and
``--reference DIR`` compares with an earlier invocation's ``--out`` instead of the record: the two
together show that a change between two commits changes no step of these rows, also where the record
itself was made by older code (the simulator rows were run before the height-map fix of 86e1169, which
changed every sensed map, so today's code re-runs them only from that fix on).
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import platform
import random
import shlex
import subprocess
import sys
import tarfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tabletop.io import atomic_write_text  # noqa: E402

HERE = Path(__file__).resolve().parent
COMPARED = ("emd_mm", "iou", "rms_mm", "max_abs_mm", "within_tol")


def pick_rows(rows: list[dict], per_group: int, seed: int) -> list[dict]:
    """``per_group`` simulator rows of every (init, planner) group, drawn without replacement."""
    rng = random.Random(seed)
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        if r.get("backend") == "sim" and r.get("state", "finished") == "finished":
            groups.setdefault((r["init"], r["planner"]), []).append(r)
    return [r for key in sorted(groups) for r in rng.sample(groups[key], min(per_group, len(groups[key])))]


def recorded_steps(archive: Path, run: str) -> list[dict]:
    """The recorded ``metrics.csv`` rows of ``run`` (``planner/NN_name``) in the record's archive."""
    with tarfile.open(archive) as tar:
        member = next(m for m in tar.getmembers() if m.name.endswith(f"/{run}/metrics.csv"))
        return list(csv.DictReader(io.TextIOWrapper(tar.extractfile(member), encoding="utf-8")))


def mismatches(recorded: list[dict], rerun: list[dict], sweeps: int) -> list[str]:
    """``step column: recorded vs re-run`` for every compared value that differs in steps 0..sweeps."""
    out = []
    if len(rerun) < sweeps + 1:
        out.append(f"the re-run has {len(rerun) - 1} steps, not {sweeps}")
    for want, got in zip(recorded[: sweeps + 1], rerun):
        for col in COMPARED:
            if col in want and want[col] != got.get(col):
                out.append(f"step {want['step']} {col}: {want[col]} vs {got.get(col)}")
    return out


def rerun(row: dict, sweeps: int, out: Path, tree: Path = ROOT) -> tuple[list[dict] | None, float, str]:
    """Re-run the row's first ``sweeps`` sweeps in the checkout ``tree``; (its metrics.csv rows or None,
    wall seconds, stderr tail)."""
    run_dir = out / row["run"]
    cmd = [sys.executable, "-m", "sandsim", *shlex.split(row["overrides"]), f"sweeps={sweeps}",
           f"hydra.run.dir={run_dir}", "resume=false"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    try:
        return list(csv.DictReader(open(run_dir / "metrics.csv", encoding="utf-8"))), wall, ""
    except OSError:
        return None, wall, p.stderr[-1500:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-group", type=int, default=1)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--sweeps", type=int, default=8, help="sweeps re-run of each row (at least 1)")
    ap.add_argument("--out", default="/tmp/sandsim_level_check")
    ap.add_argument("--md", default=None, help="also write the table here (markdown)")
    ap.add_argument("--tree", default=str(ROOT), help="the checkout whose code re-runs the rows")
    ap.add_argument("--reference", default=None, help="compare with this earlier --out, not the record")
    a = ap.parse_args(argv)
    if a.per_group < 1:
        ap.error(f"--per-group must be at least 1, got {a.per_group}")
    if a.sweeps < 1:
        ap.error(f"--sweeps must be at least 1, got {a.sweeps}")
    if not (Path(a.tree) / "sandsim" / "__main__.py").is_file():
        ap.error(f"--tree {a.tree}: not a sandsim checkout (no sandsim/__main__.py)")
    if a.reference is not None and not Path(a.reference).is_dir():
        ap.error(f"--reference {a.reference}: no such folder (an earlier --out)")
    rows = list(csv.DictReader(open(HERE / "runs.csv", encoding="utf-8")))
    picked = pick_rows(rows, a.per_group, a.seed)
    lines = [f"| init | planner | run | steps 0-{a.sweeps} equal | first difference | wall (s) |",
             "|---|---|---|---|---|---|"]
    bad = 0
    for row in picked:
        got, wall, err = rerun(row, a.sweeps, Path(a.out), Path(a.tree))
        if got is None:
            bad += 1
            print(f"FAILED {row['run']}: {err}", file=sys.stderr)
            lines.append(f"| {row['init']} | {row['planner']} | {row['run']} | failed | | {wall:.0f} |")
        else:
            if a.reference is None:
                want = recorded_steps(HERE / "runs_summary.tar.xz", row["run"])
            else:
                want = list(csv.DictReader(open(Path(a.reference) / row["run"] / "metrics.csv", encoding="utf-8")))
            diff = mismatches(want, got, a.sweeps)
            bad += bool(diff)
            lines.append(f"| {row['init']} | {row['planner']} | {row['run']} | {'no' if diff else 'yes'} | "
                         f"{diff[0] if diff else '-'} | {wall:.0f} |")
        print(lines[-1], flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=a.tree, capture_output=True, text=True).stdout.strip()
    against = "the record" if a.reference is None else f"the runs in {a.reference}"
    verdict = (f"{len(picked) - bad} of {len(picked)} rows equal to {against} in every compared value of steps "
               f"0-{a.sweeps} (commit {commit}, {platform.machine()}, {os.cpu_count()} cores, Python "
               f"{platform.python_version()})")
    print(verdict)
    if a.md:
        text = "\n".join(["# Re-run check of `benchmarks/levelling/runs.csv`", "",
                          f"`python benchmarks/levelling/check_rows.py --per-group {a.per_group} --seed {a.seed} "
                          f"--sweeps {a.sweeps}`: {verdict}. Compared: {', '.join(COMPARED)} of every step.", "",
                          *lines, ""])
        atomic_write_text(a.md, text)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
