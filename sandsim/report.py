"""The paper's tables and Figure 5 from a multirun folder.

``python -m sandsim.report <multirun dir> [--out DIR]`` reads every run folder under the directory and
writes into ``<multirun dir>/report/`` (or ``--out``):

* ``report.md``: Tables I (GATHER) and II (SEP-2/3/4 pooled) in the paper's layout (rows: initial
  distribution; columns: INITIAL, then one per planner, OURS, MAX-OT, DIFF-MAP first), a letters table
  (rows: letter), other tasks one table each; every cell is the median [5 %, 95 %] quantiles of the
  final EMD in mm over the runs in it (``numpy.percentile``, linear interpolation). INITIAL is the same
  statistic of the initial EMD over the distinct starting configurations (task, init, seed). The best
  median of a row is bold. Failed, unfinished and never-started runs are listed, not dropped.
* ``table_<name>.csv``: the same numbers with the run count ``n`` and the final IoU's median;
  ``runs.csv``: one row per run (state, configuration keys, initial and final EMD/IoU).
* ``fig_<table>_<init>.png``: EMD (mm) and IoU (and, for levelling, the RMS height error in mm)
  against the sweep number, median line and 5-95 %
  band per planner (Fig. 5; green OURS, red MAX-OT, blue DIFF-MAP). A run that stopped early because
  the target was reached keeps its last value for the remaining sweeps.
* Against the paper (Tables I and II): for each GATHER and separation row, our median final EMD over
  our median initial EMD next to the paper's same ratio (:data:`PAPER_RATIOS`), in ``report.md`` and
  ``paper_<table>.csv``. Only medians are compared: the paper's quantile brackets do not bracket its
  medians (e.g. Table I, 1-blob, INITIAL 2.9 [10.6, 23.1]), so they cannot be read as its spread.
* ``fig_letters_grid.png``: the final height map of every letter (rows) for each planner (columns)
  beside its target; with several seeds, the run with the median final EMD is shown.

Runs that differ in ``material`` (and in nothing else but the table axes) are grouped by material:
one table per material with one row per task and initial distribution, and the figures per material.

EMD is the 1-Wasserstein distance between the normalised height maps with Euclidean ground cost in
metres (:func:`planners.metrics.emd_mm`), shown in mm; IoU uses the runs' ``iou_threshold_m``.

Run states: *finished* (``summary.json``), *failed* (``failed.json``), *unfinished* (a job folder with
neither: interrupted), *not started* (in the grid of ``multirun.yaml`` but no folder). A folder with no
runs, or runs whose configurations differ in more than the table axes (task, init, planner, seed), is
refused with a message that says why (:class:`ReportError`, exit status 2).
``runs.csv`` has one row per run; its ``overrides`` column is the space-separated override list that
re-runs that one episode with ``python -m sandsim`` (the job's ``.hydra/overrides.yaml`` without
``hydra`` keys).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import shlex
import sys
from functools import cached_property
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tabletop.io import atomic_write_bytes, atomic_write_text
from sandsim.experiment.config_compare import reproducing_overrides
from sandsim.experiment.orchestration import comparable_config, config_differences

__all__ = ["ReportError", "RunRecord", "collect_runs", "check_consistent", "build_tables", "write_report",
           "main", "PLANNER_LABELS", "PAPER_RATIOS", "paper_comparison", "ratio_of_medians"]

PLANNER_LABELS = {"ours": "OURS", "max_ot": "MAX-OT", "diff_map": "DIFF-MAP", "ours_paper": "OURS (paper)"}
PLANNER_COLOURS = {"ours": "tab:green", "max_ot": "tab:red", "diff_map": "tab:blue", "ours_paper": "tab:olive"}
INIT_LABELS = {"blob1": "1-blob", "blob2": "2-blobs", "blob4": "4-blobs", "gaussian": "Gaussian", "uniform": "Uniform"}
INIT_ORDER = ["blob1", "blob2", "blob4", "gaussian", "uniform"]
QUANTILES = (50.0, 5.0, 95.0)
#: config keys the tables vary over; everything else must agree across the runs of one report
AXES = ("seed", "task", "planner", "init", "material")

#: The paper's median final EMD over its median initial EMD (Tables I and II of Alatur et al.), per
#: (table, init) and planner: e.g. Table I, 1-blob: OURS 1.2 / 2.9 = 0.41.
PAPER_RATIOS = {
    ("gather", "blob1"): {"ours": 0.41, "max_ot": 0.93, "diff_map": 1.28},
    ("gather", "blob2"): {"ours": 0.11, "max_ot": 0.64, "diff_map": 0.44},
    ("gather", "blob4"): {"ours": 0.07, "max_ot": 0.59, "diff_map": 0.42},
    ("gather", "gaussian"): {"ours": 0.16, "max_ot": 1.05, "diff_map": 0.80},
    ("gather", "uniform"): {"ours": 0.07, "max_ot": 1.10, "diff_map": 0.68},
    ("separation", "blob1"): {"ours": 0.17, "max_ot": 0.37, "diff_map": 0.42},
    ("separation", "blob2"): {"ours": 0.33, "max_ot": 0.60, "diff_map": 0.78},
    ("separation", "blob4"): {"ours": 0.18, "max_ot": 0.63, "diff_map": 0.68},
    ("separation", "gaussian"): {"ours": 0.43, "max_ot": 0.90, "diff_map": 0.84},
    ("separation", "uniform"): {"ours": 0.30, "max_ot": 1.02, "diff_map": 1.07},
}
#: which of the paper's columns a planner of ours is compared with
PAPER_COLUMN = {"ours": "ours", "ours_paper": "ours", "max_ot": "max_ot", "diff_map": "diff_map"}
SKIP_DIRS = {"report", ".submitit", ".hydra"}


class ReportError(ValueError):
    """The folder cannot be reported on (no runs, or runs that cannot be tabulated together)."""


@dataclass
class RunRecord:
    """One run of the grid and what it left on disk."""

    name: str
    path: Path | None
    state: str                      # finished | failed | unfinished | not started
    summary: dict = field(default_factory=dict)

    @property
    def config(self) -> dict:
        return self.summary.get("config") or {}

    def key(self, k: str, default=None):
        return self.summary.get(k, default)

    @property
    def task_seed(self):
        return (self.config.get("task") or {}).get("seed")

    @property
    def identity(self) -> tuple:
        return (self.key("task"), self.key("planner"), self.key("init"), self.key("seed"), self.task_seed,
                self.key("material"))

    @cached_property
    def overrides(self) -> list[str]:
        """The job's command-line overrides without ``hydra`` keys (re-run: ``python -m sandsim <these>``),
        followed by those of the settings added since it ran, set as it ran
        (:func:`sandsim.experiment.config_compare.reproducing_overrides`)."""
        if self.path is None:
            given = [o for o in self.name.split() if not _is_hydra_override(o)]
        else:
            given = [o for o in (_overrides(self.path, sort=False) or ()) if not _is_hydra_override(o)]
        keys = {o.split("=", 1)[0].lstrip("+~") for o in given}
        return given + [o for o in reproducing_overrides(self.config or {}) if o.split("=", 1)[0] not in keys]

    @property
    def experiment(self) -> str:
        for o in self.overrides:
            if o.lstrip("+").startswith("experiment="):
                return o.split("=", 1)[1]
        return ""


# -- collecting --------------------------------------------------------------------------------------

def _is_job_dir(d: Path) -> bool:
    return any((d / f).exists() for f in ("summary.json", "failed.json", ".hydra", "metrics.csv"))


def _natural(p: Path):
    """Job folders in job-number order (2_... before 10_...)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def _job_dirs(root: Path) -> list[Path]:
    if _is_job_dir(root) and not (root / "multirun.yaml").exists():
        return [root]
    found = []
    for d in sorted((p for p in root.iterdir() if p.is_dir() and p.name not in SKIP_DIRS), key=_natural):
        if _is_job_dir(d):
            found.append(d)
        else:
            found += _job_dirs(d)
    return found


