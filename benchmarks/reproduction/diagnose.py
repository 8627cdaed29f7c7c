"""Where the final EMD of a study's runs comes from: stray grains, the angle of repose, the rest.

    python benchmarks/reproduction/diagnose.py outputs/reproduction/table1 [--planner ours] [--angle-deg DEG]

For every finished run (``heightmaps.npz``: target and final heights, metres) it measures

* ``outside``: the fraction of the final material outside the target's footprint;
* ``stray``: the fraction in cells holding less than ``--stray-mm`` (default 1 mm) of mean height,
  i.e. at most a few loose grains (one 2.5 mm-radius grain in a 2 cm cell is 0.16 mm);
* ``emd_no_stray_mm``: the EMD after removing those cells' material (the rest renormalised), so
  ``final - no_stray`` is what the loose grains cost;
* ``repose_floor_mm``: the smallest EMD to the target of a pile that granular material can hold: the
  target's footprint grown by ``delta`` and heights ``min(H, tan(angle) * distance to the grown
  footprint's edge)``, with ``H`` set by the volume, minimised over ``delta`` in 0-8 cm. A flat-topped
  target with vertical sides (every GATHER/SEP/letter target) cannot stand in sand; this is an upper
  bound on the EMD floor that the material's slope alone imposes.

It prints, per task/init row and planner, the medians over runs, and the median of each cause's share
of the final EMD (SEP-N targets are grouped by task, not pooled as in Table II). EMD: W1 between normalised height maps, Euclidean ground cost (planners.metrics).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from planners.heightmap import Grid, HeightMap  # noqa: E402
from planners.metrics import emd_mm  # noqa: E402


#: measured angles of repose of the simulated materials (README, "Materials": mean of seeds 0 and 1), deg
REPOSE_DEG = {"sand": 32.0, "gravel": 27.8, "grit": 40.5, "wood_chips": 42.0}


def _map(h: np.ndarray, res: float, origin) -> HeightMap:
    return HeightMap(np.clip(h, 0.0, None), Grid(h.shape, res, tuple(origin)))


def repose_floor_mm(target_m: np.ndarray, res_m: float, origin_m, angle_deg: float,
                    deltas_m=np.arange(0.0, 0.0801, 0.0025), sub: int = 4) -> tuple[float, float]:
    """``(floor EMD in mm, best delta in m)`` of the slope-limited piles described in the module doc.

    Heights are evaluated on a ``sub`` x ``sub`` finer grid and averaged into the map's cells."""
    n0, n1 = target_m.shape
    fine_mask = np.kron(target_m > 0, np.ones((sub, sub), dtype=bool))
    fine_res = res_m / sub
    volume = target_m.sum() * res_m ** 2
    tan = np.tan(np.radians(angle_deg))
    grid = Grid(target_m.shape, res_m, tuple(origin_m))
    target = HeightMap(target_m, grid)
    best = (np.inf, 0.0)
    outside_dist = ndimage.distance_transform_edt(~fine_mask) * fine_res  # distance to the footprint
    for delta in deltas_m:
        grown = outside_dist <= delta
        if grown.all():
            break
        inside_dist = ndimage.distance_transform_edt(grown) * fine_res    # distance to the grown edge
        slope = tan * inside_dist

        def vol(H):
            return np.minimum(H, slope).sum() * fine_res ** 2

        lo, hi = 0.0, max(float(slope.max()), 1e-6)
        if vol(hi) < volume:          # even the full cone holds too little: this delta cannot carry it
            continue
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if vol(mid) < volume else (lo, mid)
        fine = np.minimum(hi, slope)
        coarse = fine.reshape(n0, sub, n1, sub).mean(axis=(1, 3))
        e = emd_mm(HeightMap(coarse, grid), target)
        if e < best[0]:
            best = (e, float(delta))
    return best


def diagnose_run(run: Path, angle_deg: float | None, stray_mm: float) -> dict | None:
    """The numbers of one run; ``angle_deg=None``: the run's material's angle (:data:`REPOSE_DEG`)."""
    s = json.loads((run / "summary.json").read_text())
    if angle_deg is None:
        angle_deg = REPOSE_DEG.get(str(s.get("material")), 32.0)
    with np.load(run / "heightmaps.npz") as z:
        target, final = np.asarray(z["target"]), np.asarray(z["final"])
        res, origin = float(z["resolution_m"]), tuple(np.asarray(z["origin_m"]))
    tot = final.sum()
    if tot <= 0:
        return None
    foot = target > 0
    stray = final < stray_mm * 1e-3
    kept = np.where(stray, 0.0, final)
    e_final = emd_mm(_map(final, res, origin), _map(target, res, origin))
    e_kept = emd_mm(_map(kept, res, origin), _map(target, res, origin)) if kept.sum() > 0 else float("nan")
    floor, delta = repose_floor_mm(target, res, origin, angle_deg)
    return {"task": s["task"], "init": s["init"], "planner": s["planner"], "seed": s["seed"],
            "material": s.get("material"),
            "final_emd_mm": e_final, "outside": float(final[~foot].sum() / tot),
            "stray": float(final[stray].sum() / tot), "emd_no_stray_mm": e_kept,
            "repose_floor_mm": floor, "floor_delta_m": delta, "initial_emd_mm": s["initial_emd_mm"]}


def diagnose_folder(folder, planners=None, angle_deg: float | None = None, stray_mm: float = 1.0):
    """``(markdown table, per-run rows)`` for the finished runs under ``folder`` (see the module doc)."""
    per_row = defaultdict(list)
    allrows = []
    for run in sorted(p.parent for p in Path(folder).glob("*/summary.json")):
        d = diagnose_run(run, angle_deg, stray_mm)
        if d is None or (planners and d["planner"] not in planners):
            continue
        allrows.append(d)
        per_row[(d["material"], d["task"], d["init"], d["planner"])].append(d)
    lines = ["| material | task | init | planner | n | final EMD (mm) | without stray grains (mm) | repose floor (mm) | "
             "mass outside the target | mass in stray grains | floor / final | stray grains' share of final |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (material, task, init, planner), ds in sorted(per_row.items()):
        med = {k: float(np.nanmedian([d[k] for d in ds])) for k in
               ("final_emd_mm", "emd_no_stray_mm", "repose_floor_mm", "outside", "stray")}
        share_floor = np.median([d["repose_floor_mm"] / d["final_emd_mm"] for d in ds])
        share_stray = np.median([(d["final_emd_mm"] - d["emd_no_stray_mm"]) / d["final_emd_mm"] for d in ds])
        lines.append(f"| {material} | {task} | {init} | {planner} | {len(ds)} | {med['final_emd_mm']:.1f} | "
                     f"{med['emd_no_stray_mm']:.1f} | {med['repose_floor_mm']:.1f} | {med['outside']:.2f} | "
                     f"{med['stray']:.3f} | {share_floor:.2f} | {share_stray:.2f} |")
    return "\n".join(lines) + "\n", allrows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", help="a multirun folder of the study")
    ap.add_argument("--planner", action="append", help="only these planners (repeatable; default all)")
    ap.add_argument("--angle-deg", type=float, default=None,
                    help="angle of repose, deg (default: each run's material's measured angle, REPOSE_DEG)")
    ap.add_argument("--stray-mm", type=float, default=1.0, help="cells below this mean height are stray grains")
    ap.add_argument("--json", help="also write the per-run numbers to this JSON file")
    args = ap.parse_args(argv)
    table, rows = diagnose_folder(args.folder, args.planner, args.angle_deg, args.stray_mm)
    print(table)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
