"""Build the reproduction record (benchmarks/reproduction/) from the study's four multiruns.

    python benchmarks/reproduction/make_record.py outputs/reproduction [--record benchmarks/reproduction]

Reads ``<study>/{table1,table2,letters,materials}`` (the folders ``run_study.sh`` writes), runs
``sandsim.report`` on each (into ``<study>/<preset>/report/``), and writes into the record folder:

* ``runs.csv``: one row per episode of every preset, the columns ``experiment, task, task_seed, init,
  planner, material, seed, sweeps, initial_emd_mm, final_emd_mm, final_iou, overrides`` (the override
  list re-runs that episode: ``python -m sandsim <overrides>``), then ``state``, ``wall_s``, ``run``;
* the figures: Fig. 5 style quantile plots (gather from uniform, separation from uniform, letters from
  blob1), the letters' picture grid, the materials' letter grids and quantile plots;
* ``README.md``: the tables with the paper's ratios beside ours, the verdicts (does shipped OURS have
  the lowest median final EMD in each row / the letters / each material x task group; is its ratio at
  or below the paper's), wall times, commit and machine, and the hand-written diagnosis kept in
  ``diagnosis.md`` (included verbatim).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import platform
import re
import shutil
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchmarks.reproduction.diagnose import diagnose_folder  # noqa: E402
from tabletop.io import atomic_write_text  # noqa: E402
from sandsim.report import (INIT_LABELS, PAPER_RATIOS, PLANNER_LABELS, ReportError, paper_markdown,  # noqa: E402
                            ratio_of_medians, table_markdown, table_of, write_report)

PRESETS = ("table1", "table2", "letters", "materials")
RECORD_COLUMNS = ["experiment", "task", "task_seed", "init", "planner", "material", "seed", "sweeps",
                  "initial_emd_mm", "final_emd_mm", "final_iou", "overrides", "state", "wall_s", "run"]
#: (preset, report figure) -> record file name
FIGURES = {
    ("table1", "fig_gather_uniform"): "fig5_gather_uniform.png",
    ("table2", "fig_separation_uniform"): "fig5_separation_uniform.png",
    ("letters", "fig_letters_blob1"): "fig5_letters_blob1.png",
    ("letters", "fig_letters_grid"): "letters_grid.png",
}
SHIPPED = "ours"
BASELINES = ("max_ot", "diff_map")


def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _study_commit(study: Path) -> str:
    """The commit the study ran at: the ``commit`` file run_study.sh writes, else the checkout's HEAD."""
    f = study / "commit"
    return f.read_text().strip() if f.is_file() else _git("rev-parse", "--short", "HEAD")


def _times(study: Path) -> dict[str, tuple[float | None, int]]:
    """Per preset: ``(wall seconds, segments)``. Each ``start`` line of ``study.log`` opens a segment
    that its ``end`` line closes; a segment cut short (another ``start`` follows: the study was
    interrupted and resumed) ends at the last ``summary.json`` written in it. The wall time is the sum
    of the segments, so time the study was not running is not counted."""
    events: dict[str, list] = {}
    log = study / "study.log"
    if not log.is_file():
        return {}
    for line in log.read_text().splitlines():
        m = re.match(r"== (\S+) (start|end) (\S+)", line)
        if m:
            t = datetime.strptime(m.group(3), "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=timezone.utc).timestamp()
            events.setdefault(m.group(1), []).append((m.group(2), t))
    out = {}
    for preset, evs in events.items():
        done = sorted(f.stat().st_mtime for f in (study / preset).glob("*/summary.json"))
        total, segments, open_at = 0.0, 0, None
        for kind, t in evs + [("start", float("inf"))]:
            if kind == "start":
                if open_at is not None:  # interrupted: up to its last finished episode
                    last = [x for x in done if open_at <= x < t]
                    total += (last[-1] - open_at) if last else 0.0
                    segments += 1
                open_at = None if t == float("inf") else t
            elif open_at is not None:
                total += t - open_at
                segments += 1
                open_at = None
        out[preset] = (total if segments else None, segments)
    return out


def _verdict_rows(table, lowest_of=(SHIPPED,) + BASELINES) -> list[tuple[str, str, dict]]:
    """Per row: the planner with the lowest median final EMD among ``lowest_of`` and the medians."""
    out = []
    for row in table.rows:
        med = {p: table.cells[(row, p)]["median"] for p in lowest_of
               if p in table.planners and table.cells[(row, p)]["n"]}
        if len(med) > 1:
            out.append((row, min(med, key=med.get), med))
    return out


def _fmt(x: float) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.1f}"


ARCHIVE = "study_runs.tar.xz"
#: what the archive keeps of a run folder: enough to rebuild this record and to resume the study
ARCHIVED = ("summary.json", "failed.json", "metrics.csv", "heightmaps.npz", ".hydra/overrides.yaml",
            ".hydra/config.yaml")


