"""Which part of a resolved config decides an episode's result, and how two configs differ.

Used to recognise a finished run of the same configuration (:mod:`sandsim.orchestration`'s resume),
a checkpoint of the same episode (:mod:`sandsim.checkpoint`), and the runs a report may put side by
side (:mod:`sandsim.report`). Imports nothing of the episode or the orchestration.
"""

from __future__ import annotations

import json

from planners.heightmap import Grid
from planners.ot import resolve_solver

__all__ = ["NON_RESULT_KEYS", "METRIC_ONLY_KEYS", "GRADING_ONLY_KEYS", "comparable_config", "config_differences"]

#: top-level config keys that do not change an episode's result (ignored when comparing runs)
NON_RESULT_KEYS = ("callbacks", "progress", "resume", "rerun", "checkpoint")


#: settings that change only a reported metric, not the episode (a run made before one existed
#: is the same run)
METRIC_ONLY_KEYS = (("metrics", "grade_tolerance_m"),)

#: planner settings that act only while the sweeps grade (a task with ``blade: grade``,
#: ``+task=level``): left out for every other task, where they cannot change the result, so a shaping
#: run made before one of them existed is the same run
GRADING_ONLY_KEYS = (("planner", "alpha_minus_grade"), ("planner", "carry_through"), ("planner", "carry_margin_m"))


def comparable_config(config: dict) -> dict:
    """The part of a resolved config that decides an episode's result (JSON-normalised)."""
    c = json.loads(json.dumps(config, default=str))
    for k in NON_RESULT_KEYS:
        c.pop(k, None)
    for group, key in METRIC_ONLY_KEYS:
        if isinstance(c.get(group), dict):
            c[group].pop(key, None)
    planner = c.get("planner")
    if isinstance(planner, dict) and planner.get("solver") == "auto":
        # solver=auto is the solver it resolves to on this grid (planners.ot.resolve_solver): POT up
        # to 50 x 50, so runs stored with solver=pot there are the same runs
        ws = c.get("workspace") if isinstance(c.get("workspace"), dict) else {}
        try:
            n_cells = Grid.for_workspace(tuple(ws["size_m"]), float(ws["resolution_m"])).n_cells
        except (KeyError, TypeError, ValueError):
            n_cells = None
        if n_cells is not None:
            planner["solver"] = resolve_solver("auto", n_cells)
    task = c.get("task")
    if not (isinstance(task, dict) and task.get("blade") == "grade"):
        for group, key in GRADING_ONLY_KEYS:
            if isinstance(c.get(group), dict):
                c[group].pop(key, None)
    return c


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys where two (nested) config dicts differ, with both values."""
    out = []
    for k in sorted(set(a) | set(b)):
        key = f"{prefix}{k}"
        va, vb = a.get(k, "<absent>"), b.get(k, "<absent>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, key + ".")
        elif va != vb:
            out.append(f"{key}: {_short(va)} vs {_short(vb)}")
    return out


def _short(v, limit: int = 80) -> str:
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."
