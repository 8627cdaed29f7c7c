"""OURS's transport-gain proxy (``planner.proxy=gain``, issue 25): its formula against a naive loop
over the push model's moves, its bound on the W1 decrease, the material in place it charges, and its
errors."""

import numpy as np
import pytest

from planners import Grid, HeightMap, OursPlanner, Sweep, push, score_sweeps, transport_plan
from planners.metrics import emd_mm


@pytest.fixture
def grid():
    return Grid((25, 25), 0.02, (0.0, 0.0))


def blob(grid, centre_m, radius_m):
    xy = grid.centres_m()
    d = np.linalg.norm(xy - np.asarray(centre_m), axis=1)
    return HeightMap(np.maximum(radius_m**2 - d**2, 0.0).reshape(grid.shape), grid).scaled_to_volume(1e-3)


@pytest.fixture
def sep2(grid):
    """One blob in the middle, two piles as the target (a SEP-2 start)."""
    cur = blob(grid, (0.25, 0.25), 0.09)
    tgt = HeightMap(blob(grid, (0.1, 0.12), 0.06).heights_m + blob(grid, (0.38, 0.36), 0.06).heights_m, grid)
    return cur, tgt.scaled_to_volume(1e-3)


def naive_gain(starts, ends, width, plan, lam=0.0):
    out = []
    for s, e in zip(starts, ends):
        sweep = Sweep(s, e, width)
        g = 0.0
        for k in range(plan.mass.size):
            x = plan.src_xy_m[k]
            if not sweep.in_patch(x[None])[0]:
                continue
            along, _ = sweep.patch_coordinates(x[None])
            moved = x + (sweep.length_m - along[0]) * sweep.direction
            t = plan.tgt_xy_m[k] - x
            past = min(t @ sweep.direction - (sweep.length_m - along[0]), 0.0)
            g += plan.mass[k] * (np.linalg.norm(t) - np.linalg.norm(plan.tgt_xy_m[k] - moved) + lam * past)
        out.append(g)
    return np.array(out)


def test_gain_equals_the_naive_loop_and_the_boxed_scores(sep2, monkeypatch):
    import planners.ours as ours_module

    cur, tgt = sep2
    plan = transport_plan(cur, tgt, solver="pot", mode="full")
    starts, ends = OursPlanner(back_offsets_m=(0.0, 0.08)).candidates(plan, 0.02, np.random.default_rng(0),
                                                                       cur.grid.extent_m)
    args = (starts, ends, 0.07, plan.src_xy_m, plan.tgt_xy_m, plan.mass, 1.0, 0.0, "gain")
    fast = score_sweeps(*args)
    np.testing.assert_allclose(fast, naive_gain(starts, ends, 0.07, plan), rtol=1e-9, atol=1e-15)
    lam = score_sweeps(*args[:7], 2.0, "gain")          # gain_overshoot = 2
    np.testing.assert_allclose(lam, naive_gain(starts, ends, 0.07, plan, 2.0), rtol=1e-9, atol=1e-15)
    assert np.all(lam <= fast + 1e-15) and np.any(lam < fast)
    monkeypatch.setattr(ours_module, "DENSE_SCORE_MAX_PAIRS", 0)
    np.testing.assert_allclose(score_sweeps(*args), fast, rtol=1e-10, atol=1e-15)
    assert np.ptp(fast) > 0


def test_gain_of_single_edges():
    s, e = np.array([[0.0, 0.0]]), np.array([[0.1, 0.0]])
    one = np.ones(1)
    def g(src, tgt, lam=0.0):
        return score_sweeps(s, e, 0.07, np.array([src]), np.array([tgt]), one, 1.0, lam, "gain")[0]
    assert g([0.0, 0.0], [0.2, 0.0]) == pytest.approx(0.1)     # moved 0.1 towards a target 0.2 away
    assert g([0.0, 0.0], [0.05, 0.0]) == pytest.approx(0.0)    # 0.05 past it: slope 1, not alpha_minus
    assert g([0.0, 0.0], [0.0, 0.0]) == pytest.approx(-0.1)    # in place: charged what it is moved
    assert g([0.0, 0.0], [-0.1, 0.0]) == pytest.approx(-0.1)   # pushed away from its target
    assert g([0.0, 0.1], [0.2, 0.1]) == 0.0                    # outside the blade
    assert g([0.0, 0.0], [0.05, 0.0], lam=3.0) == pytest.approx(-0.15)   # 0.05 past it at 1 + 3
    assert g([0.0, 0.0], [0.2, 0.0], lam=3.0) == pytest.approx(0.1)      # short of it: no charge


