"""The sense-plan-act episode: ``run(cfg, out_dir)`` composes nothing and knows no Hydra internals.

Data flows one way: observe the height map, plan a sweep, execute it, show the planner the maps
before and after it (``Planner.observe``, for planners that adapt), log. Outputs in ``out_dir``:

* ``metrics.csv``: ``step,emd_mm,iou,plan_ms,rms_mm,max_abs_mm,within_tol``; row 0 is the initial
  state, then one row per sweep, appended (and fsynced) as the run goes (the grading metrics:
  :func:`planners.metrics.grade_errors` at ``metrics.grade_tolerance_m``);
* ``steps.jsonl``: one JSON object per sweep (the sweep, the world's step info such as lost volume);
* ``heightmaps.npz``: ``target``, ``initial``, ``final`` (metres), ``resolution_m``, ``origin_m``;
* ``summary.json``: the run's configuration keys and results, written last and atomically, so its
  presence marks a finished run.

Bad configuration is rejected by :func:`build` before anything is written.
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf

from planners.base import Planner, PlannerError, TargetReached
from planners.heightmap import Grid, HeightMap, Sweep
from planners.metrics import DEFAULT_GRADE_TOLERANCE_M, DEFAULT_IOU_THRESHOLD_M, emd_mm, grade_errors, iou
from sandsim.experiment.cli_checks import CONF_DIR
from sandsim.experiment.limits import check_grid_size, check_memory
from sandsim.tasks import Task
from sandsim.tasks.inits import InitialDistribution
from sandsim.world import World, WorldError
from tabletop.io import CsvAppender, atomic_save_npz, atomic_write_json

__all__ = ["Episode", "EpisodeCallback", "build", "check_config", "run", "ConfigError", "METRICS_HEADER",
           "episode_rngs", "start_episode", "measure"]

log = logging.getLogger("sandsim")

METRICS_HEADER = ["step", "emd_mm", "iou", "plan_ms", "rms_mm", "max_abs_mm", "within_tol"]


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the setting and the valid choices."""


class EpisodeCallback:
    """Hooks for loggers (e.g. Rerun). They observe; they never change the episode. The episode
    computes each map's metrics once: at ``on_start`` they are ``episode.initial_row`` (row 0 of
    ``metrics.csv``), at ``on_step`` the ``row`` it passes."""

    def on_start(self, episode: "Episode", initial: HeightMap, target: HeightMap) -> None: ...

    def on_step(self, episode: "Episode", step: int, sweep: Sweep | None, current: HeightMap,
                row: dict, info: dict) -> None: ...

    def on_end(self, episode: "Episode", summary: dict) -> None: ...


@dataclass
class Episode:
    """Everything one episode needs, built and validated from config by :func:`build`."""

    world: World
    planner: Planner
    task: Task
    init: InitialDistribution
    grid: Grid
    sweeps: int
    seed: int
    iou_threshold_m: float = DEFAULT_IOU_THRESHOLD_M
    callbacks: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    progress: bool = True
    grade_tolerance_m: float = DEFAULT_GRADE_TOLERANCE_M
    checkpoint: bool = True         # checkpoint.pkl after every sweep (sandsim.experiment.checkpoint)
    checkpoint_keep: str = "latest"
    resume: bool = True             # continue from the run folder's checkpoint when it has one
    initial_row: dict = field(default_factory=dict)  # metrics.csv's row 0, set by run_episode before on_start


