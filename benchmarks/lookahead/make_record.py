"""Build issue 12's record (benchmarks/lookahead/) from the study's multiruns (``run_study.sh``).

    python benchmarks/lookahead/make_record.py outputs/lookahead [--record benchmarks/lookahead]

Reads ``<study>/{la_sand,la_letters,la_materials}`` and writes into the record folder:

* ``runs.csv``: one row per episode (:func:`sandsim.report.runs_csv`; its ``overrides`` column re-runs
  the row: ``python -m sandsim <overrides>``), plus ``plan_ms_median`` and ``plan_ms_max`` of the run;
* ``fig_<task>_<init>.png``: the EMD and IoU curves of both planners per sand task;
* ``README.md``: per task, the median final EMD of LOOKAHEAD and of shipped OURS over the same seeds
  and targets, LOOKAHEAD's change against OURS, and the issue's two criteria:

  - *20 % below*: ``median_LA <= 0.8 * median_OURS`` (the table also gives the median over seeds of
    the per-seed change ``LA_s / OURS_s - 1``, and on how many seeds LOOKAHEAD ended lower);
  - *60 % of the sweeps*: the first sweep ``k`` at which LOOKAHEAD's median curve (the median over
    seeds of ``emd_mm`` after ``k`` sweeps) is at or below OURS's median final EMD, and whether
    ``k <= 0.6 * budget``;

  the letters pooled over letters x seeds (as the issue asks: one median over the 12 runs), each
  material x task with "beats OURS" (``median_LA < median_OURS``), and LOOKAHEAD's planning time per
  sweep (``plan_ms`` of ``metrics.csv``: median and worst, per preset).

Only pairs where both planners finished count; the presets not yet complete and the failed runs are listed.
"""

from __future__ import annotations

import argparse
import csv
import io
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tabletop.io import atomic_write_bytes, atomic_write_text  # noqa: E402
from sandsim.report import collect_runs, figure_png, read_curves, runs_csv  # noqa: E402

PRESETS = ("la_sand", "la_letters", "la_materials")
CHALLENGER, SHIPPED = "lookahead", "ours"


def _group_key(r) -> tuple:
    task = str(r.key("task"))
    return ("letters" if task.startswith("letter_") else task, r.key("init"), r.key("material"))


def _curve(r) -> np.ndarray:
    return np.asarray(read_curves(r.path)["emd_mm"], dtype=float)


def _plan_ms(r) -> np.ndarray:
    """``plan_ms`` of every sweep of a finished run (row 0, the initial map, has none)."""
    with open(r.path / "metrics.csv", newline="", encoding="utf-8") as f:
        return np.array([float(row["plan_ms"]) for row in csv.DictReader(f)][1:])


def wall_part_mm(run_dir: Path) -> float:
    """The part of the final EMD (mm) that the material in the outer cell ring (against the walls)
    carries: ``sum_{i in ring} sum_j P*_ij |X_i - X_j|`` of the exact optimal plan ``P*`` between the
    normalised final and target maps (POT on the full grid)."""
    import ot

    with np.load(run_dir / "heightmaps.npz") as z:
        final, target, res = z["final"], z["target"], float(z["resolution_m"])
    nx, ny = final.shape
    xy = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1).reshape(-1, 2) * res * 1000.0
    cost = ot.dist(xy, xy, metric="euclidean")
    plan = ot.emd(final.ravel() / final.sum(), target.ravel() / target.sum(), cost)
    ring = np.zeros(final.shape, bool)
    ring[[0, -1], :] = True
    ring[:, [0, -1]] = True
    return float((plan * cost).sum(axis=1)[ring.ravel()].sum())


def compare(records) -> list[dict]:
    """Per (task, init, material): the paired LOOKAHEAD / OURS statistics (see the module docstring)."""
    runs: dict[tuple, dict[str, dict]] = {}
    for r in records:
        if r.state == "finished" and r.key("planner") in (CHALLENGER, SHIPPED):
            pair = (r.key("task"), r.key("seed"))
            runs.setdefault(_group_key(r), {}).setdefault(r.key("planner"), {})[pair] = r
    out = []
    for key, by in sorted(runs.items(), key=lambda kv: tuple(str(x) for x in kv[0])):
        common = sorted(set(by.get(CHALLENGER, {})) & set(by.get(SHIPPED, {})), key=str)
        if not common:
            continue
        la = [by[CHALLENGER][p] for p in common]
        ours = [by[SHIPPED][p] for p in common]
        med_la = float(np.median([r.key("final_emd_mm") for r in la]))
        med_ours = float(np.median([r.key("final_emd_mm") for r in ours]))
        curves = [_curve(r) for r in la]
        n = min(len(c) for c in curves)
        median_curve = np.median(np.stack([c[:n] for c in curves]), axis=0)
        reach = np.flatnonzero(median_curve <= med_ours)
        budget = int(la[0].key("sweeps"))
        plan = np.concatenate([_plan_ms(r) for r in la])
        out.append({"runs": la + ours, "task": key[0], "init": key[1], "material": key[2], "n": len(common),
                    "budget": budget,
                    "la_mm": med_la, "ours_mm": med_ours, "change": med_la / med_ours - 1.0,
                    "wins": sum(a.key("final_emd_mm") < b.key("final_emd_mm") for a, b in zip(la, ours)),
                    "paired_change": float(np.median([a.key("final_emd_mm") / b.key("final_emd_mm") - 1.0
                                                      for a, b in zip(la, ours)])),
                    "reach_sweep": int(reach[0]) if reach.size else None,
                    "plan_ms_median": float(np.median(plan)), "plan_ms_max": float(plan.max()),
                    "la_wall_mm": float(np.median([wall_part_mm(r.path) for r in la])),
                    "ours_wall_mm": float(np.median([wall_part_mm(r.path) for r in ours]))})
    return out