def _read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: cannot read the {what} ({exc})") from None


def _overrides(d: Path, sort: bool = True) -> tuple[str, ...] | None:
    p = d / ".hydra" / "overrides.yaml"
    if not p.is_file():
        return None
    from omegaconf import OmegaConf

    items = [str(o) for o in OmegaConf.load(p)]
    return tuple(sorted(items)) if sort else tuple(items)


def _is_hydra_override(o: str) -> bool:
    key = o.lstrip("+~").split("=", 1)[0]
    return key == "hydra" or key.startswith("hydra.") or key.startswith("hydra/")


def expected_jobs(root: Path) -> list[tuple[str, ...]] | None:
    """The override lists of every job of the grid recorded in ``root/multirun.yaml`` (expanded by
    Hydra's own basic-sweeper code), or ``None`` when there is no such record."""
    path = root / "multirun.yaml"
    if not path.is_file():
        return None
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    conf = OmegaConf.load(path)
    sweeper = OmegaConf.select(conf, "hydra.sweeper")
    if sweeper is None or "BasicSweeper" not in str(sweeper.get("_target_", "")):
        return None
    params = sweeper.get("params")   # None for a grid given only on the command line
    params = OmegaConf.to_container(params, resolve=False) if params is not None else {}
    args = [f"{k}={v}" for k, v in params.items()] + list(OmegaConf.select(conf, "hydra.overrides.task") or [])
    overrides = OverridesParser.create().parse_overrides(args)
    batches = BasicSweeper.split_arguments(overrides, None)
    return [tuple(sorted(job)) for batch in batches for job in batch]