def _instantiate(node, what: str, **kwargs):
    from hydra.utils import instantiate

    if isinstance(node, DictConfig):  # a node built on its own (sandsim.envs.PlannerPolicy) is checked too
        _check_settings(node, what)
        _check_types(node, what)
    try:
        return instantiate(node, **kwargs)
    except Exception as exc:  # Hydra wraps constructor errors in InstantiationException
        cause = exc  # the constructor's own error: the first one in the chain not raised by Hydra
        while cause.__cause__ is not None and type(cause).__module__.startswith(("hydra.", "omegaconf.")):
            cause = cause.__cause__
        where, inner = _failed_node(exc, node, what)
        if isinstance(cause, TypeError) and "unexpected keyword argument" in str(cause):
            raise ConfigError(_not_a_setting(where, cause, _parameters(inner))) from None
        if isinstance(cause, (ValueError, TypeError, FileNotFoundError)):
            # a nested node's constructor names its keys as top-level ones: name them where they are
            text = str(cause) if where == what else re.sub(rf"\b{re.escape(what)}\.", f"{where}.", str(cause))
            raise ConfigError(f"{where}: {text}") from None
        if isinstance(cause, (ImportError, AttributeError)) and "Error locating target" in str(exc):
            while (cause.__cause__ or cause.__context__) is not None:  # the import's own error
                cause = cause.__cause__ or cause.__context__
            raise ConfigError(f"{what}._target_={node.get('_target_')!r} cannot be imported: it must name a class "
                              f"importable here ({type(cause).__name__}: {cause})") from None
        raise


def _failed_node(exc: Exception, node, what: str):
    """``(key, node)`` of the config node whose constructor raised ``exc``: ``(what, node)``, or a node
    nested in it (``planner.ours``, a planner built on another one), named by Hydra's ``full_key``."""
    m = re.search(r"full_key: (\S+)", str(exc))
    if not (m and m.group(1).startswith(f"{what}.") and isinstance(node, DictConfig)):
        return what, node
    inner = OmegaConf.select(node, m.group(1)[len(what) + 1:])
    return (m.group(1), inner) if isinstance(inner, DictConfig) else (what, node)


def _not_a_setting(what: str, exc: TypeError, valid: list[str]) -> str:
    """The message for a constructor's "unexpected keyword argument" (a key added with ``+``)."""
    m = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
    key = f"{what}.{m.group(1)}" if m else what
    return f"{key} is not a setting of {what} ({exc}); valid settings: {', '.join(valid)}"


def _built(obj, kind: type, what: str):
    """``obj`` when it is a ``kind``; else a :class:`ConfigError` naming the ``_target_`` that built it."""
    if not isinstance(obj, kind):
        raise ConfigError(f"{what}._target_ must build a {kind.__module__}.{kind.__name__}, got {type(obj).__name__}")
    return obj


def _parameters(node) -> list[str]:
    """Constructor parameters of a config node's ``_target_`` (for "valid settings" messages)."""
    import inspect

    from hydra.utils import get_class

    names: list[str] = []
    try:
        for klass in inspect.getmro(get_class(node["_target_"])):
            if "__init__" in vars(klass):
                for p in inspect.signature(klass.__init__).parameters.values():
                    if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and p.name not in names:
                        names.append(p.name)
    except Exception:  # noqa: BLE001 - a message helper must never mask the real error
        pass
    return sorted(names)


def check_config(cfg: DictConfig) -> None:
    """The checks of :func:`build` that need no object built: a task and every group chosen, every
    setting resolvable and, where it is a number, finite (nan, inf and -inf are refused in every
    group), groups of settings where groups belong, and the settings of ``task``, ``planner``,
    ``init``, ``backend`` and ``callbacks`` of the types their constructors declare (a number, an
    integer, true or false). Raises :class:`ConfigError` naming the setting."""
    if "task" not in cfg or cfg.task is None:
        raise ConfigError(no_task_message())
    for key in ("planner", "init", "backend"):
        if key not in cfg or cfg[key] is None:
            raise ConfigError(f"the config has no '{key}' group; choose one with {key}=<name>")
    _check_settings(cfg)
    for key in ("task", "planner", "init", "backend", "workspace", "metrics", "callbacks"):
        if cfg.get(key) is not None and not isinstance(cfg[key], DictConfig):
            raise ConfigError(f"{key}={cfg[key]!r} must be a group of settings ({key}.<key>=...), not a single value")
    for key in ("task", "planner", "backend"):
        _check_types(cfg[key], key)
    _check_types(cfg.init, "init", InitialDistribution)
    for key, node in (cfg.get("callbacks") or {}).items():
        if isinstance(node, DictConfig):
            _check_types(node, f"callbacks.{key}")
        elif node:  # +callbacks.x=1: a callback is a group with a _target_ (a false value is none)
            raise ConfigError(f"callbacks.{key}={node!r} must be a group of settings with a _target_ "
                              f"(callbacks.{key}._target_=...), or null")


