"""A Gymnasium environment for sweep shaping, ``sandsim/Shaping-v0``, and the planners as policies.

Registered on import::

    import gymnasium as gym
    import sandsim.envs  # noqa: F401  (registers sandsim/Shaping-v0)

    env = gym.make("sandsim/Shaping-v0", task="letter", backend="push_model")
    obs, info = env.reset(seed=0)

The environment composes the CLI's Hydra config (``conf/``, the same defaults: ``backend=sim``) from
keyword arguments and/or a list of overrides, and builds every episode with
:func:`sandsim.experiment.episode.build` and :func:`sandsim.experiment.episode.start_episode`, as ``python -m sandsim``
does; each ``reset`` builds a fresh world, so an episode starts exactly as the CLI's run of that seed.

* **Observation**: ``Dict(height, target, sweeps_left)``: the current and the target height map
  (float32 metres, the map's shape ``(nx, ny)``, index ``[i, j]`` = cell at x index i, y index j) and
  the sweeps left in the budget (``Discrete(sweeps + 1)``).
* **Action**: ``Box(-1, 1, (4,), float64)`` = ``(x_start, y_start, x_end, y_end)`` mapped linearly
  onto the workspace, ``x = (x_min + x_max)/2 + a (x_max - x_min)/2`` (same for y); the sweep's width
  is the config's ``planner.width_m`` (7 cm). float64, so a sweep survives the round trip
  (:func:`sweep_to_action`, :func:`action_to_sweep`) to within 1e-16 m; a :class:`PlannedAction`
  (what :class:`PlannerPolicy` returns) also carries its sweep exactly. Components outside [-1, 1]
  are clipped and counted in ``info``; NaN, infinite values or a wrong shape raise ``ValueError``.
* **Reward**: ``reward="emd_decrease"`` (default): ``EMD_before - EMD_after`` in mm, so an episode's
  return is the EMD it removed; ``reward="negative_emd"``: ``-EMD_after`` in mm.
* **Termination**: ``terminated`` when the EMD falls to ``success_emd_mm`` (default 1 mm) or below;
  ``truncated`` when the sweep budget (``sweeps``, the CLI's default budgets) is used up.
* **Info** (``reset`` and ``step``): ``emd_mm``, ``iou``, ``step``, ``seed`` (the episode's seed);
  after a step also ``sweep_m`` (``[x_start, y_start, x_end, y_end]``, metres, as executed),
  ``sweep_width_m``, ``emd_before_mm``, ``action_clipped`` (components clipped in this step),
  ``clipped_steps`` (steps of this episode with a clipped action) and ``lost_volume_m3`` (the
  world's report: material outside the workspace, m^3). A :class:`~sandsim.world.WorldError` (a
  simulator blow-up) propagates from ``step`` and ends the episode.
* **Seeds**: ``reset(seed=s)`` gives the initial state and target of ``python -m sandsim seed=s``
  (same task, init and backend). ``reset()`` draws the next episode's seed from the environment's
  generator (Gymnasium's rule), except the first ``reset()`` of an environment made with an explicit
  ``seed=`` setting, which is ``reset(seed=that)``.
* ``render_mode="rgb_array"``: ``render()`` returns an ``(H, W, 3)`` uint8 image, the current map
  (left) beside the target (right), one colour scale (viridis, 0 to the taller map's maximum).

Backends: ``push_model`` and ``sim``. A simulator environment owns its world (a new one per
episode); Taichi starts in the process that first resets one (never at construction, so
``AsyncVectorEnv``'s probe environment in the parent starts none), and the simulator environments
of one process share its one Taichi runtime, on one arch (:mod:`sandsim.world.sim.runtime`).
``gymnasium.make_vec(..., vectorization_mode="async")`` gives every environment a process and a
runtime of its own, as the multirun gives every job one. Taichi cannot run in a process forked from
one that has started it (it hangs); a simulator environment there raises, and
``vector_kwargs={"context": "spawn"}`` is the way out.
"""