def collect_runs(root) -> list[RunRecord]:
    """Every run under ``root`` (finished, failed, unfinished, and not-started ones of the grid)."""
    root = Path(root)
    if not root.is_dir():
        raise ReportError(f"{root}: no such folder (give the multirun folder, e.g. outputs/multirun/<date>/<time>)")
    records, seen = [], set()
    for d in _job_dirs(root):
        name = str(d.relative_to(root)) if d != root else d.name
        if (d / "summary.json").is_file():
            rec = RunRecord(name, d, "finished", _read_json(d / "summary.json", "run summary"))
        elif (d / "failed.json").is_file():
            rec = RunRecord(name, d, "failed", _read_json(d / "failed.json", "failure record"))
        else:
            rec = RunRecord(name, d, "unfinished")
        records.append(rec)
        ov = _overrides(d)
        if ov is not None:
            seen.add(ov)
    try:
        grid = expected_jobs(root)
    except Exception as exc:  # a grid we cannot expand: report what is on disk
        print(f"sandsim.report: note: could not expand the grid of {root / 'multirun.yaml'} ({exc}); "
              "runs that never started are not listed", file=sys.stderr)
        grid = None
    for job in grid or []:
        if job not in seen:
            records.append(RunRecord(" ".join(job), None, "not started"))
    if not records:
        raise ReportError(
            f"no runs in {root}: expected run folders holding summary.json (finished) or failed.json "
            "(failed), as written by `python -m sandsim -m +experiment=<preset>`")
    return records


# -- checking ----------------------------------------------------------------------------------------

def check_consistent(records: list[RunRecord]) -> None:
    """Raise :class:`ReportError` unless the finished runs differ only along the table axes: the shared
    part of their configs must agree, each planner / init / task option must have one configuration, and
    no job may appear twice."""
    groups: dict[str, dict[str, list[tuple[dict, str]]]] = {}
    ident: dict[tuple, str] = {}
    for r in records:
        if r.state != "finished" or not r.config:  # failures are listed, whatever their config
            continue
        c = comparable_config(r.config)
        shared = {k: v for k, v in c.items() if k not in AXES}
        if isinstance(shared.get("backend"), dict) and "material" in shared["backend"]:
            # the simulator's copy of the material (backend.material: ${material}) is the material axis
            shared["backend"] = {k: v for k, v in shared["backend"].items() if k != "material"}
        groups.setdefault("the shared settings", {}).setdefault("", []).append((shared, r.name))
        for axis in ("planner", "init", "task", "material"):
            node = dict(c.get(axis) or {})
            node.pop("seed", None)
            groups.setdefault(axis, {}).setdefault(str(node.get("name")), []).append((node, r.name))
        if r.identity in ident:
            raise ReportError(
                f"cannot tabulate: runs {ident[r.identity]} and {r.name} are the same job "
                f"(task, planner, init, seed, task.seed, material = {r.identity}); keep one of them")
        ident[r.identity] = r.name
    problems = []
    for axis, by_name in groups.items():
        for name, items in by_name.items():
            first, first_run = items[0]
            for other, run in items[1:]:
                diff = config_differences(first, other)
                if diff:
                    where = axis if axis == "the shared settings" else f"{axis} '{name}'"
                    problems.append(f"{where} differ between {first_run} and {run}: {'; '.join(diff[:4])}")
                    break
    if problems:
        raise ReportError("cannot tabulate: the runs mix configurations (a table cell pools runs that differ "
                          "only in task target, init, planner and seed; tables are split by material):\n  "
                          + "\n  ".join(problems)
                          + "\nReport each configuration's runs from its own folder.")


# -- tables ------------------------------------------------------------------------------------------

def table_of(task_name: str) -> tuple[str, str]:
    """(file key, title) of the table a task's runs go into."""
    if task_name == "gather":
        return "gather", "Table I: GATHER, final EMD (mm)"
    if re.fullmatch(r"sep\d+", task_name or ""):
        return "separation", "Table II: separation (SEP-N pooled), final EMD (mm)"
    if (task_name or "").startswith("letter_"):
        return "letters", "Letters, final EMD (mm)"
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", str(task_name))
    return f"task_{safe}", f"Task {task_name}, final EMD (mm)"


def _row_of(r: RunRecord, table: str) -> str:
    if table == "letters":
        return f"{r.key('task')[len('letter_'):]} ({INIT_LABELS.get(r.key('init'), r.key('init'))})"
    return str(r.key("init"))


def stats(values) -> dict:
    """``n``, median and 5 % / 95 % quantiles (``numpy.percentile``, linear)."""
    v = np.asarray(list(values), dtype=float)
    if v.size == 0:
        return {"n": 0, "median": float("nan"), "q05": float("nan"), "q95": float("nan")}
    med, q05, q95 = np.percentile(v, QUANTILES)
    return {"n": int(v.size), "median": float(med), "q05": float(q05), "q95": float(q95)}