def build(cfg: DictConfig) -> Episode:
    """Validate ``cfg`` (:func:`check_config` first) and build the episode's objects (no file is
    written here)."""
    check_config(cfg)
    ws = cfg.workspace
    size = _numbers(ws.size_m, "workspace.size_m")
    origin = _numbers(ws.get("origin_m", (0.0, 0.0)), "workspace.origin_m")
    resolution = _number(ws.resolution_m, "workspace.resolution_m")
    _check_workspace(size, resolution, origin)
    try:
        grid = Grid.for_workspace(size, resolution, origin)
    except ValueError as exc:
        raise ConfigError(f"workspace: {exc}") from None
    seed = cfg.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed={seed!r} must be a non-negative integer")
    volume = _number(cfg.volume_m3, "volume_m3")
    if not volume > 0 or not np.isfinite(volume):
        raise ConfigError(f"volume_m3={cfg.volume_m3!r} must be a positive volume in m^3")
    x0, x1, y0, y1 = grid.extent_m
    init_cfg = OmegaConf.to_container(cfg.init, resolve=True)
    init_cfg.pop("_target_", None)
    try:
        init = InitialDistribution(**init_cfg, seed=seed, workspace_m=(x0, x1, y0, y1))
    except TypeError as exc:
        valid = sorted(f for f in InitialDistribution.__dataclass_fields__ if f not in ("seed", "workspace_m"))
        raise ConfigError(_not_a_setting("init", exc, valid)) from None
    except ValueError as exc:
        raise ConfigError(f"init: {exc}") from None
    task = _built(_instantiate(cfg.task, "task"), Task, "task")
    try:  # a target that cannot be drawn (disks that do not fit) is a configuration error too
        if hasattr(task, "check"):
            task.check(grid, target_rng(seed))
    except ValueError as exc:
        raise ConfigError(f"task: {exc}") from None
    planner = _built(_instantiate(cfg.planner, "planner"), Planner, "planner")
    # the task's blade rule: a grading task holds the blade at its surface (Planner.set_task)
    planner.set_task(bool(getattr(task, "grades", False)), task.blade_height_m)
    try:  # a map too large for the memory its transport problems need (sandsim.experiment.limits)
        check_memory(grid, size, resolution, planner)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    sweeps = cfg.get("sweeps")
    if sweeps is None:
        sweeps = default_budget(getattr(task, "default_sweeps", None) or init.default_sweeps, grid)
    if isinstance(sweeps, bool) or not isinstance(sweeps, int) or sweeps < 0:
        raise ConfigError(f"sweeps={sweeps!r} must be a non-negative integer number of sweeps")
    threshold = _number(cfg.get("metrics", {}).get("iou_threshold_m", DEFAULT_IOU_THRESHOLD_M),
                        "metrics.iou_threshold_m")
    if not threshold >= 0:
        raise ConfigError(f"metrics.iou_threshold_m={threshold} must be non-negative metres")
    tolerance = _number(cfg.get("metrics", {}).get("grade_tolerance_m", DEFAULT_GRADE_TOLERANCE_M),
                        "metrics.grade_tolerance_m")
    if not (tolerance > 0 and np.isfinite(tolerance)):
        raise ConfigError(f"metrics.grade_tolerance_m={tolerance} must be a positive height in metres")
    checkpointing, keep, resume = _checkpoint_settings(cfg)
    factory = _instantiate(cfg.backend, "backend", _partial_=True)
    try:
        world = factory(grid=grid, volume_m3=volume)
    except TypeError as exc:
        if any(f"argument '{k}'" in str(exc) for k in cfg.backend if not str(k).startswith("_")):
            raise ConfigError(_not_a_setting("backend", exc, _parameters(cfg.backend))) from None
        raise ConfigError(f"backend: {exc}") from None
    except (ValueError, FileNotFoundError) as exc:
        raise ConfigError(f"backend: {exc}") from None
    _built(world, World, "backend")
    try:  # e.g. volume_m3=1e9: more material than the world holds
        if hasattr(world, "check_initial"):
            world.check_initial(init)
    except ValueError as exc:
        world.close()
        raise ConfigError(f"backend: {exc}") from None
    try:
        callbacks = [_built(_instantiate(c, f"callbacks.{k}"), EpisodeCallback, f"callbacks.{k}")
                     for k, c in (cfg.get("callbacks") or {}).items() if c]
    except ConfigError:
        world.close()
        raise
    meta = {
        "task": getattr(task, "name", "task"),
        "planner": planner.name,
        "init": init.name,
        "seed": seed,
        "backend": getattr(world, "name", type(world).__name__),
        "sweeps": sweeps,
        "volume_m3": volume,
    }
    if "material" in cfg and cfg.material is not None:
        meta["material"] = cfg.material.get("name")
    return Episode(world, planner, task, init, grid, sweeps, seed, threshold, callbacks, meta,
                   bool(cfg.get("progress", True)), tolerance, checkpointing, keep, resume)


