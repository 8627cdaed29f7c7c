"""Multiruns through ``hydra/launcher=slurm`` against a real SLURM scheduler (``bash .ci/slurm-up``).

Marked ``slurm``; they skip, with the reason, where no cluster answers (no SLURM installed, not
started, no root for .ci/slurm-up), unless ``SANDSIM_REQUIRE_SLURM=1`` (set by ``.ci/run``) turns
that into a failure. They share the cluster's CPUs, so they take turns (a lock file), also under
``pytest -n 2``. Jobs run the push-model world; ``tests.pacing.Pace`` gives them a known wall time.
"""

import csv
import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slurm

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
DEFAULT_CONF = Path(os.environ.get("SANDSIM_SLURM_DIR", "/tmp/sandsim-slurm")) / "slurm.conf"
WARNINGS = ("status may be inaccurate", "Bypassing sacct error")


def _unavailable(reason: str):
    if os.environ.get("SANDSIM_REQUIRE_SLURM") == "1":
        pytest.fail(f"SANDSIM_REQUIRE_SLURM=1 but {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def cluster():
    """The environment for SLURM commands and the default partition, or a skip with the reason."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if "SLURM_CONF" not in env and DEFAULT_CONF.is_file():
        env["SLURM_CONF"] = str(DEFAULT_CONF)
    if shutil.which("sinfo") is None:
        _unavailable("SLURM is not installed (bash .ci/slurm-up installs and starts a single-node cluster; root)")
    r = subprocess.run(["sinfo", "-h", "-o", "%P %t"], capture_output=True, text=True, env=env, timeout=30)
    if r.returncode != 0:
        _unavailable(f"no SLURM controller answers (bash .ci/slurm-up starts one): {r.stderr.strip()[:200]}")
    parts = [ln.split() for ln in r.stdout.splitlines() if ln.strip()]
    default = [p.rstrip("*") for p, state in parts if p.endswith("*") and state in ("idle", "mix", "alloc")]
    if not default:
        _unavailable(f"no default SLURM partition is up (sinfo: {r.stdout.strip()!r})")
    acct = subprocess.run(["sacct", "-n", "-X", "-S", "now", "-o", "JobID"], capture_output=True, text=True,
                          env=env, timeout=30)
    if acct.returncode != 0:
        _unavailable(f"sacct does not answer (the cluster needs accounting, slurmdbd): {acct.stderr.strip()[:200]}")
    return {"env": env, "partition": default[0]}


@pytest.fixture
def turn(cluster):
    """One SLURM test at a time on this machine (they compete for the same two CPUs)."""
    lock = Path(os.environ.get("SANDSIM_SLURM_DIR", "/tmp/sandsim-slurm")) / "tests.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield cluster
        fcntl.flock(f, fcntl.LOCK_UN)


def _args(cluster, sweep: Path, *extra, pace_s: float = 0.0) -> list[str]:
    pace = ["+callbacks.pace._target_=tests.pacing.Pace", f"+callbacks.pace.sweep_s={pace_s}"] if pace_s else []
    return ["-m", *extra, "backend=push_model", "progress=false", "rerun.enabled=false", *pace,
            "hydra/launcher=slurm", f"hydra.launcher.partition={cluster['partition']}",
            "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1", f"hydra.sweep.dir={sweep}"]


def _run(cluster, args, timeout=300):
    r = subprocess.run([PY, "-m", "sandsim", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                       env=cluster["env"])
    for w in WARNINGS:
        assert w not in r.stdout + r.stderr, r.stdout + r.stderr
    return r


def _array_jobs(sweep: Path) -> dict[int, str]:
    """Hydra job number -> SLURM job id of its latest submission, from submitit's folders
    (``<array>_<index>``; a grid of one job is a plain job, ``<id>``)."""
    names = sorted((d.name for d in (sweep / ".submitit").glob("*") if d.is_dir()),
                   key=lambda n: [int(p) for p in n.split("_") if p.isdigit()])
    out = {}
    for name in names:
        array, _, index = name.partition("_")
        if array.isdigit() and index.isdigit():
            out[int(index)] = name
    if not out:
        out = {0: name for name in names if name.isdigit()}
    return out


LIVE_STATES = ("PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "REQUEUED", "RESIZING", "SUSPENDED")


def _sacct(cluster, job_ids, settle_s: float = 60.0) -> dict[str, dict]:
    """SLURM's accounting record of the jobs, once every one of them has a final state.

    A job writes its result (which ends the multirun) a moment before SLURM records it as ended: the
    job is still RUNNING or COMPLETING in sacct for up to a few seconds after. The record is read again
    until no job is in a live state, for at most ``settle_s`` seconds; then it is returned as it is."""
    deadline = time.monotonic() + settle_s
    while True:
        r = subprocess.run(["sacct", "-X", "-n", "-P", "-o", "JobID,State,Start,End", "-j", ",".join(job_ids)],
                           capture_output=True, text=True, env=cluster["env"], timeout=30, check=True)
        out = {}
        for line in r.stdout.splitlines():
            jid, state, start, end = line.split("|")
            out[jid] = {"state": state, "start": start, "end": end}
        if not any(a["state"].startswith(LIVE_STATES) for a in out.values()) or time.monotonic() > deadline:
            return out
        time.sleep(0.5)


def _rows(path: Path) -> int:
    try:
        return max(0, len(list(csv.reader(open(path)))) - 1)
    except FileNotFoundError:
        return 0


def test_grid_runs_two_jobs_at_once_and_the_report_reads_it(turn, tmp_path):
    sweep = tmp_path / "grid"
    r = _run(turn, _args(turn, sweep, "+experiment=smoke", pace_s=0.5))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 finished, 0 failed, 0 unfinished" in r.stdout
    jobs = _array_jobs(sweep)
    assert sorted(jobs) == [0, 1, 2, 3]
    acct = _sacct(turn, jobs.values())
    assert {a["state"] for a in acct.values()} == {"COMPLETED"}, acct
    # the largest number of jobs running at the same time (sacct's start and end, 1 s resolution)
    events = sorted([(a["start"], 1) for a in acct.values()] + [(a["end"], -1) for a in acct.values()],
                    key=lambda e: (e[0], e[1]))
    running = peak = 0
    for _, step in events:
        running += step
        peak = max(peak, running)
    assert peak == 2, acct  # two CPUs, one per job: two at once, never more
    rep = subprocess.run([PY, "-m", "sandsim.report", str(sweep)], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert rep.returncode == 0, rep.stderr
    assert "Runs: 4 (4 finished, 0 failed, 0 unfinished, 0 not started)" in rep.stdout
    with open(sweep / "report" / "runs.csv") as f:
        assert len(list(csv.DictReader(f))) == 4


def test_cancelled_job_is_unfinished_and_a_rerun_redoes_only_it(turn, tmp_path):
    sweep = tmp_path / "grid"
    args = _args(turn, sweep, "+task=gather", "seed=0,1", "sweeps=16", pace_s=0.5)
    proc = subprocess.Popen([PY, "-m", "sandsim", *args], cwd=ROOT, env=turn["env"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        victim = None
        while victim is None:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "job #1 wrote no metrics within 120 s"
            metrics = list(sweep.glob("1_*/metrics.csv"))
            if metrics and _rows(metrics[0]) >= 3 and 1 in _array_jobs(sweep):
                victim = _array_jobs(sweep)[1]
            time.sleep(0.2)
        subprocess.run(["scancel", victim], env=turn["env"], check=True, timeout=30)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    for w in WARNINGS:
        assert w not in out + err, out + err
    assert proc.returncode == 1, out + err
    assert "1 finished, 0 failed, 1 unfinished" in out, out + err
    assert f"SLURM job {victim}, CANCELLED" in err
    cancelled = next(sweep.glob("1_*"))
    assert not (cancelled / "summary.json").exists() and not (cancelled / "failed.json").exists()
    assert 3 <= _rows(cancelled / "metrics.csv") < 17
    assert _sacct(turn, [victim])[victim]["state"].startswith("CANCELLED")
    rep = subprocess.run([PY, "-m", "sandsim.report", str(sweep)], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert rep.returncode == 0, rep.stderr
    assert f"| {cancelled.name} | unfinished |" in rep.stdout
    finished = next(sweep.glob("0_*/summary.json"))
    before = finished.read_bytes()

    r = _run(turn, args)  # the same command, the same hydra.sweep.dir
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 finished, 0 failed, 0 unfinished" in r.stdout
    jobs = _array_jobs(sweep)  # the rerun's jobs: #0 skipped its finished run, #1 ran again
    logs = {k: (sweep / ".submitit" / j / f"{j}_0_log.out").read_text() for k, j in jobs.items()}
    assert "skipped (finished earlier)" in logs[0] and "skipped" not in logs[1]
    assert finished.read_bytes() == before
    assert json.loads((cancelled / "summary.json").read_text())["sweeps_done"] == 16


def test_job_beyond_its_time_limit_is_unfinished_with_its_metrics(turn, tmp_path):
    """With no requeue allowed (``max_num_timeout=0``; requeues: tests/test_slurm_requeue.py) a job
    ignores SLURM's warning signal and runs until its limit, checkpointing every sweep."""
    sweep = tmp_path / "grid"
    r = _run(turn, _args(turn, sweep, "+task=gather", "sweeps=400", "hydra.launcher.timeout_min=1",
                         "hydra.launcher.max_num_timeout=0", pace_s=0.5))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "0 finished, 0 failed, 1 unfinished" in r.stdout
    (job,) = _array_jobs(sweep).values()
    assert _sacct(turn, [job])[job]["state"] == "TIMEOUT"
    assert f"SLURM job {job}, TIMEOUT" in r.stderr
    run = next(sweep.glob("0_*"))
    assert not (run / "summary.json").exists() and not (run / "failed.json").exists()
    rows = _rows(run / "metrics.csv")
    assert 60 <= rows < 401, rows  # it ran its whole minute (0.5 s a sweep), and was stopped there
    log = (sweep / ".submitit" / job / f"{job}_0_log.err").read_text()
    assert "requeued max_num_timeout times already; it runs on" in log
    assert (run / "checkpoint.pkl").is_file()  # the same command resumes it