def archive(study: Path, out: Path) -> int:
    """``out`` (tar.xz) with the study's multirun records and, per run, :data:`ARCHIVED`; restore with
    ``tar -xJf out -C <folder>`` and point ``run_study.sh`` / this script at ``<folder>/<study name>``.
    Returns the number of files."""
    import tarfile

    files = [f for f in (study / "study.log", study / "commit") if f.is_file()]
    for preset in PRESETS:
        folder = study / preset
        if not folder.is_dir():
            continue
        files += [f for f in (folder / "multirun.yaml",) if f.is_file()]
        for run in sorted(d for d in folder.iterdir() if d.is_dir() and d.name != "report"):
            files += [run / name for name in ARCHIVED if (run / name).is_file()]
    tmp = out.with_name(f".{out.name}.tmp")
    with tarfile.open(tmp, "w:xz") as tar:
        for f in files:
            tar.add(f, arcname=str(Path(study.name) / f.relative_to(study)))
    tmp.replace(out)
    return len(files)


def build(study: Path, record: Path, machine_note: str = "") -> str:
    record.mkdir(parents=True, exist_ok=True)
    rows, sections, verdicts, walls, causes = [], [], [], {}, []
    times = _times(study)
    for preset in PRESETS:
        folder = study / preset
        if not folder.is_dir():
            sections.append(f"### {preset}\n\nNot run yet (no folder {folder}).\n")
            continue
        try:
            res = write_report(folder)
        except ReportError as exc:
            sections.append(f"### {preset}\n\nNo report: {exc}\n")
            continue
        records = res["records"]
        diag_table, diag_rows = diagnose_folder(folder)
        floors: dict[tuple, list[float]] = {}
        for d in diag_rows:
            floors.setdefault((table_of(d["task"])[0], d["init"]), []).append(d["repose_floor_mm"])
        counts = {s: sum(r.state == s for r in records) for s in ("finished", "failed", "unfinished", "not started")}
        walls[preset] = [float(r.key("wall_s")) for r in records if r.state == "finished" and r.key("wall_s")]
        for line in csv.DictReader(io.StringIO((folder / "report" / "runs.csv").read_text())):
            rows.append({k: line.get(k, "") for k in RECORD_COLUMNS})
        body = [f"### `+experiment={preset}`", "",
                f"Runs: {len(records)} ({', '.join(f'{v} {k}' for k, v in counts.items())}).", ""]
        for t in res["tables"]:
            body += [table_markdown(t), ""]
            vs = paper_markdown(t) if preset != "materials" else ""
            if vs:
                body += [vs, ""]
            for row, best, med in _verdict_rows(t):
                label = INIT_LABELS.get(row, row)
                ok = best == SHIPPED
                line = (f"`{preset}`: {t.title.split(':')[0]}, {label}: lowest median final EMD "
                        f"{PLANNER_LABELS[best]} ({', '.join(f'{PLANNER_LABELS[p]} {_fmt(v)}' for p, v in med.items())} mm)")
                if t.key in ("gather", "separation") and SHIPPED in t.planners and preset != "materials":
                    paper = PAPER_RATIOS.get((t.key, row), {}).get("ours")
                    ratio = ratio_of_medians(t, row, SHIPPED)
                    if paper is not None and np.isfinite(ratio):
                        line += (f"; OURS ratio {ratio:.2f} vs the paper's {paper:.2f}"
                                 + (" (at or below)" if ratio <= paper else f" (above by {ratio - paper:.2f})"))
                        floor = floors.get((t.key, row))
                        initial = t.cells[(row, "initial")]["median"]
                        if floor and initial > 0:
                            line += f"; repose floor {np.median(floor) / initial:.2f} of the initial EMD"
                verdicts.append(("yes" if ok else "**no**", line))
            if t.key == "letters":
                over = {p: float(np.median([t.cells[(r, p)]["median"] for r in t.rows if t.cells[(r, p)]["n"]]))
                        for p in t.planners if any(t.cells[(r, p)]["n"] for r in t.rows)}
                best = min((p for p in over if p in (SHIPPED,) + BASELINES), key=over.get)
                verdicts.append(("yes" if best == SHIPPED else "**no**",
                                 "Letters, median over the letters of the per-letter medians: "
                                 + ", ".join(f"{PLANNER_LABELS[p]} {over[p]:.1f}" for p in over) + " mm"))
        sections.append("\n".join(body))
        causes += [f"### `+experiment={preset}`", "", diag_table]
        for (p, fig), name in FIGURES.items():
            if p == preset and (folder / "report" / f"{fig}.png").is_file():
                shutil.copyfile(folder / "report" / f"{fig}.png", record / name)
        if preset == "materials":
            for png in sorted((folder / "report").glob("fig_letters_grid_*.png")):
                shutil.copyfile(png, record / f"materials_{png.name[4:]}")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RECORD_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(record / "runs.csv", buf.getvalue())

    all_walls = [x for v in walls.values() for x in v]
    time_lines = ["| preset | episodes finished | wall time of the preset | per episode: median / max (s) |",
                  "|---|---|---|---|"]
    total = 0.0
    for preset in PRESETS:
        if preset not in walls:
            continue
        span, segments = times.get(preset, (None, 0))
        total += span or 0.0
        v = walls[preset]
        time_lines.append(f"| {preset} | {len(v)} | {'-' if span is None else f'{span / 60:.1f} min'}"
                          f"{f' ({segments} runs of the script)' if segments > 1 else ''} | "
                          f"{np.median(v):.1f} / {max(v):.1f} |" if v else f"| {preset} | 0 | - | - |")
    commit = _study_commit(study)
    diagnosis = record / "diagnosis.md"
    md = [
        "# Reproduction of the paper's simulation study on sandsim's simulator",
        "",
        "Alatur et al., *Material-agnostic Shaping of Granular Materials with Optimal Transport*: Tables I "
        "and II (gathering and separation from five initial distributions against random targets), the six "
        "letters from one blob, and the hardware protocol (nominal targets on several materials) run in "
        "simulation. Everything here is `backend=sim` (sandsim's Taichi PBD simulator), 1 litre of material, "
        "the paper's sweep budgets (30 sweeps from blob1/blob2/gaussian, 50 from blob4/uniform and for "
        "letters), the shipped defaults.",
        "",
        f"* Commit of the study: `{commit}`; machine: {os.cpu_count()} cores, "
        f"{platform.machine()}, {platform.python_version()} (Python), no GPU; two one-thread jobs at a time."
        + (f" {machine_note}" if machine_note else ""),
        f"* Episodes finished: {len(all_walls)}; wall time, summed over the presets: {total / 60:.0f} min; "
        f"per episode (each while another ran beside it) median {np.median(all_walls) if all_walls else float('nan'):.1f} s.",
        "",
        "Commands (from the repository root, after the README's install):",
        "",
        "```bash",
        "bash benchmarks/reproduction/run_study.sh outputs/reproduction     # resumable: run it again to finish",
        "python benchmarks/reproduction/make_record.py outputs/reproduction  # this README, runs.csv, figures",
        "python -m sandsim <overrides of any row of runs.csv>                 # re-run one episode",
        "python benchmarks/reproduction/check_rows.py --md benchmarks/reproduction/rerun_check.md",
        "                                  # re-run a drawn row of every preset x planner against the record",
        "```",
        "",
        "`rerun_check.md`: the last such check (commit, machine, each row's recorded and re-run final EMD).",
        "",
        f"`{ARCHIVE}` keeps every run folder's summary, metrics, height maps and overrides (`tar -xJf "
        f"{ARCHIVE} -C outputs/` restores `outputs/{study.name}/`, from which `run_study.sh` resumes and "
        "this script rebuilds the record).",
        "",
        "`runs.csv`: one row per episode; `overrides` is the exact override list of that episode "
        "(`python -m sandsim` plus it re-runs it; `rerun.enabled=False progress=False` only switch off the "
        "recording and the progress bar).",
        "",
        "## Verdicts",
        "",
        "Does shipped OURS have the lowest median final EMD (against MAX-OT and DIFF-MAP)?",
        "",
        "| OURS lowest | row |",
        "|---|---|",
        *[f"| {ok} | {line} |" for ok, line in verdicts],
        "",
        "## Wall time",
        "",
        *time_lines,
        "",
        "## Diagnosis of the rows OURS does not win, and of the gaps to the paper",
        "",
        diagnosis.read_text().strip() if diagnosis.is_file() else "(none written yet)",
        "",
        "## Where the final EMD comes from (`benchmarks/reproduction/diagnose.py`)",
        "",
        "Per row, medians over the runs: the final EMD; the EMD once the material of cells holding under "
        "1 mm (a few loose grains: one 2.5 mm-radius grain in a 2 cm cell is 0.16 mm) is removed; the "
        "*repose floor*, the lowest EMD to the target among slope-limited piles of one family (flat top, "
        "flanks at the material's measured angle of repose, footprint grown from the target's) holding "
        "the same volume: an estimate of what the material's slope alone costs, since the flat-topped, "
        "vertical-sided targets cannot stand (an upper bound on the true floor: another pile shape can "
        "do better, as OURS's letter T without its loose grains does); the fraction of the final "
        "material outside the target and in loose grains.",
        "",
        *causes,
        "",
        "## Tables",
        "",
        *sections,
        "",
        "## Figures",
        "",
        *[f"![{p.stem}]({p.name})" for p in sorted(record.glob("*.png"))],
        "",
    ]
    text = "\n".join(md)
    atomic_write_text(record / "README.md", text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", nargs="?", default="outputs/reproduction", help="the folder run_study.sh wrote")
    ap.add_argument("--record", default=str(ROOT / "benchmarks" / "reproduction"), help="where to write")
    ap.add_argument("--machine-note", default="", help="a sentence on the machine's load during the study")
    ap.add_argument("--archive", action="store_true", help=f"also write {ARCHIVE} (the run folders' records)")
    args = ap.parse_args(argv)
    study = Path(args.study)
    if not study.is_dir():
        print(f"make_record: error: no study folder {study} (run benchmarks/reproduction/run_study.sh first)",
              file=sys.stderr)
        return 2
    build(study, Path(args.record), args.machine_note)
    if args.archive:
        n = archive(study, Path(args.record) / ARCHIVE)
        print(f"wrote {args.record}/{ARCHIVE} ({n} files)")
    print(f"wrote {args.record}/README.md and runs.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