def _checkpoint_settings(cfg) -> tuple[bool, str, bool]:
    """``(checkpoint.enabled, checkpoint.keep, resume)``, checked (see :mod:`sandsim.experiment.checkpoint`)."""
    from sandsim.experiment.checkpoint import KEEP

    node = cfg.get("checkpoint")
    node = {} if node is None else node
    if not isinstance(node, DictConfig) and not isinstance(node, dict):
        raise ConfigError(f"checkpoint={node!r} must be a group of settings (checkpoint.enabled, checkpoint.keep)")
    unknown = sorted(set(node) - {"enabled", "keep"})
    if unknown:
        raise ConfigError(f"checkpoint.{unknown[0]} is not a setting; valid settings: enabled, keep")
    enabled, keep, resume = node.get("enabled", True), node.get("keep", "latest"), cfg.get("resume", True)
    if not isinstance(enabled, bool):
        raise ConfigError(f"checkpoint.enabled={enabled!r} must be true or false")
    if keep not in KEEP:
        raise ConfigError(f"checkpoint.keep={keep!r} is not valid; valid: {', '.join(KEEP)}")
    if not isinstance(resume, bool):
        raise ConfigError(f"resume={resume!r} must be true or false")
    return enabled, str(keep), resume


#: the paper's table, over which its sweep budgets were set (0.5 m x 0.5 m)
PAPER_AREA_M2 = 0.25


def default_budget(paper_sweeps: int, grid) -> int:
    """The sweep budget when ``sweeps`` is null: the paper's budget for the task or init (set for
    its 0.25 m^2 table) at the same number of sweeps per square metre, ``round(N * A / 0.25 m^2)``
    with ``A`` the workspace area (at least 1 sweep). On the paper's table that is the paper's
    budget; a 1 m x 1 m site gets four times as many sweeps of the same 7 cm blade."""
    area_m2 = grid.n_cells * grid.cell_area_m2
    return max(1, int(round(paper_sweeps * area_m2 / PAPER_AREA_M2))) if paper_sweeps else int(paper_sweeps)


def _check_settings(cfg: DictConfig, key: str = "") -> None:
    """Refuse a setting anywhere in ``cfg`` (the config at ``key``: every group, nested nodes and
    lists included) that does not resolve (``${nosuch}``) or is a number that is not finite (nan,
    inf, -inf), naming its key."""
    from omegaconf.errors import OmegaConfBaseException

    from sandsim.experiment.cli_checks import non_finite

    try:
        settings = OmegaConf.to_container(cfg, resolve=True)
    except OmegaConfBaseException as exc:
        where = getattr(exc, "full_key", None) or key or "the config"
        reason = (getattr(exc, "msg", None) or str(exc)).strip().splitlines()[0]
        raise ConfigError(f"{where}: {reason}") from None
    msg = non_finite(settings, key)
    if msg:
        raise ConfigError(msg)


