"""The Gymnasium environment sandsim/Shaping-v0 and the planners as policies (sandsim.envs)."""

import csv
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from hydra import initialize_config_dir

from planners.base import PlannerError
from sandsim.envs import ENV_ID, PlannedAction, PlannerPolicy, ShapingEnv, action_to_sweep, compose_config, sweep_to_action
from sandsim.experiment.episode import ConfigError, EpisodeCallback, run

ROOT = Path(__file__).resolve().parent.parent
SMALL_SIM = dict(backend="sim", volume_m3=3e-4)


def _make(**kw):
    return gym.make(ENV_ID, **{"task": "letter", "backend": "push_model", **kw})


def _checked(env):
    """check_env, failing on any warning Gymnasium's checker emits."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    gym_warnings = [str(w.message) for w in caught if "gymnasium" in w.filename or "WARN" in str(w.message)]
    assert not gym_warnings, gym_warnings


class _Recorder(EpisodeCallback):
    def __init__(self):
        self.emd = []

    def on_start(self, episode, initial, target):
        from planners.metrics import emd_mm

        self.emd.append(emd_mm(initial, target))

    def on_step(self, episode, step, sweep, current, row, info):
        self.emd.append(row["emd_mm"])


def _cli_emds(tmp_path, *overrides):
    """The EMD sequence (exact floats) of the CLI's episode function on ``overrides``."""
    cfg = compose_config(["progress=false", "rerun.enabled=false", *overrides])
    rec = _Recorder()
    from sandsim.experiment.episode import build, run_episode

    ep = build(cfg)
    ep.callbacks.append(rec)
    run_episode(ep, tmp_path)
    return rec.emd


def _env_emds(env, planner, seed, steps=None):
    obs, info = env.reset(seed=seed)
    policy = PlannerPolicy(planner, seed=seed, env=env)
    emds = [info["emd_mm"]]
    while steps is None or len(emds) <= steps:
        try:
            action = policy(obs)
        except PlannerError:
            break
        obs, _, terminated, truncated, info = env.step(action)
        emds.append(info["emd_mm"])
        if terminated or truncated:
            break
    return emds


# -- the API ------------------------------------------------------------------------------------------
def test_check_env_push_model():
    env = _make(render_mode="rgb_array")
    _checked(env)
    assert isinstance(env.unwrapped, ShapingEnv)


def test_check_env_sim():
    env = _make(task="gather", sweeps=3, render_mode="rgb_array", **SMALL_SIM)
    _checked(env)
    env.close()


def test_spaces_obs_info_and_render():
    env = _make(render_mode="rgb_array", sweeps=4)
    assert env.action_space == gym.spaces.Box(-1, 1, (4,), np.float64)
    obs, info = env.reset(seed=2)
    assert set(obs) == {"height", "target", "sweeps_left"}
    assert obs["height"].dtype == np.float32 and obs["height"].shape == (25, 25)
    assert obs["target"].dtype == np.float32 and int(obs["sweeps_left"]) == 4
    assert set(info) >= {"emd_mm", "iou", "seed", "step"} and info["seed"] == 2
    base = env.unwrapped
    np.testing.assert_array_equal(obs["height"], base.current.heights_m.astype(np.float32))
    obs, reward, terminated, truncated, info = env.step(np.array([-0.5, -0.5, 0.5, 0.5]))
    assert set(info) >= {"emd_mm", "iou", "sweep_m", "sweep_width_m", "emd_before_mm", "action_clipped",
                         "clipped_steps"}
    np.testing.assert_allclose(info["sweep_m"], [0.125, 0.125, 0.375, 0.375])
    assert info["sweep_width_m"] == 0.07 and info["sweep_blade_height_m"] == 0.0
    assert reward == pytest.approx(info["emd_before_mm"] - info["emd_mm"])
    assert int(obs["sweeps_left"]) == 3 and not terminated and not truncated
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.shape[1] > img.shape[0]
    plain = gym.make(ENV_ID, task="letter", backend="push_model")
    plain.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert plain.render() is None


