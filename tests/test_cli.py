"""The episode CLI and sandsim.experiment.episode.run on the push-model world."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from sandsim.experiment.episode import ConfigError, METRICS_HEADER, build, run

ROOT = Path(__file__).resolve().parent.parent
CONF = str(ROOT / "conf")
PY = sys.executable


def _cfg(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="config", overrides=["backend=push_model", "progress=false", *overrides])


def _cli(*args, cwd=None, timeout=120):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([PY, "-m", "sandsim", *args], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_cli_letter_episode(tmp_path):
    out = tmp_path / "run"
    r = _cli("+task=letter", "planner=ours", "backend=push_model", f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr
    assert "letter_E ours" in r.stdout and "EMD" in r.stdout
    rows = list(csv.reader(open(out / "metrics.csv")))
    assert rows[0] == METRICS_HEADER
    assert len(rows) == 1 + 1 + 50  # header, row 0 the initial state, one per sweep (letters: 50)
    assert [int(r[0]) for r in rows[1:]] == list(range(51))
    summary = json.loads((out / "summary.json").read_text())
    for key in ("task", "planner", "init", "seed", "backend", "sweeps", "initial_emd_mm", "final_emd_mm", "final_iou"):
        assert key in summary
    assert summary["final_emd_mm"] == pytest.approx(float(rows[-1][1]), rel=1e-6)
    assert summary["final_emd_mm"] < 0.8 * summary["initial_emd_mm"]
    hm = np.load(out / "heightmaps.npz")
    assert set(hm.files) >= {"target", "initial", "final", "resolution_m", "origin_m"}
    assert hm["final"].sum() == pytest.approx(hm["initial"].sum())
    assert float(hm["resolution_m"]) == 0.02
    assert len((out / "steps.jsonl").read_text().splitlines()) == 50
    modes = {f: (out / f).stat().st_mode & 0o777 for f in ("metrics.csv", "summary.json", "heightmaps.npz")}
    assert len(set(modes.values())) == 1, modes  # atomic result files too get the umask's permissions


def test_run_function_overrides(tmp_path):
    cfg = _cfg("+task=gather", "planner=diff_map", "init=uniform", "seed=3", "sweeps=4")
    s = run(cfg, tmp_path)
    assert (s["task"], s["planner"], s["init"], s["seed"], s["sweeps"]) == ("gather", "diff_map", "uniform", 3, 4)
    assert len(list(csv.reader(open(tmp_path / "metrics.csv")))) == 6


@pytest.mark.parametrize("init,expected", [("blob1", 30), ("blob2", 30), ("gaussian", 30), ("blob4", 50), ("uniform", 50)])
def test_default_sweep_counts(init, expected):
    assert build(_cfg("+task=gather", f"init={init}")).sweeps == expected
    assert build(_cfg("+task=letter", f"init={init}")).sweeps == 50
    assert build(_cfg("+task=gather", f"init={init}", "sweeps=7")).sweeps == 7


def test_same_seed_same_run(tmp_path):
    a = run(_cfg("+task=sep2", "sweeps=5", "seed=4"), tmp_path / "a")
    b = run(_cfg("+task=sep2", "sweeps=5", "seed=4"), tmp_path / "b")
    c = run(_cfg("+task=sep2", "sweeps=5", "seed=5"), tmp_path / "c")
    assert a["final_emd_mm"] == b["final_emd_mm"]
    assert a["initial_emd_mm"] != c["initial_emd_mm"]


def test_no_task_explains(tmp_path):
    r = _cli("planner=ours", f"hydra.run.dir={tmp_path / 'x'}")
    assert r.returncode != 0
    assert "+task=" in r.stderr
    for name in ("gather", "sep2", "sep3", "sep4", "letter", "image"):
        assert name in r.stderr


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    """Target files that cannot be masks: corrupt, wrong type, wrong shape, no material."""
    from PIL import Image

    d = tmp_path_factory.mktemp("bad_inputs")
    (d / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really a png")
    (d / "mask.txt").write_text("1 0\n0 1\n")
    np.save(d / "cube.npy", np.ones((3, 3, 3)))
    nan = np.ones((5, 5))
    nan[2, 2] = np.nan
    np.save(d / "nan.npy", nan)
    np.save(d / "negative.npy", -np.ones((5, 5)))
    np.save(d / "zeros.npy", np.zeros((5, 5)))
    np.save(d / "pickled.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    (d / "truncated.npy").write_bytes((d / "zeros.npy").read_bytes()[:100])
    np.save(d / "text.npy", np.array([["a", "b"], ["c", "d"]]))
    Image.fromarray(np.zeros((8, 8), np.uint8)).save(d / "black.png")
    (d / "folder.png").mkdir()
    return d


# The catalogue of bad inputs: every one is answered before the run by exactly one line
# "sandsim: error: ..." naming the setting (the needle), exit status 2, and no results in the run folder.
BAD_INPUTS = [
    # the command line (composition, before Hydra starts)
    (["+task=nosuch"], "'task' has no option 'nosuch'. Available options in 'task': gather"),
    (["+task=gather", "planner=nosuch"], "Available options in 'planner'"),
    (["+task=gather", "init=nosuch"], "Available options in 'init'"),
    (["+task=gather", "backend=nosuch"], "Available options in 'backend'"),
    (["+task=gather", "material=quicksand"], "'material' has no option 'quicksand'"),
    (["+experiment=nosuch"], "Available options in 'experiment'"),
    (["task=gather"], "+task=gather"),
    (["+task=gather", "planner.alpha=3"], "unknown setting 'planner.alpha'"),
    (["+task=gather", "seed=["], "seed=[: not a valid override"),
    # the config
    (["+task=gather", "seed=-1"], "seed=-1"),
    (["+task=gather", "seed=abc"], "seed='abc'"),
    (["+task=gather", "sweeps=-3"], "sweeps=-3"),
    (["+task=gather", "sweeps=1.5"], "sweeps=1.5"),
    (["+task=gather", "volume_m3=-1"], "volume_m3=-1"),
    (["+task=gather", "volume_m3=1e9"], "volume_m3=1e+09 piles up to"),
    (["+task=gather", "volume_m3=abc"], "volume_m3='abc' is not a number"),
    (["+task=gather", "workspace.resolution_m=-0.02"], "resolution_m"),
    (["+task=gather", "workspace.resolution_m=abc"], "workspace.resolution_m='abc'"),
    (["+task=gather", "workspace.size_m=0.5"], "workspace.size_m"),
    (["+task=gather", "metrics.iou_threshold_m=-1"], "metrics.iou_threshold_m"),
    (["+task=gather", "task.radius_m=-0.1"], "task.radius_m"),
    (["+task=gather", "task.margin_m=-1"], "task.margin_m"),
    (["+task=sep4", "task.radius_m=0.2"], "could not place 4 disks of radius 0.2 m"),
    (["+task=letter", "task.letter=7"], "task.letter=7"),
    (["+task=letter", "task.letter=ab"], "A-Z"),
    (["+task=level", "task.region_m=[0,0.6,0,0.5]"], "task.region_m=[0.0, 0.6, 0.0, 0.5] leaves the workspace"),
    (["+task=level", "task.region_m=[0.3,0.1,0,0.5]"], "task.region_m must be"),
    (["+task=level", "task.slope_deg=5"], "task.slope_deg=5.0 drives the plane"),
    (["+task=level", "task.slope_deg=-1"], "task.slope_deg must lie in [0, 90)"),
    (["+task=level", "metrics.grade_tolerance_m=0"], "metrics.grade_tolerance_m=0"),
    (["+task=level", "backend=sim", "task.region_m=[0,0.6,0,0.5]"], "task.region_m=[0.0, 0.6, 0.0, 0.5] leaves"),
    (["+task=level", "backend=sim", "task.slope_deg=5"], "allow at most 0.95 deg"),
    # maps too large (sandsim.experiment.limits): more cells than any map may have, more memory than there is
    (["+task=gather", "workspace.size_m=[1000,1000]", "workspace.resolution_m=0.001"],
     "makes 1e+12 cells, more than the 1,000,000 a height map may have: use a coarser workspace.resolution_m"),
    (["+task=level", "workspace.size_m=[4,4]", "workspace.resolution_m=0.005", "planner.solver=pot"],
     "planner.solver=pot (excess mode, dense cost matrix) needs up to 4.92e+03 GB of memory on workspace.size_m="),
    # target images and arrays
    (["+task=image"], "task.path"),
    (["+task=image", "task.path=/nonexistent/x.png"], "no such file"),
    (["+task=image", "task.path={files}/corrupt.png"], "corrupt.png: cannot read it as a .png mask"),
    (["+task=image", "task.path={files}/mask.txt"], "unsupported file type '.txt'"),
    (["+task=image", "task.path={files}/cube.npy"], "cube.npy: expected a 2-D mask"),
    (["+task=image", "task.path={files}/nan.npy"], "nan.npy: the mask must hold finite"),
    (["+task=image", "task.path={files}/negative.npy"], "negative.npy: the mask must hold finite, non-negative"),
    (["+task=image", "task.path={files}/zeros.npy"], "zeros.npy: the mask is empty"),
    (["+task=image", "task.path={files}/black.png"], "black.png: the mask is empty"),
    (["+task=image", "task.path={files}/pickled.npy"], "pickled.npy: cannot read it as a .npy mask"),
    (["+task=image", "task.path={files}/truncated.npy"], "truncated.npy: cannot read it"),
    (["+task=image", "task.path={files}/text.npy"], "text.npy: cannot read it"),
    (["+task=image", "task.path={files}/folder.png"], "folder.png: is a folder"),
    # planners
    (["+task=gather", "planner.n_samples=0"], "planner.n_samples"),
    (["+task=gather", "planner.solver=magic"], "pot, highs, clarabel"),
    (["+task=gather", "planner.alpha_minus=-1"], "planner.alpha_minus"),
    (["+task=gather", "planner.delta_refine_m=-0.01"], "planner.delta_refine_m"),
    (["+task=gather", "planner=max_ot", "planner.n_samples=3"], "unknown setting 'planner.n_samples'"),
    # hardware options (fake robot, nothing moves)
    (["+task=gather", "backend=hardware", "backend.robot=nosuch"], "backend.robot='nosuch'"),
    (["+task=gather", "backend=hardware", "backend.robot_model=xyz"], "backend.robot_model='xyz'"),
    (["+task=gather", "backend=hardware", "backend.sensor=nosuch"], "backend.sensor='nosuch'"),
    (["+task=gather", "backend=hardware", "backend.sensor=replay"], "backend.replay_path"),
    (["+task=gather", "backend=hardware", "backend.sensor=replay", "backend.replay_path=/nonexistent"],
     "backend.replay_path='/nonexistent' does not exist"),
    (["+task=gather", "backend=hardware", "backend.robot=none"], "backend.robot=none"),
    (["+task=gather", "backend=hardware", "backend.robot=franky"], "backend.hostname"),
    (["+task=gather", "backend=hardware", "backend.spatula_width_m=0"], "backend.spatula_width_m=0"),
    (["+task=gather", "backend=hardware", "backend.motion.sweep_speed_mps=-1"], "backend.motion.sweep_speed_mps"),
    (["+task=gather", "backend=hardware", "backend.fake.world=mars"], "backend.fake.world='mars'"),
    (["+task=gather", "backend=hardware", "backend.camera.width_px=0"], "backend.camera.width_px=0"),
    # the simulator
    (["+task=gather", "backend=sim", "backend.arch=tpu"], "backend.arch='tpu'"),
    (["+task=gather", "backend=sim", "backend.solver.substep_hz=100"], "substep_hz >= 400"),
    (["+task=gather", "backend=sim", "volume_m3=0.2"], "volume_m3=0.2 needs"),
    (["+task=gather", "backend=sim", "workspace.resolution_m=0.004"], "workspace.resolution_m"),
    (["+task=gather", "backend=sim", "workspace.resolution_m=0.005"],
     "workspace.resolution_m=0.005 is finer than the particles and the camera allow: a cell must span 2 particle "
     "diameters of material 'sand' (radius_m=0.0025: 0.01 m)"),
    (["+task=gather", "backend=sim", "material=grit", "workspace.resolution_m=0.005"],
     "the smallest allowed workspace.resolution_m is 0.01"),
    (["+task=gather", "backend=sim", "backend.camera.width_px=40"],
     "(15.00 mm each, backend.camera.width_px=40: 0.03 m); the smallest allowed workspace.resolution_m is 0.03"),
    (["+task=gather", "backend=sim", "+backend.camera.view_m=0.3"], "not the whole workspace [0, 0.5] x [0, 0.5] m"),
    (["+task=level", "backend=sim", "workspace.size_m=[1,1]", "volume_m3=5.5e-3"],
     "spawns 50420 particles of material 'sand' (radius_m=0.0025) in columns up to 0.90 m, above backend.z_max_m=0.6"),
]


@pytest.mark.parametrize("args,needle", BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_is_refused_in_one_line(tmp_path, bad_files, args, needle):
    out = tmp_path / "run"
    args = [a.replace("{files}", str(bad_files)) for a in args]
    backend = [] if any(a.startswith("backend=") for a in args) else ["backend=push_model"]
    r = _cli(*args, *backend, "progress=false", f"hydra.run.dir={out}")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("sandsim: error: "), r.stderr[-2000:]
    assert needle in lines[0]
    for f in ("metrics.csv", "summary.json", "heightmaps.npz", "steps.jsonl", "failed.json", "trajectories"):
        assert not (out / f).exists()
    assert not out.exists()  # not even Hydra's .hydra/ and log: a refused run leaves no run folder


def test_the_catalogue_covers_every_kind_of_input():
    assert len(BAD_INPUTS) >= 25
    text = [" ".join(a) for a, _ in BAD_INPUTS]
    assert sum("backend=hardware" in t for t in text) >= 5 and sum("task.path=" in t for t in text) >= 5
    assert sum("planner" in t for t in text) >= 5


def test_image_task_cli(tmp_path):
    mask = np.zeros((20, 20))
    mask[4:16, 8:12] = 1
    np.save(tmp_path / "bar.npy", mask)
    out = tmp_path / "run"
    r = _cli("+task=image", f"task.path={tmp_path / 'bar.npy'}", "sweeps=3", "backend=push_model",
             f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["sweeps_done"] == 3


def test_target_reached_stops_early(tmp_path):
    from planners.heightmap import HeightMap
    from sandsim.experiment.episode import run_episode

    ep = build(_cfg("+task=gather", "sweeps=5"))

    class SameAsCurrent:
        name = "same"
        default_sweeps = None

        def target(self, current, rng):
            return HeightMap(current.heights_m, current.grid)

    ep.task = SameAsCurrent()
    s = run_episode(ep, tmp_path)
    assert s["status"] == "target_reached" and s["sweeps_done"] == 0
    assert s["final_emd_mm"] == pytest.approx(0.0, abs=1e-9)


def test_world_error_keeps_metrics(tmp_path):
    from sandsim.experiment.episode import run_episode
    from sandsim.world import WorldError

    ep = build(_cfg("+task=gather", "sweeps=6"))
    real_execute = ep.world.execute
    calls = {"n": 0}

    def failing(sweep):
        calls["n"] += 1
        if calls["n"] == 3:
            raise WorldError("simulated blow-up")
        return real_execute(sweep)

    ep.world.execute = failing
    with pytest.raises(WorldError, match="blow-up"):
        run_episode(ep, tmp_path)
    rows = list(csv.reader(open(tmp_path / "metrics.csv")))
    assert len(rows) == 1 + 3  # header, initial, two sweeps
    assert not (tmp_path / "summary.json").exists()
    assert json.loads((tmp_path / "failed.json").read_text())["status"] == "failed"


def test_unknown_key_lists_valid(tmp_path):
    r = _cli("+task=gather", "planner.alpha=3", "backend=push_model", f"hydra.run.dir={tmp_path / 'r'}")
    assert r.returncode == 2
    assert "planner.alpha" in r.stderr and "alpha_minus" in r.stderr and "alpha_plus" in r.stderr
    r = _cli("+task=gather", "+planner.alpha=3", "backend=push_model", f"hydra.run.dir={tmp_path / 'r'}")
    assert r.returncode == 2 and "valid settings" in r.stderr and "n_samples" in r.stderr
    assert not (tmp_path / "r" / "metrics.csv").exists()