from __future__ import annotations

import os
import re
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from omegaconf import DictConfig, OmegaConf

from planners.base import Planner
from sandsim.experiment.cli_checks import CONF_DIR
from sandsim.experiment.episode import ConfigError, Episode, available, build, episode_rngs, measure, start_episode
from sandsim.world import WorldError
from tabletop.heightmap import Grid, HeightMap, Sweep

__all__ = ["ENV_ID", "ShapingEnv", "PlannerPolicy", "PlannedAction", "compose_config", "action_to_sweep", "sweep_to_action",
           "REWARDS", "ENV_BACKENDS"]

ENV_ID = "sandsim/Shaping-v0"

#: reward options: the EMD decrease per step (mm) or the negative EMD after the step (mm)
REWARDS = ("emd_decrease", "negative_emd")
#: the backends the environment runs on, by ``_target_``
ENV_BACKENDS = {"push_model": "sandsim.world.backends.push_model.PushModelWorld", "sim": "sandsim.world.backends.sim.SimWorld"}
#: config groups chosen by name (``task`` and ``nominal`` have no default: they are appended, ``+task=``)
GROUPS = ("task", "nominal", "init", "planner", "backend", "material")
APPENDED_GROUPS = ("task", "nominal")
#: top-level config settings that mean something to an environment
SETTINGS = ("seed", "sweeps", "volume_m3", "workspace", "metrics")
#: the environment's own keyword arguments (not config)
OPTIONS = ("cfg", "overrides", "reward", "success_emd_mm", "render_mode")


