"""How much of a study's recorded EMD was the height-map bias fixed at commit 86e1169, and what a re-run measures.

    python benchmarks/reproduction/sensing_bias.py STUDY [--rerun RERUN] [--planner ours[,max_ot,...]]
                                                   [--md OUT.md] [--csv OUT.csv]

Until 86e1169 the fusion (:class:`tabletop.sensing.HeightMapFuser`) clipped every depth point at the
table before it averaged a cell's points. On a cell the material has left, the camera's Gaussian depth
noise ``e ~ N(0, sigma^2)`` then read ``E[max(e, 0)] = sigma / sqrt(2 pi)`` of material (0.2 mm for the
simulator camera's ``sigma = 0.5 mm``): phantom material spread over the whole swept table, which no
sweep can move and every EMD pays for. From 86e1169 the points are averaged as measured and only each
cell's estimate is clipped, so an empty cell reads ``sigma / sqrt(2 pi n)`` (``n`` points a cell,
about 110 here: 0.02 mm).

For every finished run of the study's presets (``STUDY/{table1,table2,letters,materials}/*/``, their
``heightmaps.npz`` and ``summary.json``) it prints, per row, the median final EMD and the ratio of
medians final / initial (the paper's Tables I/II), as recorded and as estimated without the bias:
the EMD of ``max(h - b, 0)`` to the target for the initial and the final maps, ``b = sigma / sqrt(2 pi)``
with ``sigma`` the run's own ``backend.camera.noise_m`` (an estimate: a cell partly covered by grains
had less than ``b`` of bias). With ``--rerun`` it adds the same row's medians from a re-run of those
episodes at the fixed commit (the same overrides in a fresh folder, ``RERUN/<preset>/``), which
measures what the estimate guesses. Rows: Table I and II by initial distribution (SEP-2/3/4 pooled, as
the paper's Table II), letters by letter, the material study by material and task; with several
``--planner`` names (comma-separated) each row is one planner's. ``--csv`` writes one line per re-run
episode beside the recorded episode with the same overrides (``python -m sandsim <overrides>`` re-runs
it).
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners.heightmap import Grid, HeightMap  # noqa: E402
from planners.metrics import emd_mm  # noqa: E402
from tabletop.io import atomic_write_text  # noqa: E402
from sandsim.report import PAPER_COLUMN, PAPER_RATIOS, ReportError, collect_runs  # noqa: E402

PRESETS = ("table1", "table2", "letters", "materials")
PAPER_TASK = {"table1": "gather", "table2": "separation"}


def row_key(preset: str, summary: dict) -> tuple[str, ...]:
    """The study row an episode belongs to (see the module docstring)."""
    cfg = summary["config"]
    if preset in ("table1", "table2"):
        return preset, cfg["init"]["name"]
    if preset == "letters":
        return preset, cfg["task"]["name"]
    return preset, cfg["backend"]["material"]["name"], cfg["task"]["name"]


def episodes(folder: Path, planners: tuple[str, ...]):
    """``(preset, run record)`` of every finished run of one of ``planners`` under ``folder``'s presets
    (:func:`sandsim.report.collect_runs`), each folder read once."""
    for preset in PRESETS:
        if not (folder / preset).is_dir():
            continue
        for run in collect_runs(folder / preset):
            if (run.state == "finished" and run.key("status") == "finished"
                    and run.config["planner"]["name"] in planners):
                yield preset, run


def debiased_emd_mm(run: Path, summary: dict) -> tuple[float, float]:
    """``(initial, final)`` EMD (mm) of the run's maps with the clip bias ``sigma / sqrt(2 pi)`` removed."""
    z = np.load(run / "heightmaps.npz")
    grid = Grid(z["final"].shape, float(z["resolution_m"]), tuple(z["origin_m"]))
    target = HeightMap(z["target"], grid)
    bias_m = float(summary["config"]["backend"]["camera"]["noise_m"]) / np.sqrt(2 * np.pi)
    return tuple(emd_mm(HeightMap(np.maximum(z[k] - bias_m, 0.0), grid), target) for k in ("initial", "final"))