def test_action_mapping_is_linear_over_the_workspace():
    extent = (0.0, 0.5, 0.0, 0.5)
    s = action_to_sweep([-1, -1, 1, 1], extent, 0.07)
    np.testing.assert_array_equal(s.start_m, [0, 0])
    np.testing.assert_array_equal(s.end_m, [0.5, 0.5])
    s = action_to_sweep([0, 0.5, -0.5, 0], extent, 0.07)
    np.testing.assert_allclose(np.r_[s.start_m, s.end_m], [0.25, 0.375, 0.125, 0.25])
    rng = np.random.default_rng(0)
    for _ in range(100):
        a = rng.uniform(-1, 1, 4)
        np.testing.assert_allclose(sweep_to_action(action_to_sweep(a, extent, 0.07), extent), a, atol=1e-15)


def test_budget_truncates_and_success_terminates():
    env = _make(sweeps=2)
    env.reset(seed=0)
    assert env.step([0, 0, 0.2, 0.2])[3] is False
    _, _, terminated, truncated, _ = env.step([0, 0, 0.2, 0.2])
    assert truncated and not terminated
    with pytest.raises(ResetNeeded):
        env.step([0, 0, 0.2, 0.2])
    env = _make(success_emd_mm=1e6)
    env.reset(seed=0)
    assert env.step([0, 0, 0.2, 0.2])[2] is True


def test_rewards_sum_to_the_emd_removed_or_are_the_negative_emd():
    env = _make(sweeps=5)
    obs, info = env.reset(seed=1)
    e0, total = info["emd_mm"], 0.0
    env.action_space.seed(0)
    for _ in range(5):
        _, r, _, _, info = env.step(env.action_space.sample())
        total += r
    assert total == pytest.approx(e0 - info["emd_mm"])
    env = _make(sweeps=5, reward="negative_emd")
    env.reset(seed=1)
    _, r, _, _, info = env.step([0, 0, 0.3, 0.3])
    assert r == -info["emd_mm"]


def test_bad_actions_raise_and_out_of_range_ones_are_clipped_and_counted():
    env = _make(sweeps=5)
    env.reset(seed=0)
    for bad, words in (([np.nan, 0, 0, 0], "NaN"), ([0, np.inf, 0, 0], "infinite"), (np.zeros(3), r"got shape \(3,\)"),
                       (np.zeros((2, 4)), "vector env"), ("abc", "4 numbers")):
        with pytest.raises(ValueError, match=words):
            env.step(bad)
    _, _, _, _, info = env.step([2.0, -3.0, 0.5, 0.5])
    assert info["action_clipped"] == 2 and info["clipped_steps"] == 1
    np.testing.assert_allclose(info["sweep_m"], [0.5, 0.0, 0.375, 0.375])
    _, _, _, _, info = env.step([0.1, -0.3, 0.5, 0.5])
    assert info["action_clipped"] == 0 and info["clipped_steps"] == 1
    with pytest.raises(ResetNeeded):
        _make().unwrapped.step([0, 0, 0, 0])


def test_bad_keyword_arguments_name_the_valid_ones():
    with pytest.raises(TypeError, match="sweps.*Valid.*sweeps.*task.*reward"):
        ShapingEnv(task="letter", backend="push_model", sweps=3)
    with pytest.raises(ConfigError, match="letter_E|Valid keys there: .*letter"):
        ShapingEnv(task="letter", backend="push_model", **{"task.leter": "A"})
    with pytest.raises(ConfigError, match="gather.*letter"):
        ShapingEnv(task="leter", backend="push_model")
    with pytest.raises(ConfigError, match="diff_map.*max_ot.*ours"):
        ShapingEnv(task="letter", backend="push_model", planner="ourz")
    with pytest.raises(ConfigError, match="tasks: gather"):
        ShapingEnv(backend="push_model")
    with pytest.raises(ConfigError, match="push_model or sim"):
        ShapingEnv(task="letter", backend="hardware")
    with pytest.raises(ConfigError, match="emd_decrease, negative_emd"):
        ShapingEnv(task="letter", backend="push_model", reward="emd")
    with pytest.raises(ConfigError, match="rgb_array"):
        ShapingEnv(task="letter", backend="push_model", render_mode="human")
    with pytest.raises(ConfigError, match="volume_m3"):
        ShapingEnv(task="letter", backend="push_model", volume_m3=-1.0)
    with pytest.raises(ConfigError, match="at least one sweep"):
        ShapingEnv(task="letter", backend="push_model", sweeps=0)
    with pytest.raises(ConfigError, match="n_samples"):
        PlannerPolicy("ours", n_sample=3)


