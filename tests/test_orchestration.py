"""Config groups and presets, Hydra launchers (basic, joblib via test_report, submitit_local), resume."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from sandsim.experiment.episode import build
from sandsim.experiment.orchestration import FAILED, FINISHED, SKIPPED, ResumeError, finished_summary, run_job

ROOT = Path(__file__).resolve().parent.parent
CONF = ROOT / "conf"
PY = sys.executable
BASE = ["backend=push_model", "progress=false"]


def _compose(overrides, hydra_cfg=False):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=hydra_cfg)


def _cli(*args, timeout=120, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([PY, "-m", "sandsim", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env, **kw)


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def _grid(preset: str, *extra) -> list[list[str]]:
    """The jobs a preset expands to, by Hydra's own basic-sweeper code."""
    cfg = _compose([f"+experiment={preset}", *extra], hydra_cfg=True)
    params = OmegaConf.to_container(cfg.hydra.sweeper.params)
    args = [f"{k}={v}" for k, v in params.items()] + [f"+experiment={preset}", *extra]
    batches = BasicSweeper.split_arguments(OverridesParser.create().parse_overrides(args), None)
    return [list(job) for batch in batches for job in batch]


def _groups_in_root_defaults() -> set[str]:
    defaults = OmegaConf.load(CONF / "config.yaml").defaults
    return {next(iter(d)) for d in defaults if isinstance(d, dict) or OmegaConf.is_dict(d)}


# -- composing -----------------------------------------------------------------------------------

# experiment, nominal and la_task are global-package groups (presets that set several groups), tested on their own
GROUPS = sorted(p.name for p in CONF.iterdir()
                if p.is_dir() and p.name not in ("hydra", "experiment", "nominal", "la_task"))


@pytest.mark.parametrize("group", GROUPS)
def test_every_group_option_composes(group):
    in_defaults = _groups_in_root_defaults()
    task = [] if group == "task" else ["+task=gather"]
    options = _options(group)
    assert options, f"conf/{group} has no options"
    for opt in options:
        prefix = "" if group in in_defaults else "+"
        cfg = _compose([*task, f"{prefix}{group}={opt}"])
        assert group in cfg and cfg[group] is not None, (group, opt)
        choice = _compose([*task, f"{prefix}{group}={opt}"], hydra_cfg=True).hydra.runtime.choices[group]
        assert choice == opt


def test_nominal_targets_compose_on_their_own_and_are_fixed():
    """``+nominal=X`` picks the task and its fixed layout (the paper's hardware targets)."""
    assert set(_options("nominal")) == {"gather", "sep2", "sep4", "letter_E", "letter_T", "letter_H"}
    for opt in _options("nominal"):
        cfg = _compose([f"+nominal={opt}"])
        assert cfg.task.name == opt
        if not opt.startswith("letter"):
            assert cfg.task.nominal is True
    centres = []
    for seed in (0, 7):
        ep = build(_compose(["+nominal=sep4", f"seed={seed}", *BASE]))
        ep.world.reset(ep.init)
        ep.task.target(ep.world.observe(), np.random.default_rng(seed))
        centres.append(ep.task.centres_m)
    np.testing.assert_allclose(centres[0], centres[1])
    np.testing.assert_allclose(centres[0], [[0.125, 0.125], [0.375, 0.125], [0.125, 0.375], [0.375, 0.375]])


@pytest.mark.parametrize("launcher", ["basic", "joblib", "submitit_local", "submitit_slurm", "slurm"])
def test_launcher_configs_compose(launcher):
    cfg = _compose(["+experiment=smoke", f"hydra/launcher={launcher}"], hydra_cfg=True)
    assert cfg.hydra.launcher._target_
    if launcher == "slurm":  # the shipped SLURM config: submitit's SLURM launcher with our defaults
        assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
        assert cfg.hydra.launcher.timeout_min == 60 and cfg.hydra.launcher.array_parallelism == 64


