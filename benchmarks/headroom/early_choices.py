"""The first sweep on the oracle's sep2-from-blob1 episodes: the oracle's, OURS's (the paper's proxy
``g``) and the transport gain's (``planner.proxy=gain``), each on the oracle's observed initial map.

    tar xJf benchmarks/oracle/oracle_runs.tar.xz -C /tmp/oracle
    python benchmarks/headroom/early_choices.py /tmp/oracle/oracle [--task sep2_blob1] [--seeds 0 1 2 3]

Prints per seed the oracle's executed first sweep (``steps.jsonl``), OURS's choice for three planner
random generators with each proxy (conf/planner/ours.yaml, the walls at the grid's edge), each sweep's
length and the EMD the push model predicts after it (the oracle's measured outcomes are in
``oracle.jsonl``; these are push-model predictions, not simulated).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from planners import emd_mm, push  # noqa: E402
from planners.ours import OursPlanner  # noqa: E402
from tabletop.heightmap import Grid, HeightMap, Sweep  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("oracle_dir", type=Path)
    ap.add_argument("--task", default="sep2_blob1")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3])
    a = ap.parse_args(argv)
    kw = {k: v for k, v in OmegaConf.to_container(OmegaConf.load(ROOT / "conf/planner/ours.yaml")).items()
          if k != "_target_"}
    for seed in a.seeds:
        run = a.oracle_dir / f"{a.task}_s{seed}"
        d = np.load(run / "heightmaps.npz")
        grid = Grid(d["initial"].shape, float(d["resolution_m"]), tuple(d["origin_m"]))
        cur, tgt = HeightMap(d["initial"], grid), HeightMap(d["target"], grid)
        first = json.loads((run / "steps.jsonl").read_text().splitlines()[0])["sweep"]
        sweep = Sweep(np.array(first["start_m"]), np.array(first["end_m"]), 0.07)
        print(f"seed {seed}: EMD now {emd_mm(cur, tgt):.1f} mm; the oracle's first sweep {sweep.length_m:.2f} m long, "
              f"push model after it {emd_mm(push(cur, sweep), tgt):.1f}")
        for proxy in ("paper", "gain"):
            planner = OursPlanner(**{**kw, "proxy": proxy}, workspace_m=grid.extent_m)
            for r in range(3):
                s = planner(cur, tgt, np.random.default_rng(r))
                print(f"  {proxy:5s} rng {r}: {np.round(s.start_m, 3)} -> {np.round(s.end_m, 3)}, {s.length_m:.2f} m, "
                      f"push model after it {emd_mm(push(cur, s), tgt):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
