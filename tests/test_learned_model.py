"""The learned sweep model (planners/learned_model.py) and its training script (issue 25)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.headroom import train_model
from planners import Grid, HeightMap, Sweep, push
from planners.learned_model import DEFAULT_WEIGHTS, N_FEATURES, LearnedSweepModel, features, region

GRID = Grid((25, 25), 0.02)


def blob(cx=0.25, cy=0.25, r=0.08, h=0.03) -> HeightMap:
    x, y = GRID.axes_m()
    d2 = (x[:, None] - cx) ** 2 + (y[None, :] - cy) ** 2
    return HeightMap(np.maximum(h * (1 - d2 / r ** 2), 0.0), GRID)


def tiny_data(path, n_states=3, seed=0):
    """A branch_data.py-shaped file whose outcomes are the push model's."""
    rng = np.random.default_rng(seed)
    before, target, state, sweeps, after, emd, ours = [], [], [], [], [], [], []
    for i in range(n_states):
        b = blob(0.2 + 0.05 * i, 0.25)
        before.append(b.heights_m)
        target.append(blob(0.3, 0.3).heights_m)
        for j in range(3):
            x0 = rng.uniform(0.1, 0.2, 2)
            x1 = x0 + rng.uniform(0.05, 0.2, 2)
            s = Sweep(x0, x1, 0.07)
            state.append(i)
            sweeps.append(np.r_[x0, x1])
            after.append(push(b, s).heights_m)
            emd.append(float(j))
            ours.append(j == 0)
    np.savez(path, before=np.asarray(before, np.float32), target=np.asarray(target, np.float32),
             seed=np.arange(n_states) + 100, step=np.zeros(n_states, int), state=np.asarray(state),
             sweep_m=np.asarray(sweeps), after=np.asarray(after, np.float32), emd_after_mm=np.asarray(emd),
             is_ours=np.asarray(ours), width_m=0.07, resolution_m=0.02, origin_m=np.zeros(2),
             overrides=np.asarray(["+task=sep2"]))


def test_features_cover_the_patch_and_margin():
    hm, s = blob(), Sweep((0.1, 0.25), (0.3, 0.25), 0.07)
    cells, X = features(hm, s)
    assert X.shape == (cells.size, N_FEATURES) and np.all(np.isfinite(X))
    assert set(np.flatnonzero(s.in_patch(GRID.centres_m()))) <= set(cells)
    assert np.array_equal(cells, region(hm, s))


def test_training_script_runs_and_its_model_predicts(tmp_path, capsys):
    data, out = tmp_path / "d.npz", tmp_path / "m.npz"
    tiny_data(data)
    assert train_model.main([str(data), "--out", str(out), "--epochs", "2", "--hidden", "8",
                             "--val-seeds", "102"]) == 0
    assert "ranking regret" in capsys.readouterr().out
    model = LearnedSweepModel(out)
    hm, s = blob(), Sweep((0.1, 0.25), (0.3, 0.25), 0.07)
    after = model.predict(hm, s)
    assert after.heights_m.min() >= 0
    assert after.heights_m.sum() == pytest.approx(hm.heights_m.sum(), rel=1e-9)   # volume kept
    far = np.ones(GRID.n_cells, bool)
    far[region(hm, s)] = False
    assert np.allclose(after.heights_m.ravel()[far] * hm.heights_m.sum() / after.heights_m.sum(),
                       hm.heights_m.ravel()[far])
    assert model.predict(hm, Sweep((0.2, 0.2), (0.2, 0.2), 0.07)) is hm        # no move, no change


def test_training_is_deterministic(tmp_path):
    data = tmp_path / "d.npz"
    tiny_data(data)
    for name in ("a", "b"):
        assert train_model.main([str(data), "--out", str(tmp_path / f"{name}.npz"), "--epochs", "1",
                                 "--hidden", "8"]) == 0
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files)


def test_bad_weights_and_data_are_refused(tmp_path, capsys):
    with pytest.raises(ValueError, match="no weight file"):
        LearnedSweepModel(tmp_path / "missing.npz")
    np.savez(tmp_path / "w.npz", W0=np.zeros((3, 1)), b0=np.zeros(1), mean=np.zeros(3), std=np.ones(3))
    with pytest.raises(ValueError, match="inputs"):
        LearnedSweepModel(tmp_path / "w.npz")
    assert train_model.main([str(tmp_path / "none.npz")]) == 2
    assert "no data file" in capsys.readouterr().err


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="no shipped weights")
def test_shipped_model_carries_material_along_the_sweep():
    from threadpoolctl import threadpool_info
    hm, s = blob(0.2, 0.25), Sweep((0.1, 0.25), (0.35, 0.25), 0.07)
    blas = [p["num_threads"] for p in threadpool_info()]
    after = LearnedSweepModel().predict(hm, s)
    assert [p["num_threads"] for p in threadpool_info()] == blas   # one BLAS thread inside, restored after
    x, _ = GRID.axes_m()
    centroid = lambda m: float((m.heights_m.sum(1) * x).sum() / m.heights_m.sum())  # noqa: E731
    assert centroid(after) > centroid(hm) + 0.02