def test_settings_overrides_and_dotted_keys_compose_like_the_cli():
    a = ShapingEnv(task="letter", backend="push_model", sweeps=7, init="blob4", **{"task.letter": "A"})
    b = ShapingEnv(overrides=["+task=letter", "backend=push_model", "sweeps=7", "init=blob4", "task.letter=A"])
    assert a.cfg == b.cfg and a.sweeps == 7 and a.cfg.task.name == "letter_A"
    assert ShapingEnv(task="gather", backend="push_model", init="uniform").sweeps == 50  # the CLI's budgets
    c = ShapingEnv(task="gather", backend="push_model", workspace={"resolution_m": 0.05})
    assert c.observation_space["height"].shape == (10, 10)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):  # inside a Hydra app
        assert ShapingEnv(task="gather", backend="push_model").cfg.task.name == "gather"
        from hydra.core.global_hydra import GlobalHydra

        assert GlobalHydra.instance().is_initialized()


# -- seeds and the CLI ----------------------------------------------------------------------------------
def test_reset_seed_reproduces_the_initial_state_and_target():
    env = _make(task="sep2")
    o1, i1 = env.reset(seed=7)
    env.step(env.action_space.sample())
    o2, i2 = env.reset(seed=7)
    o3, _ = env.reset(seed=8)
    for k in ("height", "target"):
        np.testing.assert_array_equal(o1[k], o2[k])
    assert i1 == i2 and not np.array_equal(o1["target"], o3["target"])
    # the first reset() of an env made with seed= is reset(seed=that), then the generator's seeds follow
    e = _make(task="sep2", seed=7)
    o4, i4 = e.reset()
    np.testing.assert_array_equal(o4["height"], o1["height"])
    assert i4["seed"] == 7
    env.reset(seed=7)
    assert e.reset()[1]["seed"] == env.reset()[1]["seed"]


def test_unseeded_resets_follow_gymnasiums_rule():
    env = _make()
    env.reset(seed=3)
    s1 = env.reset()[1]["seed"]
    env.reset(seed=3)
    assert env.reset()[1]["seed"] == s1
    assert env.reset()[1]["seed"] != s1


@pytest.mark.parametrize("task,init,planner,seed", [("letter", "blob1", "ours", 0), ("gather", "uniform", "ours", 3),
                                                    ("sep2", "blob1", "ours_paper", 1), ("sep4", "blob4", "max_ot", 1),
                                                    ("sep2", "blob1", "diff_map", 0)])
def test_planner_policy_replays_the_cli_episode_step_for_step(tmp_path, task, init, planner, seed):
    overrides = [f"+task={task}", f"init={init}", f"planner={planner}", f"seed={seed}", "backend=push_model"]
    cli = _cli_emds(tmp_path, *overrides)
    env = gym.make(ENV_ID, overrides=overrides, success_emd_mm=0.0)
    assert _env_emds(env, planner, seed) == cli  # exactly, every step


def test_planner_policy_replays_an_adapting_planner(tmp_path):
    """LOOKAHEAD fits its sweep model to what each sweep did: the policy shows it the same maps."""
    overrides = ["+task=gather", "init=uniform", "planner=lookahead", "seed=0", "sweeps=8", "backend=push_model",
                 "planner.n_candidates=8", "planner.n_excess_candidates=2"]
    cli = _cli_emds(tmp_path, *overrides)
    env = gym.make(ENV_ID, overrides=overrides, success_emd_mm=0.0)
    assert _env_emds(env, None, 0) == cli


def test_planner_policy_replays_a_grading_episode(tmp_path):
    """On +task=level the planner knows the task grades (Planner.set_task, as the CLI's episode does):
    OURS's carry-through and its grading weight act, and the policy replays the CLI step for step."""
    overrides = ["+task=level", "init=blob4", "planner=ours", "seed=0", "sweeps=6", "backend=push_model"]
    cli = _cli_emds(tmp_path, *overrides)
    env = gym.make(ENV_ID, overrides=overrides, success_emd_mm=0.0)
    assert _env_emds(env, None, 0) == cli


