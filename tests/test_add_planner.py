"""Adding a planner from outside the project, the standard Hydra way (docs/planners.md, "Add a planner").

A toy planner (a :class:`planners.Planner` subclass in a module of its own) and its YAML
``planner/toy.yaml`` are written into a temporary folder, with no edit to the project: the module is on
``PYTHONPATH``, the YAML's folder on Hydra's config search path (``hydra.searchpath=[file://DIR]`` or
``--config-dir DIR``). ``python -m sandsim`` then runs it as a single episode and in a multirun beside
OURS, and ``python -m sandsim.report`` reports both. Push model, 5 sweeps: a few seconds each.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sandsim.experiment.cli_checks import compose_command_line

ROOT = Path(__file__).resolve().parent.parent
SWEEPS = 5

TOY_MODULE = '''
"""A toy planner: sweep from the highest cell towards the target's centroid (deterministic)."""

import numpy as np

from planners import HeightMap, Planner, Sweep


class ToyPlanner(Planner):
    name = "toy"

    def _plan(self, current: HeightMap, target: HeightMap, rng) -> Sweep:
        xy = current.grid.centres_m()                      # (cells, 2), metres, C order
        weights = target.normalised()
        centroid = weights @ xy / weights.sum()
        far = np.linalg.norm(xy - centroid, axis=1) > current.resolution_m
        heights = np.where(far, current.heights_m.ravel(), -np.inf)  # a sweep of at least one cell
        return Sweep(xy[int(np.argmax(heights))], centroid, self.width_m)
'''

TOY_YAML = """\
# planner=toy: toy_planner_ext.ToyPlanner, a module on PYTHONPATH
_target_: toy_planner_ext.ToyPlanner
name: toy
width_m: 0.07
"""


@pytest.fixture(scope="module")
def outside(tmp_path_factory) -> Path:
    """A folder outside the project: ``toy_planner_ext.py`` and ``conf_extra/planner/toy.yaml``."""
    d = tmp_path_factory.mktemp("outside")
    (d / "toy_planner_ext.py").write_text(textwrap.dedent(TOY_MODULE))
    (d / "conf_extra" / "planner").mkdir(parents=True)
    (d / "conf_extra" / "planner" / "toy.yaml").write_text(TOY_YAML)
    return d


def _searchpath(outside: Path) -> str:
    return f"hydra.searchpath=[file://{outside / 'conf_extra'}]"


def _run(outside: Path, *args: str, module: str = "sandsim") -> subprocess.CompletedProcess:
    path = os.pathsep.join(p for p in (str(outside), os.environ.get("PYTHONPATH", "")) if p)
    env = dict(os.environ, PYTHONPATH=path, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env=env)


EPISODE = ["+task=gather", "backend=push_model", f"sweeps={SWEEPS}", "progress=false", "rerun.enabled=false"]


def test_the_project_is_not_edited(outside):
    assert not (ROOT / "conf" / "planner" / "toy.yaml").exists()
    assert not (ROOT / "toy_planner_ext.py").exists()


@pytest.mark.parametrize("form", ["hydra.searchpath", "--config-dir", "-cd"])
def test_a_planner_from_outside_runs_a_single_episode(outside, tmp_path, form):
    out = tmp_path / "run"
    where = [_searchpath(outside)] if form == "hydra.searchpath" else [form, str(outside / "conf_extra")]
    r = _run(outside, *where, *EPISODE, "planner=toy", f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["planner"], summary["status"], summary["sweeps_done"]) == ("toy", "finished", SWEEPS)
    assert summary["final_emd_mm"] < summary["initial_emd_mm"]
    assert len(list(csv.reader(open(out / "metrics.csv")))) == 1 + 1 + SWEEPS
    steps = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == SWEEPS


def test_a_planner_from_outside_in_a_multirun_beside_ours_and_its_report(outside, tmp_path):
    sweep = tmp_path / "sweep"
    r = _run(outside, "-m", _searchpath(outside), *EPISODE, "planner=toy,ours", "hydra/launcher=basic",
             f"hydra.sweep.dir={sweep}")
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    planners = {json.loads((job / "summary.json").read_text())["planner"] for job in jobs}
    assert len(jobs) == 2 and planners == {"toy", "ours"}
    r = _run(outside, str(sweep), module="sandsim.report")
    assert r.returncode == 0, r.stderr[-3000:]
    report = (sweep / "report" / "report.md").read_text()
    header = next(line for line in report.splitlines() if line.startswith("|  | INITIAL"))
    assert "OURS" in header and "TOY" in header
    with open(sweep / "report" / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted(row["planner"] for row in rows) == ["ours", "toy"]
    assert all(row["status"] == "finished" for row in rows)


@pytest.mark.parametrize("form", ["hydra.searchpath", "--config-dir"])
def test_the_check_lists_the_added_option_and_still_refuses_unknown_ones(outside, form):
    where = [_searchpath(outside)] if form == "hydra.searchpath" else [f"--config-dir={outside / 'conf_extra'}"]
    cfg, msg = compose_command_line([*where, "+task=gather", "planner=toy"])
    assert msg is None and cfg.planner._target_ == "toy_planner_ext.ToyPlanner"
    for argv in ([*where, "+task=gather", "planner=toyy"], ["-m", *where, "+task=gather", "planner=ours,toy,toyy"]):
        _, msg = compose_command_line(argv)
        assert msg is not None and "'planner' has no option 'toyy'" in msg
        assert "Available options in 'planner': diff_map, lookahead, max_ot, ours, ours_paper, toy" in msg
    # without the added folder, the option is unknown as before
    _, msg = compose_command_line(["+task=gather", "planner=toy"])
    assert msg.endswith("Available options in 'planner': diff_map, lookahead, max_ot, ours, ours_paper")


def test_options_between_the_overrides_are_refused_in_one_line():
    """Hydra's argument parser takes the overrides as one block: the check says so (status 2) where the
    app would print its usage."""
    _, msg = compose_command_line(["+task=gather", "-m", "planner=toy,ours"])
    assert msg.startswith("unrecognized arguments: planner=toy,ours (the overrides stand together")


def test_a_mistyped_folder_is_named(outside, tmp_path):
    _, msg = compose_command_line([f"hydra.searchpath=[file://{tmp_path / 'nosuch'}]", "+task=gather", "planner=toy"])
    assert "'planner' has no option 'toy'" in msg and f"no configs found at {tmp_path / 'nosuch'}" in msg
    _, msg = compose_command_line([f"--config-dir={tmp_path / 'nosuch'}", "+task=gather", "planner=toy"])
    assert msg == f"--config-dir={tmp_path / 'nosuch'}: no such directory (Hydra adds it to the config search path)"
    r = _run(outside, "-cd", str(tmp_path / "nosuch"), *EPISODE, "planner=toy", f"hydra.run.dir={tmp_path / 'r'}")
    assert r.returncode == 2 and r.stderr.strip().startswith("sandsim: error: --config-dir=")
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()