def test_gain_bounds_the_push_models_w1_decrease(sep2):
    """W1(after) <= W1(before) - G under the push model, for every candidate (the plan stays feasible),
    up to the push model putting what it moves on cell centres: at most half a cell's diagonal per unit
    of mass moved."""
    cur, tgt = sep2
    ours = OursPlanner(proxy="gain", ot_mode="excess", solver="pot", back_offsets_m=(0.0, 0.08, 0.16),
                       delta_min_m=0.03, workspace_m=cur.grid.extent_m)
    cands = ours.candidate_set(cur, tgt, np.random.default_rng(1))
    before = emd_mm(cur, tgt)
    bounded = 0
    for k in np.random.default_rng(2).choice(len(cands), size=25, replace=False):
        sweep = Sweep(cands.starts_m[k], cands.ends_m[k], 0.07)
        after = emd_mm(push(cur, sweep), tgt)
        moved = cur.normalised().ravel()[sweep.in_patch(cur.centres_m())].sum()
        assert after <= before - 1e3 * cands.scores[k] + 1e3 * moved * 0.02 / np.sqrt(2) + 1e-6
        bounded += after <= before - 1e3 * cands.scores[k] + 1e-6
    assert bounded >= 10      # most hold without the slack


def test_excess_mode_charges_the_material_in_place(grid):
    """In excess mode the plan has no edge for material already where the target wants it; the gain
    adds it, so a sweep through a finished pile scores below one that leaves it."""
    big = 3 * blob(grid, (0.25, 0.25), 0.06).heights_m      # three quarters of the material, in place
    cur = HeightMap(big + blob(grid, (0.1, 0.1), 0.04).heights_m, grid)
    tgt = HeightMap(big + blob(grid, (0.4, 0.4), 0.04).heights_m, grid)
    ours = OursPlanner(proxy="gain", ot_mode="excess", solver="pot", workspace_m=grid.extent_m)
    plan = transport_plan(cur, tgt, solver="pot", mode="excess")
    scored = ours.scored_plan(plan, cur, tgt)
    assert scored.mass.sum() == pytest.approx(1.0)                  # excess + in place = all the material
    through = (np.array([[0.06, 0.06]]), np.array([[0.4, 0.4]]))   # carries the small pile through the big one
    short = (np.array([[0.06, 0.06]]), np.array([[0.17, 0.17]]))    # stops short of it
    g_plan = [ours.proxy_scores(*a, plan)[0] for a in (through, short)]
    g_full = [ours.proxy_scores(*a, scored)[0] for a in (through, short)]
    assert g_plan[0] > g_plan[1]       # without the material in place the long sweep looks better
    assert g_full[0] < g_full[1]       # with it, ploughing through the finished pile costs


def test_gain_takes_the_long_split_on_a_sep2_start(sep2):
    """On a blob to be split into two piles the gain's choice carries material further than g(T, a)'s
    and its push-model outcome is closer to the target (the oracle's early choices, benchmarks/headroom)."""
    cur, tgt = sep2
    kw = dict(ot_mode="excess", solver="pot", back_offsets_m=(0.0, 0.04, 0.08, 0.16, 0.32), delta_min_m=0.03,
              workspace_m=cur.grid.extent_m)
    paper = OursPlanner(**kw)(cur, tgt, np.random.default_rng(0))
    gain = OursPlanner(proxy="gain", **kw)(cur, tgt, np.random.default_rng(0))
    assert gain.length_m > paper.length_m
    assert emd_mm(push(cur, gain), tgt) < emd_mm(push(cur, paper), tgt)


def test_bad_proxy_is_refused():
    with pytest.raises(ValueError, match="planner.proxy"):
        OursPlanner(proxy="oracle")
    with pytest.raises(ValueError, match="planner.proxy"):
        score_sweeps(np.zeros((1, 2)), np.ones((1, 2)), 0.07, np.zeros((1, 2)), np.ones((1, 2)), np.ones(1), 1, 1,
                     "nope")


def test_gain_hands_over_to_the_paper_proxy_once_enough_is_in_place(sep2):
    """gain_overlap: G while less than that share of the material is in place, g from then on (read
    off the maps each step, no state)."""
    blob_, tgt = sep2
    cur = HeightMap(0.5 * blob_.heights_m + 0.5 * tgt.heights_m, tgt.grid)   # half of it in place
    overlap = float(np.minimum(cur.normalised(), tgt.normalised()).sum())
    assert 0.4 < overlap < 0.9
    kw = dict(ot_mode="excess", solver="pot", back_offsets_m=(0.0, 0.08), workspace_m=cur.grid.extent_m)
    early = OursPlanner(proxy="gain", gain_overlap=min(overlap + 0.1, 1.0), **kw)
    late = OursPlanner(proxy="gain", gain_overlap=overlap, **kw)
    paper = OursPlanner(**kw)
    gain = OursPlanner(proxy="gain", **kw)
    assert early.choose_proxy(cur, tgt) == "gain" and late.choose_proxy(cur, tgt) == "paper"
    for planner, same_as in ((early, gain), (late, paper)):
        a = planner.candidate_set(cur, tgt, np.random.default_rng(3))
        b = same_as.candidate_set(cur, tgt, np.random.default_rng(3))
        np.testing.assert_array_equal(a.scores, b.scores)
    assert early.choose_proxy(tgt, tgt) == "paper"      # everything in place
    early.set_task(True, lambda sweep, target: 0.004)
    assert early.choose_proxy(cur, tgt) == "paper"      # grading: the gain is the shaping push model's
    assert paper.choose_proxy(cur, tgt) == "paper"
    for bad in (0.0, 1.5, True, "0.5"):
        with pytest.raises(ValueError, match="planner.gain_overlap"):
            OursPlanner(proxy="gain", gain_overlap=bad)
    with pytest.raises(ValueError, match="planner.gain_overshoot"):
        OursPlanner(proxy="gain", gain_overshoot=-1.0)


