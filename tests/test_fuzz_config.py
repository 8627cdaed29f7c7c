"""Config fuzzing (issue 28): drawn command lines either run or are refused in one line.

Hypothesis draws combinations of overrides across the config groups (task, planner, init, backend,
material, workspace, metrics, sweeps, seed, volume, every group's own keys), valid and invalid
(unknown options and keys, wrong types, values out of range, numbers that are not finite, unresolvable
interpolations, _target_s), from a fixed seed. Every command line must either run (a tiny push-model
episode: a 0.3-0.4 m workspace, at most 2 sweeps) or be refused with exit status 2, exactly one
``sandsim: error:`` line that names the setting, and no run folder; never a traceback. The simulator
and the hardware backends appear only with a number that is not finite, refused before they are built
(no Taichi).

300 draws run in this process through the CLI's two steps, its check (:func:`check_or_exit`, which
composes the command line) and its job (:func:`sandsim.__main__.run_command`) in a folder made as
Hydra makes one: one composition each. 12 more go through the whole entry function
:func:`sandsim.__main__.cli`, Hydra's app included (three compositions each). A few cases run
``python -m sandsim`` in a subprocess (a fresh interpreter, Hydra's run folder, a multirun), and the
Gymnasium environment's config path (it builds through ``episode.build``) is checked too.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings, strategies as st
from omegaconf import OmegaConf

from sandsim.__main__ import cli, run_command
from sandsim.experiment.cli_checks import FINITE, check_or_exit

ROOT = Path(__file__).resolve().parent.parent
CONF = ROOT / "conf"

#: the drawn configurations the property test runs at least (CI runs exactly this many)
N_EXAMPLES = 300
#: of them, drawn anew, through Hydra's app (three compositions each: the CLI's check, Hydra's two)
N_THROUGH_HYDRA = 12

TASKS = ["gather", "sep2", "sep3", "sep4", "letter", "level", "image"]
PLANNERS = ["ours", "max_ot", "diff_map", "ours_paper", "lookahead"]
INITS = ["blob1", "blob2", "blob4", "gaussian", "uniform"]
MATERIALS = ["sand", "grit", "gravel", "wood_chips"]
#: backends drawn only beside a number that is not finite (refused before the world is built)
HEAVY_BACKENDS = ["sim", "hardware", "sim_franka"]

NONFINITE = ["nan", "inf", "-inf", "1e400", "-1e400", "+inf", "NaN"]
WRONG_TYPE = ["abc", "true", "false", "null", "[1,2]", "{a:1}", "'0.1'", "''", "${nosuch}", "[]"]
OUT_OF_RANGE = ["-1", "0", "-0.5", "1e9", "1e-9", "3.7", "100", "2"]
#: overrides the grammar refuses
UNPARSABLE = ["seed=[", "planner.alpha_minus=(", "volume_m3=]"]
#: a number that is not finite inside a string: only the config walk of episode.build sees it
DECODED_NONFINITE = "'${oc.decode:\"nan\"}'"

#: error lines must name the setting: a dotted key, key=value, or one of the CLI's own explanations
NAMES_A_SETTING = re.compile(
    r"\b(task|planner|init|backend|material|workspace|metrics|rerun|callbacks)\.\w+"
    r"|\b(seed|sweeps|volume_m3|task|planner|init|backend|material|experiment|nominal|progress|resume|workspace"
    r"|metrics|rerun|callbacks)="
    r"|unknown setting|no task chosen|is a sweep|not a valid override|has no option")


def _leaves(node, prefix: str):
    """(dotted key, default) of a YAML file's settings: no _target_ / name / defaults / interpolations."""
    for k, v in node.items():
        key = f"{prefix}.{k}"
        if str(k).startswith("_") or k in ("name", "defaults", "description", "repose_source"):
            continue
        if isinstance(v, dict):
            yield from _leaves(v, key)
        elif not (isinstance(v, str) and "${" in v):
            yield key, v


def _group_keys(group: str, option: str) -> list[tuple[str, object]]:
    node = OmegaConf.to_container(OmegaConf.load(CONF / group / f"{option}.yaml"), resolve=False)
    if "defaults" in node and group == "planner":  # a planner built on another (planner.ours): as composed
        from sandsim.experiment.cli_checks import compose_command_line

        cfg, _ = compose_command_line(["+task=gather", f"planner={option}"])
        node = OmegaConf.to_container(cfg.planner, resolve=False)
    return list(_leaves(node, group))


