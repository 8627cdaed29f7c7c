"""Planning + validation time of one sweep (IK, toppra, 1 kHz sampling, all checks), per robot model.

    python benchmarks/bench_hardware.py [--sweeps 20]

Random sweeps over the whole 0.5 m x 0.5 m workspace, each planned from the previous one's end
configuration, with the default cell layout of conf/backend/hardware.yaml.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from hardware.errors import PlanningError
from planners.heightmap import Grid, Sweep
from sandsim.backends.hardware import HardwareWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sweeps", type=int, default=20)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; load {os.getloadavg()}")
    for model in ("fer", "fr3"):
        w = HardwareWorld(Grid.for_workspace(), 1e-3, robot="none", dry_run=True, robot_model=model)
        rng = np.random.default_rng(0)
        q = w.q_park
        times, durations, refused = [], [], 0
        for _ in range(args.sweeps):
            s, e = rng.uniform(0, 0.5, 2), rng.uniform(0, 0.5, 2)
            t0 = time.perf_counter()
            try:
                p = w.planner.plan(Sweep(s, e), q)
            except PlanningError as exc:
                refused += 1
                print(f"  {model} refused ({s[0]:.3f}, {s[1]:.3f}) -> ({e[0]:.3f}, {e[1]:.3f}) m: {exc}")
                continue
            times.append(time.perf_counter() - t0)
            durations.append(p.trajectory.duration_s)
            q = p.trajectory.q[-1]
        t = np.array(times)
        print(f"{model}: plan+validate per sweep median {1000 * np.median(t):.0f} ms, p90 {1000 * np.percentile(t, 90):.0f} ms, "
              f"max {1000 * t.max():.0f} ms over {len(t)} sweeps ({refused} refused); motion {np.median(durations):.1f} s median")


if __name__ == "__main__":
    main()