def test_the_gain_settings_cannot_distinguish_runs_under_the_papers_proxy():
    from sandsim.experiment.config_compare import comparable_config

    def run(**ours):
        return {"planner": {"_target_": "planners.OursPlanner", "name": "ours", **ours}}

    assert comparable_config(run(proxy="paper", gain_overlap=0.65)) == comparable_config(run(proxy="paper"))
    assert comparable_config(run(proxy="gain", gain_overlap=0.65)) != comparable_config(run(proxy="gain"))
    assert comparable_config(run(proxy="gain")) != comparable_config(run(proxy="paper"))
    la = {"planner": {"_target_": "planners.LookaheadPlanner", "name": "lookahead",
                      "ours": {"_target_": "planners.OursPlanner", "proxy": "paper", "gain_overlap": 0.65}}}
    assert comparable_config(la)["planner"]["ours"].get("gain_overlap") is None


def test_gain_gives_way_for_good_once_the_observed_w1_stalls(sep2):
    """gain_stall_sweeps k / gain_stall_drop eps: the gain scores until an observed W1 is at least
    (1 - eps) times the one k steps before; then g for the rest of the episode (per target, reset
    between episodes, and predicted maps are not recorded)."""
    cur, tgt = sep2
    kw = dict(ot_mode="excess", solver="pot", workspace_m=cur.grid.extent_m)
    p = OursPlanner(proxy="gain", gain_stall_sweeps=2, gain_stall_drop=0.05, **kw)
    w1s = [0.10, 0.08, 0.07, 0.09]     # 0.07 >= 0.95 * 0.10? no; 0.09 >= 0.95 * 0.08 (two steps back): stalled
    got = [p.choose_proxy(cur, tgt, w) for w in w1s]
    assert got == ["gain", "gain", "gain", "paper"]
    assert p.choose_proxy(cur, tgt, 0.01) == "paper"             # for good: a later drop does not undo it
    assert p.choose_proxy(cur, tgt, None) == "paper"
    other = HeightMap(tgt.heights_m[::-1].copy(), tgt.grid)
    assert p.choose_proxy(cur, other, 0.10) == "gain"            # another target: a new record
    p.reset()
    assert [p.choose_proxy(cur, tgt, w) for w in w1s[:3]] == ["gain"] * 3
    q = OursPlanner(proxy="gain", gain_stall_sweeps=2, **kw)
    for _ in range(5):                                              # predicted maps: never recorded
        assert q.choose_proxy(cur, tgt, None) == "gain"
    off = OursPlanner(proxy="gain", **kw)
    assert [off.choose_proxy(cur, tgt, w) for w in w1s] == ["gain"] * 4
    # the record goes with the planner: a pickled (checkpointed) one goes on where it was
    import pickle
    r = OursPlanner(proxy="gain", gain_stall_sweeps=2, gain_stall_drop=0.05, **kw)
    for w in w1s[:3]:
        r.choose_proxy(cur, tgt, w)
    assert pickle.loads(pickle.dumps(r)).choose_proxy(cur, tgt, 0.09) == "paper"
    # a step of the planner records the W1 it solves (candidate_set)
    s = OursPlanner(proxy="gain", gain_stall_sweeps=1, gain_stall_drop=0.05, **kw)
    s.candidate_set(cur, tgt, np.random.default_rng(0))
    assert s.active_proxy == "gain"
    s.candidate_set(cur, tgt, np.random.default_rng(0))              # the same map again: W1 unchanged
    assert s.active_proxy == "paper"
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="planner.gain_stall_sweeps"):
            OursPlanner(proxy="gain", gain_stall_sweeps=bad)
    for bad in (-0.1, 1.0, True, "0.05"):
        with pytest.raises(ValueError, match="planner.gain_stall_drop"):
            OursPlanner(proxy="gain", gain_stall_sweeps=3, gain_stall_drop=bad)


def test_the_stall_drop_cannot_distinguish_runs_without_the_stall_rule():
    from sandsim.experiment.config_compare import comparable_config

    def run(**ours):
        return {"planner": {"_target_": "planners.OursPlanner", "name": "ours", "proxy": "gain", **ours}}

    assert comparable_config(run(gain_stall_sweeps=0, gain_stall_drop=0.2)) == comparable_config(run())
    assert comparable_config(run(gain_stall_sweeps=3)) != comparable_config(run())
    assert comparable_config(run(gain_stall_sweeps=3, gain_stall_drop=0.2)) != \
        comparable_config(run(gain_stall_sweeps=3))
