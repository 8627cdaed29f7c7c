"""run.rrd: written by the Rerun logger, read back with rerun's chunk reader, entities checked."""

import csv
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from hydra import compose, initialize_config_dir
from omegaconf import open_dict

from sandsim.world.backends.push_model import PushModelWorld
from sandsim.experiment.episode import run
from sandsim.experiment.rerun_log import RerunLogger

ROOT = Path(__file__).resolve().parent.parent


def _cfg(*overrides, rrd=None, **opts):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["backend=push_model", "progress=false", *overrides])
    if rrd is not None:
        with open_dict(cfg):
            cfg.callbacks["rerun"] = {"_target_": "sandsim.experiment.rerun_log.RerunLogger", "path": str(rrd), **opts}
    return cfg


def _read(path):
    """entity path -> list of (sweep index or None, record batch) of the recording store."""
    reader = rr.chunk.RrdReader(path)
    assert len(reader.recordings()) == 1
    out = {}
    for chunk in reader.stream():
        out.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk)
    return reader, out


def _scalars(chunks):
    """(sweep, value) pairs of a Scalars entity."""
    pairs = []
    for c in chunks:
        batch = c.to_record_batch()
        if "sweep" not in batch.schema.names or "Scalars:scalars" not in batch.schema.names:
            continue
        sweeps = batch.column("sweep").to_pylist()
        values = batch.column("Scalars:scalars").to_pylist()
        pairs += [(s, v[0]) for s, v in zip(sweeps, values) if v]
    return sorted(pairs)


@pytest.mark.parametrize("planner", ["ours", "max_ot", "diff_map"])
def test_recording_holds_the_episode(tmp_path, planner):
    rrd = tmp_path / "run.rrd"
    sweeps = 4
    run(_cfg("+task=gather", f"planner={planner}", f"sweeps={sweeps}", rrd=rrd), tmp_path)
    assert rrd.is_file() and not (tmp_path / ".run.rrd.partial").exists()
    reader, ents = _read(rrd)
    assert reader.blueprints(), "the recording carries its default blueprint"
    expected = {"world/table", "world/heightmap/current", "world/heightmap/target", "world/sweep/chosen",
                "world/sweep/patch", "world/spatula", "maps/current", "maps/target", "maps/current/sweep",
                "metrics/emd_mm", "metrics/iou", "metrics/plan_ms"}
    if planner in ("ours", "max_ot"):
        expected.add("world/transport/edges")
    if planner == "ours":
        expected.add("world/sweep/candidates")
    assert expected <= set(ents), expected - set(ents)
    assert "world/particles" not in ents  # the push-model world has no particles
    # EMD and IoU on the sweep timeline equal metrics.csv, row for row
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    for metric in ("emd_mm", "iou"):
        logged = _scalars(ents[f"metrics/{metric}"])
        assert [s for s, _ in logged] == list(range(sweeps + 1))
        np.testing.assert_allclose([v for _, v in logged], [float(r[metric]) for r in rows], atol=1e-6)
    # the chosen sweep arrows are the executed sweeps of steps.jsonl
    import json

    steps = [json.loads(line) for line in open(tmp_path / "steps.jsonl")]
    origins = []
    for c in ents["world/sweep/chosen"]:
        b = c.to_record_batch()
        origins += [o[0][:2] for o in b.column("Arrows3D:origins").to_pylist()]
    np.testing.assert_allclose(origins, [s["sweep"]["start_m"] for s in steps], atol=1e-6)
    # the spatula moves along each sweep on the finer motion timeline
    spatula_rows = sum(c.num_rows for c in ents["world/spatula"])
    assert spatula_rows == sweeps * 9


