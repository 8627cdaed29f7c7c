"""python -m sandsim.dataset: planner transitions, one shard per episode, resumable (sandsim.dataset)."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from sandsim.dataset import INDEX_HEADER, shard_name, write_dataset
from sandsim.experiment.episode import ConfigError

ROOT = Path(__file__).resolve().parent.parent


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="dataset", overrides=["backend=push_model", *overrides])


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "sandsim.dataset", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_dataset_command_writes_shards_and_an_index_and_resumes(tmp_path):
    out = tmp_path / "ds"
    args = ["+task=gather", "planner=ours", "backend=push_model", "sweeps=4", f"hydra.run.dir={out}"]
    r = _cli(*args, "episodes=2")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.glob("episode_*.npz")) == [shard_name(0), shard_name(1)]
    rows = list(csv.DictReader(open(out / "index.csv")))
    assert list(rows[0]) == INDEX_HEADER and [int(r["seed"]) for r in rows] == [0, 1]
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["finished"] == 2 and manifest["transitions"] == 8 and "episodes" not in manifest["config"]
    with np.load(out / shard_name(1)) as z:
        assert z["height_before"].shape == z["height_after"].shape == (4, 25, 25)
        assert z["height_before"].dtype == np.float32 and z["action"].shape == (4, 4)
        assert z["target"].shape == (25, 25) and int(z["seed"]) == 1 and str(z["status"]) == "truncated"
        np.testing.assert_array_equal(z["height_before"][1:], z["height_after"][:-1])  # consecutive
        np.testing.assert_array_equal(z["emd_before_mm"][1:], z["emd_after_mm"][:-1])
        assert z["truncated"][-1] and not z["truncated"][:-1].any()
        assert np.all(np.abs(z["action"]) <= 1)
        first = z["height_after"].copy()
    # resume with a larger dataset: the finished episodes are skipped, episode 2 is added
    r = _cli(*args, "episodes=3")
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("skipped (finished earlier)") == 2 and "episode 2 seed 2" in r.stdout
    with np.load(out / shard_name(1)) as z:
        np.testing.assert_array_equal(z["height_after"], first)
    assert len(list(csv.DictReader(open(out / "index.csv")))) == 3
    # another configuration in the same folder is refused
    r = _cli("+task=gather", "planner=max_ot", "backend=push_model", "sweeps=4", f"hydra.run.dir={out}", "episodes=3")
    assert r.returncode == 2 and "different configuration" in r.stderr and "planner" in r.stderr


def test_dataset_transitions_are_the_cli_episode(tmp_path):
    from tests.test_envs import _cli_emds

    write_dataset(_cfg("+task=letter", "planner=ours", "seed=4", "sweeps=6", "episodes=1"), tmp_path / "ds")
    with np.load(tmp_path / "ds" / shard_name(0)) as z:
        emds = [float(z["emd_before_mm"][0]), *map(float, z["emd_after_mm"])]
    assert emds == _cli_emds(tmp_path / "cli", "+task=letter", "planner=ours", "seed=4", "sweeps=6", "backend=push_model")


def test_interrupted_episode_is_redone_and_a_corrupt_shard_too(tmp_path):
    cfg = _cfg("+task=sep2", "planner=diff_map", "sweeps=3", "episodes=2")
    out = tmp_path / "ds"
    write_dataset(cfg, out)
    (out / shard_name(1)).write_bytes(b"not a zip")  # as if cut off while written by something else
    (out / shard_name(0)).unlink()
    manifest = write_dataset(cfg, out)
    assert manifest["finished"] == 2
    with np.load(out / shard_name(1)) as z:
        assert len(z["action"]) == 3


def test_bad_dataset_settings(tmp_path):
    with pytest.raises(ConfigError, match="episodes"):
        write_dataset(_cfg("+task=gather", "episodes=0"), tmp_path)
    with pytest.raises(ConfigError, match="push_model or sim"):
        write_dataset(_cfg("+task=gather", "backend=hardware"), tmp_path)


def test_mistyped_key_names_the_valid_ones(tmp_path):
    r = _cli("+task=gather", "episode=2", "backend=push_model", f"hydra.run.dir={tmp_path / 'ds'}")
    assert r.returncode == 2 and "unknown setting 'episode'" in r.stderr and "episodes" in r.stderr
    assert not (tmp_path / "ds").exists()
