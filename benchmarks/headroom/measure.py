"""Where the final EMD of a set of episodes sits: the wall ring, loose grains, the rest (issue 25).

    python benchmarks/headroom/measure.py RUNS_DIR [RUNS_DIR ...] [--by KEY ...] [--md OUT.md] [--csv OUT.csv]

For every finished run folder under each ``RUNS_DIR`` (``summary.json`` and ``heightmaps.npz``) it
measures, on the final height map ``h`` (metres) against the target ``h*``:

* ``ratio``: final / initial EMD (the paper's Table I/II figure);
* ``ring``: the share of the final material in the outer cell ring, the cells along the walls
  (``sum_{i in ring} h_i / sum_i h_i``), where no blade kept off the walls collects it;
* ``stray``: the share in cells holding less than 1 mm (at most a few loose grains), and
  ``stray_cost``: ``(EMD(h) - EMD(h without those cells)) / EMD(h)``, what they cost
  (benchmarks/reproduction/diagnose.py, the same definition).

and prints per group (``--by``: config keys such as ``planner`` or ``backend.spatula.wall_clearance_m``
read from each run's ``summary.json`` config; the default groups by task, init and planner) the
medians over the runs, with the seeds they cover. ``--csv`` writes one row per run with the
overrides that re-run it.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from planners.heightmap import Grid, HeightMap  # noqa: E402
from planners.metrics import emd_mm  # noqa: E402

__all__ = ["ring_mask", "run_numbers", "collect", "table"]

#: cells holding less than this count as loose grains (one 2.5 mm grain in a 2 cm cell is 0.16 mm)
STRAY_M = 1e-3


def ring_mask(shape) -> np.ndarray:
    """The outer cell ring of a ``shape`` grid (the cells that touch a wall)."""
    m = np.zeros(shape, dtype=bool)
    m[0, :] = m[-1, :] = m[:, 0] = m[:, -1] = True
    return m


def _get(cfg: dict, dotted: str):
    for part in dotted.split("."):
        if not isinstance(cfg, dict) or part not in cfg:
            return None
        cfg = cfg[part]
    return cfg


def run_numbers(run: Path) -> dict | None:
    """The numbers of one finished run folder (module docstring), or ``None`` if it is unfinished."""
    try:
        s = json.loads((run / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if s.get("state", "finished") != "finished" or not (run / "heightmaps.npz").exists():
        return None
    with np.load(run / "heightmaps.npz") as z:
        target, final = np.clip(z["target"], 0, None), np.clip(z["final"], 0, None)
        grid = Grid(target.shape, float(z["resolution_m"]), tuple(np.asarray(z["origin_m"])))
    total = final.sum()
    if total <= 0:
        return None
    e = float(s["final_emd_mm"])
    stray = final < STRAY_M
    kept = np.where(stray, 0.0, final)
    e_kept = emd_mm(HeightMap(kept, grid), HeightMap(target, grid)) if kept.sum() > 0 else float("nan")
    overrides = ""
    ov = run / ".hydra" / "overrides.yaml"
    if ov.exists():
        overrides = " ".join(line[2:].strip() for line in ov.read_text().splitlines() if line.startswith("- "))
    elif (run / "command.txt").exists():   # a trace.py run: the command that re-runs it
        overrides = (run / "command.txt").read_text().strip()
    return {"run": str(run), "config": s.get("config", {}), "task": s.get("task"), "init": s.get("init"),
            "planner": s.get("planner"), "seed": s.get("seed"), "material": s.get("material"),
            "initial_emd_mm": float(s["initial_emd_mm"]), "final_emd_mm": e,
            "ratio": e / float(s["initial_emd_mm"]), "ring": float(final[ring_mask(final.shape)].sum() / total),
            "stray": float(final[stray].sum() / total), "stray_cost": (e - e_kept) / e if e > 0 else 0.0,
            "plan_ms_median": _plan_ms(run), "overrides": overrides, "variant": run.parent.name}


def _plan_ms(run: Path) -> float:
    try:
        with open(run / "metrics.csv") as f:
            vals = [float(r["plan_ms"]) for r in csv.DictReader(f) if r.get("plan_ms") not in (None, "")]
    except (OSError, KeyError, ValueError):
        return float("nan")
    return float(np.median(vals)) if vals else float("nan")


def collect(dirs) -> list[dict]:
    """Every finished run folder's numbers under the folders ``dirs`` (searched recursively)."""
    rows = []
    for d in dirs:
        for f in sorted(Path(d).rglob("summary.json")):
            r = run_numbers(f.parent)
            if r is not None:
                rows.append(r)
    return rows


def table(rows: list[dict], by=("task", "init", "planner")) -> str:
    """A Markdown table of the medians per group (module docstring)."""
    groups = defaultdict(list)
    for r in rows:
        key = tuple(str(r[k]) if k in r and k != "config" else str(_get(r["config"], k)) for k in by)
        groups[key].append(r)
    head = "| " + " | ".join(by) + " | runs | seeds | median final EMD (mm) | median final/initial | ring share | " \
           "stray share | stray cost | plan ms |"
    lines = [head, "|" + "---|" * (len(by) + 8)]
    for key, rs in sorted(groups.items()):
        med = {k: float(np.nanmedian([r[k] for r in rs])) for k in
               ("final_emd_mm", "ratio", "ring", "stray", "stray_cost", "plan_ms_median")}
        seeds = ",".join(str(s) for s in sorted({r["seed"] for r in rs}))
        lines.append("| " + " | ".join(key) + f" | {len(rs)} | {seeds} | {med['final_emd_mm']:.2f} | "
                     f"{med['ratio']:.3f} | {100 * med['ring']:.1f} % | {100 * med['stray']:.1f} % | "
                     f"{100 * med['stray_cost']:.1f} % | {med['plan_ms_median']:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--by", nargs="+", default=["task", "init", "planner"])
    ap.add_argument("--md", type=Path)
    ap.add_argument("--csv", type=Path)
    a = ap.parse_args(argv)
    missing = [str(d) for d in a.dirs if not d.is_dir()]
    if missing:
        print(f"measure.py: error: not a folder: {', '.join(missing)}", file=sys.stderr)
        return 2
    rows = collect(a.dirs)
    text = table(rows, a.by)
    print(text, end="")
    if a.md:
        tmp = a.md.with_suffix(a.md.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(a.md)
    if a.csv:
        keys = ["task", "init", "planner", "seed", "material", *[k for k in a.by if k not in
                ("task", "init", "planner", "seed", "material")], "initial_emd_mm", "final_emd_mm", "ratio",
                "ring", "stray", "stray_cost", "plan_ms_median", "overrides"]
        tmp = a.csv.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(keys)
            for r in rows:
                w.writerow([r[k] if k in r and k != "config" else _get(r["config"], k) for k in keys])
        tmp.replace(a.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