def test_ours_learned_pick_runs_the_candidate_of_least_predicted_w1(tmp_path):
    from planners import OursPlanner, emd_m
    from planners.ours import distinct_starts
    data, out = tmp_path / "d.npz", tmp_path / "m.npz"
    tiny_data(data)
    assert train_model.main([str(data), "--out", str(out), "--epochs", "1", "--hidden", "8"]) == 0
    current = blob(0.2, 0.25)
    target = HeightMap(blob(0.15, 0.15).heights_m + blob(0.35, 0.35).heights_m, GRID)
    target = target.with_heights(target.heights_m * current.heights_m.sum() / target.heights_m.sum())
    planner = OursPlanner(model_pick=4, model_weights=str(out), proxy="gain", back_offsets_m=(0.0, 0.04))
    sweep = planner(current, target, np.random.default_rng(0))
    info, model = planner.last_info, LearnedSweepModel(out)
    pool = distinct_starts(np.argsort(-info["scores"], kind="stable"), info["candidate_starts_m"], 4)
    w1 = [emd_m(model.predict(current, Sweep(info["candidate_starts_m"][i], info["candidate_ends_m"][i], 0.07)),
                target) for i in pool]
    assert info["best"] == pool[int(np.argmin(w1))]
    assert np.allclose(sweep.start_m, info["candidate_starts_m"][info["best"]])
    assert sweep.meta["predicted_emd_mm"] == 1e3 * min(w1)   # the pick's threaded solves: the same bits
    again = OursPlanner(model_pick=4, model_weights=str(out), proxy="gain", back_offsets_m=(0.0, 0.04))
    assert np.array_equal(again(current, target, np.random.default_rng(0)).end_m, sweep.end_m)   # per seed


def test_ours_learned_pick_options_are_checked(tmp_path):
    from planners import OursPlanner
    with pytest.raises(ValueError, match="planner.model_pick"):
        OursPlanner(model_pick=-1)
    with pytest.raises(ValueError, match="planner.model_pick"):
        OursPlanner(model_pick=2.5)
    with pytest.raises(ValueError, match="planner.model_weights: .*no weight file"):
        OursPlanner(model_pick=3, model_weights=str(tmp_path / "none.npz"))
    assert OursPlanner(model_pick=0, model_weights=str(tmp_path / "none.npz"))._model is None   # off: not read
    for bad in (-0.1, 1.0, float("nan"), float("inf"), True, "0.1"):
        with pytest.raises(ValueError, match=r"planner.model_margin must be a fraction in \[0, 1\)"):
            OursPlanner(model_pick=3, model_margin=bad)


def test_ours_learned_pick_margin_keeps_the_proxys_choice_unless_the_model_sees_a_clear_gain():
    from planners import OursPlanner, emd_m
    from planners.ours import distinct_starts
    current = blob(0.2, 0.25)
    target = HeightMap(blob(0.15, 0.15).heights_m + blob(0.35, 0.35).heights_m, GRID)
    target = target.with_heights(target.heights_m * current.heights_m.sum() / target.heights_m.sum())
    kw = dict(model_pick=6, proxy="gain", back_offsets_m=(0.0, 0.04))
    free = OursPlanner(**kw)
    free(current, target, np.random.default_rng(0))
    info = free.last_info
    pool = distinct_starts(np.argsort(-info["scores"], kind="stable"), info["candidate_starts_m"], 6)
    model = LearnedSweepModel()
    w1 = [emd_m(model.predict(current, Sweep(info["candidate_starts_m"][i], info["candidate_ends_m"][i], 0.07)),
                target) for i in pool]
    assert info["best"] == pool[int(np.argmin(w1))] != pool[0]   # the model overrules the proxy here
    gain = 1 - min(w1) / w1[0]                                    # by this predicted fraction
    for margin, expect in ((0.5 * gain, pool[int(np.argmin(w1))]), (min(1.5 * gain, 0.99), pool[0])):
        planner = OursPlanner(model_margin=margin, **kw)
        planner(current, target, np.random.default_rng(0))
        assert planner.last_info["best"] == expect
