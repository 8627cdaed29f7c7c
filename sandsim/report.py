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
* ``fig_<table>_<init>.png``: EMD (mm) and IoU against the sweep number, median line and 5-95 %
  band per planner (Fig. 5; green OURS, red MAX-OT, blue DIFF-MAP). A run that stopped early because
  the target was reached keeps its last value for the remaining sweeps.

EMD is the 1-Wasserstein distance between the normalised height maps with Euclidean ground cost in
metres (:func:`planners.metrics.emd_mm`), shown in mm; IoU uses the runs' ``iou_threshold_m``.

Run states: *finished* (``summary.json``), *failed* (``failed.json``), *unfinished* (a job folder with
neither: interrupted), *not started* (in the grid of ``multirun.yaml`` but no folder). A folder with no
runs, or runs whose configurations differ in more than the table axes (task, init, planner, seed), is
refused with a message that says why (:class:`ReportError`, exit status 2).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sandsim.io import atomic_write_bytes, atomic_write_text
from sandsim.orchestration import comparable_config, config_differences

__all__ = ["ReportError", "RunRecord", "collect_runs", "check_consistent", "build_tables", "write_report",
           "main", "PLANNER_LABELS"]

PLANNER_LABELS = {"ours": "OURS", "max_ot": "MAX-OT", "diff_map": "DIFF-MAP", "ours_paper": "OURS (paper)"}
PLANNER_COLOURS = {"ours": "tab:green", "max_ot": "tab:red", "diff_map": "tab:blue", "ours_paper": "tab:olive"}
INIT_LABELS = {"blob1": "1-blob", "blob2": "2-blobs", "blob4": "4-blobs", "gaussian": "Gaussian", "uniform": "Uniform"}
INIT_ORDER = ["blob1", "blob2", "blob4", "gaussian", "uniform"]
QUANTILES = (50.0, 5.0, 95.0)
#: config keys the tables vary over; everything else must agree across the runs of one report
AXES = ("seed", "task", "planner", "init")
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
    def identity(self) -> tuple:
        task_seed = (self.config.get("task") or {}).get("seed")
        return (self.key("task"), self.key("planner"), self.key("init"), self.key("seed"), task_seed)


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


def _overrides(d: Path) -> tuple[str, ...] | None:
    p = d / ".hydra" / "overrides.yaml"
    if not p.is_file():
        return None
    from omegaconf import OmegaConf

    return tuple(sorted(str(o) for o in OmegaConf.load(p)))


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
    params = OmegaConf.to_container(sweeper.get("params") or {}, resolve=False)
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
        groups.setdefault("the shared settings", {}).setdefault("", []).append((shared, r.name))
        for axis in ("planner", "init", "task"):
            node = dict(c.get(axis) or {})
            node.pop("seed", None)
            groups.setdefault(axis, {}).setdefault(str(node.get("name")), []).append((node, r.name))
        if r.identity in ident:
            raise ReportError(
                f"cannot tabulate: runs {ident[r.identity]} and {r.name} are the same job "
                f"(task, planner, init, seed, task.seed = {r.identity}); keep one of them")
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
                          "only in task target, init, planner and seed):\n  " + "\n  ".join(problems)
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


def build_tables(records: list[RunRecord]) -> list[Table]:
    finished = [r for r in records if r.state == "finished"]
    by_table: dict[str, list[RunRecord]] = {}
    titles = {}
    for r in finished:
        key, title = table_of(r.key("task"))
        by_table.setdefault(key, []).append(r)
        titles[key] = title
    tables = []
    for key in sorted(by_table, key=lambda k: ({"gather": 0, "separation": 1, "letters": 2}.get(k, 3), k)):
        runs = by_table[key]
        rows = _row_order({_row_of(r, key) for r in runs})
        planners = _planner_order({r.key("planner") for r in runs})
        cells, iou = {}, {}
        for row in rows:
            in_row = [r for r in runs if _row_of(r, key) == row]
            starts = {}
            for r in in_row:  # one initial EMD per starting configuration, whichever planner ran it
                starts.setdefault(r.identity[:1] + r.identity[2:], r.key("initial_emd_mm"))
            cells[(row, "initial")] = stats(starts.values())
            for p in planners:
                mine = [r for r in in_row if r.key("planner") == p]
                cells[(row, p)] = stats(r.key("final_emd_mm") for r in mine)
                iou[(row, p)] = stats(r.key("final_iou") for r in mine)["median"]
        tables.append(Table(key, titles[key], rows, planners, cells, iou))
    return tables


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


RUN_COLUMNS = ["run", "state", "task", "planner", "init", "seed", "backend", "sweeps_done", "sweeps",
               "initial_emd_mm", "final_emd_mm", "initial_iou", "final_iou", "status", "error"]


def runs_csv(records: list[RunRecord]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(RUN_COLUMNS)
    for r in records:
        vals = {"run": r.name, "state": r.state, **{k: r.summary.get(k, "") for k in RUN_COLUMNS[2:]}}
        w.writerow([_num(v) if isinstance(v, float) else v for v in (vals.get(k, "") for k in RUN_COLUMNS)])
    return buf.getvalue()


# -- figures -----------------------------------------------------------------------------------------

def read_curves(run_dir: Path) -> dict[str, np.ndarray]:
    """``step``, ``emd_mm``, ``iou`` columns of a run's metrics.csv."""
    with open(run_dir / "metrics.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(row[k]) for row in rows]) for k in ("step", "emd_mm", "iou")}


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

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    planners = _planner_order({r.key("planner") for r in runs})
    for p in planners:
        curves = [read_curves(r.path) for r in runs if r.key("planner") == p]
        length = max(int(r.key("sweeps", 0)) + 1 for r in runs if r.key("planner") == p)
        colour = PLANNER_COLOURS.get(p)
        for ax, metric in zip(axes, ("emd_mm", "iou")):
            q = band([c[metric] for c in curves], length)
            x = np.arange(length)
            label = f"{PLANNER_LABELS.get(p, p.upper())} (n={len(curves)})"
            ax.plot(x, q[1], color=colour, label=label)
            ax.fill_between(x, q[0], q[2], color=colour, alpha=0.2, linewidth=0)
    axes[0].set_ylabel("EMD (mm)")
    axes[1].set_ylabel("IoU")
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
    """``fig_<table>_<init>`` -> (title, finished runs): one figure per table and initial distribution."""
    out: dict[str, tuple[str, list[RunRecord]]] = {}
    for r in records:
        if r.state != "finished" or r.path is None or not (r.path / "metrics.csv").is_file():
            continue
        key, title = table_of(r.key("task"))
        init = r.key("init")
        name = f"fig_{key}_{init}"
        out.setdefault(name, (f"{title.split(',')[0]} from {INIT_LABELS.get(init, init)}", []))[1].append(r)
    return dict(sorted(out.items()))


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
    if figures:
        lines += ["## Figures (EMD and IoU against sweep, 5/50/95 % quantiles)", ""]
        lines += [f"![{f}]({f}.png)" for f in figures] + [""]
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
    for t in tables:
        atomic_write_text(out / f"table_{t.key}.csv", table_csv(t))
        files.append(out / f"table_{t.key}.csv")
    atomic_write_text(out / "runs.csv", runs_csv(records))
    md = report_markdown(root, records, tables, list(groups))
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