def _check_types(node: DictConfig, what: str, klass: type | None = None) -> None:
    """Refuse a setting of ``node`` whose value is not of the type the constructor of ``klass`` (by
    default the node's ``_target_``) declares for it, where that is a number, an integer or a bool
    (optionally null); other settings are left to the constructor. A nested node with a ``_target_``
    of its own (``planner.ours``) is checked against its constructor."""
    if klass is None:
        import importlib

        module, _, name = str(node.get("_target_")).rpartition(".")
        try:
            klass = getattr(importlib.import_module(module), name)
        except Exception:  # noqa: BLE001 - an unknown _target_ is reported when it is instantiated
            return
        if not isinstance(klass, type):
            return
    declared = _declared_types(klass)
    for key in node:
        if isinstance(node[key], DictConfig) and "_target_" in node[key] and not str(key).startswith("_"):
            _check_types(node[key], f"{what}.{key}")
            continue
        kinds = declared.get(key)
        if kinds is None or str(key).startswith("_"):
            continue
        value = node[key]
        if not _is_kind(value, kinds):
            shown = OmegaConf.to_container(value) if isinstance(value, (DictConfig, ListConfig)) else value
            allowed = " or ".join([{bool: "true or false", int: "an integer", float: "a number"}[k]
                                   for k in (float, int, bool) if k in kinds and not (k is int and float in kinds)]
                                  + (["null"] if type(None) in kinds else []))
            raise ConfigError(f"{what}.{key}={shown!r} must be {allowed}")


#: the declared types :func:`_check_types` checks; any other annotation is left to the constructor
_SIMPLE_KINDS = {float, int, bool, type(None)}


def _declared_types(klass: type) -> dict[str, set]:
    """``{parameter: {float, int, bool, NoneType} subset}`` of the constructor parameters (over the
    class's MRO) annotated with numbers or bools only (``float``, ``int | None``, ``bool``)."""
    import inspect
    import types
    import typing

    out: dict[str, set] = {}
    for k in inspect.getmro(klass):
        init = vars(k).get("__init__")
        if init is None:
            continue
        try:
            hints = typing.get_type_hints(init)
        except Exception:  # noqa: BLE001 - an annotation that does not resolve here: no check
            continue
        for name, hint in hints.items():
            union = typing.get_origin(hint) in (typing.Union, types.UnionType)
            kinds = set(typing.get_args(hint)) if union else {hint}
            if name not in out and name != "return" and kinds <= _SIMPLE_KINDS and kinds - {type(None)}:
                out[name] = kinds
    return out


def _is_kind(value, kinds: set) -> bool:
    if value is None or isinstance(value, bool):
        return type(value) in kinds
    if isinstance(value, int):
        return int in kinds or float in kinds
    return isinstance(value, float) and float in kinds


def _check_workspace(size: tuple[float, ...], resolution: float, origin: tuple[float, ...]) -> None:
    """The workspace's settings, in their own keys (:meth:`Grid.for_workspace` checks them too)."""
    text = "[" + ", ".join(f"{v:g}" for v in size) + "]"
    if len(size) != 2 or not min(size) > 0:
        raise ConfigError(f"workspace.size_m={text} must be two positive lengths in metres, e.g. [0.5, 0.5]")
    if not resolution > 0:
        raise ConfigError(f"workspace.resolution_m={resolution:g} must be a positive cell size in metres")
    if len(origin) != 2:
        raise ConfigError(f"workspace.origin_m={list(origin)} must be two coordinates in metres, e.g. [0.0, 0.0]")
    try:  # e.g. workspace.resolution_m=1e-6: refused before any array exists
        check_grid_size(size, resolution)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    cells = np.asarray(size) / resolution
    if np.any(np.abs(cells - np.round(cells)) > 1e-6):
        raise ConfigError(f"workspace.size_m={text} is not a whole number of workspace.resolution_m={resolution:g} "
                          "m cells: choose a size that is a multiple of the resolution")


def _number(value, key: str) -> float:
    """``value`` as a finite float, or a :class:`ConfigError` naming ``key``."""
    from sandsim.experiment.cli_checks import FINITE

    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}={value!r} is not a number") from None
    if not np.isfinite(number):
        raise ConfigError(f"{key}={value!r} {FINITE}")
    return number