# -- configuration ----------------------------------------------------------------------------------
def _value(v) -> str:
    """A Python value as a Hydra override value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, (int, float, np.integer, np.floating)):
        return repr(v.item() if isinstance(v, np.generic) else v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ",".join(_value(x) for x in v) + "]"
    text = str(v)
    if re.fullmatch(r"[\w./:+-]+", text):
        return text
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _flatten(key: str, value) -> list[str]:
    if isinstance(value, dict):
        return [o for k, v in value.items() for o in _flatten(f"{key}.{k}", v)]
    return [f"{key}={_value(value)}"]


def settings_to_overrides(settings: dict) -> list[str]:
    """Keyword settings as Hydra overrides: a group name chooses an option (``task="letter"`` ->
    ``+task=letter``), a setting or a dotted key sets a value (``sweeps=5``, ``**{"task.letter": "A"}``),
    a dict sets the keys below it (``workspace={"resolution_m": 0.04}``).

    Raises ``TypeError`` naming the valid keywords for an unknown one."""
    out = []
    for key, value in settings.items():
        root = key.split(".", 1)[0]
        if root not in GROUPS and root not in SETTINGS:
            raise TypeError(f"ShapingEnv: unknown keyword argument {key!r}. Valid: config groups "
                            f"{', '.join(GROUPS)} (an option name each), settings {', '.join(SETTINGS)}, "
                            f"dotted config keys below them (e.g. task.letter, backend.arch, via **{{...}}), "
                            f"and the environment's options {', '.join(OPTIONS)}")
        if key in GROUPS:
            if not isinstance(value, str):
                raise TypeError(f"ShapingEnv: {key}= takes the name of a conf/{key}/ option "
                                f"({', '.join(available(key))}), got {value!r}; set its keys as {key}.<key>=...")
            out.append(f"{'+' if key in APPENDED_GROUPS else ''}{key}={value}")
        else:
            out += _flatten(key, value)
    return out


def compose_config(overrides=()) -> DictConfig:
    """The CLI's config (``conf/config.yaml`` and its defaults) composed with ``overrides`` (Hydra
    syntax, as on the command line). Works inside a running Hydra app too (its state is restored).

    Raises :class:`~sandsim.experiment.episode.ConfigError` naming the valid keys or options for a mistyped one."""
    from hydra import compose, initialize_config_dir

    overrides = [str(o) for o in overrides]
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name="config", overrides=overrides)
    except ValueError as exc:  # a running Hydra app: compose in its place, then give it back
        if "GlobalHydra is already initialized" not in str(exc):
            raise ConfigError(_compose_message(overrides, exc)) from None
    except Exception as exc:  # noqa: BLE001 - Hydra's errors carry the reason; turn them into ConfigError
        raise ConfigError(_compose_message(overrides, exc)) from None
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.singleton import Singleton

    saved = Singleton._instances.get(GlobalHydra)
    GlobalHydra.instance().clear()
    try:
        return compose_config(overrides)
    finally:
        Singleton._instances[GlobalHydra] = saved


def _compose_message(overrides: list[str], exc: Exception) -> str:
    from sandsim.experiment.cli_checks import config_error_message

    try:
        msg = config_error_message(overrides)
    except Exception:  # noqa: BLE001 - a message helper must not mask the real error
        msg = None
    if msg:
        return msg
    text, cause = str(exc), exc.__cause__
    while cause is not None:
        text, cause = f"{text}: {cause}", cause.__cause__
    text = text.split("\nConfig search path")[0].strip()  # Hydra appends its search path
    text = re.sub(r"\s*\n\s*", " ", re.sub(r"\n\t", ", ", re.sub(r":\n\t", ": ", text)))  # one line
    return f"the config does not compose with {overrides}: {text}"


# -- actions ----------------------------------------------------------------------------------------
def _centre_half(extent_m) -> tuple[np.ndarray, np.ndarray]:
    x0, x1, y0, y1 = (float(v) for v in extent_m)
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2]), np.array([(x1 - x0) / 2, (y1 - y0) / 2])


def action_to_sweep(action, extent_m, width_m: float) -> Sweep:
    """The sweep of an action ``(x_start, y_start, x_end, y_end)`` in [-1, 1]: ``centre + a * half``
    of the workspace ``extent_m = (x_min, x_max, y_min, y_max)`` (metres)."""
    a = np.asarray(action, dtype=np.float64)
    c, h = _centre_half(extent_m)
    return Sweep(c + a[:2] * h, c + a[2:] * h, width_m)


def sweep_to_action(sweep: Sweep, extent_m) -> np.ndarray:
    """The action (float64, shape (4,)) whose :func:`action_to_sweep` is ``sweep``."""
    c, h = _centre_half(extent_m)
    return np.concatenate([(sweep.start_m - c) / h, (sweep.end_m - c) / h]).astype(np.float64)


class PlannedAction(np.ndarray):
    """An action (float64, shape (4,)) that also carries the exact :class:`~planners.heightmap.Sweep`
    it stands for (:attr:`sweep`), as :class:`PlannerPolicy` returns it.

    A float64 action in [-1, 1] cannot hold every sweep end exactly (near the workspace's lower edges
    the action's grid is coarser than the coordinates'); the round trip moves an end by < 1e-16 m,
    which is enough to move a pushed cell across a cell boundary when the push model puts it exactly
    on one. :meth:`ShapingEnv.step` executes :attr:`sweep` itself when the action's values are
    exactly ``sweep_to_action(sweep)``; arrays derived from it (slices, arithmetic, a vector env's
    batch) carry no sweep and are mapped as any action."""

    sweep: Sweep | None

    def __new__(cls, values, sweep: Sweep | None = None):
        obj = np.asarray(values, dtype=np.float64).view(cls)
        obj.sweep = sweep
        return obj

    def __array_finalize__(self, obj) -> None:
        self.sweep = None


def _check_action(action) -> np.ndarray:
    try:
        a = np.array(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be 4 numbers (x_start, y_start, x_end, y_end) in [-1, 1], "
                         f"got {action!r}") from None
    if a.shape != (4,):
        raise ValueError(f"action must have shape (4,) = (x_start, y_start, x_end, y_end) in [-1, 1], got shape "
                         f"{a.shape}" + ("; a batch of actions goes to a vector env (gymnasium.make_vec)"
                                         if a.ndim == 2 and a.shape[-1] == 4 else ""))
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN or infinite values: {a.tolist()}")
    return a


# -- the environment --------------------------------------------------------------------------------
class ShapingEnv(gym.Env):
    """Sweep a granular material towards a target height map (see the module docstring).

    Args:
        cfg: a composed config (as ``python -m sandsim`` gets it); otherwise it is composed from
            ``overrides`` and the settings.
        overrides: Hydra overrides, as on the command line (``["+task=letter", "backend=push_model"]``).
        reward: one of :data:`REWARDS`.
        success_emd_mm: ``terminated`` once the EMD is at most this (mm).
        render_mode: ``None`` or ``"rgb_array"``.
        **settings: config groups by option name (``task="letter"``, ``backend="push_model"``,
            ``init``, ``planner``, ``material``, ``nominal``), settings (``seed``, ``sweeps``,
            ``volume_m3``, ``workspace``, ``metrics``) and dotted keys (``**{"task.letter": "A"}``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, cfg: DictConfig | None = None, overrides=(), reward: str = "emd_decrease",
                 success_emd_mm: float = 1.0, render_mode: str | None = None, **settings: Any):
        if isinstance(overrides, str):
            overrides = [overrides]
        if cfg is not None and (settings or overrides):
            raise TypeError("ShapingEnv: pass either cfg= or overrides/settings, not both")
        explicit_seed = cfg is not None or "seed" in settings or any(str(o).startswith("seed=") for o in overrides)
        if cfg is None:
            cfg = compose_config([*settings_to_overrides(settings), *overrides])
        elif not isinstance(cfg, DictConfig):
            cfg = OmegaConf.create(cfg)
        if reward not in REWARDS:
            raise ConfigError(f"reward={reward!r}; valid: {', '.join(REWARDS)}")
        if not (isinstance(success_emd_mm, (int, float)) and np.isfinite(success_emd_mm) and success_emd_mm >= 0):
            raise ConfigError(f"success_emd_mm={success_emd_mm!r} must be a non-negative number of mm")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode={render_mode!r}; valid: None, {', '.join(self.metadata['render_modes'])}")
        if "task" not in cfg or cfg.task is None:
            raise ConfigError("no task chosen: pass task=<name> (or the override +task=<name>); tasks: "
                              + ", ".join(available("task")))
        target = cfg.backend.get("_target_") if cfg.get("backend") is not None else None
        if target not in ENV_BACKENDS.values():
            raise ConfigError(f"backend: the environment runs on {' or '.join(ENV_BACKENDS)} "
                              f"(backend=<name>), not on {target!r}")
        self.cfg = cfg
        self._run_cfg = cfg.copy()  # the config of the current episode: cfg with its seed
        self.reward_mode = reward
        self.success_emd_mm = float(success_emd_mm)
        self.render_mode = render_mode
        probe = build(cfg)  # validates everything now; no world is reset (no Taichi) until reset()
        if probe.sweeps < 1:
            raise ConfigError(f"sweeps={probe.sweeps}: an environment needs a budget of at least one sweep")
        self.grid: Grid = probe.grid
        self.sweeps: int = probe.sweeps
        self.width_m: float = probe.planner.width_m
        self.backend: str = probe.meta["backend"]
        probe.world.close()
        self._config_seed = int(cfg.seed) if explicit_seed else None
        volume = float(cfg.volume_m3)
        high = max(volume / self.grid.cell_area_m2, float(cfg.backend.get("z_max_m", 0.0) or 0.0))
        maps = spaces.Box(0.0, high, self.grid.shape, np.float32)
        self.observation_space = spaces.Dict({"height": maps, "target": maps,
                                              "sweeps_left": spaces.Discrete(self.sweeps + 1)})
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float64)
        self._ep: Episode | None = None
        self._current: HeightMap | None = None
        self._target: HeightMap | None = None
        self._target32: np.ndarray | None = None
        self._emd = self._iou = 0.0
        self._step = 0
        self._seed = 0
        self._clipped_steps = 0
        self._done = False

    # -- Gymnasium API ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"reset(options=...): this environment takes no options, got {sorted(options)}")
        if seed is None and self._np_random is None and self._config_seed is not None:
            seed = self._config_seed  # gym.make(..., seed=s).reset() is the CLI's episode of seed s
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        seed = int(seed)
        self._close_world()
        if self.backend == "sim" and _FORK["taichi_inherited"]:
            raise RuntimeError("this process was forked from one that had started Taichi, and Taichi cannot run in "
                               "it; make the vector env with vector_kwargs={'context': 'spawn'} (or before any "
                               "simulator environment is reset in the parent)")
        self._run_cfg.seed = seed
        self._ep = build(self._run_cfg)  # a fresh world, exactly as the CLI builds its run
        rng_target, _ = episode_rngs(seed)
        self._current, self._target = start_episode(self._ep, rng_target)
        self._target32 = self._target.heights_m.astype(np.float32)
        self._emd, self._iou = measure(self._current, self._target, self._ep.iou_threshold_m)
        self._seed, self._step, self._clipped_steps, self._done = seed, 0, 0, False
        return self._obs(), self._info()

    def step(self, action):
        if self._ep is None:
            raise ResetNeeded("call reset() before step()")
        if self._done:
            raise ResetNeeded("the episode has ended (terminated or truncated); call reset()")
        a = _check_action(action)
        clipped = np.clip(a, -1.0, 1.0)
        n_clipped = int(np.count_nonzero(clipped != a))
        self._clipped_steps += n_clipped > 0
        sweep = getattr(action, "sweep", None)
        if not (isinstance(sweep, Sweep) and n_clipped == 0 and sweep.width_m == self.width_m
                and np.array_equal(a, sweep_to_action(sweep, self.grid.extent_m))):
            sweep = action_to_sweep(clipped, self.grid.extent_m, self.width_m)
        sweep = self._ep.task.grade(sweep, self._target)  # a grading task raises the blade
        before = self._emd
        try:
            world_info = self._ep.world.execute(sweep) or {}
            self._current = self._ep.world.observe()
        except WorldError:  # e.g. a simulator blow-up: this episode cannot go on, reset() starts the next
            self._done = True
            raise
        self._emd, self._iou = measure(self._current, self._target, self._ep.iou_threshold_m)
        self._step += 1
        reward = before - self._emd if self.reward_mode == "emd_decrease" else -self._emd
        terminated = bool(self._emd <= self.success_emd_mm)
        truncated = bool(not terminated and self._step >= self.sweeps)
        self._done = terminated or truncated
        info = self._info()
        info.update(sweep_m=np.concatenate([sweep.start_m, sweep.end_m]), sweep_width_m=sweep.width_m,
                    sweep_blade_height_m=sweep.blade_height_m,
                    emd_before_mm=before, action_clipped=n_clipped, clipped_steps=self._clipped_steps,
                    lost_volume_m3=float(world_info.get("lost_volume_m3", 0.0)))
        return self._obs(), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the environment with render_mode='rgb_array'")
            return None
        if self._current is None:
            raise ResetNeeded("call reset() before render()")
        return render_maps(self._current.heights_m, self._target.heights_m)

    def close(self):
        self._close_world()
        super().close()

    # -- for policies and tools ---------------------------------------------------------------------
    @property
    def current(self) -> HeightMap | None:
        """The current height map (float64, as the CLI's planner sees it); ``None`` before ``reset``."""
        return self._current

    @property
    def target(self) -> HeightMap | None:
        """The episode's target height map (float64); ``None`` before ``reset``."""
        return self._target

    @property
    def world(self):
        """The episode's :class:`~sandsim.world.World` (``None`` before ``reset``)."""
        return self._ep.world if self._ep is not None else None

    # -- internals ----------------------------------------------------------------------------------
    def _close_world(self) -> None:
        if self._ep is not None:
            self._ep.world.close()
            self._ep = None

    def _obs(self) -> dict:
        return {"height": self._current.heights_m.astype(np.float32), "target": self._target32.copy(),
                "sweeps_left": np.int64(self.sweeps - self._step)}

    def _info(self) -> dict:
        return {"emd_mm": float(self._emd), "iou": float(self._iou), "step": self._step, "seed": self._seed}