def _verdict(row: dict) -> str:
    if row["change"] <= -0.2:
        return "20 % below: **met**"
    k = row["reach_sweep"]
    if k is not None and k <= 0.6 * row["budget"]:
        return f"60 % of the sweeps: **met** (sweep {k} of {row['budget']})"
    where = "not reached within the budget" if k is None else f"reached at sweep {k} of {row['budget']}"
    return f"not met (OURS's median final EMD {where})"


def build(study: Path, record: Path) -> str:
    record.mkdir(parents=True, exist_ok=True)
    records, missing, per_run = [], [], []
    for preset in PRESETS:
        folder = study / preset
        if not folder.is_dir():
            missing.append(f"{preset}: not run yet")
            continue
        recs = collect_runs(folder)
        records += recs
        states = {}
        for r in recs:
            states[r.state] = states.get(r.state, 0) + 1
        if set(states) != {"finished"}:
            missing.append(f"{preset}: " + ", ".join(f"{v} {k}" for k, v in sorted(states.items())))
        missing += [f"{preset}: {r.name} (failed)" for r in recs if r.state == "failed"]
    table = runs_csv(records)
    rows = list(csv.reader(io.StringIO(table)))
    rows[0] += ["plan_ms_median", "plan_ms_max"]
    for line, r in zip(rows[1:], records):
        plan = _plan_ms(r) if r.state == "finished" else np.array([])
        line += [f"{np.median(plan):.1f}", f"{plan.max():.1f}"] if plan.size else ["", ""]
        per_run.append(line)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([rows[0], *per_run])
    atomic_write_text(record / "runs.csv", buf.getvalue())

    stats = compare(records)
    sand = [s for s in stats if s["material"] == "sand"]
    others = [s for s in stats if s["material"] != "sand"]
    lines = ["# Issue 12: LOOKAHEAD against shipped OURS on the simulator", "",
             f"Study commit {(study / 'commit').read_text().strip() if (study / 'commit').is_file() else '?'}; "
             f"record built on {platform.node()} ({platform.machine()}, {_cores()} cores). "
             "Re-run any row of `runs.csv` with `python -m sandsim <overrides>`. Made with `bash "
             "benchmarks/lookahead/run_study.sh OUT`, then `python benchmarks/lookahead/make_record.py OUT`; "
             "the findings are discussed in benchmarks/RESULTS.md (\"Sweep model gap\").", "",
             "## Sand: the issue's five tasks (same seeds and targets for both planners)", "",
             "| task | init | runs per planner | budget | LOOKAHEAD median final EMD (mm) | OURS | change | "
             "LOOKAHEAD better on | median per-seed change | wall-ring part, LOOKAHEAD / OURS (mm) | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in sand:
        lines.append(f"| {s['task']} | {s['init']} | {s['n']} | {s['budget']} | {s['la_mm']:.2f} | {s['ours_mm']:.2f} | "
                     f"{100 * s['change']:+.1f} % | {s['wins']} of {s['n']} | {100 * s['paired_change']:+.1f} % | "
                     f"{s['la_wall_mm']:.1f} / "
                     f"{s['ours_wall_mm']:.1f} | {_verdict(s)} |")
    for s in sand:
        name = f"fig_{s['task']}_{s['init']}.png"
        png = figure_png(s["runs"], f"{s['task']} from {s['init']}, sand: LOOKAHEAD vs OURS")
        atomic_write_bytes(record / name, png)
    lines += ["", "Curves (median and 5-95 % band over the runs): " + ", ".join(
        f"[{s['task']} from {s['init']}](fig_{s['task']}_{s['init']}.png)" for s in sand) + "."]
    lines += ["", "The wall-ring part is the share of the final EMD carried by the material in the outer cell "
              "ring, against the walls, where the blade (kept two grain diameters off them) cannot collect it "
              "(`wall_part_mm`: the median over seeds of the exact plan's cost from those cells)."]
    lines += ["", "## Gravel, grit and wood chips (the planner is given no material setting)", "",
              "| material | task | init | runs per planner | LOOKAHEAD (mm) | OURS (mm) | change | beats OURS |",
              "|---|---|---|---|---|---|---|---|"]
    for s in others:
        lines.append(f"| {s['material']} | {s['task']} | {s['init']} | {s['n']} | {s['la_mm']:.2f} | "
                     f"{s['ours_mm']:.2f} | {100 * s['change']:+.1f} % | {'yes' if s['change'] < 0 else '**no**'} |")
    lines += ["", "## Planning time per sweep (LOOKAHEAD, `plan_ms`, 25 x 25 cells)", "",
              "| task | init | material | median (ms) | worst (ms) |", "|---|---|---|---|---|"]
    for s in stats:
        lines.append(f"| {s['task']} | {s['init']} | {s['material']} | {s['plan_ms_median']:.0f} | "
                     f"{s['plan_ms_max']:.0f} |")
    if missing:
        lines += ["", "## Not finished", "", *[f"- {m}" for m in missing]]
    text = "\n".join(lines) + "\n"
    atomic_write_text(record / "README.md", text)
    return text


def _cores() -> str:
    try:
        return subprocess.run(["nproc"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", type=Path, help="the folder run_study.sh wrote (outputs/lookahead)")
    ap.add_argument("--record", type=Path, default=ROOT / "benchmarks" / "lookahead")
    args = ap.parse_args(argv)
    if not args.study.is_dir():
        ap.error(f"no study folder {args.study}")
    print(build(args.study, args.record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