def test_presets_expand_to_the_papers_grids():
    assert set(_options("experiment")) >= {"table1", "table2", "letters", "smoke", "materials"}
    t1 = _grid("table1")
    assert len(t1) == 5 * 10 * 4                    # inits x gather targets x planners (+ OURS as in the paper)
    assert {o for job in t1 for o in job if o.startswith("planner=")} == {
        f"planner={p}" for p in ("ours", "max_ot", "diff_map", "ours_paper")}
    t2 = _grid("table2")
    assert len(t2) == 3 * 5 * 3 * 4                 # SEP-2/3/4 x inits x 3 targets x planners
    assert {o for job in t2 for o in job if o.startswith("planner=")} == {
        f"planner={p}" for p in ("ours", "max_ot", "diff_map", "ours_paper")}
    letters = _grid("letters")
    assert len(letters) == 6 * 4
    assert {o for job in letters for o in job if o.startswith("task.letter=")} == {
        f"task.letter={c}" for c in "ETHASL"}
    assert len(_grid("smoke")) == 4
    # the paper's budgets: 30 sweeps from blob1/blob2/gaussian, 50 from blob4/uniform and for letters
    budgets = {}
    for job in t1[::4] + t2[::12] + letters[:1]:
        ep = build(_compose([*job, *BASE]))
        budgets[(ep.meta["task"][:6], ep.meta["init"])] = ep.sweeps
    assert budgets[("gather", "blob1")] == budgets[("gather", "gaussian")] == 30
    assert budgets[("gather", "blob4")] == budgets[("gather", "uniform")] == 50
    assert budgets[("sep2", "blob2")] == 30 and budgets[("sep2", "uniform")] == 50
    assert budgets[("letter", "blob1")] == 50


def test_sim_1m_preset_holds_50k_particles_and_passes_its_checks():
    """``+experiment=sim_1m``: levelling at 1 m x 1 m on the simulator with at least 50 000 particles
    (issue 13); blob4 and gaussian spawn below z_max_m, the camera sees the whole table."""
    grid = _grid("sim_1m")
    assert len(grid) == 2 * 3 * 5
    for init in ("blob4", "gaussian"):
        ep = build(_compose(["+experiment=sim_1m", f"init={init}", "progress=false"]))
        try:
            assert ep.meta["task"] == "level" and ep.meta["backend"] == "sim"
            assert ep.grid.shape == (50, 50) and ep.world.n_particles == 50420 >= 50_000
            cam = ep.world.scene.camera
            assert cam.view_m == pytest.approx(1.2) and cam.centre_m == (0.5, 0.5)
        finally:
            ep.world.close()


def test_materials_preset_runs_the_nominal_targets_on_every_material():
    grid = _grid("materials")
    assert len(grid) == 6 * 4 * 3 * 3                # targets x materials x planners x seeds
    assert {o for job in grid for o in job if o.startswith("material=")} == {
        f"material={m}" for m in ("sand", "gravel", "grit", "wood_chips")}
    seen = {}
    for job in grid[::4]:                             # every (target, material), several seeds
        ep = build(_compose([*job, *BASE]))
        assert ep.meta["init"] == "blob1"
        ep.world.reset(ep.init)
        initial = ep.world.observe()
        target = ep.task.target(initial, np.random.default_rng([int(ep.seed), 1]))
        seen.setdefault(ep.meta["task"], []).append((ep.sweeps, target.heights_m))
    assert set(seen) == {"gather", "sep2", "sep4", "letter_E", "letter_T", "letter_H"}
    for task, runs in seen.items():
        assert {s for s, _ in runs} == {50 if task.startswith("letter") else 30}
        # nominal targets: the same layout whatever the seed or material (up to the volume scale)
        shapes = [h > 0 for _, h in runs]
        assert all(np.array_equal(shapes[0], m) for m in shapes[1:]), task


def test_gather_targets_differ_by_seed_and_agree_across_planners_and_inits():
    centres = {}
    for seed in range(10):
        for init in ("blob1", "uniform"):
            ep = build(_compose(["+experiment=table1", f"init={init}", f"seed={seed}", *BASE]))
            ep.world.reset(ep.init)
            initial = ep.world.observe()
            target = ep.task.target(initial, np.random.default_rng([seed, 1]))  # as episode.run draws it
            centres[(seed, init)] = ep.task.centres_m[0]
            assert target.volume_m3 == pytest.approx(initial.volume_m3)
    for seed in range(10):
        np.testing.assert_allclose(centres[(seed, "blob1")], centres[(seed, "uniform")])
    assert len({tuple(np.round(centres[(s, "blob1")], 6)) for s in range(10)}) == 10


def test_unknown_preset_lists_the_presets():
    r = _cli("-m", "+experiment=tabel1", *BASE)
    assert r.returncode == 2
    text = r.stdout + r.stderr
    assert "'experiment' has no option 'tabel1'" in text
    for name in ("letters", "smoke", "table1", "table2"):
        assert name in text


