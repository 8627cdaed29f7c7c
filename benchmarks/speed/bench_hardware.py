"""Planning + validation time of one sweep (IK, toppra, 1 kHz sampling, all checks), per robot model.

    python benchmarks/speed/bench_hardware.py [--sweeps 20] [--parity-volume 3e-4 --parity-sweeps 2]

Random sweeps over the whole 0.5 m x 0.5 m workspace, each planned from the previous one's end
configuration, with the default cell layout of conf/backend/hardware.yaml. With
``--parity-volume``, also the wall time per sweep of a short episode on backend=sim (the
simulator's own straight sweep) and on backend=sim_franka (the spatula replaying the forward
kinematics of the whole validated trajectory), same task, seed and material volume.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from hardware.errors import PlanningError
from planners.heightmap import Grid, Sweep
from sandsim.world.backends.hardware import HardwareWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sweeps", type=int, default=20)
    ap.add_argument("--parity-volume", type=float, default=None, help="m^3 of material for the parity episodes")
    ap.add_argument("--parity-sweeps", type=int, default=2)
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

    if args.parity_volume:
        parity(args.parity_volume, args.parity_sweeps)


def parity(volume_m3: float, sweeps: int) -> None:
    import json
    import tempfile
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from sandsim.experiment.episode import run

    conf = str(Path(__file__).resolve().parents[2] / "conf")
    for backend in ("sim", "sim_franka"):
        with initialize_config_dir(config_dir=conf, version_base="1.3"):
            cfg = compose(config_name="config", overrides=[
                "+task=gather", "init=blob1", f"backend={backend}", f"sweeps={sweeps}", f"volume_m3={volume_m3}",
                "progress=false", "callbacks={}"])
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            summary = run(cfg, out)
            wall = time.perf_counter() - t0
            steps = [json.loads(line) for line in open(Path(out) / "steps.jsonl")]
        sim_s = sum(s.get("sim_s", 0.0) for s in steps)
        step_wall = sum(s.get("wall_s", 0.0) for s in steps)
        print(f"{backend}: {summary['sweeps_done']} sweeps, {volume_m3:g} m^3; simulated {sim_s:.1f} s of motion "
              f"in {step_wall:.1f} s of sweep wall time ({step_wall / max(1, len(steps)):.1f} s per sweep); "
              f"episode {wall:.1f} s incl. settling and Taichi start")


if __name__ == "__main__":
    main()
