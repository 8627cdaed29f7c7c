"""A 2 planners x 2 seeds multirun with the joblib launcher, and the report on it."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sandsim.report import ReportError, collect_runs, main, write_report

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
SWEEPS = 3


def _cli(*args, module="sandsim", timeout=180):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([PY, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    sweep = tmp_path_factory.mktemp("multirun") / "smoke"
    r = _cli("-m", "+experiment=smoke", "backend=push_model", "progress=false", f"sweeps={SWEEPS}",
             "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 finished, 0 failed, 0 unfinished" in r.stdout
    return sweep


def _summaries(sweep):
    return [json.loads(p.read_text()) for p in sorted(sweep.glob("*/summary.json"))]


def _copy(grid, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(grid, dst, ignore=shutil.ignore_patterns("report"))
    return dst


def test_joblib_grid_finished_every_job(grid):
    summaries = _summaries(grid)
    assert sorted((s["planner"], s["seed"]) for s in summaries) == [
        ("max_ot", 0), ("max_ot", 1), ("ours", 0), ("ours", 1)]
    assert all(s["backend"] == "push_model" and s["sweeps_done"] == SWEEPS for s in summaries)
    assert all((p.parent / "run.rrd").is_file() for p in grid.glob("*/summary.json"))
    # same seed -> same start and target for both planners
    init = {(s["planner"], s["seed"]): s["initial_emd_mm"] for s in summaries}
    assert init[("ours", 0)] == init[("max_ot", 0)] and init[("ours", 1)] == init[("max_ot", 1)]


def test_report_numbers_match_the_summaries(grid):
    r = _cli(str(grid), module="sandsim.report")
    assert r.returncode == 0, r.stderr
    out = grid / "report"
    assert "Table I: GATHER" in r.stdout and "| **1-blob** |" in r.stdout
    for name in ("report.md", "runs.csv", "table_gather.csv", "fig_gather_blob1.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "fig_gather_blob1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = {(row["row"], row["column"]): row for row in csv.DictReader(open(out / "table_gather.csv"))}
    summaries = _summaries(grid)
    for planner in ("ours", "max_ot"):
        final = [s["final_emd_mm"] for s in summaries if s["planner"] == planner]
        med, q05, q95 = np.percentile(final, [50, 5, 95])
        row = rows[("blob1", planner)]
        assert int(row["n"]) == 2
        assert float(row["median_emd_mm"]) == pytest.approx(med, abs=1e-6)
        assert float(row["q05_emd_mm"]) == pytest.approx(q05, abs=1e-6)
        assert float(row["q95_emd_mm"]) == pytest.approx(q95, abs=1e-6)
        ious = [s["final_iou"] for s in summaries if s["planner"] == planner]
        assert float(row["median_final_iou"]) == pytest.approx(np.median(ious), abs=1e-6)
        assert f"{med:.1f} [{q05:.1f}, {q95:.1f}]" in r.stdout
    initial = sorted({s["initial_emd_mm"] for s in summaries})
    assert int(rows[("blob1", "initial")]["n"]) == 2
    assert float(rows[("blob1", "initial")]["median_emd_mm"]) == pytest.approx(np.median(initial), abs=1e-6)
    runs = list(csv.DictReader(open(out / "runs.csv")))
    assert len(runs) == 4 and {r["state"] for r in runs} == {"finished"}


def test_failed_unfinished_and_never_started_runs_are_listed(grid, tmp_path):
    d = _copy(grid, tmp_path)
    names = sorted(p.name for p in d.iterdir() if p.is_dir())
    (d / names[0] / "summary.json").unlink()          # interrupted: neither summary nor failure
    shutil.rmtree(d / names[1])                        # never started
    failed = json.loads((d / names[2] / "summary.json").read_text())
    (d / names[2] / "summary.json").unlink()
    failed.update(status="failed", error="WorldError: the simulation blew up at sweep 2")
    (d / names[2] / "failed.json").write_text(json.dumps(failed))
    res = write_report(d)
    states = {r.name: r.state for r in res["records"]}
    assert states[names[0]] == "unfinished" and states[names[2]] == "failed" and states[names[3]] == "finished"
    assert list(states.values()).count("not started") == 1
    md = (d / "report" / "report.md").read_text()
    assert "## Runs without a result" in md and names[0] in md and names[2] in md
    assert "the simulation blew up" in md and "not started" in md
    runs = {r["run"]: r["state"] for r in csv.DictReader(open(d / "report" / "runs.csv"))}
    assert sorted(runs.values()) == ["failed", "finished", "not started", "unfinished"]
    table = list(csv.DictReader(open(d / "report" / "table_gather.csv")))
    assert sum(int(r["n"]) for r in table if r["column"] != "initial") == 1


def test_report_refuses_mixed_configurations(grid, tmp_path):
    d = _copy(grid, tmp_path)
    one = sorted(d.glob("*/summary.json"))[0]
    s = json.loads(one.read_text())
    s["config"]["volume_m3"] = 2e-3
    one.write_text(json.dumps(s))
    with pytest.raises(ReportError, match="(?s)mix configurations.*volume_m3"):
        write_report(d)
    s["config"]["volume_m3"] = 1e-3
    s["config"]["planner"]["width_m"] = 0.1
    one.write_text(json.dumps(s))
    with pytest.raises(ReportError, match=f"(?s)planner .{s['planner']}.*width_m"):
        write_report(d)
    assert not (d / "report").exists()              # nothing half-written


def test_report_refuses_duplicated_runs(grid, tmp_path):
    d = _copy(grid, tmp_path)
    first = sorted(p.parent for p in d.glob("*/summary.json"))[0]
    shutil.copytree(first, d / "copy_of_first")
    with pytest.raises(ReportError, match="same job"):
        write_report(d)


def test_report_bad_folders(tmp_path, capsys):
    assert main([str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2
    assert "no runs in" in capsys.readouterr().err
    with pytest.raises(ReportError, match="no runs"):
        collect_runs(tmp_path / "empty")
    job = tmp_path / "interrupted" / "0_gather_ours_blob1_s0"
    (job / ".hydra").mkdir(parents=True)
    with pytest.raises(ReportError, match="(?s)no finished runs.*unfinished"):
        write_report(tmp_path / "interrupted")


# -- against the paper, by material, the letters' picture grid ------------------------------------------

def test_paper_comparison_columns(grid, tmp_path):
    from sandsim.report import PAPER_RATIOS

    d = _copy(grid, tmp_path)
    res = write_report(d)
    rows = {r["planner"]: r for r in csv.DictReader(open(d / "report" / "paper_gather.csv"))}
    summaries = _summaries(d)
    initial = np.median(sorted({s["initial_emd_mm"] for s in summaries}))
    for planner in ("ours", "max_ot"):
        final = np.median([s["final_emd_mm"] for s in summaries if s["planner"] == planner])
        assert float(rows[planner]["ratio_of_medians"]) == pytest.approx(final / initial, rel=1e-6)
        assert float(rows[planner]["paper_ratio"]) == PAPER_RATIOS[("gather", "blob1")][planner]
        assert rows[planner]["row"] == "blob1" and rows[planner]["n"] == "2"
    md = res["markdown"]
    assert "against the paper" in md and "do not bracket its medians" in md
    assert f"{float(rows['ours']['ratio_of_medians']):.2f} / 0.41" in md


@pytest.fixture(scope="module")
def material_grid(tmp_path_factory):
    """The materials preset cut down: 2 targets x 2 materials x 2 planners x 2 seeds, 2 sweeps, push model."""
    sweep = tmp_path_factory.mktemp("multirun") / "materials"
    r = _cli("-m", "+experiment=materials", "+nominal=gather,letter_E", "material=sand,grit",
             "planner=ours,max_ot", "seed=0,1", "backend=push_model", "sweeps=2", "progress=false",
             "rerun.enabled=false", f"hydra.sweep.dir={sweep}")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "16 finished, 0 failed, 0 unfinished" in r.stdout
    return sweep


def test_report_groups_by_material_and_draws_the_letter_grid(material_grid, tmp_path):
    d = _copy(material_grid, tmp_path)
    res = write_report(d)
    out = d / "report"
    assert {t.key for t in res["tables"]} == {"material_sand", "material_grit"}
    md = res["markdown"]
    assert "### Material grit" in md and "### Material sand" in md
    assert "| **gather (1-blob)** |" in md and "| **letter E (1-blob)** |" in md
    rows = {(r["row"], r["column"]): r for r in csv.DictReader(open(out / "table_material_grit.csv"))}
    grit = [s for s in _summaries(d) if s["material"] == "grit" and s["task"] == "letter_E" and s["planner"] == "ours"]
    assert float(rows[("letter E (1-blob)", "ours")]["median_emd_mm"]) == pytest.approx(
        np.median([s["final_emd_mm"] for s in grit]), abs=1e-6)
    for name in ("fig_letters_grid_sand.png", "fig_letters_grid_grit.png", "fig_gather_blob1_grit.png",
                 "fig_letter_E_blob1_sand.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    from PIL import Image as PILImage
    w, h = PILImage.open(out / "fig_letters_grid_sand.png").size
    assert w > 300 and h > 150             # one row (E) x target + 2 planners
    assert "fig_letters_grid_grit.png" in md


def test_runs_csv_rows_rerun_their_episode(material_grid):
    out = material_grid / "report"
    if not (out / "runs.csv").is_file():
        write_report(material_grid)
    runs = list(csv.DictReader(open(out / "runs.csv")))
    assert list(runs[0])[:12] == ["experiment", "task", "task_seed", "init", "planner", "material", "seed",
                                 "sweeps", "initial_emd_mm", "final_emd_mm", "final_iou", "overrides"]
    assert len(runs) == 16 and {r["experiment"] for r in runs} == {"materials"}
    assert all("hydra" not in r["overrides"] for r in runs)
    row = next(r for r in runs if r["task"] == "letter_E" and r["material"] == "grit" and r["seed"] == "1")
    import shlex
    rerun = _cli(*shlex.split(row["overrides"]), "hydra.run.dir=" + str(material_grid.parent / "rerun"))
    assert rerun.returncode == 0, rerun.stderr
    s = json.loads((material_grid.parent / "rerun" / "summary.json").read_text())
    assert s["final_emd_mm"] == pytest.approx(float(row["final_emd_mm"]), abs=1e-6)
    assert s["material"] == "grit" and s["task"] == "letter_E"


def test_simulator_runs_group_by_material_although_the_backend_copies_it(material_grid, tmp_path):
    """backend=sim holds its own copy of the material (backend.material: ${material}); that copy is the
    material axis, not a shared setting that differs."""
    d = _copy(material_grid, tmp_path)
    for f in d.glob("*/summary.json"):
        s = json.loads(f.read_text())
        s["config"]["backend"]["material"] = dict(s["config"]["material"])
        f.write_text(json.dumps(s))
    res = write_report(d)
    assert {t.key for t in res["tables"]} == {"material_sand", "material_grit"}


def test_report_refuses_a_material_mixed_with_another_setting(material_grid, tmp_path):
    d = _copy(material_grid, tmp_path)
    one = sorted(d.glob("*grit*/summary.json"))[0]
    s = json.loads(one.read_text())
    s["config"]["material"]["mu_static"] = 0.9     # two different 'grit' materials in one folder
    one.write_text(json.dumps(s))
    with pytest.raises(ReportError, match="(?s)material 'grit'.*mu_static"):
        write_report(d)
    assert not (d / "report").exists()


def test_a_grid_given_on_the_command_line_lists_its_never_started_runs(tmp_path):
    sweep = tmp_path / "cli_grid"
    r = _cli("-m", "+task=gather", "init=blob1", "planner=ours,max_ot", "seed=0,1", "backend=push_model",
             "sweeps=1", "progress=false", "rerun.enabled=false", f"hydra.sweep.dir={sweep}")
    assert r.returncode == 0, r.stdout + r.stderr
    gone = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.startswith("1_"))
    assert len(gone) == 1
    shutil.rmtree(gone[0])
    res = write_report(sweep)
    states = sorted(r.state for r in res["records"])
    assert states == ["finished", "finished", "finished", "not started"]
    missing = next(r for r in res["records"] if r.state == "not started")
    assert "planner=ours" in missing.name and "seed=1" in missing.name     # job 1: ours, seed 1


def test_check_rows_reruns_a_row_per_group_and_fails_a_row_off_the_record(material_grid, tmp_path):
    """benchmarks/reproduction/check_rows.py re-runs one row of each (experiment, planner) group of a
    runs.csv and exits 1 when a re-run ends more than --tol-mm from the recorded final EMD."""
    sys.path.insert(0, str(ROOT))
    from benchmarks.reproduction.check_rows import main, pick_rows

    out = material_grid / "report"
    if not (out / "runs.csv").is_file():
        write_report(material_grid)
    rows = list(csv.DictReader(open(out / "runs.csv")))
    picked = pick_rows(rows, 1, 0)
    assert sorted((r["experiment"], r["planner"]) for r in picked) == [("materials", "max_ot"), ("materials", "ours")]
    assert pick_rows(rows, 1, 0) == picked                      # the same draw for the same seed
    md = tmp_path / "check.md"
    assert main(["--runs", str(out / "runs.csv"), "--out", str(tmp_path / "runs"), "--md", str(md)]) == 0
    assert "2 of 2 rows within 0.5 mm of the record" in md.read_text()
    bad = tmp_path / "bad.csv"                                  # a record 1 mm off its episode
    with open(bad, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerow({**picked[0], "final_emd_mm": str(float(picked[0]["final_emd_mm"]) + 1.0)})
    assert main(["--runs", str(bad), "--out", str(tmp_path / "runs2")]) == 1


def test_the_reproduction_record_builds_from_a_study_folder(grid, tmp_path):
    """benchmarks/reproduction/make_record.py on a study folder holding one small push-model 'table1'."""
    sys.path.insert(0, str(ROOT))
    from benchmarks.reproduction.make_record import RECORD_COLUMNS, build

    study = tmp_path / "study"
    shutil.copytree(grid, study / "table1", ignore=shutil.ignore_patterns("report"))
    (study / "study.log").write_text("== table1 start 2026-01-01T00:00:00Z\n== table1 end 2026-01-01T00:10:00Z\n")
    text = build(study, tmp_path / "record")
    rows = list(csv.DictReader(open(tmp_path / "record" / "runs.csv")))
    assert list(rows[0]) == RECORD_COLUMNS and len(rows) == 4
    assert {r["experiment"] for r in rows} == {"smoke"} and all(r["overrides"] for r in rows)
    assert "| yes | `table1`: Table I, 1-blob: lowest median final EMD OURS" in text or "| **no** | `table1`: Table I" in text
    assert "OURS ratio" in text and "repose floor" in text and "10.0 min" in text
    assert "Not run yet" in text                           # table2, letters, materials are missing


def test_report_shows_the_grading_metrics_of_a_levelling_grid(tmp_path):
    """+task=level runs get a grading table: medians of RMS before/after, its reduction, max, within."""
    sweep = tmp_path / "level"
    r = _cli("-m", "+task=level", "init=blob4", "planner=ours,diff_map", "seed=0,1", "backend=push_model",
             "workspace.size_m=[1,1]", "volume_m3=4e-3", "sweeps=2", "progress=false", "rerun.enabled=false",
             f"hydra.sweep.dir={sweep}")
    assert r.returncode == 0, r.stdout + r.stderr
    md = write_report(sweep)["markdown"]
    assert "#### Task level: grading (medians over the runs)" in md and "within 1 cm final" in md
    for planner, label in (("ours", "OURS"), ("diff_map", "DIFF-MAP")):
        runs = [s for s in _summaries(sweep) if s["planner"] == planner]
        red = np.median([1 - s["final_rms_mm"] / s["initial_rms_mm"] for s in runs])
        final = np.median([s["final_rms_mm"] for s in runs])
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| **4-blobs** | {label} |"))
        assert f"-> {final:.2f} |" in line and f"{100 * red:.1f} %" in line
    # the figure of a levelling grid has a third panel, the RMS height error (three panels are wider)
    from PIL import Image

    with Image.open(sweep / "report" / "fig_task_level_blob4.png") as img:
        assert img.width > 1.4 * 1100


def test_the_lookahead_record_pairs_the_planners_seed_by_seed(tmp_path):
    """benchmarks/lookahead/make_record.py on issue 12's sand preset cut down (one task, 2 seeds, 3 sweeps,
    push model): one row per task with both planners' medians, the verdict, and runs.csv with plan_ms."""
    from benchmarks.lookahead.make_record import build, compare, wall_part_mm

    study = tmp_path / "study"
    r = _cli("-m", "+experiment=la_sand", "+la_task=sep2_blob1", "seed=0,1", "backend=push_model", "sweeps=3",
             "progress=false", "rerun.enabled=false", f"hydra.sweep.dir={study / 'la_sand'}")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 finished, 0 failed, 0 unfinished" in r.stdout
    text = build(study, tmp_path / "record")
    records = collect_runs(study / "la_sand")
    (row,) = compare(records)
    finals = {(x.key("planner"), x.key("seed")): x.key("final_emd_mm") for x in records}
    assert row["n"] == 2 and row["budget"] == 3 and (row["task"], row["init"]) == ("sep2", "blob1")
    assert row["la_mm"] == pytest.approx(np.median([finals[("lookahead", s)] for s in (0, 1)]))
    assert row["ours_mm"] == pytest.approx(np.median([finals[("ours", s)] for s in (0, 1)]))
    assert f"| sep2 | blob1 | 2 | 3 | {row['la_mm']:.2f} | {row['ours_mm']:.2f} |" in text
    assert "la_letters: not run yet" in text
    assert (tmp_path / "record" / "fig_sep2_blob1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(open(tmp_path / "record" / "runs.csv")))
    assert len(rows) == 4 and all(float(x["plan_ms_max"]) >= float(x["plan_ms_median"]) > 0 for x in rows)
    assert all("+la_task=sep2_blob1" in x["overrides"] for x in rows)
    target = np.zeros((25, 25))
    target[12, 12] = 0.01
    corner = np.zeros((25, 25))
    corner[0, 0] = 0.01                              # everything in the corner cell, against two walls
    for name, final, expected in (("same", target, 0.0), ("corner", corner, np.hypot(12, 12) * 20.0)):
        (tmp_path / name).mkdir()
        np.savez(tmp_path / name / "heightmaps.npz", final=final, target=target, resolution_m=0.02)
        assert wall_part_mm(tmp_path / name) == pytest.approx(expected, abs=1e-9)


def _fake_run(folder: Path, seed: int, final_m: np.ndarray, target_m: np.ndarray, final_emd_mm: float,
              noise_m: float = 0.0005, planner: str = "ours"):
    """A finished table1 run folder as the episode CLI writes it (the files sensing_bias reads)."""
    folder.mkdir(parents=True)
    initial_m = np.roll(final_m, 4, axis=0)            # the same map, 8 cm away
    np.savez(folder / "heightmaps.npz", target=target_m, initial=initial_m, final=final_m,
             resolution_m=0.02, origin_m=np.zeros(2))
    cfg = {"planner": {"name": planner}, "init": {"name": "blob1"}, "task": {"name": "gather"},
           "backend": {"camera": {"noise_m": noise_m}, "material": {"name": "sand"}}}
    (folder / "summary.json").write_text(json.dumps({"config": cfg, "status": "finished", "seed": seed,
                                                     "initial_emd_mm": 50.0, "final_emd_mm": final_emd_mm}))
    (folder / ".hydra").mkdir()
    (folder / ".hydra" / "overrides.yaml").write_text(
        f"- +experiment=table1\n- init=blob1\n- seed={seed}\n- planner={planner}\n- hydra.launcher.n_jobs=2\n")


def test_sensing_bias_removes_the_clip_bias_and_pairs_reruns(tmp_path):
    """benchmarks/reproduction/sensing_bias.py: a final map that is the target plus the old fuser's
    sigma / sqrt(2 pi) on every cell is estimated at the target's EMD (0); a re-run pairs by overrides."""
    from benchmarks.reproduction.sensing_bias import main

    target = np.zeros((10, 10))
    target[4:6, 4:6] = 0.03
    bias = 0.0005 / np.sqrt(2 * np.pi)
    _fake_run(tmp_path / "study" / "table1" / "0_run", 0, target + bias, target, 10.0)
    _fake_run(tmp_path / "rerun" / "table1" / "0_run", 0, target, target, 5.0)
    md, out_csv = tmp_path / "t.md", tmp_path / "t.csv"
    assert main([str(tmp_path / "study"), "--rerun", str(tmp_path / "rerun"), "--md", str(md),
                 "--csv", str(out_csv)]) == 0
    row = [line for line in md.read_text().splitlines() if line.startswith("| table1 blob1")][0].split(" | ")
    assert row[1:6] == ["1", "10.0", "0.20", "0.0", "0.00"]      # recorded 10 mm; the estimate: none left
    assert row[7:9] == ["5.0", "0.10"]                            # the re-run's recorded EMDs
    assert row[6] == "1" and row[-1].startswith("0.41")           # re-run paired; the paper's ratio
    lines = out_csv.read_text().splitlines()
    assert len(lines) == 2 and lines[1].endswith("+experiment=table1 init=blob1 seed=0 planner=ours")  # hydra keys dropped
    assert float(lines[1].split(",")[6]) == 10.0                  # the recorded run with the same overrides
    # several planners: one row each, the paper's ratio of that planner's column (MAX-OT 0.93 on 1-blob)
    _fake_run(tmp_path / "study" / "table1" / "1_run", 0, target + bias, target, 20.0, planner="max_ot")
    _fake_run(tmp_path / "rerun" / "table1" / "1_run", 0, target, target, 8.0, planner="max_ot")
    assert main([str(tmp_path / "study"), "--rerun", str(tmp_path / "rerun"), "--planner", "ours,max_ot",
                 "--md", str(md), "--csv", str(out_csv)]) == 0
    rows = [line.split(" | ") for line in md.read_text().splitlines() if "| table1 blob1 |" in line]
    assert [(r[0], r[3], r[8], r[-1]) for r in rows] == [("| ours", "10.0", "5.0", "0.41 |"),
                                                          ("| max_ot", "20.0", "8.0", "0.93 |")]
    lines = out_csv.read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == ["ours", "max_ot"]
    assert float(lines[2].split(",")[6]) == 20.0                  # max_ot paired with max_ot's recorded run
    with pytest.raises(SystemExit, match="no finished diff_map runs"):
        main([str(tmp_path / "study"), "--planner", "ours,diff_map"])
    with pytest.raises(SystemExit, match="give --rerun"):
        main([str(tmp_path / "study"), "--csv", str(out_csv)])
    with pytest.raises(SystemExit, match="not a folder"):
        main([str(tmp_path / "missing")])