# -- the job function ----------------------------------------------------------------------------

def test_run_job_skips_finished_and_refuses_other_configs(tmp_path, capsys):
    cfg = _compose(["+task=gather", "planner=max_ot", "sweeps=2", "rerun.enabled=false", *BASE])
    status, first = run_job(cfg, tmp_path, multirun=True)
    assert status == FINISHED and (tmp_path / "summary.json").is_file()
    before = (tmp_path / "summary.json").read_bytes()
    status, again = run_job(cfg, tmp_path, multirun=True)
    assert status == SKIPPED and again["final_emd_mm"] == first["final_emd_mm"]
    assert "skipped (finished earlier)" in capsys.readouterr().out
    assert (tmp_path / "summary.json").read_bytes() == before
    # a progress-bar or logger change is not a different run
    assert finished_summary(tmp_path, _compose(["+task=gather", "planner=max_ot", "sweeps=2", *BASE[:1]]))
    other = _compose(["+task=gather", "planner=max_ot", "sweeps=3", "rerun.enabled=false", *BASE])
    with pytest.raises(ResumeError, match="sweeps: 2 vs 3"):
        finished_summary(tmp_path, other)
    assert run_job(other, tmp_path, multirun=True)[0] == FAILED
    assert (tmp_path / "summary.json").read_bytes() == before  # never overwritten
    # ... and the refusal is on record: the multirun's tally counts the job as refused, not finished
    from sandsim.experiment import orchestration
    assert "sweeps: 2 vs 3" in json.loads((tmp_path / "refused.json").read_text())["error"]
    t = orchestration.tally(tmp_path.parent)
    assert tmp_path.name in t["refused"] and tmp_path.name not in t[FINISHED]
    assert run_job(cfg, tmp_path, multirun=True)[0] == SKIPPED      # its own config again: no refusal left
    assert not (tmp_path / "refused.json").exists()
    run_job(other, tmp_path, multirun=True)
    # resume=false runs it again (and clears the refusal); a single (non-multirun) run never skips
    assert run_job(_compose(["+task=gather", "planner=max_ot", "sweeps=2", "resume=false",
                             "rerun.enabled=false", *BASE]), tmp_path, multirun=True)[0] == FINISHED
    assert not (tmp_path / "refused.json").exists()
    assert run_job(cfg, tmp_path, multirun=False)[0] == FINISHED


def test_failed_job_in_a_multirun_leaves_failed_json(tmp_path):
    cfg = _compose(["+task=gather", "sweeps=-1", "rerun.enabled=false", *BASE])
    status, _ = run_job(cfg, tmp_path, multirun=True)
    assert status == FAILED
    rec = json.loads((tmp_path / "failed.json").read_text())
    assert rec["status"] == "config_error" and "sweeps=-1" in rec["error"]
    assert rec["config"]["sweeps"] == -1 and not (tmp_path / "summary.json").exists()
    # fixed and re-run: the stale failure goes away
    good = _compose(["+task=gather", "sweeps=1", "rerun.enabled=false", *BASE])
    assert run_job(good, tmp_path, multirun=True)[0] == FINISHED
    assert not (tmp_path / "failed.json").exists()


# -- launchers and kill-and-resume ----------------------------------------------------------------

def _submitit_logs(sweep: Path) -> str:
    """Every file submitit left (name, size, the logs' last lines): what a failure needs to be understood."""
    out = []
    for f in sorted((sweep / ".submitit").rglob("*")):
        if f.is_file():
            out.append(f"{f.relative_to(sweep)} ({f.stat().st_size} B)")
            if f.suffix in (".out", ".err"):
                out += ["    " + ln for ln in f.read_text(errors="replace").splitlines()[-15:]]
    return "\n".join(out) or "(no submitit files)"


