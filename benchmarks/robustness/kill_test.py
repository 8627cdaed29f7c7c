"""Kill test of the sweep-level checkpoints (issue 28): SIGKILL episodes at random moments, resume each
with the same command, and check that every resumed episode ends bit-identical to its uninterrupted twin.

    .venv/bin/python benchmarks/robustness/kill_test.py [--episodes 4] [--kills 3] [--seed 0]
                                                        [--out /tmp/kill_test] [--backends sim,push_model]

For every backend and episode (seeds 0, 1, ...; small episodes: the letter task, 6 sweeps, 0.15 litre on
the simulator) it runs the twin without interruption, then the same command into a fresh folder,
``--kills`` times interrupted and finally to the end. Each interruption is drawn at random (seeded):

* ``timer``: SIGKILL from outside after a delay drawn uniformly over the twin's wall time (start-up
  included), so it lands anywhere: while importing, settling, sweeping, sensing, planning, writing;
* ``sweep:k`` / ``sensing:k`` / ``checkpoint:k`` (``$SANDSIM_KILL_AT``): the process kills itself while
  the world executes sweep k, while it senses after it, or between writing the checkpoint of sweep k
  and renaming it into place.

A resume that fails, reads a damaged file or ends with other numbers than the twin (metrics.csv and
steps.jsonl less their timings, heightmaps.npz, the summary's results) is a failure; the script prints
one line per episode and the tally, and exits 1 on any failure.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

BASE = ["+task=letter", "planner=ours", "progress=false", "rerun.enabled=false", "sweeps=6"]
BACKEND = {"sim": ["backend=sim", "volume_m3=1.5e-4", "backend.initial_settle_s=1.0"],
           "push_model": ["backend=push_model"]}


def record(out: Path) -> dict:
    rows = (out / "metrics.csv").read_text().splitlines()
    metrics = [",".join(c for k, c in enumerate(r.split(",")) if k != 3) for r in rows]  # column 3: plan_ms
    steps = [{k: v for k, v in json.loads(ln).items() if k != "wall_s"}
             for ln in (out / "steps.jsonl").read_text().splitlines()]
    z = np.load(out / "heightmaps.npz")
    s = json.loads((out / "summary.json").read_text())
    return {"metrics": metrics, "steps": steps, "maps": {k: z[k].tobytes() for k in z.files},
            "summary": {k: s[k] for k in ("final_emd_mm", "final_iou", "sweeps_done", "status")}}


def launch(args: list[str], out: Path, kill_at: str | None = None, after_s: float | None = None):
    env = {k: v for k, v in os.environ.items() if k != "SANDSIM_KILL_AT"}
    if kill_at:
        env["SANDSIM_KILL_AT"] = kill_at
    cmd = [sys.executable, "-m", "sandsim", *args, f"hydra.run.dir={out}"]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = p.communicate(timeout=after_s)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGKILL)
        _, err = p.communicate()
    return p.returncode, time.perf_counter() - t0, err


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=4, help="episodes per backend")
    ap.add_argument("--kills", type=int, default=3, help="interruptions per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backends", default="sim,push_model")
    ap.add_argument("--out", default="/tmp/kill_test")
    a = ap.parse_args()
    backends = a.backends.split(",")
    bad = [b for b in backends if b not in BACKEND]
    if bad or a.episodes < 1 or a.kills < 1:
        print(f"kill_test: error: --backends from {', '.join(BACKEND)}; --episodes and --kills at least 1",
              file=sys.stderr)
        return 2
    rng = random.Random(a.seed)
    root = Path(a.out)
    tally = {"kills": 0, "landed": 0, "resumed_identical": 0, "failures": 0}
    kinds: dict[str, int] = {}
    for backend in backends:
        for ep in range(a.episodes):
            args = [*BASE, *BACKEND[backend], f"seed={ep}"]
            twin, out = root / f"{backend}_s{ep}" / "twin", root / f"{backend}_s{ep}" / "run"
            for d in (twin, out):
                if d.exists():
                    subprocess.run(["rm", "-rf", str(d)], check=True)
            rc, twin_s, err = launch(args, twin)
            if rc != 0:
                print(f"{backend} s{ep}: the twin failed: {err[-500:]}")
                tally["failures"] += 1
                continue
            events = []
            for _ in range(a.kills):
                kind = rng.choice(["timer", "timer", "sweep", "sensing", "checkpoint"])
                if kind == "timer":
                    rc, _, err = launch(args, out, after_s=rng.uniform(0.2, 1.0) * twin_s)
                else:  # a sweep the run has not checkpointed yet
                    done = 0
                    if (out / "checkpoint.pkl").exists():
                        import pickle

                        done = int(pickle.loads((out / "checkpoint.pkl").read_bytes())["step"])
                    kind = f"{kind}:{rng.randint(min(done + 1, 6), 6)}"
                    rc, _, err = launch(args, out, kill_at=kind)
                tally["kills"] += 1
                landed = rc == -signal.SIGKILL
                tally["landed"] += landed
                kinds[kind.split(":")[0]] = kinds.get(kind.split(":")[0], 0) + 1
                events.append(f"{kind}{'' if landed else f' (finished first, rc {rc})'}")
                if rc not in (0, -signal.SIGKILL):
                    print(f"{backend} s{ep}: an interrupted run failed (rc {rc}): {err[-800:]}")
                    tally["failures"] += 1
            rc, _, err = launch(args, out)
            ok = rc == 0 and record(out) == record(twin)
            tally["resumed_identical" if ok else "failures"] += 1
            resumed = json.loads((out / "summary.json").read_text()).get("resumed", []) if rc == 0 else []
            print(f"{backend} s{ep}: {'identical' if ok else 'DIFFERENT or failed'} after {', '.join(events)}; "
                  f"resumed after sweeps {[r['after_step'] for r in resumed]}" + ("" if rc == 0 else f": {err[-800:]}"),
                  flush=True)
    print(f"kills {tally['kills']} ({tally['landed']} landed before the run ended; "
          + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items()))
          + f"), episodes resumed bit-identical {tally['resumed_identical']}, failures {tally['failures']}")
    return 1 if tally["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