_VIRIDIS = None


def render_maps(current_m: np.ndarray, target_m: np.ndarray, cell_px: int = 8, gap_px: int = 4) -> np.ndarray:
    """An RGB image (uint8, ``(H, W, 3)``) of two height maps side by side on one colour scale, x to
    the right and y up (``current_m`` left, ``target_m`` right)."""
    global _VIRIDIS
    if _VIRIDIS is None:
        from matplotlib import colormaps

        _VIRIDIS = (colormaps["viridis"](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
    top = max(float(current_m.max()), float(target_m.max()), 1e-12)

    def panel(h):
        idx = np.clip(np.rint(h / top * 255), 0, 255).astype(np.intp).T[::-1]  # rows: y down the image
        return np.repeat(np.repeat(_VIRIDIS[idx], cell_px, axis=0), cell_px, axis=1)

    a, b = panel(np.asarray(current_m)), panel(np.asarray(target_m))
    gap = np.full((a.shape[0], gap_px, 3), 255, np.uint8)
    return np.concatenate([a, gap, b], axis=1)


# -- planners as policies ---------------------------------------------------------------------------
def _make_planner(planner, settings: dict) -> Planner:
    from sandsim.experiment.episode import _instantiate

    if isinstance(planner, Planner):
        if settings:
            raise TypeError("PlannerPolicy: settings go with a planner name, not with a Planner object")
        return planner
    if isinstance(planner, str):
        overrides = [o for k, v in settings.items() for o in _flatten(f"planner.{k}", v)]
        planner = compose_config([f"planner={planner}", *overrides]).planner
    elif settings:
        raise TypeError("PlannerPolicy: settings go with a planner name")
    node = planner if isinstance(planner, DictConfig) else OmegaConf.create(planner)
    made = _instantiate(node, "planner")
    if not isinstance(made, Planner):
        raise ConfigError(f"PlannerPolicy: {planner!r} does not build a planners.Planner")
    return made


class PlannerPolicy:
    """A sandsim planner as a policy: ``policy(obs) -> action``.

    Seeded like the CLI's planner sampling (:func:`sandsim.experiment.episode.episode_rngs`): driving
    ``env.reset(seed=s)`` with ``PlannerPolicy(planner, seed=s, env=env)`` replays the sweeps of
    ``python -m sandsim ... planner=<planner> seed=s`` (one policy per episode; its generator is drawn
    from once per call, as the CLI draws once per sweep).

    Args:
        planner: ``None`` (the environment's configured planner; needs ``env``), an option name of
            ``conf/planner/`` (``"ours"``, ``"max_ot"``, ``"diff_map"``, ``"ours_paper"``, ``"lookahead"``), a
            :class:`planners.Planner`, or a config mapping with ``_target_``. From its second call on,
            the planner is shown the previous observation, its sweep and the new observation
            (:meth:`planners.Planner.observe`), as the CLI's episode does.
        seed: the episode's seed.
        env: the environment (or a wrapper of it), in this process: the policy takes its grid, its
            task's blade rule (:meth:`planners.Planner.set_task`: a grading task's planner knows it), and,
            for an observation of the environment's current state, the exact float64 maps behind
            it. Without it the planner sees the float32 maps, and its sweeps drift from the CLI's
            within a few steps in most episodes (the OT plan and the sampling see other numbers).
        grid: the observation grid when there is no ``env`` (default: the config's 0.5 m at 2 cm).
        **settings: planner settings with a planner name (``n_samples=5``).

    Returns a :class:`PlannedAction`, which the environment executes as exactly the planner's sweep.
    Raises the planner's :class:`planners.PlannerError` (e.g. ``TargetReached``) when it has no
    sweep to make: the CLI ends its episode there.
    """

    def __init__(self, planner=None, seed: int = 0, env=None, grid: Grid | None = None, **settings):
        self._env = env.unwrapped if env is not None else None
        if self._env is not None and not isinstance(self._env, ShapingEnv):
            raise TypeError(f"PlannerPolicy(env=...) takes one (wrapped) ShapingEnv, got {type(self._env).__name__}; "
                            "for a vector env make one policy per environment, without env=")
        if planner is None:
            if self._env is None:
                raise TypeError("PlannerPolicy(planner=None) takes the environment's planner: pass env=")
            planner = self._env.cfg.planner
        self.planner = _make_planner(planner, settings)
        if self._env is not None:
            grid = self._env.grid
            if abs(self.planner.width_m - self._env.width_m) > 1e-12:
                raise ConfigError(f"PlannerPolicy: the planner's sweeps are {self.planner.width_m} m wide, the "
                                  f"environment's {self._env.width_m} m (planner.width_m)")
        self.grid = grid if grid is not None else Grid.for_workspace()
        self.seed = int(seed)
        _, self.rng = episode_rngs(self.seed)
        self.last_sweep: Sweep | None = None
        self._last_map: HeightMap | None = None

    def __call__(self, obs: dict) -> PlannedAction:
        current, target = self._maps(obs)
        if self._env is not None and self._env._step == 0 and self.last_sweep is not None:
            # the environment was reset: a new episode (the last sweep is not this map's past)
            self.planner.reset()
            self.last_sweep = self._last_map = None
        ep = getattr(self._env, "_ep", None) if self._env is not None else None
        if ep is not None:  # the task's blade rule, as the CLI's episode hands it (Planner.set_task)
            self.planner.set_task(bool(getattr(ep.task, "grades", False)), ep.task.blade_height_m)
        if self.last_sweep is not None and self._last_map is not None:
            # what the last sweep did, as the CLI's episode shows it (Planner.observe; LOOKAHEAD adapts)
            self.planner.observe(self._last_map, self.last_sweep, current)
        sweep = self.planner(current, target, self.rng)
        self.last_sweep, self._last_map = sweep, current
        return PlannedAction(sweep_to_action(sweep, self.grid.extent_m), sweep)

    def _maps(self, obs: dict) -> tuple[HeightMap, HeightMap]:
        h, t = np.asarray(obs["height"]), np.asarray(obs["target"])
        if h.shape != self.grid.shape or t.shape != self.grid.shape:
            raise ValueError(f"PlannerPolicy: observation maps of shape {h.shape}, the grid is {self.grid.shape}"
                             + ("; one policy per environment of a vector env" if h.ndim == 3 else "")
                             + ("; pass env= or grid=" if self._env is None and h.ndim == 2 else ""))
        env = self._env
        if env is not None and env.current is not None and np.array_equal(h, env.current.heights_m.astype(h.dtype)) \
                and np.array_equal(t, env.target.heights_m.astype(t.dtype)):
            return env.current, env.target  # the exact maps behind this observation
        return HeightMap(h.astype(np.float64), self.grid), HeightMap(t.astype(np.float64), self.grid)


def _after_fork_in_child() -> None:
    runtime = sys.modules.get("sandsim.world.sim.runtime")
    if runtime is not None and runtime.current_arch() is not None:
        _FORK["taichi_inherited"] = True


#: set in a process forked from one that runs Taichi: Taichi cannot run there (it hangs)
_FORK = {"taichi_inherited": False}
os.register_at_fork(after_in_child=_after_fork_in_child)

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="sandsim.envs:ShapingEnv")
