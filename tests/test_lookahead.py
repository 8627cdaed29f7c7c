"""The adaptive sweep model (planners.sweep_model) and the LOOKAHEAD planner (planners.lookahead)."""

import numpy as np
import pytest

from planners import Grid, HeightMap, LookaheadPlanner, OursPlanner, Sweep, emd_mm, push
from planners.heightmap import keep_blade_inside
from planners.sweep_model import DEFAULT_GRID, WEDGE_GRID, SweepModel, SweepModelParams, relax

GRID = Grid.for_workspace()
CONF = __import__("pathlib").Path(__file__).resolve().parent.parent / "conf"


def shipped_ours(**settings) -> OursPlanner:
    """planner=ours's OURS (conf/planner/ours.yaml) as planner=lookahead builds on it: the paper's proxy
    score and no learned pick (conf/planner/lookahead.yaml's ``ours.proxy`` and ``ours.model_pick``)."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    return instantiate(OmegaConf.merge(OmegaConf.load(CONF / "planner" / "ours.yaml"), {"proxy": "paper", "model_pick": 0},
                                       settings))


def _blobs(rng, n=3):
    x, y = np.meshgrid(*GRID.axes_m(), indexing="ij")
    h = np.zeros(GRID.shape)
    for _ in range(n):
        cx, cy = rng.uniform(0.1, 0.4, 2)
        h += np.maximum(0.0, 0.04 - 0.5 * np.hypot(x - cx, y - cy))
    return HeightMap(h, GRID)


def _sweep(rng):
    a = rng.uniform(0.08, 0.42, 2)
    b = rng.uniform(0.08, 0.42, 2)
    while np.linalg.norm(b - a) < 0.1:
        b = rng.uniform(0.08, 0.42, 2)
    return Sweep(a, b)


def _transitions(true: SweepModelParams, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    model = SweepModel()
    out = []
    for _ in range(n):
        before, sweep = _blobs(rng), _sweep(rng)
        out.append((before, sweep, model.predict(before, sweep, true)))
    return out


def test_prediction_conserves_volume_and_the_zero_model_is_the_push_model():
    rng = np.random.default_rng(3)
    model = SweepModel()
    for params in (SweepModelParams(), SweepModelParams(0.001, 5.0, 30.0, 0.02), SweepModelParams(0.0005, 1.0, 20.0)):
        for _ in range(5):
            hm, sw = _blobs(rng), _sweep(rng)
            pred = model.predict(hm, sw, params)
            assert pred.volume_m3 == pytest.approx(hm.volume_m3, rel=1e-12)
            assert pred.heights_m.min() >= 0
    hm, sw = _blobs(rng), _sweep(rng)
    np.testing.assert_allclose(model.predict(hm, sw, SweepModelParams()).heights_m, push(hm, sw).heights_m)


def test_relaxation_bounds_every_slope():
    h = np.zeros((11, 11))
    h[5, 5] = 0.2
    out = relax(h, 0.02, 30.0)
    limit = np.tan(np.radians(30.0)) * 0.02
    assert out.sum() == pytest.approx(h.sum())
    assert np.abs(np.diff(out, axis=0)).max() <= limit + 2e-4
    assert np.abs(np.diff(out, axis=1)).max() <= limit + 2e-4
    np.testing.assert_array_equal(relax(h, 0.02, 90.0), h)


@pytest.mark.parametrize("true", [SweepModelParams(0.0005, 2.5, 33.0, 0.0), SweepModelParams(0.001, 10.0, 27.0, 0.02),
                                  SweepModelParams(0.0, 0.0, 90.0, 0.0)])
def test_fit_recovers_parameters_on_the_grid(true):
    model = SweepModel()
    for before, sweep, after in _transitions(true, 6):
        model.observe(before, sweep, after)
    assert model.params == true and model.n_observed == 6


def test_fit_recovers_parameters_off_the_grid_within_one_grid_step():
    """Stated tolerance: each fitted value is a grid neighbour of the true one."""
    true = SweepModelParams(0.0007, 3.5, 36.0, 0.0)
    model = SweepModel()
    for before, sweep, after in _transitions(true, 10, seed=1):
        model.observe(before, sweep, after)
    for key, value in (("residue_m", 0.0007), ("spill_per_m", 3.5), ("repose_deg", 36.0)):
        grid = np.array(DEFAULT_GRID[key])
        lo, hi = grid[grid <= value].max(), grid[grid >= value].min()
        assert lo <= getattr(model.params, key) <= hi, (key, model.params)


def test_memory_forgets_old_observations():
    model = SweepModel(memory=3)
    for b, s, a in _transitions(SweepModelParams(0.002, 10.0, 20.0, 0.02), 3, seed=2):
        model.observe(b, s, a)
    for b, s, a in _transitions(SweepModelParams(0.0, 0.0, 90.0, 0.0), 3, seed=3):
        model.observe(b, s, a)
    assert model.params == SweepModelParams(0.0, 0.0, 90.0, 0.0)
    model.reset()
    assert model.params == model.prior and model.n_observed == 0


def _disagreeing_case():
    x, y = np.meshgrid(*GRID.axes_m(), indexing="ij")
    cur = HeightMap(np.where((np.abs(x - 0.15) < 0.06) & (np.abs(y - 0.25) < 0.06), 0.02, 0.0), GRID)
    tgt = HeightMap(np.where((x - 0.38) ** 2 + (y - 0.25) ** 2 < 0.07 ** 2, 0.01, 0.0), GRID)
    return cur, tgt


def test_lookahead_picks_the_lowest_predicted_emd_where_the_proxy_score_disagrees():
    cur, tgt = _disagreeing_case()
    prior = dict(residue_m=0.0, spill_per_m=5.0, repose_deg=33.0)
    p = LookaheadPlanner(shipped_ours(), n_excess_candidates=0, adaptive=False, prior=prior, margin_mm=0.0)
    sweep = p(cur, tgt, np.random.default_rng(0))
    info = p.last_info
    proxy_best, chosen = int(np.argmax(info["scores"])), info["best"]
    assert chosen != proxy_best
    # the predicted EMDs are what the model predicts, and the chosen sweep has the lowest
    model = SweepModel(prior=SweepModelParams(**prior), adaptive=False)
    for k in (proxy_best, chosen):
        s = Sweep(info["candidate_starts_m"][k], info["candidate_ends_m"][k])
        assert info["predicted_emd_mm"][k] == pytest.approx(emd_mm(model.predict(cur, s), tgt), rel=1e-9)
    assert info["predicted_emd_mm"][chosen] == info["predicted_emd_mm"].min()
    assert info["predicted_emd_mm"][chosen] < info["predicted_emd_mm"][proxy_best] - 10.0
    np.testing.assert_allclose(sweep.start_m, info["candidate_starts_m"][chosen])
    # OURS, seeded alike, sweeps its proxy-best candidate instead
    o = shipped_ours()(cur, tgt, np.random.default_rng(0))
    np.testing.assert_allclose(o.end_m, info["candidate_ends_m"][proxy_best])


def test_margin_keeps_the_proxy_best_sweep_unless_the_predicted_gain_exceeds_it():
    cur, tgt = _disagreeing_case()
    prior = dict(residue_m=0.0, spill_per_m=5.0, repose_deg=33.0)
    big = LookaheadPlanner(shipped_ours(), n_excess_candidates=0, adaptive=False, prior=prior, margin_mm=1000.0)
    big(cur, tgt, np.random.default_rng(0))
    assert big.last_info["best"] == int(np.argmax(big.last_info["scores"])) == 0
    auto = LookaheadPlanner(shipped_ours(), n_excess_candidates=0, adaptive=False, prior=prior)
    assert auto.margin == 0.0                        # no executed sweep seen yet
    sweep = auto(cur, tgt, np.random.default_rng(0))
    after = auto.model.predict(cur, sweep)           # a world that behaves like the model: error 0
    auto.observe(cur, sweep, after)
    assert auto.errors_mm[-1] == pytest.approx(0.0, abs=1e-9) and auto.margin == pytest.approx(0.0, abs=1e-9)
    auto.observe(cur, sweep, cur)                    # nothing moved: the model was wrong by its predicted change
    assert auto.margin == pytest.approx(0.5 * emd_mm(after, cur), rel=1e-6)


def test_lookahead_is_deterministic_and_horizon_two_plans():
    cur, tgt = _disagreeing_case()
    a = LookaheadPlanner()(cur, tgt, np.random.default_rng(4))
    b = LookaheadPlanner()(cur, tgt, np.random.default_rng(4))
    assert a == b
    two = LookaheadPlanner(horizon=2, beam=2, n_candidates=10, n_excess_candidates=4)
    s = two(cur, tgt, np.random.default_rng(4))
    assert s.length_m > 0 and two.last_info["predicted_emd_mm"].size >= 1


@pytest.mark.parametrize("kwargs, setting", [
    ({"n_candidates": 0}, "planner.n_candidates"), ({"n_excess_candidates": -1}, "planner.n_excess_candidates"),
    ({"horizon": 3}, "planner.horizon"), ({"beam": 0}, "planner.beam"), ({"memory": 0}, "planner.memory"),
    ({"adaptive": "yes"}, "planner.adaptive"), ({"prior": {"stickiness": 1}}, "planner.prior"),
    ({"prior": {"residue_m": -0.001}}, "residue_m"), ({"prior": {"repose_deg": 0}}, "repose_deg"),
    ({"n_candidates": 2.5}, "planner.n_candidates"), ({"ours": {"n_samples": 5}}, "planner.ours"),
    ({"margin_mm": -1}, "planner.margin_mm"), ({"margin_mm": "big"}, "planner.margin_mm"),
    ({"trap_weight": -1}, "planner.trap_weight"), ({"wall_band_m": "wide"}, "planner.wall_band_m"),
    ({"prior": {"wall_keep": 2.0}}, "wall_keep"), ({"prior": {"spill_out_m": -0.01}}, "spill_out_m"),
    ({"prior": {"keep_off_m": -0.01}}, "keep_off_m"), ({"heap": "cone"}, "planner.heap"),
    ({"heap": ["wedge"]}, "planner.heap"), ({"prior": {"wedge": "yes"}}, "wedge"),
])
def test_bad_options_name_the_setting(kwargs, setting):
    with pytest.raises(ValueError, match=setting.replace(".", r"\.")):
        LookaheadPlanner(**kwargs)


@pytest.mark.parametrize("key", ["n_samples", "ot_mode", "alpha_minus", "back_offsets_m", "solver", "width_m"])
def test_ourss_settings_go_with_its_ours_and_a_flat_one_names_the_new_key(key):
    with pytest.raises(ValueError, match=rf"planner\.{key} is a setting of LOOKAHEAD's OURS: set planner\.ours\.{key}"):
        LookaheadPlanner(**{key: 1})
    with pytest.raises(TypeError, match="unexpected keyword argument 'nosuch'"):
        LookaheadPlanner(nosuch=1)
    with pytest.raises(ValueError, match="mode"):
        LookaheadPlanner(OursPlanner(ot_mode="half"))


def test_lookahead_takes_its_candidates_blade_and_workspace_from_its_ours():
    cur, tgt = _disagreeing_case()
    ours = shipped_ours(width_m=0.05, n_samples=4)
    p = LookaheadPlanner(ours, n_excess_candidates=0, adaptive=False, margin_mm=1000.0)
    assert p.ours is ours and p.width_m == 0.05 and p.workspace_m is None
    sweep = p(cur, tgt, np.random.default_rng(3))
    # OURS's candidate set for the same draws: LOOKAHEAD keeps its n_candidates best, proxy-best first
    cands = ours.candidate_set(cur, tgt, np.random.default_rng(3), score=False)
    scored = ours.candidate_set(cur, tgt, np.random.default_rng(3))
    assert len(cands) == len(scored) and cands.scores is None and scored.scores.shape == (len(scored),)
    best = int(np.argmax(scored.scores))
    np.testing.assert_allclose([sweep.start_m, sweep.end_m], [scored.starts_m[best], scored.ends_m[best]])
    assert sweep.width_m == 0.05 and p.last_info["scores"][0] == pytest.approx(scored.scores[best], rel=1e-12)
    assert ours(cur, tgt, np.random.default_rng(3)) == Sweep(scored.starts_m[best], scored.ends_m[best], 0.05,
                                                            meta={"score": float(scored.scores[best]),
                                                                  "n_candidates": len(scored)})
    ws = (0.05, 0.45, 0.05, 0.45)
    assert LookaheadPlanner(OursPlanner(workspace_m=ws)).workspace_m == ws


def test_set_task_reaches_lookaheads_ours_and_its_carry_through_is_ourss():
    """The task's blade rule reaches LOOKAHEAD's OURS (its proxy weight); LOOKAHEAD's chosen grading
    sweep is carried on exactly when its OURS carries its own (planner=lookahead: off)."""
    from sandsim.tasks import Level

    grid = Grid.for_workspace((0.5, 0.5), 0.02)
    h = np.full(grid.shape, 0.004)
    h[3:5, 10:14] = 0.02
    h[5:15, 10:14] = 0.0
    h *= 0.004 * grid.n_cells / h.sum()
    cur, task = HeightMap(h, grid), Level()
    tgt = task.target(cur, np.random.default_rng(0))
    plans = {}
    for carry in (False, True):
        p = LookaheadPlanner(shipped_ours(carry_through=carry, back_offsets_m=[0.0]), n_excess_candidates=0,
                             adaptive=False, margin_mm=1000.0)
        p.set_task(True, task.blade_height_m)
        assert p.grading and p.ours.grading and p.ours.blade_for == task.blade_height_m
        assert p.ours.overshoot_weight == p.ours.alpha_minus_grade
        plans[carry] = p(cur, tgt, np.random.default_rng(0))
    assert "carried_m" not in plans[False].meta and plans[True].meta["carried_m"] > 0
    np.testing.assert_array_equal(plans[False].start_m, plans[True].start_m)
    p.set_task(False, task.blade_height_m)
    assert not p.grading and not p.ours.grading and p.blade_for is None and p.ours.blade_for is None


def test_the_config_builds_lookahead_on_planner_ours_and_refuses_the_flat_keys_naming_the_new_one():
    from sandsim.experiment.cli_checks import compose_command_line
    from sandsim.experiment.episode import build, check_config

    cfg, msg = compose_command_line(["+task=gather", "planner=lookahead", "backend=push_model",
                                     "planner.ours.n_samples=7"])
    assert msg is None
    ours_yaml = __import__("omegaconf").OmegaConf.load(CONF / "planner" / "ours.yaml")
    own = ("n_samples", "carry_through", "proxy", "model_pick")   # the keys lookahead.yaml sets for its OURS
    assert {k: v for k, v in cfg.planner.ours.items() if k not in own} == \
        {k: v for k, v in ours_yaml.items() if k not in own}   # one set of defaults
    assert cfg.planner.ours.carry_through is False and cfg.planner.ours.proxy == "paper"
    assert cfg.planner.ours.model_pick == 0
    ep = build(cfg)
    assert isinstance(ep.planner.ours, OursPlanner) and ep.planner.ours.n_samples == 7 and ep.planner.width_m == 0.07
    for key in ("n_samples", "width_m", "solver"):
        _, msg = compose_command_line(["+task=gather", "planner=lookahead", f"planner.{key}=1"])
        assert f"it is planner.ours.{key} (write planner.ours.{key}=...)" in msg and "\n" not in msg
    cfg, msg = compose_command_line(["+task=gather", "planner=lookahead", "planner@planner.ours=ours_paper"])
    assert msg is None and cfg.planner.ours.name == "ours_paper" and cfg.planner.ours.ot_mode == "full"
    from sandsim.experiment.episode import ConfigError

    for override, needle in (("planner.ours.n_samples=2.5", "planner.ours.n_samples=2.5 must be an integer"),
                             ("planner.ours.n_samples=0", "planner.ours.n_samples must be at least 1"),
                             ("+planner.ours.nosuch=1", "planner.ours.nosuch is not a setting of planner.ours")):
        cfg, _ = compose_command_line(["+task=gather", "planner=lookahead", "backend=push_model", override])
        with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
            check_config(cfg)
            build(cfg)


def test_the_episode_shows_every_executed_sweep_to_the_planner(tmp_path):
    from hydra import compose, initialize_config_dir

    from sandsim.experiment.episode import build, run_episode

    conf = str((__import__("pathlib").Path(__file__).resolve().parent.parent / "conf"))
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+task=gather", "backend=push_model", "sweeps=3",
                                                       "planner=lookahead", "progress=false"])
    ep = build(cfg)
    seen = []
    real = ep.planner.observe
    ep.planner.observe = lambda b, s, a: (seen.append((b, s, a)), real(b, s, a))
    summary = run_episode(ep, tmp_path)
    assert len(seen) == summary["sweeps_done"] == 3
    for (b, s, a), (b2, _, _) in zip(seen, seen[1:]):
        assert b2 is a                                    # the next sweep starts from what was observed
    assert all(push(b, s).heights_m.tolist() == a.heights_m.tolist() for b, s, a in seen)  # push world
    assert ep.planner.model.params == SweepModelParams(0.0, 0.0, 90.0, 0.0)  # it learned the push model


def test_fit_recovers_the_wall_and_spill_distance_parameters():
    """Sweeps that run beside and into the walls: ``keep_off_m`` and ``spill_out_m`` are found exactly."""
    true = SweepModelParams(0.0005, 5.0, 33.0, 0.02, spill_out_m=0.02, keep_off_m=0.0125)
    rng = np.random.default_rng(5)
    model = SweepModel(grid={**DEFAULT_GRID, "spill_out_m": (0.0, 0.01, 0.02), "keep_off_m": (None, 0.0, 0.0125)})
    x, y = np.meshgrid(*GRID.axes_m(), indexing="ij")
    for _ in range(6):
        h = np.where(rng.uniform(size=GRID.shape) < 0.5, 0.004, 0.002) * (1 + 0 * x)
        side = rng.uniform(0.0, 0.1)         # planned this far from the wall x = 0.5 (executed >= 4.75 cm)
        a = np.array([0.5 - side, rng.uniform(0.0, 0.1)])
        b = np.array([0.5 - side, rng.uniform(0.3, 0.45)])
        before, sweep = HeightMap(h, GRID), Sweep(a, b)
        model.observe(before, sweep, model.predict(before, sweep, true))
        wall = Sweep(np.array([rng.uniform(0.1, 0.4), 0.0]), np.array([rng.uniform(0.1, 0.4), 0.3]))
        model.observe(before, wall, model.predict(before, wall, true))
    assert model.params == true


def test_the_model_predicts_the_sweep_as_a_blade_kept_off_the_walls_executes_it():
    """With ``keep_off_m`` a sweep planned along a wall is predicted where the simulator runs it
    (:func:`planners.heightmap.keep_blade_inside`, the same function :func:`sandsim.world.sim.scene.sweep_tool_path`
    uses): its footprint ``keep_off_m`` inside the wall."""
    from sandsim.world.sim.scene import SpatulaParams, sweep_tool_path

    h = np.full(GRID.shape, 0.003)
    hm = HeightMap(h, GRID)
    planned = Sweep(np.array([0.49, 0.05]), np.array([0.49, 0.35]))          # along the wall x = 0.5
    a, b = keep_blade_inside(planned.start_m, planned.end_m, planned.width_m, GRID.extent_m, 0.0125)
    np.testing.assert_allclose(a, [0.5 - 0.035 - 0.0125, 0.05])
    np.testing.assert_allclose(b, [0.5 - 0.035 - 0.0125, 0.35])
    model = SweepModel()
    kept = model.predict(hm, planned, SweepModelParams(keep_off_m=0.0125)).heights_m
    np.testing.assert_array_equal(kept, model.predict(hm, Sweep(a, b), SweepModelParams()).heights_m)
    assert kept[24, 10] == pytest.approx(0.003)        # the wall cells are left alone
    assert model.predict(hm, planned, SweepModelParams()).heights_m[24, 10] == 0.0
    # the simulator's tool path clamps the same way (plus half the blade's thickness along the sweep)
    _, pos, _ = sweep_tool_path(planned, SpatulaParams(thickness_m=0.0), 0.0, GRID.extent_m, keep_off_m=0.0125)
    np.testing.assert_allclose(pos[1, :2], a)
    np.testing.assert_allclose(pos[2, :2], b)


def test_side_spill_lands_along_the_way_by_the_exponential_law():
    """One cell's load, swept 0.4 m at ``spill_per_m = 10``: the spilled mass beside the blade is centred
    near the truncated exponential's mean distance ``1/k - L e^{-kL} / (1 - e^{-kL})`` (9.3 cm) from
    where it was picked up, not halfway along the rest of the sweep (20 cm)."""
    h = np.zeros(GRID.shape)
    h[5, 12] = 0.01                                    # at x = 0.11, y = 0.25
    hm = HeightMap(h, GRID)
    sweep = Sweep(np.array([0.1, 0.25]), np.array([0.5, 0.25]))
    pred = SweepModel().predict(hm, sweep, SweepModelParams(spill_per_m=10.0, spill_out_m=0.0)).heights_m
    x = GRID.axes_m()[0]
    beside = pred[:, [10, 14]].sum(axis=1)             # 4.5 cm either side: just outside the blade
    assert beside.sum() == pytest.approx(0.01 * (1 - np.exp(-10 * 0.39)), rel=1e-9)
    k, dist = 10.0, 0.39
    mean = 1 / k - dist * np.exp(-k * dist) / (1 - np.exp(-k * dist))
    assert abs((beside @ x) / beside.sum() - (0.11 + mean)) < 0.02


def test_a_blade_kept_off_the_walls_leaves_the_wall_cells_alone():
    h = np.full(GRID.shape, 0.003)
    hm = HeightMap(h, GRID)
    sweep = Sweep(np.array([0.25, 0.0]), np.array([0.25, 0.3]))      # from the wall y = 0
    model = SweepModel()
    keep = model.predict(hm, sweep, SweepModelParams(wall_keep=1.0)).heights_m
    free = model.predict(hm, sweep, SweepModelParams()).heights_m
    assert keep[12, 0] == pytest.approx(0.003) and free[12, 0] == 0.0
    assert keep.sum() == pytest.approx(h.sum()) and free.sum() == pytest.approx(h.sum())


def test_the_wall_band_term_prices_new_material_against_the_walls_by_its_distance_to_the_target():
    x, y = np.meshgrid(*GRID.axes_m(), indexing="ij")
    tgt = HeightMap(np.where((np.abs(x - 0.25) < 0.03) & (np.abs(y - 0.25) < 0.03), 0.01, 0.0), GRID)
    cur_h = np.full(GRID.shape, 0.002)
    cur = HeightMap(cur_h, GRID)
    p = LookaheadPlanner(trap_weight=2.0)
    trap = p._trap_cost(cur, tgt)
    assert trap(cur) == 0.0
    moved = cur_h.copy()
    moved[12, 12] -= 0.001                          # from the middle into the wall cell (24, 12)
    moved[24, 12] += 0.001
    share = 0.001 / cur_h.sum()
    dist_mm = 1000 * (GRID.axes_m()[0][24] - GRID.axes_m()[0][13])   # nearest filled cell: (13, 12)
    assert trap(HeightMap(moved, GRID)) == pytest.approx(2.0 * share * dist_mm, rel=1e-9)
    inward = cur_h.copy()                            # material leaving the band costs nothing
    inward[24, 12] -= 0.001
    inward[12, 12] += 0.001
    assert trap(HeightMap(inward, GRID)) == 0.0
    assert LookaheadPlanner(trap_weight=0.0)._trap_cost(cur, tgt)(HeightMap(moved, GRID)) == 0.0


@pytest.mark.parametrize("bundle, task, init, sweeps", [("gather_uniform", "gather", "uniform", 50),
                                                        ("gather_blob4", "gather", "blob4", 50),
                                                        ("sep2_blob1", "sep2", "blob1", 30),
                                                        ("sep4_uniform", "sep4", "uniform", 50)])
def test_the_study_bundles_compose_the_issues_tasks_with_the_papers_budgets(bundle, task, init, sweeps):
    from hydra import compose, initialize_config_dir

    from sandsim.experiment.episode import build

    conf = str((__import__("pathlib").Path(__file__).resolve().parent.parent / "conf"))
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"+la_task={bundle}", "planner=lookahead",
                                                       "backend=push_model", "progress=false"])
    assert (cfg.task.name, cfg.init.name) == (task, init)
    assert build(cfg).sweeps == sweeps


def test_the_fit_shares_deposits_without_changing_a_misfit():
    """``misfits`` builds one deposit per parameter set up to ``repose_deg``; each value must equal the
    L1 misfit of a prediction made on its own, to the last bit."""
    model = SweepModel()
    for before, sweep, after in _transitions(SweepModelParams(0.0005, 5.0, 33.0, 0.02, wall_keep=1.0), 2, seed=7):
        direct = np.array([np.abs(model.predict(before, sweep, c).normalised() - after.normalised()).sum()
                           for c in model.candidates])
        np.testing.assert_array_equal(model.misfits(before, sweep, after), direct)


def test_the_ranking_benchmark_executes_the_proxy_best_the_predicted_best_and_the_chosen_candidate():
    from benchmarks.lookahead import bench_ranking as mod

    value = np.array([5.0, 3.0, 9.0, 1.0, 7.0, 2.0])
    picks = mod._pick(value, chosen=4, n=4)
    assert picks[:3] == [0, 3, 4] and len(picks) == 4 and len(set(picks)) == 4
    assert sorted(mod._pick(value, chosen=0, n=10)) == list(range(6))     # all of them, each once
    with pytest.raises(SystemExit):
        mod.main(["--n", "2"])


def test_a_wedge_lands_the_load_ahead_of_the_blade_as_its_volume_and_angle_demand():
    """With ``wedge`` the arriving load is a triangle ahead of the blade's face, length
    ``l = sqrt(2 V / (w tan(repose)))``: its mass centroid lies ``l / 3`` beyond the end line (three
    quantile pieces: 0.324 l), where the end-line deposit has it at 0; volume is conserved; at 90 deg
    there is no wedge."""
    h = np.zeros(GRID.shape)
    h[5:20, 10:15] = 0.004                                     # a 4 mm layer, 30 cm x 10 cm
    before = HeightMap(h, GRID)
    sweep = Sweep(np.array([0.09, 0.25]), np.array([0.33, 0.25]), 0.07)
    model = SweepModel()
    geom = model._geometry(before, sweep)
    flat = SweepModelParams(repose_deg=33.0)
    wedge = SweepModelParams(repose_deg=33.0, wedge=True)
    xy = GRID.centres_m()
    arrived = geom["m"].sum()                                   # no residue, no spill: all of it arrives
    length = np.sqrt(2 * arrived * GRID.resolution_m ** 2 / 0.07 / np.tan(np.radians(33.0)))
    assert 0.04 < length < 0.08                                 # a load that matters at 2 cm cells

    def centroid_ahead(p):
        d = model._deposit(geom, p)
        moved = d - np.where(geom["moving"], 0.0, geom["h"])    # what landed (the untouched cells taken out)
        assert np.isclose(d.sum(), h.sum())
        return float(((xy[:, 0] - 0.33) * moved).sum() / moved.sum())

    shift = centroid_ahead(wedge) - centroid_ahead(flat)
    assert abs(shift - 0.324 * length) < GRID.resolution_m / 2
    steep = SweepModelParams(repose_deg=90.0, wedge=True)
    np.testing.assert_array_equal(model._deposit(geom, steep), model._deposit(geom, SweepModelParams()))


def test_the_wedge_grid_is_opt_in_and_its_fit_shares_deposits_without_changing_a_misfit():
    assert LookaheadPlanner().model.grid["wedge"] == (False,)
    planner = LookaheadPlanner(heap="wedge")
    assert planner.model.grid["wedge"] == (False, True) and len(planner.model.candidates) == 600
    model = SweepModel(grid=WEDGE_GRID)
    for before, sweep, after in _transitions(SweepModelParams(0.0005, 2.5, 33.0, wedge=True), 2, seed=3):
        direct = np.array([np.abs(model.predict(before, sweep, c).normalised() - after.normalised()).sum()
                           for c in model.candidates])
        np.testing.assert_array_equal(model.misfits(before, sweep, after), direct)
        assert model.candidates[int(np.argmin(direct))].wedge


def test_the_oracle_benchmark_executes_ours_choice_lookaheads_choice_then_the_best_of_each_ranking():
    from benchmarks.oracle import bench_oracle as mod

    value = np.array([5.0, 3.0, 9.0, 1.0, 7.0, 2.0])          # predicted order: 3, 5, 1, 0, 4, 2
    proxy_order = np.array([0, 2, 4, 1, 3, 5])                 # by proxy score, best first
    # 0 and the chosen one first, then alternately the next by value and by proxy, skipping repeats
    assert mod.pick(value, proxy_order, chosen=4, k=5) == [0, 4, 3, 5, 2]
    assert sorted(mod.pick(value, proxy_order, chosen=0, k=10)) == list(range(6))   # all, each once
    assert mod.pick(value, proxy_order, chosen=1, k=2) == [0, 1]
    for bad in (["--k", "1", "--out", "x"], ["--value", "proxy", "--out", "x"], ["--rollout", "-1", "--out", "x"]):
        with pytest.raises(SystemExit):
            mod.main(bad)


def test_the_oracle_over_ours_executes_the_best_length_of_each_of_the_best_edges():
    from benchmarks.oracle import bench_oracle as mod

    # candidates 0-2 share one start (one sampled edge, three lengths), 3-4 another, 5 a third
    starts = np.array([[0.1, 0.1]] * 3 + [[0.2, 0.3]] * 2 + [[0.4, 0.1]])
    order = np.array([1, 0, 4, 2, 5, 3])                       # by proxy score, best first
    assert mod.distinct_starts(order, starts, k=3) == [1, 4, 5]
    assert mod.distinct_starts(order, starts, k=2) == [1, 4]
    for bad in (["--planner", "max_ot", "--out", "x"], ["--planner", "ours", "--value", "emd+trap", "--out", "x"]):
        with pytest.raises(SystemExit):
            mod.main(bad)


def test_the_oracle_record_pairs_each_episode_with_ours_and_lookahead_on_the_same_seed(tmp_path, capsys):
    import json

    from benchmarks.oracle import make_record as mod

    study = tmp_path / "study.csv"
    study.write_text("task,init,planner,material,seed,final_emd_mm\n"
                     "sep2,blob1,ours,sand,0,20.0\nsep2,blob1,ours,sand,1,10.0\nsep2,blob1,ours,sand,2,30.0\n"
                     "sep2,blob1,lookahead,sand,0,18.0\nsep2,blob1,ours,gravel,0,99.0\n")
    ep = tmp_path / "out" / "sep2_blob1_s0"
    ep.mkdir(parents=True)
    (ep / "summary.json").write_text(json.dumps({"initial_emd_mm": 100.0, "final_emd_mm": 15.0}))
    (ep / "metrics.csv").write_text("step,emd_mm\n0,100\n1,25\n2,15\n")
    steps = [{"picks": [0, 3], "emd_mm": [30.0, 25.0], "value_mm": [30.0, 25.0], "chosen": 3, "ours_emd_mm": 30.0},
             {"value": "emd", "picks": [0, 5], "emd_mm": [15.0, 16.0], "value_mm": [15.0, 16.0], "chosen": 0,
              "ours_emd_mm": 15.0}]
    (ep / "oracle.jsonl").write_text("".join(json.dumps(s) + "\n" for s in steps))
    assert mod.main([str(tmp_path / "out"), "--study", str(study), "--record", str(tmp_path / "rec")]) == 0
    row = (tmp_path / "rec" / "runs.csv").read_text().splitlines()[1].split(",")
    assert row[:5] == ["sep2", "blob1", "0", "emd", "2"] and float(row[7]) == 20.0 and float(row[8]) == 18.0
    assert row[9].endswith("--seeds 0 --k 2 --value emd --rollout 0 --out OUT")
    table = capsys.readouterr().out.splitlines()[-1]
    # 15 against OURS's 20 on seed 0: -25 %; OURS's median over all its seeds (20) first reached at sweep 2
    assert "| 15.00 | 20.00 | 18.00 | -25.0 % | 1 of 1 | sweep 2 of 2 (20.00 mm) | 2.50 / 2.50 | 1 of 2 |" in table
    assert mod.step_value([{"emd_mm": [1.0], "value_mm": [1.5]}]) == "emd+trap"
    assert mod.main([str(tmp_path / "empty"), "--study", str(study)]) == 1
