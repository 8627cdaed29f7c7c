"""Fault soak (issue 28): many short fake-hardware episodes with random injected faults.

Each episode runs ``backend=hardware`` (fake robot, fake depth camera, push-model fake world) for a
few sweeps with ``backend.fake.faults.random_rate`` > 0 (every kind, seeded per episode), under
``backend.on_fault=recover`` or ``stop`` in turn, and some with more bad frames in a row than the
re-takes can replace (so ``recover`` stops too). An episode that stops is run again with the same
command into the same folder, until it finishes. It is *lost* when it does not finish within
``--attempts`` runs, when a stop after a finished sweep left no checkpoint, or when its record
disagrees with itself (``metrics.csv`` and ``steps.jsonl`` not one row per sweep, ``summary.json``'s
fault counts not those of ``faults.jsonl``, a ``failed.json`` or ``checkpoint.pkl`` left behind).

    python benchmarks/robustness/soak_faults.py             # 50 episodes, in-process (the CLI's own job)
    python benchmarks/robustness/soak_faults.py --cli -n 10 # through `python -m sandsim`, a process per run

Prints the tally and exits 1 when an episode was lost.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def overrides(e: int, sweeps: int, rate: float) -> list[str]:
    """Episode ``e``'s command line: policies alternate, bad frames in a row cycle 1..7 (6 and 7
    outlast ``frames`` + ``retakes`` = 6 frames: a dropped, NaN or empty frame then stops even
    ``recover``)."""
    return ["+task=letter", "backend=hardware", "progress=false", "callbacks={}", "rerun.enabled=false",
            f"seed={e % 5}", f"sweeps={sweeps}", f"backend.on_fault={'recover' if e % 2 == 0 else 'stop'}",
            f"backend.fake.faults.random_rate={rate}", f"backend.fake.faults.seed={e}",
            "backend.fake.faults.at_fraction=null", f"backend.fake.faults.bad_frames={1 + e % 7}"]


def run_once(args: list[str], out: Path, cli: bool) -> int:
    """One run of the command into ``out``: its exit status (0 finished, 3 the episode stopped)."""
    if cli:
        r = subprocess.run([sys.executable, "-m", "sandsim", *args, f"hydra.run.dir={out}"], cwd=ROOT,
                           capture_output=True, text=True, timeout=600)
        if r.returncode not in (0, 3):
            print(r.stderr[-2000:], file=sys.stderr)
        return r.returncode
    from hydra import compose, initialize_config_dir

    from sandsim.__main__ import run_command

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=args)
    err = io.StringIO()
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            run_command(cfg, out)
    except SystemExit as exc:
        if exc.code not in (0, 3, None):
            print(err.getvalue()[-2000:], file=sys.stderr)
        return int(exc.code or 0)
    return 0


def check_record(out: Path, sweeps: int) -> list[str]:
    """What is wrong with a finished episode's run folder (empty: nothing)."""
    problems = []
    s = json.loads((out / "summary.json").read_text())
    done = s["sweeps_done"]
    if done != sweeps and s["status"] == "finished":
        problems.append(f"{done} of {sweeps} sweeps")
    rows = (out / "metrics.csv").read_text().splitlines()
    if len(rows) != done + 2:
        problems.append(f"metrics.csv has {len(rows) - 1} rows for {done} sweeps")
    steps = [json.loads(ln) for ln in (out / "steps.jsonl").read_text().splitlines()]
    if [x["step"] for x in steps if "step" in x] != list(range(1, done + 1)):
        problems.append("steps.jsonl is not one line per sweep")
    log = [json.loads(ln) for ln in (out / "faults.jsonl").read_text().splitlines()] \
        if (out / "faults.jsonl").exists() else []
    f = s["faults"]
    if (f["total"], f["injected"], f["recovered"]) != (len(log), sum(x["injected"] for x in log),
                                                       sum(x["recovered"] for x in log)):
        problems.append(f"summary.json counts {f}, faults.jsonl holds {len(log)}")
    if any(not x["injected"] for x in log):
        problems.append("a fault that was not injected")
    for leftover in ("failed.json", "checkpoint.pkl"):
        if (out / leftover).exists():
            problems.append(f"{leftover} left behind")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", "--episodes", type=int, default=50)
    ap.add_argument("--sweeps", type=int, default=4)
    ap.add_argument("--rate", type=float, default=0.3, help="backend.fake.faults.random_rate")
    ap.add_argument("--attempts", type=int, default=8, help="runs of the same command before an episode is lost")
    ap.add_argument("--cli", action="store_true", help="run `python -m sandsim` in a process per run")
    ap.add_argument("--keep", type=Path, help="keep the run folders here (default: a temporary folder)")
    a = ap.parse_args(argv)
    logging.disable(logging.WARNING)  # the faults' own warnings, by the hundred
    tally = {"episodes": a.episodes, "runs": 0, "faults_injected": 0, "recovered": 0, "stopped": 0,
             "resumed": 0, "restarted": 0, "finished": 0, "lost": 0}
    kinds: dict[str, int] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = a.keep or Path(tmp)
        for e in range(a.episodes):
            out = root / f"episode_{e:03d}"
            args = overrides(e, a.sweeps, a.rate)
            why = None
            for _ in range(a.attempts):
                rc = run_once(args, out, a.cli)
                tally["runs"] += 1
                if rc == 0:
                    break
                if rc != 3:
                    why = f"exit status {rc}"
                    break
                failed = json.loads((out / "failed.json").read_text())
                if failed["sweeps_done"] > 0 and not (out / "checkpoint.pkl").is_file():
                    why = f"stopped after sweep {failed['sweeps_done']} without a checkpoint"
                    break
                tally["resumed" if failed["sweeps_done"] > 0 else "restarted"] += 1
            else:
                why = f"not finished in {a.attempts} runs"
            if why is None:
                problems = check_record(out, a.sweeps)
                why = "; ".join(problems) or None
            if why is not None:
                tally["lost"] += 1
                print(f"LOST episode {e} ({' '.join(args)}): {why}", flush=True)
                continue
            s = json.loads((out / "summary.json").read_text())
            tally["finished"] += 1
            tally["faults_injected"] += s["faults"]["injected"]
            tally["recovered"] += s["faults"]["recovered"]
            tally["stopped"] += s["faults"]["stopped"]
            for k, n in s["faults"]["by_kind"].items():
                kinds[k] = kinds.get(k, 0) + n
    tally["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(tally))
    print("by kind:", json.dumps(dict(sorted(kinds.items()))))
    return 1 if tally["lost"] else 0


if __name__ == "__main__":
    sys.exit(main())