def test_each_map_s_metrics_are_computed_once_with_the_recording_on(tmp_path, monkeypatch):
    """One EMD solve per observed map (the initial one and one a sweep): the recording logs the
    episode's own row 0 and rows, the summary's final metrics are the last row's."""
    import json

    import planners.metrics
    import sandsim.experiment.episode

    solves = []
    for module in (planners.metrics, sandsim.experiment.episode):
        real = module.emd_mm
        monkeypatch.setattr(module, "emd_mm", lambda *a, _real=real, **k: solves.append(1) or _real(*a, **k))
    sweeps = 3
    run(_cfg("+task=gather", "planner=ours", f"sweeps={sweeps}", rrd=tmp_path / "run.rrd"), tmp_path)
    assert len(solves) == sweeps + 1
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert float(rows[0]["emd_mm"]) == pytest.approx(summary["initial_emd_mm"], abs=1e-8)
    assert float(rows[-1]["emd_mm"]) == pytest.approx(summary["final_emd_mm"], abs=1e-8)


def test_edges_are_the_heaviest_of_the_plan(tmp_path):
    rrd = tmp_path / "run.rrd"
    cfg = _cfg("+task=gather", "planner=max_ot", "sweeps=1", rrd=rrd, top_edges=5)
    run(cfg, tmp_path)
    _, ents = _read(rrd)
    b = pa.concat_tables([pa.Table.from_batches([c.to_record_batch()]) for c in ents["world/transport/edges"]])
    labels = b.column("Arrows3D:labels").to_pylist()[0]
    masses = [float(x) for x in labels]
    assert len(masses) == 5 and masses == sorted(masses, reverse=True)


class _GrainWorld(PushModelWorld):
    """The push-model world seen as grains: one point per occupied cell at its height (a test of the
    particle channel, which the simulator backend feeds)."""

    name = "grains"

    def particles_m(self):
        hm = self.observe()
        c = hm.grid.centres_m()
        h = hm.heights_m.ravel()
        return np.column_stack([c[h > 0], h[h > 0]])


def test_particles_logged_when_the_world_has_them(tmp_path):
    rrd = tmp_path / "run.rrd"
    cfg = _cfg("+task=gather", "planner=max_ot", "sweeps=2", rrd=rrd, max_particles=50)
    with open_dict(cfg):
        cfg.backend._target_ = f"{__name__}._GrainWorld"
    run(cfg, tmp_path)
    _, ents = _read(rrd)
    counts = []
    for c in ents["world/particles"]:
        b = c.to_record_batch()
        counts += [len(p) for p in b.column("Points3D:positions").to_pylist()]
    assert len(counts) == 3               # initial state and after each sweep
    assert all(0 < n <= 50 for n in counts)


class _ShuffledGrainWorld(_GrainWorld):
    """_GrainWorld whose particles come in a different row order at every call unless asked in spawn
    order, as the simulator's do after its rebuilds re-sort them."""

    calls = []

    def particles_m(self, spawn_order=True):
        p = super().particles_m()
        type(self).calls.append(spawn_order)
        if spawn_order:
            return p
        return p[np.random.default_rng(len(type(self).calls)).permutation(p.shape[0])]


def test_a_subset_of_the_particles_is_the_same_grains_at_every_sweep(tmp_path):
    """With more particles than ``max_particles`` the logger draws a strided subset and reads the
    particles in spawn order (once it knows, from the first read, that it must), so the subset is the
    same grains at every sweep; with fewer it takes them in any order (the simulator's cheaper read)."""
    for cap, calls in ((50, [False, True, True, True]), (10 ** 6, [False, False, False])):
        _ShuffledGrainWorld.calls = []
        rrd = tmp_path / f"run{cap}.rrd"
        cfg = _cfg("+task=gather", "planner=max_ot", "sweeps=2", rrd=rrd, max_particles=cap)
        with open_dict(cfg):
            cfg.backend._target_ = f"{__name__}._ShuffledGrainWorld"
        run(cfg, tmp_path / f"out{cap}")
        assert _ShuffledGrainWorld.calls == calls
        clouds = [p for c in _read(rrd)[1]["world/particles"]
                  for p in c.to_record_batch().column("Points3D:positions").to_pylist()]
        assert len(clouds) == 3 and all(0 < len(p) <= cap for p in clouds)


def test_logger_rejects_bad_settings():
    with pytest.raises(ValueError, match="path"):
        RerunLogger(None)
    with pytest.raises(ValueError, match="motion_poses"):
        RerunLogger("x.rrd", motion_poses=0)