def test_planner_policy_replays_python_m_sandsim(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "sandsim", "+task=letter", "planner=ours", "backend=push_model",
                        "seed=2", "sweeps=12", "rerun.enabled=false", f"hydra.run.dir={out}"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    cli = [float(row["emd_mm"]) for row in csv.DictReader(open(out / "metrics.csv"))]
    env = _make(sweeps=12, seed=2)
    assert [round(e, 9) for e in _env_emds(env, "ours", 2)] == cli  # metrics.csv holds 9 decimals


def test_planner_policy_defaults_and_float32_observations():
    env = _make(planner="max_ot", sweeps=3)
    obs, _ = env.reset(seed=0)
    policy = PlannerPolicy(env=env, seed=0)  # the environment's planner
    assert policy.planner.name == "max_ot"
    action = policy(obs)
    assert isinstance(action, PlannedAction) and action.sweep == policy.last_sweep
    assert action.dtype == np.float64 and action.shape == (4,) and np.all(np.abs(action) <= 1)
    assert np.clip(action, -1, 1).sweep is None  # derived arrays carry no sweep
    env.step(action)
    resets = []
    policy.planner.reset = lambda: resets.append(1)
    obs, _ = env.reset(seed=1)                 # a new episode with the same policy
    action = policy(obs)
    assert resets == [1]                       # Planner.reset, as the CLI's episode calls it
    obs, *_ = env.step(action)
    policy(obs)
    assert resets == [1]                       # not within an episode
    plain = PlannerPolicy("ours", seed=0)  # no env: from the float32 observation on the default grid
    assert env.action_space.contains(np.asarray(plain(obs)))
    with pytest.raises(ValueError, match="one policy per environment"):
        plain({"height": np.zeros((2, 25, 25), np.float32), "target": np.zeros((2, 25, 25), np.float32)})
    with pytest.raises(TypeError, match="env="):
        PlannerPolicy()
    venv = gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="sync", task="letter", backend="push_model")
    with pytest.raises(TypeError, match="one policy per environment"):
        PlannerPolicy("ours", env=venv)


def test_sim_planner_policy_matches_the_cli(tmp_path):
    overrides = ["+task=gather", "planner=ours", "seed=1", "sweeps=2", "backend=sim", "volume_m3=3e-4"]
    cli = _cli_emds(tmp_path, *overrides)
    env = gym.make(ENV_ID, overrides=overrides)
    emds = _env_emds(env, "ours", 1)
    env.close()
    assert len(emds) == len(cli) == 3
    assert abs(emds[-1] - cli[-1]) <= 0.5
    assert emds[0] == cli[0]  # the same settled initial state


# -- vector environments ------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_push_model(mode):
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, task="gather", backend="push_model", sweeps=3)
    try:
        obs, info = envs.reset(seed=5)
        assert obs["height"].shape == (2, 25, 25) and list(info["seed"]) == [5, 6]
        single = _make(task="gather", sweeps=3)
        for k in range(2):
            o, i = single.reset(seed=5 + k)
            np.testing.assert_array_equal(obs["target"][k], o["target"])
            assert info["emd_mm"][k] == i["emd_mm"]
        actions = np.array([[-0.5, -0.5, 0.5, 0.5], [0.5, 0.5, -0.5, -0.5]])
        for step in range(3):
            obs, reward, terminated, truncated, info = envs.step(actions)
        assert truncated.all() and reward.shape == (2,)
        obs, reward, terminated, truncated, info = envs.step(actions)  # next-step autoreset
        assert list(obs["sweeps_left"]) == [3, 3]
    finally:
        envs.close()


def test_make_vec_async_sim():
    # spawn: a forked child cannot run Taichi once this test process has started it (it would hang;
    # the environment says so), and earlier tests in this worker may have
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async", vector_kwargs={"context": "spawn"},
                        task="gather", sweeps=2, **SMALL_SIM)
    try:
        obs, info = envs.reset(seed=1)
        assert obs["height"].shape == (2, 25, 25) and (info["emd_mm"] > 0).all()
        obs, reward, terminated, truncated, info = envs.step(np.array([[-0.5, -0.5, 0.5, 0.5]] * 2))
        assert np.isfinite(reward).all() and (info["lost_volume_m3"] == 0).all()
    finally:
        envs.close()


def test_level_task_grades_in_the_environment_as_in_episodes():
    env = _make(task="level", sweeps=2)
    env.reset(seed=0)
    plane_m = env.unwrapped.target.heights_m.max()
    _, _, _, _, info = env.step(np.array([-0.5, 0.0, 0.5, 0.0]))
    assert info["sweep_blade_height_m"] == pytest.approx(plane_m) and plane_m > 0
