"""Which part of a resolved config decides an episode's result, and how two configs differ.

Used to recognise a finished run of the same configuration (:mod:`sandsim.experiment.orchestration`'s resume),
a checkpoint of the same episode (:mod:`sandsim.experiment.checkpoint`), and the runs a report may put side by
side (:mod:`sandsim.report`). Imports nothing of the episode or the orchestration. What of the
planner's settings decides a result the planner says itself (:meth:`planners.base.Planner.resolved_config`,
:meth:`planners.base.Planner.result_irrelevant_keys`).
"""

from __future__ import annotations

import importlib
import json

from planners.base import Planner, fill_absent, key_parent
from planners.heightmap import Grid

__all__ = ["NON_RESULT_KEYS", "METRIC_ONLY_KEYS", "ADDED_SETTINGS", "MOVED_MODULES", "comparable_config", "config_differences", "planner_class",
           "reproducing_overrides"]

#: top-level config keys that do not change an episode's result (ignored when comparing runs)
NON_RESULT_KEYS = ("callbacks", "progress", "resume", "rerun", "checkpoint")


#: settings that change only a reported metric, not the episode (a run made before one existed
#: is the same run)
METRIC_ONLY_KEYS = (("metrics", "grade_tolerance_m"),)


#: world settings added after runs were stored, with the value that reproduces the runs made
#: before them (a stored run that lacks one is the same run as one with that value): the blade's
#: wall clearances of the simulator (issue 25; before it, two particle diameters everywhere)
ADDED_SETTINGS = ((("backend", "spatula", "wall_clearance_m"), None),
                  (("backend", "spatula", "wall_face_clearance_m"), None))


#: modules that moved after runs were stored (issue 27, sandsim/ grouped by role), old -> new prefix of
#: a ``_target_``: a stored run whose backend is ``sandsim.backends.sim.SimWorld`` is the same run as
#: one with ``sandsim.world.backends.sim.SimWorld``
MOVED_MODULES = (("sandsim.backends.", "sandsim.world.backends."),)


def _moved_targets(node) -> None:
    """Rewrite, in place, every ``_target_`` under ``node`` that names a module of :data:`MOVED_MODULES`."""
    if isinstance(node, dict):
        target = node.get("_target_")
        if isinstance(target, str):
            for old, new in MOVED_MODULES:
                if target.startswith(old):
                    node["_target_"] = new + target[len(old):]
        for v in node.values():
            _moved_targets(v)
    elif isinstance(node, list):
        for v in node:
            _moved_targets(v)


def planner_class(node: dict) -> type[Planner]:
    """The planner class a config node's ``_target_`` names; :class:`~planners.base.Planner` when it
    names none, does not import here, or is no planner."""
    module, _, name = str(node.get("_target_", "")).rpartition(".")
    try:
        klass = getattr(importlib.import_module(module), name)
    except Exception:  # noqa: BLE001 - a planner from elsewhere: compared setting by setting
        return Planner
    return klass if isinstance(klass, type) and issubclass(klass, Planner) else Planner


def comparable_config(config: dict) -> dict:
    """The part of a resolved config that decides an episode's result (JSON-normalised). The planner's
    node is as the planner reads it on this grid (:meth:`~planners.base.Planner.resolved_config`:
    ``solver: auto`` is the solver it resolves to, POT up to 50 x 50, so runs stored with ``solver: pot``
    there are the same runs), without the settings it says cannot change this task's result
    (:meth:`~planners.base.Planner.result_irrelevant_keys`; a task grades when ``task.blade`` is
    ``grade``, ``+task=level``), so a run made before one of them existed is the same run. A
    ``_target_`` naming a module that has moved since (:data:`MOVED_MODULES`) reads as its new name."""
    c = json.loads(json.dumps(config, default=str))
    for k in NON_RESULT_KEYS:
        c.pop(k, None)
    for group, key in METRIC_ONLY_KEYS:
        if isinstance(c.get(group), dict):
            c[group].pop(key, None)
    fill_absent(c, ADDED_SETTINGS)
    _moved_targets(c)
    planner = c.get("planner")
    if isinstance(planner, dict):
        ws = c.get("workspace") if isinstance(c.get("workspace"), dict) else {}
        try:
            n_cells = Grid.for_workspace(tuple(ws["size_m"]), float(ws["resolution_m"])).n_cells
        except (KeyError, TypeError, ValueError):
            n_cells = None
        klass = planner_class(planner)
        planner = c["planner"] = klass.resolved_config(planner, n_cells)
        task = c.get("task")
        for path in klass.result_irrelevant_keys(isinstance(task, dict) and task.get("blade") == "grade"):
            parent = key_parent(planner, path)
            if parent is not None:
                parent.pop(path[-1], None)
    return c


def reproducing_overrides(config: dict) -> list[str]:
    """The overrides that re-run a stored run made before some settings existed: each setting it lacks
    (:data:`ADDED_SETTINGS`, the planner's :attr:`~planners.base.Planner.added_settings`) set to the
    value it ran with, e.g. ``backend.spatula.wall_clearance_m=null`` (``python -m sandsim`` plus the
    run's own overrides plus these re-runs it today)."""
    def absent(node, path):
        parent = key_parent(node, path)
        return parent is not None and path[-1] not in parent

    def value(v):
        return "null" if v is None else json.dumps(v)

    out = [f"{'.'.join(p)}={value(v)}" for p, v in ADDED_SETTINGS if absent(config, p)]
    planner = config.get("planner")
    if isinstance(planner, dict):
        klass = planner_class(planner)
        node = klass.current_layout(json.loads(json.dumps(planner, default=str)))
        out += [f"planner.{'.'.join(p)}={value(v)}" for p, v in klass.added_settings if absent(node, p)]
    return out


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