ROOT_KEYS = [("seed", 0), ("volume_m3", 1.0e-3), ("workspace.origin_m", [0.0, 0.0]),
             ("metrics.iou_threshold_m", 0.002), ("metrics.grade_tolerance_m", 0.01),
             ("rerun.top_edges", 30), ("rerun.max_particles", 20000), ("resume", True)]


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_fmt(x) for x in v) + "]"
    return str(v)


def _valid(default) -> st.SearchStrategy[str]:
    """Values of a setting near its shipped default (mostly valid; the checks decide)."""
    if isinstance(default, bool):
        return st.booleans().map(_fmt)
    if isinstance(default, int):
        lo = 0 if default == 0 else max(1, default // 2)
        return st.integers(lo, max(lo, default)).map(str)
    if isinstance(default, float):
        if default == 0:
            return st.just("0.0")
        lo, hi = sorted((0.5 * default, 1.5 * default))
        return st.floats(lo, hi).map(_fmt)
    return st.just(_fmt(default))


#: values a setting should refuse (out of range may still be valid: the checks decide)
INVALID = st.one_of(st.sampled_from(NONFINITE), st.sampled_from(WRONG_TYPE), st.sampled_from(WRONG_TYPE),
                    st.sampled_from(OUT_OF_RANGE))


@st.composite
def command_lines(draw, image_path: str) -> list[str]:
    """A drawn command line (overrides only; the caller adds the run folder): a valid configuration of
    a tiny push-model episode, then 0-3 mutations (most of them invalid)."""
    chooser = draw(st.sampled_from(["task"] * 10 + ["nominal", "experiment"]))
    task = draw(st.sampled_from(TASKS))
    if chooser == "nominal":
        task = draw(st.sampled_from(["gather", "sep2", "sep4"]))
    elif chooser == "experiment":
        task = "gather"
    planner = draw(st.sampled_from(PLANNERS))
    init = draw(st.sampled_from(INITS))
    material = draw(st.sampled_from(MATERIALS))
    args = {"task": f"+{chooser}={'smoke' if chooser == 'experiment' else task}", "planner": f"planner={planner}",
            "init": f"init={init}", "backend": "backend=push_model",
            "workspace.size_m": "workspace.size_m=" + draw(st.sampled_from(["[0.3,0.3]", "[0.4,0.4]", "[0.4,0.3]"])),
            "workspace.resolution_m": "workspace.resolution_m=" + draw(st.sampled_from(["0.02", "0.025", "0.05"])),
            # LOOKAHEAD's model takes seconds a sweep: its settings are checked, it plans none
            "sweeps": f"sweeps={'0' if planner == 'lookahead' else draw(st.sampled_from(['0', '1', '2']))}"}
    if draw(st.booleans()):
        args["material"] = f"material={material}"
    if task in ("sep2", "sep3", "sep4"):
        args["task.radius_m"] = "task.radius_m=0.03"  # disks that fit the small workspace
    if task == "image":
        args["task.path"] = f"task.path={image_path}"
    keys = list(ROOT_KEYS) + _KEYS["backend", "push_model"] + _KEYS["planner", planner] + _KEYS["init", init]
    if chooser == "task":
        keys += _KEYS["task", task]
    if draw(st.integers(0, 3)) == 0:  # the push model reads no material setting: a few of them
        keys += _KEYS["material", material]
    for key, default in draw(st.lists(st.sampled_from(keys), max_size=3)):  # valid settings near the defaults
        args.setdefault(key, f"{key}={draw(_valid(default))}")
    mutations = []
    n_mutations = draw(st.sampled_from([0, 1, 1, 1, 2, 2, 3]))
    for kind in draw(st.lists(st.sampled_from(MUTATIONS), min_size=n_mutations, max_size=n_mutations)):
        if kind == "option":  # an option that does not exist
            group = draw(st.sampled_from(["task", "planner", "init", "material", "backend"]))
            args[group] = f"{'+' if group == 'task' else ''}{group}=nosuch"
        elif kind == "no_task":
            args.pop("task", None)
        elif kind == "value":  # a setting of a chosen group, invalid
            key, _ = draw(st.sampled_from(keys))
            mutations.append(f"{key}={draw(INVALID)}")
        elif kind == "workspace":
            key = draw(st.sampled_from(["workspace.size_m", "workspace.resolution_m"]))
            args[key] = f"{key}=" + draw(st.sampled_from(
                ["0.3", "[0.3]", "[0.3,nan]", "[-0.3,0.3]", "[0,0]", "[a,b]", "[0.3,0.3,0.3]", "{x:1}", "[1e400,0.3]",
                 "[0.35,0.3]", "abc", "0", "-0.02", "0.04", "inf", "1e-9", "null"]))
        elif kind == "sweeps":
            args["sweeps"] = "sweeps=" + draw(st.sampled_from(["-1", "1.5", "abc", "nan", "inf", "true", "[1]"]))
        elif kind == "other_key":  # a key of another planner or task: unknown unless this one has it too
            group = draw(st.sampled_from(["planner", "task"]))
            key, default = draw(st.sampled_from(_KEYS[group, draw(st.sampled_from(PLANNERS if group == "planner"
                                                                                 else TASKS))]))
            mutations.append(f"{key}={draw(_valid(default))}")
        elif kind == "unknown":
            mutations.append(draw(st.sampled_from(
                ["planner.nosuch=1", "nosuch=1", "workspace.nosuch=1", "task.nosuch=1", "init.nosuch=2",
                 "backend.nosuch=0.1", "metrics.nosuch=nan", "+planner.nosuch=1", "+init.nosuch=1",
                 "+task.nosuch=1", "+backend.nosuch=1", "+nosuch=1", "+workspace.nosuch=1", "+metrics.nosuch=inf"])))
        elif kind == "scalar":  # a single value where a group of settings belongs
            mutations.append(draw(st.sampled_from(
                ["workspace=abc", "metrics=5", "callbacks=abc", "+callbacks.x=1", "rerun=1", "rerun.enabled=abc",
                 "rerun.enabled=1", "task=1", "planner={}", "task.nominal=maybe", "planner.carry_through=2"])))
        elif kind == "target":
            mutations.append(draw(st.sampled_from(
                ["planner._target_=builtins.dict", "task._target_=nosuch.Thing",
                 "backend._target_=planners.OursPlanner",
                 "+callbacks.x._target_=nosuch.Logger", "+callbacks.x._target_=builtins.dict", "init._target_=x"])))
        elif kind == "decoded":
            key, _ = draw(st.sampled_from(keys))
            mutations.append(f"{key}={DECODED_NONFINITE}")
        elif kind == "image_path":  # the image task, with a path that is no image
            if not (task == "image" and chooser == "task"):
                args = {k: v for k, v in args.items() if not k.startswith("task.")}
                args["task"], task, chooser = "+task=image", "image", "task"
            args["task.path"] = "task.path=" + draw(st.sampled_from(
                ["/nonexistent/x.npy", "null", str(ROOT / "README.md"), str(ROOT), "''"]))
        elif kind == "unparsable":
            mutations.append(draw(st.sampled_from(UNPARSABLE)))
        elif kind == "heavy":  # the simulator or the robot, with a number that is not finite: never built
            args["backend"] = f"backend={draw(st.sampled_from(HEAVY_BACKENDS))}"
            key, _ = draw(st.sampled_from(keys))
            mutations.append(f"{key}={draw(st.sampled_from(NONFINITE))}")
    return [*args.values(), *mutations, "progress=false", "rerun.enabled=false"]


MUTATIONS = ["option", "no_task", "value", "value", "value", "value", "workspace", "sweeps", "other_key", "unknown",
             "target", "decoded", "image_path", "unparsable", "heavy", "scalar"]


_KEYS = {(g, o): _group_keys(g, o) for g, opts in (("task", TASKS), ("planner", PLANNERS), ("init", INITS),
                                                  ("material", MATERIALS), ("backend", ["push_model"]))
         for o in opts}


def _capture(call) -> tuple[int, str, str]:
    """Run ``call()`` as the command would run: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            call()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return code, out.getvalue(), err.getvalue()


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``python -m sandsim ARGV`` in this process (the check, then Hydra's app): (status, stdout, stderr)."""
    return _capture(lambda: cli(argv))


def run_job(argv: list[str], run_dir: Path) -> tuple[int, str, str]:
    """``python -m sandsim ARGV hydra.run.dir=RUN_DIR`` without Hydra's app, a third of the time: the
    CLI's check composes the command line, then the CLI's job runs in a folder made as Hydra makes one
    (``.hydra/`` with the composed config, an empty ``__main__.log``)."""

    def call():
        cfg = check_or_exit(argv)
        (run_dir / ".hydra").mkdir(parents=True)
        for name, text in (("config.yaml", OmegaConf.to_yaml(cfg)), ("hydra.yaml", "hydra: {}\n"),
                           ("overrides.yaml", "".join(f"- {a}\n" for a in argv))):
            (run_dir / ".hydra" / name).write_text(text)
        (run_dir / "__main__.log").touch()
        run_command(cfg, run_dir)

    return _capture(call)


def check_outcome(argv: list[str], code: int, stderr: str, run_dir: Path) -> str:
    """Assert that ``argv`` ran or was refused cleanly; returns "ran" or the error line."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    context = f"argv={argv}\nstatus={code}\nstderr:\n{stderr[-3000:]}"
    assert "Traceback" not in stderr, context
    if code == 0:
        assert (run_dir / "summary.json").is_file(), context
        assert not (run_dir / "failed.json").exists(), context
        assert not lines, context
        drawn = [a for a in argv if a.split("=", 1)[-1] in NONFINITE]
        assert not drawn, f"ran with a number that is not finite: {drawn}\n{context}"
        return "ran"
    assert code == 2, context
    assert len(lines) == 1 and lines[0].startswith("sandsim: error: "), context
    assert NAMES_A_SETTING.search(lines[0]), f"the error names no setting\n{context}"
    assert not run_dir.exists(), f"a refused run left {sorted(p.name for p in run_dir.iterdir())}\n{context}"
    if any(a.split("=", 1)[-1] in NONFINITE for a in argv) and not any(a in UNPARSABLE for a in argv):
        assert FINITE in lines[0], context  # numbers that are not finite are answered first
    return lines[0]


@pytest.fixture(scope="module")
def image_path(tmp_path_factory) -> str:
    mask = np.zeros((12, 12))
    mask[3:9, 4:8] = 1.0
    path = tmp_path_factory.mktemp("fuzz_inputs") / "mask.npy"
    np.save(path, mask)
    return str(path)


def _in_a_thread(call) -> None:
    """``call()`` on a thread of its own, re-raising what it raises. Under pytest the main thread's stack
    is deep, and CPython 3.11 then allocates and frees a frame-stack chunk (an mmap) on almost every call
    Hydra's composition makes at one depth (measured: 40 % longer, 500 000 page faults for 100 draws).
    A new thread starts on a shallow stack."""
    raised: list[BaseException] = []

    def body():
        try:
            call()
        except BaseException as exc:  # noqa: BLE001 - handed to the test's thread
            raised.append(exc)

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    if raised:
        raise raised[0]


_SETTINGS = settings(deadline=None, database=None, suppress_health_check=list(HealthCheck), print_blob=True)


def test_drawn_configurations_run_or_are_refused_in_one_line(tmp_path, image_path):
    outcomes: list[tuple[list[str], str]] = []
    t0 = time.perf_counter()

    @seed(28)
    @settings(_SETTINGS, max_examples=N_EXAMPLES)
    @given(command_lines(image_path))
    def check(argv):
        run_dir = tmp_path / f"run{len(outcomes)}"
        code, _, stderr = run_job([*argv, f"hydra.run.dir={run_dir}"], run_dir)
        outcomes.append((argv, check_outcome(argv, code, stderr, run_dir)))

    _in_a_thread(check)
    wall_s = time.perf_counter() - t0
    ran = [a for a, o in outcomes if o == "ran"]
    refused = [o for _, o in outcomes if o != "ran"]
    finite = [o for o in refused if FINITE in o]
    print(f"\n{len(outcomes)} drawn configurations in {wall_s:.1f} s: {len(ran)} ran, {len(refused)} refused "
          f"({len(finite)} for a number that is not finite)")
    assert len(outcomes) >= 300
    # the draws cover both answers and every kind of refusal
    assert len(ran) >= 60 and len(finite) >= 25   # 29 at seed 28 since LOOKAHEAD took OURS as planner.ours
    for needle in ("has no option", "unknown setting", re.escape(FINITE),
                   r"must be (a number|an integer|true or false)", r"\bplanner\.", r"\btask\.", r"\binit\.",
                   r"\bworkspace\.", "_target_", "not a valid override", "no task chosen"):
        assert any(re.search(needle, o) for o in refused), needle
    assert {a.split("=", 1)[1] for argv in ran for a in argv if a.startswith("planner=")} == set(PLANNERS)
    assert {a.split("=", 1)[1] for argv in ran for a in argv if a.startswith("+task=")} == set(TASKS)


def test_drawn_configurations_through_hydras_app(tmp_path, image_path):
    """Fewer draws through the whole entry function: Hydra makes (and the CLI removes) the run folder."""
    outcomes: list[str] = []

    @seed(2028)
    @settings(_SETTINGS, max_examples=N_THROUGH_HYDRA)
    @given(command_lines(image_path))
    def check_through_hydra(argv):
        run_dir = tmp_path / f"run{len(outcomes)}"
        code, _, stderr = run_cli([*argv, f"hydra.run.dir={run_dir}"])
        outcomes.append(check_outcome(argv, code, stderr, run_dir))

    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    try:
        _in_a_thread(check_through_hydra)
    finally:  # Hydra's app configured logging into run folders the CLI removed: the next test must not log there
        for h in root.handlers:
            if h not in handlers:
                h.close()
        root.handlers[:] = handlers
        root.setLevel(level)
    assert len(outcomes) == N_THROUGH_HYDRA
    assert 0 < outcomes.count("ran") < N_THROUGH_HYDRA


# -- where the process matters: a fresh interpreter, Hydra's run folder, a multirun --------------------

def _subprocess(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "sandsim", *args, "progress=false", "rerun.enabled=false"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("sandsim: error: "), stderr[-3000:]
    return lines[0]


@pytest.mark.parametrize("args,needle", [
    # the command line: refused before Hydra starts
    (["+task=letter", "planner=ours", "planner.alpha_minus=nan"], "planner.alpha_minus=nan " + FINITE),
    # a number that is not finite inside a string: refused by episode.build, in the run folder Hydra made
    (["+task=gather", f"backend.max_height_m={DECODED_NONFINITE}"], "backend.max_height_m=nan " + FINITE),
])
def test_not_finite_is_refused_by_the_command(tmp_path, args, needle):
    out = tmp_path / "run"
    r = _subprocess(*args, "backend=push_model", f"hydra.run.dir={out}")
    assert r.returncode == 2, r.stderr[-3000:]
    assert needle in _one_error_line(r.stderr)
    assert not out.exists()


def test_a_multirun_job_with_a_number_that_is_not_finite_is_refused(tmp_path):
    """Every job of the multirun is refused with the same line (failed.json, status config_error); the
    multirun goes on and ends with status 1, as for any other configuration error of a job."""
    sweep = tmp_path / "sweep"
    r = _subprocess("-m", "+task=gather", "backend=push_model", "sweeps=1", "seed=0,1",
                    f"planner.alpha_minus={DECODED_NONFINITE}", f"hydra.sweep.dir={sweep}")
    assert r.returncode == 1, r.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert len(jobs) == 2
    for job in jobs:
        failed = json.loads((job / "failed.json").read_text())
        assert failed["status"] == "config_error"
        assert "planner.alpha_minus=nan " + FINITE in failed["error"]
        assert not (job / "summary.json").exists() and not (job / "metrics.csv").exists()
    assert r.stderr.count("planner.alpha_minus=nan " + FINITE) == 2


@pytest.mark.parametrize("args,needle", [
    (["-m", "+task=gather", "seed=0,1", "planner.alpha_minus=1,nan"],
     "planner.alpha_minus=1,nan: planner.alpha_minus=nan"),
    (["-m", "+task=gather", "seed=range(0,inf)"], "seed=range(0,inf): seed=inf " + FINITE),
    (["-m", "+task=gather", "workspace.size_m=[0.5,1e400]"], "workspace.size_m[1]=inf " + FINITE),
    (["-m", "+task=gather", "planner=ours,nosuch"], "'planner' has no option 'nosuch'"),
    (["-m", "+task=gather", "seed=0,1", "planner.alpha=3"], "unknown setting 'planner.alpha'"),
    (["+task=gather", "seed=0,1"], "seed=0,1 is a sweep, one job per value: add -m (--multirun)"),
])
def test_a_multirun_command_line_is_refused_before_any_job(tmp_path, args, needle):
    sweep = tmp_path / "sweep"
    code, _, stderr = run_cli([*args, "backend=push_model", f"hydra.sweep.dir={sweep}", f"hydra.run.dir={sweep}"])
    assert code == 2, stderr[-3000:]
    assert needle in _one_error_line(stderr)
    assert not sweep.exists()


# -- the other ways in: sandsim.envs builds through episode.build, PlannerPolicy instantiates a planner --

@pytest.mark.parametrize("settings,needle", [
    ({"planner.alpha_minus": float("nan")}, "planner.alpha_minus=nan"),
    ({"volume_m3": float("inf")}, "volume_m3=inf"),
    ({"workspace": {"size_m": [0.5, -float("inf")]}}, "workspace.size_m[1]=-inf"),
    ({"overrides": ["backend.max_height_m=-inf"]}, "backend.max_height_m=-inf"),
    ({"task.radius_m": float("nan")}, "task.radius_m=nan"),
    ({"metrics": {"iou_threshold_m": float("inf")}}, "metrics.iou_threshold_m=inf"),
])
def test_the_environment_refuses_numbers_that_are_not_finite(settings, needle):
    from sandsim.envs import ShapingEnv
    from sandsim.experiment.episode import ConfigError

    with pytest.raises(ConfigError, match=re.escape(f"{needle} {FINITE}")):
        ShapingEnv(task="gather", backend="push_model", **settings)


def test_a_planner_policy_refuses_numbers_that_are_not_finite():
    from sandsim.envs import PlannerPolicy
    from sandsim.experiment.episode import ConfigError

    with pytest.raises(ConfigError, match=re.escape(f"planner.alpha_plus=inf {FINITE}")):
        PlannerPolicy("ours", alpha_plus=float("inf"))
    with pytest.raises(ConfigError, match=re.escape("planner.n_samples=2.5 must be an integer")):
        PlannerPolicy("ours", n_samples=2.5)


def test_a_callback_that_is_no_group_is_refused_in_one_line():
    """``+callbacks.x=1`` (drawn once the fuzzing drew other keys) was a traceback from Hydra's instantiate."""
    from sandsim.experiment.cli_checks import compose_command_line
    from sandsim.experiment.episode import ConfigError, check_config

    cfg, msg = compose_command_line(["+task=gather", "+callbacks.x=1"])
    assert msg is None
    with pytest.raises(ConfigError, match=r"callbacks\.x=1 must be a group of settings with a _target_"):
        check_config(cfg)


# -- the shipped configuration -------------------------------------------------------------------------

def test_no_shipped_config_needs_a_number_that_is_not_finite():
    from sandsim.experiment.cli_checks import non_finite

    files = sorted(CONF.rglob("*.yaml"))
    assert len(files) > 40
    for path in files:
        assert non_finite(OmegaConf.to_container(OmegaConf.load(path)), path.stem) is None, path


@pytest.mark.parametrize("override", [f"{g}={o}" for g, opts in (("backend", ["sim", "hardware", "sim_franka"]),
                                                               ("planner", PLANNERS)) for o in opts]
                         + [f"+task={t}" for t in TASKS])
def test_every_shipped_option_passes_the_checks(override):
    """The types every constructor declares match the shipped defaults (the simulator's and the robot's
    too, checked without building them)."""
    from sandsim.experiment.cli_checks import compose_command_line
    from sandsim.experiment.episode import check_config

    cfg, msg = compose_command_line([override] if override.startswith("+task") else ["+task=gather", override])
    assert msg is None
    check_config(cfg)