def collect(study: Path, rerun: Path | None, planners: tuple[str, ...]):
    """``(recorded rows, re-run rows, per-episode CSV text)``: each row, ``(planner, *study row)``, maps
    to its episodes' ``(initial, final[, initial debiased, final debiased])`` EMDs, mm."""
    rec: dict[tuple, list] = defaultdict(list)
    new: dict[tuple, list] = defaultdict(list)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["planner", "row", "seed", "rerun_initial_emd_mm", "rerun_final_emd_mm", "recorded_initial_emd_mm",
                "recorded_final_emd_mm", "estimate_final_emd_mm", "overrides"])
    by_overrides: dict[frozenset, tuple] = {}       # the overrides name the planner
    for preset, run in episodes(study, planners):
        s = run.summary
        values = (s["initial_emd_mm"], s["final_emd_mm"], *debiased_emd_mm(run.path, s))
        rec[(run.config["planner"]["name"], *row_key(preset, s))].append(values)
        by_overrides[frozenset(run.overrides)] = values
    reruns = list(episodes(rerun, planners)) if rerun is not None else []
    for preset, run in sorted(reruns, key=lambda pr: planners.index(pr[1].config["planner"]["name"])):
        s, ov, planner = run.summary, run.overrides, run.config["planner"]["name"]
        key = row_key(preset, s)
        new[(planner, *key)].append((s["initial_emd_mm"], s["final_emd_mm"]))
        old = by_overrides.get(frozenset(ov))
        w.writerow([planner, " ".join(key), s["seed"], f"{s['initial_emd_mm']:.9f}", f"{s['final_emd_mm']:.9f}",
                    *(("", "", "") if old is None else (f"{old[0]:.9f}", f"{old[1]:.9f}", f"{old[3]:.9f}")),
                    " ".join(ov)])
    return rec, new, out.getvalue()


def table(rec: dict, new: dict, study: Path, rerun: Path | None, planners: tuple[str, ...]) -> list[str]:
    missing = [p for p in planners if not any(key[0] == p for key in rec)]
    if missing:
        raise SystemExit(f"sensing_bias: no finished {', '.join(missing)} runs under {study}/{{{','.join(PRESETS)}}}")
    several = len(planners) > 1
    head = ["planner"] * several + ["row", "runs", "recorded final (mm)", "ratio", "bias removed, estimate (mm)", "ratio"]
    if rerun is not None:
        head += ["re-run runs", "re-run final (mm)", "ratio"]
    head.append("paper's ratio")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(rec, key=lambda k: (planners.index(k[0]), k[1:])):
        m = np.median(np.array(rec[key]), axis=0)
        cells = [key[0]] * several + [" ".join(key[1:]), str(len(rec[key])), f"{m[1]:.1f}", f"{m[1] / m[0]:.2f}", f"{m[3]:.1f}",
                 f"{m[3] / m[2]:.2f}"]
        if rerun is not None:
            if new.get(key):
                r = np.median(np.array(new[key]), axis=0)
                cells += [str(len(new[key])), f"{r[1]:.1f}", f"{r[1] / r[0]:.2f}"]
            else:
                cells += ["0", "", ""]
        paper = PAPER_RATIOS.get((PAPER_TASK.get(key[1], ""), key[-1]), {}).get(PAPER_COLUMN.get(key[0], key[0]))
        cells.append("" if paper is None else f"{paper:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", type=Path, help="a study folder (run_study.sh's OUT, or the unpacked archive)")
    ap.add_argument("--rerun", type=Path, default=None, help="the same episodes re-run at the fixed commit")
    ap.add_argument("--planner", default="ours", help="a planner's name, or several, comma-separated")
    ap.add_argument("--md", type=Path, default=None, help="also write the table to this file")
    ap.add_argument("--csv", type=Path, default=None, help="write the re-run's episodes to this CSV (needs --rerun)")
    args = ap.parse_args(argv)
    for folder in (args.study, args.rerun):
        if folder is not None and not folder.is_dir():
            raise SystemExit(f"sensing_bias: {folder} is not a folder")
    if args.csv is not None and args.rerun is None:
        raise SystemExit("sensing_bias: --csv lists the re-run's episodes; give --rerun too")
    planners = tuple(p.strip() for p in args.planner.split(",") if p.strip())
    if not planners:
        raise SystemExit("sensing_bias: --planner names no planner")
    try:
        rec, new, per_episode = collect(args.study, args.rerun, planners)
    except ReportError as exc:
        raise SystemExit(f"sensing_bias: {exc}") from None
    text = "\n".join(table(rec, new, args.study, args.rerun, planners)) + "\n"
    print(text, end="")
    if args.md is not None:
        atomic_write_text(args.md, text)
    if args.csv is not None:
        atomic_write_text(args.csv, per_episode)
    return 0


if __name__ == "__main__":
    sys.exit(main())