def _numbers(values, key: str) -> tuple[float, ...]:
    try:
        if not isinstance(values, (list, tuple, ListConfig)):
            raise TypeError(values)
        numbers = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}={values!r} must be a list of numbers, e.g. [0.5, 0.5]") from None
    if not all(np.isfinite(numbers)):
        raise ConfigError(f"{key}={values!r} must be a list of finite numbers, e.g. [0.5, 0.5]")
    return numbers


def target_rng(seed: int) -> np.random.Generator:
    """The generator an episode of ``seed`` draws its target from."""
    return np.random.default_rng([seed, 1])


def no_task_message() -> str:
    names = ", ".join(available("task"))
    return ("no task chosen: add +task=<name> to the command, e.g. "
            "`python -m sandsim +task=letter planner=ours`. Tasks: " + names)


def available(group: str) -> list[str]:
    """Option names of a config group (the YAML files under conf/<group>/)."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def measure(current: HeightMap, target: HeightMap, threshold: float) -> tuple[float, float]:
    """An episode's metrics of ``current`` against ``target``: ``(EMD in mm, IoU at threshold_m)``."""
    return emd_mm(current, target), iou(current, target, threshold)


def episode_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The random generators of the episode with ``seed``: ``(target's, planner's)``. The planner's
    one is drawn from once per sweep, in order (:class:`sandsim.envs.PlannerPolicy` replays it)."""
    return target_rng(seed), np.random.default_rng([seed, 2])


def start_episode(ep: Episode, rng_target: np.random.Generator) -> tuple[HeightMap, HeightMap]:
    """Lay out the initial distribution in ``ep.world`` and draw the target: ``(initial, target)``."""
    ep.world.reset(ep.init)
    initial = ep.world.observe()
    if initial.grid != ep.grid:
        raise WorldError(f"backend {ep.meta['backend']} observed a map on {initial.grid}, expected {ep.grid}")
    return initial, ep.task.target(initial, rng_target)


def run(cfg: DictConfig, out_dir) -> dict:
    """Run one episode from ``cfg`` into ``out_dir`` and return its summary."""
    episode = build(cfg)
    return run_episode(episode, out_dir, config=OmegaConf.to_container(cfg, resolve=True))


def run_episode(ep: Episode, out_dir, config: dict | None = None) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if hasattr(ep.world, "set_output_dir"):  # worlds that write files of their own (hardware trajectories)
        ep.world.set_output_dir(out)
    rng_target, rng_plan = episode_rngs(ep.seed)
    summary: dict[str, Any] = dict(ep.meta)
    summary["status"] = "running"
    t_start = time.perf_counter()
    clock = _Clock()
    from sandsim.experiment import checkpoint as ckpt

    fp = ckpt.fingerprint(config, ep.meta)
    try:
        saved = ckpt.load(out, fp) if ep.resume and ep.checkpoint else None
    except ckpt.CheckpointError as exc:
        ep.world.close()
        raise ConfigError(str(exc)) from None
    if saved is None:
        ckpt.remove(out)  # a checkpoint of a run that is started over
    with ep.world:
        if saved is None:
            with clock("reset"):
                initial, target = start_episode(ep, rng_target)
            ep.planner.reset()   # a fresh episode (a resumed one keeps the checkpoint's planner)
            with clock("metrics"):
                e0, i0 = measure(initial, target, ep.iou_threshold_m)
            g0 = grade_errors(initial, target, ep.grade_tolerance_m)
            metrics = CsvAppender(out / "metrics.csv", METRICS_HEADER)
            steps_log = open(out / "steps.jsonl", "w", encoding="utf-8")
            metrics.append({"step": 0, "emd_mm": e0, "iou": i0, "plan_ms": 0.0, **g0})
            current, done, lost, last = initial, 0, 0.0, (e0, i0, g0)
        else:  # an interrupted episode: on from its last completed sweep (sandsim.experiment.checkpoint)
            with clock("reset"):
                initial, target, current = saved["initial"], saved["target"], saved["current"]
                e0, i0, g0 = saved["initial_metrics"]
                done, lost, last = int(saved["step"]), float(saved["lost"]), saved["last_metrics"]
                ep.planner = saved["planner"]
                rng_plan.bit_generator.state = saved["rng_plan"]
                ep.world.restore(saved["world"])
                metrics = CsvAppender.resume(out / "metrics.csv", METRICS_HEADER, done + 1)
                steps_log = _resume_lines(out / "steps.jsonl", done)
                resumed = {"event": "resumed", "after_step": done, "exact": bool(ep.world.resumes_exactly)}
                if not ep.world.resumes_exactly:  # a real cell: sensed as it is now
                    current = ep.world.observe()
                    steps_log.write(json.dumps(resumed) + "\n")
                    steps_log.flush()
                summary["resumed"] = saved.get("resumed", []) + [resumed]
            log.info("resuming %s after sweep %d of %d", out, done, ep.sweeps)
        ep.initial_row = {"step": 0, "emd_mm": e0, "iou": i0, "plan_ms": 0.0, **g0}
        summary.update(initial_emd_mm=e0, initial_iou=i0, iou_threshold_m=ep.iou_threshold_m,
                       **{f"initial_{k}": v for k, v in g0.items()}, grade_tolerance_m=ep.grade_tolerance_m)
        with clock("logging"):
            for cb in ep.callbacks:
                cb.on_start(ep, initial, target)
        status = "finished"
        error = None
        bar = _progress(ep, done)
        try:
            for step in range(done + 1, ep.sweeps + 1):
                t0 = time.perf_counter()
                try:
                    sweep = ep.planner(current, target, rng_plan)
                except PlannerError as exc:  # TargetReached, or no reachable sweep left
                    status = "target_reached" if isinstance(exc, TargetReached) else "planner_stopped"
                    summary["stop_reason"] = str(exc)
                    log.info("stopping early at step %d: %s", step, exc)
                    break
                sweep = ep.task.grade(sweep, target)   # a grading task raises the blade
                plan_ms = 1000.0 * (time.perf_counter() - t0)
                with clock("execute"):
                    ckpt.kill_point("sweep", step)
                    info = ep.world.execute(sweep) or {}
                lost += float(info.get("lost_volume_m3", 0.0))
                with clock("observe"):
                    ckpt.kill_point("sensing", step)
                    before, current = current, ep.world.observe()
                    info = {**info, **ep.world.observation_info()}
                t1 = time.perf_counter()
                ep.planner.observe(before, sweep, current)   # planners that adapt to what they see
                plan_ms += 1000.0 * (time.perf_counter() - t1)
                clock.add("plan", plan_ms / 1000.0)
                with clock("metrics"):
                    e, i = measure(current, target, ep.iou_threshold_m)
                    row = {"step": step, "emd_mm": e, "iou": i, "plan_ms": plan_ms,
                           **grade_errors(current, target, ep.grade_tolerance_m)}
                metrics.append(row)
                steps_log.write(json.dumps({"step": step, "sweep": sweep.to_dict(),
                                            **{k: v for k, v in info.items() if _jsonable(v)}}) + "\n")
                steps_log.flush()
                os.fsync(steps_log.fileno())
                with clock("logging"):
                    for cb in ep.callbacks:
                        cb.on_step(ep, step, sweep, current, row, info)
                done, last = step, (e, i, {k: row[k] for k in g0})
                if ep.checkpoint:
                    with clock("checkpoint"):
                        ep.checkpoint = ckpt.save(out, {"fingerprint": fp, "step": done, "world": ep.world.state(),
                                        "planner": ep.planner, "rng_plan": rng_plan.bit_generator.state,
                                        "initial": initial, "target": target, "current": current,
                                        "initial_metrics": (e0, i0, g0), "last_metrics": last, "lost": lost,
                                        "resumed": summary.get("resumed", [])}, ep.checkpoint_keep) > 0
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(emd_mm=f"{e:.1f}", iou=f"{i:.2f}")
        except WorldError as exc:
            status, error = "failed", str(exc)
            log.error("episode stopped at sweep %d: %s", done + 1, exc)
        finally:
            if bar is not None:
                bar.close()
            metrics.close()
            steps_log.close()
        final_emd, final_iou, final_grade = last  # the metrics of the last observed map (row `done`)
        summary.update(
            status=status, sweeps_done=done, final_emd_mm=final_emd, final_iou=final_iou,
            emd_ratio=final_emd / e0 if e0 > 0 else 0.0, lost_volume_m3=lost,
            wall_s=time.perf_counter() - t_start,
            **{f"final_{k}": v for k, v in final_grade.items()},
        )
        summary.update(ep.world.summary_info())
        if error:
            summary["error"] = error
        atomic_save_npz(out / "heightmaps.npz", target=target.heights_m, initial=initial.heights_m,
                        final=current.heights_m, resolution_m=np.float64(ep.grid.resolution_m),
                        origin_m=np.asarray(ep.grid.origin_m, dtype=float))
        with clock("logging"):
            for cb in ep.callbacks:
                cb.on_end(ep, summary)
        summary["timing_s"] = {**clock.totals, "total": time.perf_counter() - t_start,
                               **ep.world.stats()}
    if config is not None:
        summary["config"] = config
    if status == "failed":
        atomic_write_json(out / "failed.json", summary)
        raise WorldError(error)
    atomic_write_json(out / "summary.json", summary)
    (out / "failed.json").unlink(missing_ok=True)  # an earlier stop this run resumed from
    ckpt.remove(out)  # summary.json is the record now
    return summary


def _resume_lines(path: Path, lines: int):
    """``steps.jsonl`` cut back to its first ``lines`` sweep lines and the event lines among them
    (an earlier resume's ``{"event": "resumed"}``), atomically, open for appending."""
    from tabletop.io import atomic_write_text

    kept, sweeps = [], 0
    if path.exists():
        with open(path, encoding="utf-8", newline="") as f:
            for line in f.read().splitlines(keepends=True):
                if sweeps == lines:
                    break
                kept.append(line)
                sweeps += not line.startswith('{"event"')
    if sweeps < lines:
        raise WorldError(f"{path} holds {sweeps} of the {lines} sweeps the checkpoint has done")
    atomic_write_text(path, "".join(kept))
    return open(path, "a", encoding="utf-8")


class _Clock:
    """Wall time per part of an episode (``summary.json``'s ``timing_s``: reset, plan, execute,
    observe, metrics, logging), for ``benchmarks/speed/bench_sim.py --episode``'s breakdown."""

    def __init__(self):
        self.totals: dict[str, float] = {}

    def add(self, part: str, seconds: float) -> None:
        self.totals[part] = self.totals.get(part, 0.0) + seconds

    def __call__(self, part: str):
        import contextlib

        @contextlib.contextmanager
        def timed():
            t0 = time.perf_counter()
            try:
                yield
            finally:
                self.add(part, time.perf_counter() - t0)

        return timed()


def _jsonable(v) -> bool:
    return isinstance(v, (int, float, str, bool, list, dict)) or v is None


def _progress(ep: Episode, done: int = 0):
    if not ep.progress or ep.sweeps == 0:
        return None
    from tqdm import tqdm

    desc = f"{ep.meta['task']}/{ep.meta['planner']}/{ep.meta['init']}/s{ep.seed}"
    return tqdm(total=ep.sweeps, initial=done, desc=desc, unit="sweep", leave=False, dynamic_ncols=True)


def one_line(summary: dict) -> str:
    """The one-line summary printed at the end of a run."""
    return (f"{summary['task']} {summary['planner']} init={summary['init']} seed={summary['seed']} "
            f"backend={summary['backend']}: {summary['sweeps_done']}/{summary['sweeps']} sweeps, "
            f"EMD {summary['initial_emd_mm']:.2f} -> {summary['final_emd_mm']:.2f} mm "
            f"(x{summary['emd_ratio']:.2f}), IoU {summary['initial_iou']:.2f} -> {summary['final_iou']:.2f} "
            f"[{summary['status']}, {summary['wall_s']:.1f} s]")
