"""Issue 25's held-out table: each evaluated row against the reproduction record's shipped OURS.

    python benchmarks/headroom/make_record.py outputs/headroom/eval [--md benchmarks/headroom/eval.md]
        [--csv benchmarks/headroom/eval_runs.csv]

``outputs/headroom/eval`` is what ``benchmarks/headroom/run_eval.sh`` makes: one Hydra multirun folder
per row (``<planner>[_norule]_<task>_<init>``), seeds 0-9. Each row is set beside the record's OURS
runs of the same task, init and seeds (``benchmarks/reproduction/runs.csv``: blade 1 cm off the walls,
no wall rule): median final EMD, the change of the median, on how many seeds it is lower, the median
final/initial ratio, the ring's share of the material at the end and ``plan_ms`` (median and worst,
on this machine with two episodes at a time). The record's ring shares come from its archived
height maps when given (``--record-runs``: the folder ``study_runs.tar.xz`` unpacks to).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.headroom.measure import collect  # noqa: E402

#: the records of shipped OURS before issue 25 (commit 86e1169): the reproduction's Tables I/II, and
#: issue 12's study, which ran the same episodes (same code, seeds and targets: seed 0 of sep2 from
#: blob1 ends at 17.457 mm in both) on all 10 seeds of the rows Table II runs on 3
RECORDS = ((ROOT / "benchmarks" / "reproduction" / "runs.csv", ("table1", "table2", "letters")),
           (ROOT / "benchmarks" / "lookahead" / "runs.csv", ("la_sand", "la_materials")))


def record_rows() -> dict:
    """``{(task, init, material, seed): final EMD (mm)}`` of the records' shipped OURS
    (:data:`RECORDS`, the reproduction's where both have a row)."""
    out = {}
    for path, experiments in RECORDS:
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                if r["planner"] == "ours" and r["experiment"] in experiments:
                    out.setdefault((r["task"], r["init"], r["material"], int(r["seed"])), float(r["final_emd_mm"]))
    return out


def plan_ms(run: Path) -> list[float]:
    with open(Path(run) / "metrics.csv", newline="") as f:
        return [float(r["plan_ms"]) for r in csv.DictReader(f) if int(r["step"]) > 0]


def table(eval_dir: Path, record_ring: dict | None = None) -> tuple[str, list[dict]]:
    rec = record_rows()
    rows = collect([eval_dir])
    groups = defaultdict(list)
    for r in rows:
        task = "letters" if str(r["task"]).startswith("letter_") else r["task"]   # the six as one row
        groups[(Path(r["run"]).parent.name, task, r["init"], r["material"])].append(r)
    lines = ["| row | planner | runs | median final EMD (mm) | record OURS (same seeds) | change | lower on | "
             "final/initial | ring share (record) | plan_ms median / worst |", "|---|---|---|---|---|---|---|---|---|---|"]
    for (name, *_), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r["seed"])
        mine = np.array([r["final_emd_mm"] for r in rs])
        base = np.array([rec.get((r["task"], r["init"], r["material"], int(r["seed"])), np.nan) for r in rs])
        ok = np.isfinite(base)
        change = float(np.median(mine[ok]) / np.median(base[ok]) - 1) if ok.any() else float("nan")
        lower = int(np.sum(mine[ok] < base[ok]))
        ring = np.median([r["ring"] for r in rs])
        rring = ""
        if record_ring is not None:
            vals = [record_ring.get((r["task"], r["init"], r["material"], int(r["seed"]))) for r in rs]
            vals = [v for v in vals if v is not None]
            rring = f" ({100 * np.median(vals):.1f} %)" if vals else ""
        ms = np.concatenate([plan_ms(Path(r["run"])) for r in rs])
        task = "letters" if str(rs[0]["task"]).startswith("letter_") else rs[0]["task"]
        label = f"{task} from {rs[0]['init']}" + (f", {rs[0]['material']}" if rs[0]["material"] != "sand" else "") \
            + (" (no wall rule)" if "norule" in name else "") + (" (gain proxy)" if name.startswith("gain") else "") \
            + (" (learned pick)" if name.startswith("pick") else "") \
            + (" (learned pick, margin)" if name.startswith("margin") else "") \
            + (" (Table II grid)" if name.endswith("table2") else "")
        lines.append(f"| {label} | {rs[0]['planner']} | {len(rs)} | {np.median(mine):.2f} | "
                     f"{np.median(base[ok]) if ok.any() else float('nan'):.2f} | {100 * change:+.1f} % | "
                     f"{lower} of {int(ok.sum())} | {np.median([r['ratio'] for r in rs]):.3f} | "
                     f"{100 * ring:.1f} %{rring} | {np.median(ms):.0f} / {np.max(ms):.0f} |")
    return "\n".join(lines) + "\n", rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path)
    ap.add_argument("--record-runs", type=Path, help="the record's unpacked run folders (for its ring shares)")
    ap.add_argument("--md", type=Path)
    ap.add_argument("--csv", type=Path)
    a = ap.parse_args(argv)
    if not a.eval_dir.is_dir():
        print(f"make_record.py: error: not a folder: {a.eval_dir}", file=sys.stderr)
        return 2
    record_ring = None
    if a.record_runs:
        record_ring = {(r["task"], r["init"], r["material"], int(r["seed"])): r["ring"] for r in collect([a.record_runs])
                       if r["planner"] == "ours"}
    text, rows = table(a.eval_dir, record_ring)
    print(text, end="")
    if a.md:
        tmp = a.md.with_suffix(".md.tmp")
        tmp.write_text(text)
        tmp.replace(a.md)
    if a.csv:
        keys = ["task", "init", "planner", "seed", "initial_emd_mm", "final_emd_mm", "ratio", "ring", "stray",
                "stray_cost", "plan_ms_median", "overrides"]
        tmp = a.csv.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["row", *keys])
            for r in sorted(rows, key=lambda r: (r["run"], r["seed"])):
                w.writerow([Path(r["run"]).parent.name, *[r[k] for k in keys]])
        tmp.replace(a.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