def test_submitit_local_multirun(tmp_path):
    """The SLURM path (submitit) run locally, two jobs at once (the grid of the smoke preset with one
    planner). Twice in December, in full-suite runs on the loaded 2-core machine, the second job's
    controller died at start-up without output; not reproduced since in 70 such grids (140 jobs) run
    alone, beside each other and beside the suite's process-heavy tests (see the README). If it
    happens again, the assertion message holds submitit's files and logs."""
    sweep = tmp_path / "grid"
    r = _cli("-m", "+experiment=smoke", "planner=max_ot", "sweeps=1", "rerun.enabled=false",
             "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5", f"hydra.sweep.dir={sweep}",
             *BASE, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr + "\n" + _submitit_logs(sweep)
    summaries = sorted(sweep.glob("*/summary.json"))
    assert len(summaries) == 2, _submitit_logs(sweep)
    assert {json.loads(p.read_text())["seed"] for p in summaries} == {0, 1}
    assert len(list(sweep.glob(".submitit/*/*_result.pkl"))) == 2, "the jobs did not run through submitit"


def _check_run_files(run_dir: Path, sweeps: int) -> None:
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["sweeps_done"] == sweeps
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == list(range(sweeps + 1))
    assert float(rows[-1]["emd_mm"]) == pytest.approx(s["final_emd_mm"], abs=1e-6)
    assert len((run_dir / "steps.jsonl").read_text().splitlines()) == sweeps
    with np.load(run_dir / "heightmaps.npz") as z:
        assert z["final"].shape == z["target"].shape
    assert (run_dir / "run.rrd").stat().st_size > 0


def test_kill_and_resume_multirun(tmp_path):
    sweep = tmp_path / "grid"
    sweeps = 8
    # uniform at 1.25 cm: big enough OT problems that each job takes about a second
    args = ["-m", "+experiment=smoke", "planner=ours", "seed=0,1,2", "init=uniform",
            "workspace.resolution_m=0.0125", f"sweeps={sweeps}", f"hydra.sweep.dir={sweep}", *BASE]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([PY, "-m", "sandsim", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while not list(sweep.glob("*/summary.json")):
            assert proc.poll() is None, proc.stdout.read().decode()
            assert time.monotonic() < deadline, "no job finished in 90 s"
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the multirun's own process group, started above
        proc.wait()
        proc.stdout.close()
    done_before = {p.parent.name: p.read_bytes() for p in sweep.glob("*/summary.json")}
    assert 1 <= len(done_before) < 3, "the kill came after the whole grid finished"
    for p in sweep.glob("*/summary.json"):
        _check_run_files(p.parent, sweeps)

    r = _cli(*args)
    assert r.returncode == 0, r.stdout + r.stderr
    skipped = [line for line in r.stdout.splitlines() if line.startswith("skipped (finished earlier)")]
    assert len(skipped) == len(done_before)
    for name in done_before:
        assert any(line.endswith(name) for line in skipped)
    assert "3 finished, 0 failed, 0 unfinished" in r.stdout
    runs = sorted(p.parent for p in sweep.glob("*/summary.json"))
    assert len(runs) == 3
    for run_dir in runs:
        _check_run_files(run_dir, sweeps)
        assert not list(run_dir.glob(".run.rrd.partial"))
        if run_dir.name in done_before:  # finished results are kept byte for byte
            assert (run_dir / "summary.json").read_bytes() == done_before[run_dir.name]
    assert {json.loads((d / "summary.json").read_text())["seed"] for d in runs} == {0, 1, 2}


def test_failing_jobs_do_not_stop_the_multirun_and_set_the_exit_status(tmp_path):
    sweep = tmp_path / "grid"
    r = _cli("-m", "+experiment=smoke", "planner=max_ot", "sweeps=-1", f"hydra.sweep.dir={sweep}", *BASE)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "0 finished, 2 failed, 0 unfinished" in r.stdout
    records = [json.loads(p.read_text()) for p in sorted(sweep.glob("*/failed.json"))]
    assert [rec["seed"] for rec in records] == [0, 1]       # both jobs ran
    assert all(rec["status"] == "config_error" and "sweeps=-1" in rec["error"] for rec in records)
    assert not list(sweep.glob("*/summary.json"))


def test_a_multirun_worker_keeps_its_taichi_runtime_from_job_to_job(tmp_path):
    """joblib reuses worker processes: the next job runs on the same Taichi program (no recompiling)
    with the same result as in a fresh process (one Taichi thread: bit-reproducible); a failed job
    leaves the next one a fresh runtime. In a subprocess, so that resets touch no other test's scene."""
    script = f"""
import json, taichi as ti
from hydra import compose, initialize_config_dir
import sandsim.experiment.episode as episode
from sandsim.experiment.orchestration import run_job
from sandsim.world.sim import runtime
with initialize_config_dir(config_dir={str(ROOT / "conf")!r}, version_base="1.3"):
    cfg = compose(config_name="config", overrides=["+task=gather", "backend=sim", "sweeps=1", "volume_m3=2e-4",
                  "resume=false", "rerun.enabled=false", "progress=false"])
out = []
for k in range(2):
    status, summary = run_job(cfg, {str(tmp_path)!r} + f"/job{{k}}", multirun=True)
    out.append([status, summary["final_emd_mm"], id(ti.lang.impl.get_runtime().prog), runtime.current_arch()])
real = episode.run
def broken(cfg, out_dir):
    real(cfg, out_dir)
    raise RuntimeError("crashed after the episode")
episode.run = broken
status, _ = run_job(cfg, {str(tmp_path)!r} + "/job2", multirun=True)
out.append([status, None, None, runtime.current_arch()])
print("RESULT " + json.dumps(out))
"""
    r = subprocess.run([PY, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    (a, b, c), = [json.loads(line[7:]) for line in r.stdout.splitlines() if line.startswith("RESULT ")]
    assert a[0] == b[0] == FINISHED and a[3] == b[3] == "cpu"
    assert a[1] == b[1]          # the same job, the same result
    assert a[2] == b[2]          # on the same Taichi program: its kernels were compiled once
    assert c[0] == FAILED and c[3] is None   # after a failure the runtime was reset


def _taichi_glitch():
    """A RuntimeError raised from a frame that looks like Taichi's kernel launcher."""
    ns: dict = {}
    exec(compile("def launch():\n    raise RuntimeError('argument not found')\n",
                 "/venv/site-packages/taichi/lang/kernel_impl.py", "exec"), ns)
    return ns["launch"]


@pytest.mark.parametrize("failures, expected", [(1, "finished"), (2, "failed")])
def test_taichi_first_launch_glitch_is_retried_once(monkeypatch, tmp_path, failures, expected):
    import sandsim.world.sim.runtime  # noqa: F401  (the simulator is in use in this process)
    from sandsim.experiment import episode, orchestration

    launch, real_run, calls = _taichi_glitch(), episode.run, []

    def flaky(cfg, out):
        calls.append(1)
        if len(calls) <= failures:
            launch()
        return real_run(cfg, out)

    monkeypatch.setattr(episode, "run", flaky)
    cfg = _compose(["+task=gather", "sweeps=1", "rerun.enabled=false", *BASE])
    status, summary = orchestration.run_job(cfg, tmp_path / "job", multirun=True)
    assert status == expected and len(calls) == 2            # never a third try
    assert (tmp_path / "job" / ("summary.json" if expected == "finished" else "failed.json")).is_file()
    # any other RuntimeError, or a single run, is not retried
    calls.clear()
    monkeypatch.setattr(episode, "run", lambda cfg, out: (calls.append(1), launch())[1])
    with pytest.raises(RuntimeError):
        orchestration.run_job(cfg, tmp_path / "single", multirun=False)
    assert len(calls) == 1


def test_job_stopped_by_submitit_is_unfinished_not_failed(monkeypatch, tmp_path):
    """submitit's time-limit handler raises UncompletedJobError inside the job: the run stays
    unfinished (metrics so far, no failed.json) instead of being recorded as a failure."""
    from submitit.core.utils import UncompletedJobError

    from sandsim.experiment import episode, orchestration

    def stopped(cfg, out):
        (Path(out) / "metrics.csv").parent.mkdir(parents=True, exist_ok=True)
        (Path(out) / "metrics.csv").write_text("step,emd_mm,iou,plan_ms\n0,1.0,0.1,0.0\n")
        raise UncompletedJobError("Job not requeued because: timed-out too many times.")

    monkeypatch.setattr(episode, "run", stopped)
    cfg = _compose(["+task=gather", "sweeps=1", "rerun.enabled=false", *BASE])
    with pytest.raises(UncompletedJobError):
        orchestration.run_job(cfg, tmp_path / "job", multirun=True)
    assert not (tmp_path / "job" / "failed.json").exists()
    assert orchestration.tally(tmp_path)["unfinished"] == ["job"]


def test_slurm_launcher_counts_jobs_without_a_result_and_goes_on(capsys):
    """hydra/launcher=slurm collects every job: one SLURM cancelled (no result), one stopped inside
    (a failed JobReturn) and one finished; the first two are reported, none ends the multirun."""
    from hydra.core.utils import JobReturn, JobStatus
    from submitit.core.utils import UncompletedJobError

    from hydra_plugins.sandsim_launcher.slurm_launcher import SlurmLauncher

    class FakeJob:
        def __init__(self, job_id, state, outcome):
            self.job_id, self.state, self._outcome = job_id, state, outcome

        def results(self):
            if isinstance(self._outcome, Exception):
                raise self._outcome
            return [self._outcome]

    done = JobReturn(status=JobStatus.COMPLETED, _return_value=("finished", {}))
    jobs = [FakeJob("7_0", "COMPLETED", done),
            FakeJob("7_1", "CANCELLED by 0", UncompletedJobError("Job 7_1 (task: 0) has not produced any output")),
            FakeJob("7_2", "FAILED", JobReturn(status=JobStatus.FAILED, _return_value=RuntimeError("stopped")))]
    out = [SlurmLauncher._result(j, k, [f"seed={k}"]) for k, j in enumerate(jobs)]
    assert out[0] is done
    assert all(r.status == JobStatus.COMPLETED and r.return_value is None for r in out[1:])
    err = capsys.readouterr().err
    assert "job #1 (SLURM job 7_1, CANCELLED by 0) ended without a result" in err
    assert "job #2 (SLURM job 7_2, FAILED) ended without a result" in err and "RuntimeError: stopped" in err


def test_tally_lists_unfinished_runs_and_sets_the_exit_status(tmp_path, capsys):
    from sandsim.experiment.orchestration import MultirunTally

    (tmp_path / "0_done").mkdir()
    (tmp_path / "0_done" / "summary.json").write_text("{}")
    (tmp_path / "1_cut" / ".hydra").mkdir(parents=True)
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    with pytest.raises(SystemExit) as stop:
        MultirunTally().on_multirun_end(cfg)
    assert stop.value.code == 1
    out = capsys.readouterr().out
    assert "1 finished, 0 failed, 1 unfinished" in out and "unfinished: 1_cut" in out
    (tmp_path / "1_cut" / "summary.json").write_text("{}")
    MultirunTally().on_multirun_end(cfg)  # everything finished: no exit
    (tmp_path / "0_done" / "refused.json").write_text("{}")  # a finished run of another configuration
    with pytest.raises(SystemExit) as stop:
        MultirunTally().on_multirun_end(cfg)
    assert stop.value.code == 1
    out = capsys.readouterr().out
    assert "1 finished, 1 refused, 0 failed, 0 unfinished" in out and "refused: 0_done holds a finished run" in out


def test_resume_accepts_runs_made_before_a_metric_only_setting_existed(tmp_path):
    """metrics.grade_tolerance_m changes a reported metric only: a run whose stored config predates
    it is the same run; a changed result setting is still refused."""
    cfg = _compose(["+task=gather", "sweeps=1", "rerun.enabled=false", *BASE])
    status, summary = run_job(cfg, tmp_path / "job", multirun=True)
    assert status == FINISHED
    path = tmp_path / "job" / "summary.json"
    s = json.loads(path.read_text())
    del s["config"]["metrics"]["grade_tolerance_m"]
    path.write_text(json.dumps(s))
    assert finished_summary(tmp_path / "job", cfg)["final_emd_mm"] == summary["final_emd_mm"]
    s["config"]["metrics"]["iou_threshold_m"] = 0.005
    path.write_text(json.dumps(s))
    with pytest.raises(ResumeError, match="iou_threshold_m"):
        finished_summary(tmp_path / "job", cfg)


def test_resume_accepts_shaping_runs_made_before_the_grading_only_planner_settings():
    """planner.alpha_minus_grade and planner.carry_through act only while the sweeps grade: a shaping
    run stored without them is the same run (the reproduction study's archive resumes), a levelling
    run stored without them is not."""
    from sandsim.experiment.orchestration import comparable_config, config_differences

    def stored_and_current(overrides):
        current = OmegaConf.to_container(_compose([*overrides, "planner=ours", *BASE]), resolve=True)
        stored = json.loads(json.dumps(current))
        for key in ("alpha_minus_grade", "carry_through", "carry_margin_m"):
            del stored["planner"][key]
        return comparable_config(stored), comparable_config(current)

    assert config_differences(*stored_and_current(["+task=gather"])) == []
    diff = config_differences(*stored_and_current(["+task=level"]))
    assert diff == ["planner.alpha_minus_grade: '<absent>' vs 1.0", "planner.carry_margin_m: '<absent>' vs 0.02",
                    "planner.carry_through: '<absent>' vs True"]
    # a level task with the table blade does not grade either
    assert config_differences(*stored_and_current(["+task=level", "task.blade=table"])) == []


def test_a_lookahead_run_stored_before_planner_ours_is_the_same_run():
    """LOOKAHEAD held OURS's settings flat in its node (planner.n_samples) before planner.ours: such a
    shaping run (issue 12's study) is the same run; the planner says so itself (resolved_config), and
    its OURS's solver=auto, name and grading-only settings compare as OURS's do. Such runs had no wall
    rule (issue 25's planner.ours.along_walls_m, filled in as 0): they are the same runs as those
    with it off, not as today's default."""
    from planners.lookahead import FLAT_OURS_KEYS
    from sandsim.experiment.orchestration import comparable_config, config_differences

    def stored_and_current(overrides, solver="auto", rule="planner.ours.along_walls_m=0"):
        current = OmegaConf.to_container(_compose([*overrides, "planner=lookahead", *BASE, rule]), resolve=True)
        assert current["planner"]["ours"]["solver"] == "auto"
        stored = json.loads(json.dumps(current))
        ours = stored["planner"].pop("ours")
        stored["planner"].update({k: ours[k] for k in FLAT_OURS_KEYS}, solver=solver)
        return comparable_config(stored), comparable_config(current)

    assert config_differences(*stored_and_current(["+task=gather"])) == []
    assert config_differences(*stored_and_current(["+task=gather"], rule="planner.ours.wall_clearance_m=0.002")) == [
        "planner.ours.along_walls_m: 0.0 vs 0.03"]
    assert config_differences(*stored_and_current(["+task=gather"], solver="pot")) == []
    assert config_differences(*stored_and_current(["+task=gather", "workspace.size_m=[2,2]"], solver="pot")) == [
        "planner.ours.solver: 'pot' vs 'stencil'"]
    assert config_differences(*stored_and_current(["+task=gather"], solver="highs")) == [
        "planner.ours.solver: 'highs' vs 'pot'"]
    diff = config_differences(*stored_and_current(["+task=level"]))   # grading: OURS's grading settings count
    assert diff == ["planner.ours.alpha_minus_grade: '<absent>' vs 1.0", "planner.ours.carry_margin_m: '<absent>' vs 0.02",
                    "planner.ours.carry_through: '<absent>' vs False"]
    a, b = (OmegaConf.to_container(_compose(["+task=gather", "planner=lookahead", *BASE, o]), resolve=True)
            for o in ("planner.ours.name=other", "planner.ours.carry_through=true"))
    assert config_differences(comparable_config(a), comparable_config(b)) == []


def test_solver_auto_compares_as_the_solver_it_resolves_to_on_the_grid():
    """The shipped planner.solver=auto is POT up to 50 x 50 cells: a run stored with solver=pot there
    (the reproduction study's) is the same run; on a larger grid auto is the stencil, a different run."""
    from sandsim.experiment.orchestration import comparable_config, config_differences

    def stored_and_current(overrides):
        current = OmegaConf.to_container(_compose([*overrides, "planner=ours", *BASE]), resolve=True)
        assert current["planner"]["solver"] == "auto"
        stored = json.loads(json.dumps(current))
        stored["planner"]["solver"] = "pot"
        return comparable_config(stored), comparable_config(current)

    assert config_differences(*stored_and_current(["+task=gather"])) == []                       # 25 x 25
    assert config_differences(*stored_and_current(["+task=gather", "workspace.size_m=[1,1]"])) == []  # 50 x 50
    assert config_differences(*stored_and_current(["+task=gather", "workspace.size_m=[2,2]"])) == [
        "planner.solver: 'pot' vs 'stencil'"]


def test_a_run_stored_before_the_backends_moved_is_the_same_run():
    from sandsim.experiment.config_compare import comparable_config
    new = {"backend": {"_target_": "sandsim.world.backends.sim.SimWorld", "arch": "cpu"}, "seed": 0}
    old = {"backend": {"_target_": "sandsim.backends.sim.SimWorld", "arch": "cpu"}, "seed": 0}
    assert comparable_config(old) == comparable_config(new)
    old["backend"]["_target_"] = "sandsim.backends.push_model.PushModelWorld"
    assert comparable_config(old) != comparable_config(new)