@dataclass
class Table:
    key: str
    title: str
    rows: list[str]
    planners: list[str]
    cells: dict            # (row, column) -> stats; column "initial" or a planner name
    iou: dict              # (row, planner) -> median final IoU
    grading: dict = field(default_factory=dict)  # (row, planner) -> medians of the grading metrics (level)


def _planner_order(names) -> list[str]:
    known = [p for p in PLANNER_LABELS if p in names]
    return known + sorted(n for n in names if n not in PLANNER_LABELS)


LETTER_ORDER = "ETHASL"  # the paper's letters, in its order


def _row_order(rows) -> list[str]:
    def rank(r: str):
        if r in INIT_ORDER:
            return (INIT_ORDER.index(r), r)
        if r[:1] in LETTER_ORDER and r[1:2] in ("", " "):
            return (LETTER_ORDER.index(r[0]), r)
        return (len(INIT_ORDER), r)

    return sorted(rows, key=rank)


def _materials(records: list[RunRecord]) -> list[str]:
    return sorted({str(r.key("material")) for r in records if r.state == "finished" and r.key("material")})


TASK_ORDER = ["gather", "sep2", "sep3", "sep4"]


def _material_row(r: RunRecord) -> str:
    """Row label of a run in a per-material table: task and initial distribution."""
    task = str(r.key("task"))
    label = f"letter {task[len('letter_'):]}" if task.startswith("letter_") else task
    return f"{label} ({INIT_LABELS.get(r.key('init'), r.key('init'))})"


def _material_row_rank(row: str):
    task, _, init = row.partition(" (")
    if task in TASK_ORDER:
        t = (0, TASK_ORDER.index(task), "")
    elif task.startswith("letter ") and task[7:] in LETTER_ORDER:
        t = (1, LETTER_ORDER.index(task[7:]), "")
    else:
        t = (2, 0, task)
    inits = [INIT_LABELS[i] for i in INIT_ORDER]
    i = init.rstrip(")")
    return (*t, inits.index(i) if i in inits else len(inits), i)


def _groups(records: list[RunRecord]) -> dict[str, tuple[str, list[RunRecord], object]]:
    """Table key -> (title, finished runs, row function). One table per paper table; with runs on
    several materials, one table per material instead, rows = task and initial distribution."""
    finished = [r for r in records if r.state == "finished"]
    out: dict[str, tuple[str, list[RunRecord], object]] = {}
    if len(_materials(records)) > 1:
        for r in finished:
            m = str(r.key("material"))
            out.setdefault(f"material_{m}", (f"Material {m}: final EMD (mm) by task", [], _material_row))[1].append(r)
        return out
    for r in finished:
        key, title = table_of(r.key("task"))
        out.setdefault(key, (title, [], lambda run, k=key: _row_of(run, k)))[1].append(r)
    return out


def build_tables(records: list[RunRecord]) -> list[Table]:
    groups = _groups(records)
    tables = []
    order = {"gather": 0, "separation": 1, "letters": 2}
    for key in sorted(groups, key=lambda k: (order.get(k, 3), k)):
        title, runs, row_of = groups[key]
        if key.startswith("material_"):
            rows = sorted({row_of(r) for r in runs}, key=_material_row_rank)
        else:
            rows = _row_order({row_of(r) for r in runs})
        planners = _planner_order({r.key("planner") for r in runs})
        cells, iou, grading = {}, {}, {}
        for row in rows:
            in_row = [r for r in runs if row_of(r) == row]
            starts = {}
            for r in in_row:  # one initial EMD per starting configuration, whichever planner ran it
                starts.setdefault(r.identity[:1] + r.identity[2:], r.key("initial_emd_mm"))
            cells[(row, "initial")] = stats(starts.values())
            for p in planners:
                mine = [r for r in in_row if r.key("planner") == p]
                cells[(row, p)] = stats(r.key("final_emd_mm") for r in mine)
                iou[(row, p)] = stats(r.key("final_iou") for r in mine)["median"]
                graded = [r for r in mine if r.key("final_rms_mm") is not None and r.key("initial_rms_mm")]
                if graded and all(r.key("task") == "level" for r in graded):
                    grading[(row, p)] = {
                        "n": len(graded),
                        "initial_rms_mm": float(np.median([r.key("initial_rms_mm") for r in graded])),
                        "final_rms_mm": float(np.median([r.key("final_rms_mm") for r in graded])),
                        "rms_reduction": float(np.median([1 - r.key("final_rms_mm") / r.key("initial_rms_mm")
                                                          for r in graded])),
                        "final_max_abs_mm": float(np.median([r.key("final_max_abs_mm") for r in graded])),
                        "final_within_tol": float(np.median([r.key("final_within_tol") for r in graded])),
                        "tolerance_m": graded[0].key("grade_tolerance_m")}
        tables.append(Table(key, title, rows, planners, cells, iou, grading))
    return tables


def ratio_of_medians(t: Table, row: str, planner: str) -> float:
    """Median final EMD over median initial EMD of a row (the paper's Tables I/II, read as a ratio)."""
    init, final = t.cells[(row, "initial")], t.cells[(row, planner)]
    if not init["n"] or not final["n"] or not init["median"] > 0:
        return float("nan")
    return final["median"] / init["median"]


def paper_comparison(t: Table) -> list[dict]:
    """Per row of a GATHER or separation table: our ratio of medians and the paper's, per planner."""
    out = []
    for row in t.rows:
        paper = PAPER_RATIOS.get((t.key, row))
        if paper is None:
            continue
        for p in t.planners:
            col = PAPER_COLUMN.get(p)
            ours = ratio_of_medians(t, row, p)
            out.append({"table": t.key, "row": row, "planner": p, "n": t.cells[(row, p)]["n"],
                        "ratio": ours, "paper_ratio": paper.get(col, float("nan")) if col else float("nan")})
    return out


def paper_markdown(t: Table) -> str:
    rows = paper_comparison(t)
    if not rows:
        return ""
    planners = [p for p in t.planners if any(r["planner"] == p for r in rows)]
    head = [""] + [f"{PLANNER_LABELS.get(p, p.upper())} ours / paper" for p in planners]
    lines = [f"#### {t.title.split(',')[0]} against the paper: median final EMD / median initial EMD", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in t.rows:
        mine = {r["planner"]: r for r in rows if r["row"] == row}
        if not mine:
            continue
        cells = []
        for p in planners:
            r = mine.get(p)
            if r is None or np.isnan(r["ratio"]):
                cells.append("-")
                continue
            paper = "-" if np.isnan(r["paper_ratio"]) else f"{r['paper_ratio']:.2f}"
            mark = " (at or below)" if not np.isnan(r["paper_ratio"]) and r["ratio"] <= r["paper_ratio"] else ""
            cells.append(f"{r['ratio']:.2f} / {paper}{mark if p in ('ours', 'ours_paper') else ''}")
        lines.append(f"| **{INIT_LABELS.get(row, row)}** | " + " | ".join(cells) + " |")
    lines += ["", "The paper's ratios are its median final EMD over its median INITIAL EMD (Tables I and II). "
              "Only medians are compared: the paper's 5 %/95 % brackets do not bracket its medians "
              "(e.g. Table I, 1-blob: INITIAL 2.9 [10.6, 23.1]), so they cannot be read as its spread. "
              "OURS (paper) is compared with the paper's OURS column."]
    return "\n".join(lines) + "\n"


def grading_markdown(t: Table) -> str:
    """The grading metrics of a levelling table (issue 13): per row and planner, medians over the runs
    of the RMS height error before and after, its reduction ``1 - RMS_final / RMS_initial`` (the median
    of the runs' reductions), the largest absolute error and the fraction of cells within tolerance."""
    if not t.grading:
        return ""
    tol = sorted({g["tolerance_m"] for g in t.grading.values() if g["tolerance_m"] is not None})
    lines = [f"#### {t.title.split(',')[0]}: grading (medians over the runs)", "",
             "| | planner | n | RMS mm initial -> final | RMS reduction | max abs mm final | "
             f"within {', '.join(f'{x * 100:g} cm' for x in tol) or 'tolerance'} final |",
             "|---|---|---|---|---|---|---|"]
    for row in t.rows:
        best = max((g["rms_reduction"] for (r, _), g in t.grading.items() if r == row), default=None)
        for p in t.planners:
            g = t.grading.get((row, p))
            if g is None:
                continue
            red = f"{100 * g['rms_reduction']:.1f} %"
            if best is not None and g["rms_reduction"] == best:
                red = f"**{red}**"
            lines.append(f"| **{INIT_LABELS.get(row, row)}** | {PLANNER_LABELS.get(p, p.upper())} | {g['n']} | "
                         f"{g['initial_rms_mm']:.2f} -> {g['final_rms_mm']:.2f} | {red} | "
                         f"{g['final_max_abs_mm']:.1f} | {g['final_within_tol']:.3f} |")
    return "\n".join(lines) + "\n"


def paper_csv(t: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["table", "row", "planner", "n", "ratio_of_medians", "paper_ratio"])
    for r in paper_comparison(t):
        w.writerow([r["table"], r["row"], r["planner"], r["n"], _num(r["ratio"]), _num(r["paper_ratio"])])
    return buf.getvalue()


def _fmt_cell(s: dict, bold: bool = False, n_full: int | None = None) -> str:
    if s["n"] == 0:
        return "-"
    text = f"{s['median']:.1f}" if s["n"] == 1 else f"{s['median']:.1f} [{s['q05']:.1f}, {s['q95']:.1f}]"
    if bold:
        text = f"**{text}**"
    if n_full is not None and s["n"] < n_full:
        text += f" (n={s['n']})"
    return text


def table_markdown(t: Table) -> str:
    head = ["", "INITIAL"] + [PLANNER_LABELS.get(p, p.upper()) for p in t.planners]
    lines = [f"### {t.title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    n_full = max(s["n"] for (row, col), s in t.cells.items() if col != "initial")
    for row in t.rows:
        medians = {p: t.cells[(row, p)]["median"] for p in t.planners if t.cells[(row, p)]["n"]}
        best = min(medians, key=medians.get) if len(medians) > 1 else None
        label = INIT_LABELS.get(row, row)
        cells = [_fmt_cell(t.cells[(row, "initial")])]
        cells += [_fmt_cell(t.cells[(row, p)], bold=p == best, n_full=n_full) for p in t.planners]
        lines.append(f"| **{label}** | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_csv(t: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["table", "row", "column", "n", "median_emd_mm", "q05_emd_mm", "q95_emd_mm", "median_final_iou"])
    for row in t.rows:
        for col in ["initial"] + t.planners:
            s = t.cells[(row, col)]
            iou = "" if col == "initial" else _num(t.iou[(row, col)])
            w.writerow([t.key, row, col, s["n"], _num(s["median"]), _num(s["q05"]), _num(s["q95"]), iou])
    return buf.getvalue()


def _num(x) -> str:
    return "" if x is None or (isinstance(x, float) and np.isnan(x)) else repr(round(float(x), 9))


RUN_COLUMNS = ["experiment", "task", "task_seed", "init", "planner", "material", "seed", "sweeps",
               "initial_emd_mm", "final_emd_mm", "final_iou", "overrides",
               "run", "state", "backend", "sweeps_done", "initial_iou", "wall_s", "status", "error",
               # grading metrics (issue 13; empty for runs made before them)
               "initial_rms_mm", "final_rms_mm", "final_max_abs_mm", "final_within_tol", "grade_tolerance_m"]


def runs_csv(records: list[RunRecord]) -> str:
    """One row per run; ``overrides`` re-runs it: ``python -m sandsim <overrides>``."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(RUN_COLUMNS)
    for r in records:
        vals = {k: r.summary.get(k, "") for k in RUN_COLUMNS}
        ts = r.task_seed
        vals.update(run=r.name, state=r.state, experiment=r.experiment, task_seed="" if ts is None else ts,
                    overrides=" ".join(shlex.quote(o) for o in r.overrides))
        if isinstance(vals.get("error"), str):
            vals["error"] = vals["error"].splitlines()[0][:300] if vals["error"] else ""
        w.writerow([_num(v) if isinstance(v, float) else v for v in (vals.get(k, "") for k in RUN_COLUMNS)])
    return buf.getvalue()


# -- figures -----------------------------------------------------------------------------------------

def read_curves(run_dir: Path) -> dict[str, np.ndarray]:
    """``step``, ``emd_mm``, ``iou`` columns of a run's metrics.csv (and ``rms_mm``, the grading RMS
    height error, where the file has it)."""
    with open(run_dir / "metrics.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    keys = ("step", "emd_mm", "iou") + (("rms_mm",) if rows and rows[0].get("rms_mm") not in (None, "") else ())
    return {k: np.array([float(row[k]) for row in rows]) for k in keys}


def band(curves: list[np.ndarray], length: int) -> np.ndarray:
    """5 / 50 / 95 % quantiles per sweep, ``(3, length)``; shorter curves hold their last value."""
    padded = np.stack([np.concatenate([c, np.full(length - c.size, c[-1])]) if c.size < length else c[:length]
                       for c in curves])
    return np.percentile(padded, [5.0, 50.0, 95.0], axis=0)


def figure_png(runs: list[RunRecord], title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    curves_of = {id(r): read_curves(r.path) for r in runs}
    # levelling runs: a third panel, the RMS height error the grading metrics report
    metrics = ("emd_mm", "iou") + (("rms_mm",) if all(r.key("task") == "level" and "rms_mm" in curves_of[id(r)]
                                                     for r in runs) else ())
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.8))
    planners = _planner_order({r.key("planner") for r in runs})
    for p in planners:
        curves = [curves_of[id(r)] for r in runs if r.key("planner") == p]
        length = max(int(r.key("sweeps", 0)) + 1 for r in runs if r.key("planner") == p)
        colour = PLANNER_COLOURS.get(p)
        for ax, metric in zip(axes, metrics):
            q = band([c[metric] for c in curves], length)
            x = np.arange(length)
            label = f"{PLANNER_LABELS.get(p, p.upper())} (n={len(curves)})"
            ax.plot(x, q[1], color=colour, label=label)
            ax.fill_between(x, q[0], q[2], color=colour, alpha=0.2, linewidth=0)
    axes[0].set_ylabel("EMD (mm)")
    axes[1].set_ylabel("IoU")
    if len(metrics) == 3:
        axes[2].set_ylabel("RMS height error (mm)")
    for ax in axes:
        ax.set_xlabel("sweep")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"{title}: median and 5-95 % band")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def figure_groups(records: list[RunRecord]) -> dict[str, tuple[str, list[RunRecord]]]:
    """``fig_<table>_<init>`` -> (title, finished runs): one figure per table and initial distribution
    (``fig_<table>_<init>_<material>`` per material when the runs are on several materials)."""
    out: dict[str, tuple[str, list[RunRecord]]] = {}
    per_material = len(_materials(records)) > 1
    for r in records:
        if r.state != "finished" or r.path is None or not (r.path / "metrics.csv").is_file():
            continue
        key, title = table_of(r.key("task"))
        init = r.key("init")
        name, what = f"fig_{key}_{init}", f"{title.split(',')[0]} from {INIT_LABELS.get(init, init)}"
        if per_material:
            task = str(r.key("task"))
            key = task if key in ("separation", "letters") else key
            name, what = f"fig_{key}_{init}_{r.key('material')}", f"{task} from {INIT_LABELS.get(init, init)}, {r.key('material')}"
        out.setdefault(name, (what, []))[1].append(r)
    return dict(sorted(out.items()))


def _median_run(runs: list[RunRecord]) -> RunRecord:
    """The run whose final EMD is the median (the lower middle one for an even count)."""
    ordered = sorted(runs, key=lambda r: (r.key("final_emd_mm"), r.key("seed")))
    return ordered[(len(ordered) - 1) // 2]


def letter_grid_groups(records: list[RunRecord]) -> dict[str, list[RunRecord]]:
    """``fig_letters_grid`` (``_<material>`` per material) -> the finished letter runs with height maps."""
    per_material = len(_materials(records)) > 1
    out: dict[str, list[RunRecord]] = {}
    for r in records:
        if (r.state == "finished" and str(r.key("task")).startswith("letter_") and r.path is not None
                and (r.path / "heightmaps.npz").is_file()):
            name = f"fig_letters_grid_{r.key('material')}" if per_material else "fig_letters_grid"
            out.setdefault(name, []).append(r)
    return dict(sorted(out.items()))


def letter_grid_png(runs: list[RunRecord], title: str) -> bytes:
    """Rows: letter (and init); columns: the target, then each planner's final height map (the run with
    the median final EMD over seeds). One colour scale per row, 0 to 1.5 x the target's height (mm);
    higher material is drawn saturated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _row_order({_row_of(r, "letters") for r in runs})
    planners = _planner_order({r.key("planner") for r in runs})
    fig, axes = plt.subplots(len(rows), 1 + len(planners), figsize=(1.9 * (1 + len(planners)), 2.25 * len(rows) + 0.6),
                             squeeze=False)
    for i, row in enumerate(rows):
        in_row = [r for r in runs if _row_of(r, "letters") == row]
        maps = {}
        for p in planners:
            mine = [r for r in in_row if r.key("planner") == p]
            if mine:
                best = _median_run(mine)
                with np.load(best.path / "heightmaps.npz") as z:
                    maps[p] = (np.asarray(z["final"]) * 1e3, np.asarray(z["target"]) * 1e3, best)
        target = next(iter(maps.values()))[1] if maps else None
        vmax = 1.5 * float(target.max()) if maps and target.max() > 0 else 1.0
        panels = [("target", target, None)] + [(p, maps[p][0] if p in maps else None, maps.get(p)) for p in planners]
        for j, (name, img, info) in enumerate(panels):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if img is None:
                ax.set_axis_off()
                continue
            im = ax.imshow(img.T, origin="lower", cmap="viridis", vmin=0.0, vmax=vmax)
            if info is None:
                ax.set_ylabel(row, fontsize=9)
                label = f"target, {target.max():.0f} mm" if i == 0 else f"{target.max():.0f} mm"
            else:
                r = info[2]
                label = f"EMD {r.key('final_emd_mm'):.1f} mm, s{r.key('seed')}"
                if i == 0:
                    label = f"{PLANNER_LABELS.get(name, name.upper())}\n" + label
            ax.set_title(label, fontsize=8)
        del im
    fig.suptitle(f"{title}: final height maps against the target\n(each cell: its median-EMD seed; "
                 "colour 0 to 1.5 x the target height)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


# -- the report --------------------------------------------------------------------------------------

def report_markdown(root: Path, records: list[RunRecord], tables: list[Table], figures: list[str]) -> str:
    counts = {s: sum(r.state == s for r in records) for s in ("finished", "failed", "unfinished", "not started")}
    finished = [r for r in records if r.state == "finished"]
    thresholds = sorted({r.key("iou_threshold_m") for r in finished if r.key("iou_threshold_m") is not None})
    backends = sorted({str(r.key("backend")) for r in finished})
    lines = [f"# Report: {root}", "",
             f"Runs: {len(records)} ({', '.join(f'{v} {k}' for k, v in counts.items())}). "
             f"Backend: {', '.join(backends) or '-'}.", "",
             "Cells: median [5 %, 95 %] of the final EMD in mm over the runs in the cell (INITIAL: the "
             "initial EMD over the distinct starting configurations). EMD = W1 between the normalised "
             "height maps, Euclidean ground cost (planners.metrics.emd_mm). IoU threshold: "
             f"{', '.join(f'{t} m' for t in thresholds) or '-'}. Bold: the lowest median in the row; "
             "(n=k): the cell has fewer runs than the fullest cell of its table.", ""]
    for t in tables:
        lines += [table_markdown(t), ""]
        if t.grading:
            lines += [grading_markdown(t), ""]
        vs_paper = paper_markdown(t) if len(_materials(records)) <= 1 else ""
        if vs_paper:
            lines += [vs_paper, ""]
    if not tables:
        lines += ["No finished runs: nothing to tabulate.", ""]
    problems = [r for r in records if r.state != "finished"]
    if problems:
        lines += ["## Runs without a result", "", "| run | state | detail |", "|---|---|---|"]
        for r in problems:
            detail = str(r.summary.get("error", "")).splitlines()[0][:200] if r.summary.get("error") else (
                "interrupted (no summary.json, no failed.json)" if r.state == "unfinished" else
                "in the grid of multirun.yaml, no run folder" if r.state == "not started" else "")
            lines.append(f"| {r.name} | {r.state} | {detail.replace('|', '/')} |")
        lines.append("")
    grids = [f for f in figures if f.startswith("fig_letters_grid")]
    curves = [f for f in figures if f not in grids]
    if grids:
        lines += ["## Letters: final height maps against the target", ""]
        lines += [f"![{f}]({f}.png)" for f in grids] + [""]
    if curves:
        lines += ["## Figures (EMD and IoU against sweep, 5/50/95 % quantiles)", ""]
        lines += [f"![{f}]({f}.png)" for f in curves] + [""]
    return "\n".join(lines)


def write_report(root, out_dir=None) -> dict:
    """Collect, check, tabulate and write the report; returns ``{"markdown", "files", "records"}``."""
    root = Path(root)
    records = collect_runs(root)
    if not any(r.state == "finished" for r in records):
        states = ", ".join(f"{r.name}: {r.state}" for r in records[:10])
        raise ReportError(f"no finished runs in {root} to tabulate ({states}{', ...' if len(records) > 10 else ''})")
    check_consistent(records)
    tables = build_tables(records)
    out = Path(out_dir) if out_dir is not None else root / "report"
    files = []
    groups = figure_groups(records)
    for name, (title, runs) in groups.items():
        atomic_write_bytes(out / f"{name}.png", figure_png(runs, title))
        files.append(out / f"{name}.png")
    grids = letter_grid_groups(records)
    for name, runs in grids.items():
        material = name[len("fig_letters_grid_"):] if name != "fig_letters_grid" else ""
        atomic_write_bytes(out / f"{name}.png", letter_grid_png(runs, f"Letters{', ' + material if material else ''}"))
        files.append(out / f"{name}.png")
    for t in tables:
        atomic_write_text(out / f"table_{t.key}.csv", table_csv(t))
        files.append(out / f"table_{t.key}.csv")
        if paper_comparison(t) and len(_materials(records)) <= 1:
            atomic_write_text(out / f"paper_{t.key}.csv", paper_csv(t))
            files.append(out / f"paper_{t.key}.csv")
    atomic_write_text(out / "runs.csv", runs_csv(records))
    md = report_markdown(root, records, tables, list(grids) + list(groups))
    atomic_write_text(out / "report.md", md)
    files += [out / "runs.csv", out / "report.md"]
    return {"markdown": md, "files": files, "records": records, "tables": tables}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sandsim.report", description=__doc__.split("\n\n")[0])
    ap.add_argument("multirun_dir", help="the folder of a multirun (hydra.sweep.dir)")
    ap.add_argument("--out", default=None, help="where to write (default: <multirun_dir>/report)")
    args = ap.parse_args(argv)
    try:
        result = write_report(args.multirun_dir, args.out)
    except ReportError as exc:
        print(f"sandsim.report: error: {exc}", file=sys.stderr)
        return 2
    print(result["markdown"])
    print(f"wrote {len(result['files'])} files to {Path(result['files'][-1]).parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
