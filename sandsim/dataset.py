"""``python -m sandsim.dataset +task=<name> planner=<name> episodes=N``: a planner's transitions.

Every episode ``k = 0 .. episodes-1`` runs with seed ``seed + k`` through the Gymnasium environment
(:class:`sandsim.envs.ShapingEnv`), driven by :class:`sandsim.envs.PlannerPolicy` (so it is the CLI's
episode of that seed, sweep for sweep), until the budget is used up, the EMD reaches
``success_emd_mm`` or the planner stops. The run folder (``hydra.run.dir``, default
``outputs/datasets/<date>/<time>_<task>_<planner>_<init>_s<seed>``) gets:

* ``episode_<k>.npz`` (compressed, written atomically when the episode ends), ``T`` transitions:
  ``height_before``, ``height_after`` ``(T, nx, ny)`` float32 metres; ``action`` ``(T, 4)`` float64
  in [-1, 1] (see :mod:`sandsim.envs`); ``sweep_m`` ``(T, 4)`` the executed sweep
  ``(x_start, y_start, x_end, y_end)``, metres; ``emd_before_mm``, ``emd_after_mm``, ``iou_before``,
  ``iou_after``, ``reward``, ``plan_ms`` ``(T,)``; ``terminated``, ``truncated`` ``(T,)`` bool; and
  per episode ``target`` ``(nx, ny)`` float32 metres, ``episode``, ``seed``, ``status``,
  ``sweep_width_m``, ``resolution_m``, ``origin_m``;
* ``index.csv``: one row per finished episode (``episode, file, seed, transitions, initial_emd_mm,
  final_emd_mm, status``) and ``dataset.json`` (the configuration, counts, failed episodes), both
  rewritten atomically after every episode.

Resume as a multirun: run the same command with ``hydra.run.dir=<that folder>``; episodes whose shard
is there are skipped, the others run (a larger ``episodes=`` extends the dataset). A folder holding a
dataset of another configuration is refused (``resume=false`` replaces it).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict

from planners.base import PlannerError, TargetReached
from sandsim.experiment.episode import ConfigError
from tabletop.io import atomic_save_npz, atomic_write_json, atomic_write_text
from sandsim.experiment.orchestration import comparable_config, config_differences
from sandsim.world import WorldError

__all__ = ["write_dataset", "run_episode_transitions", "DATASET_KEYS", "INDEX_HEADER"]

#: keys of conf/dataset.yaml that are not the episode's configuration
DATASET_KEYS = ("episodes", "success_emd_mm")
INDEX_HEADER = ["episode", "file", "seed", "transitions", "initial_emd_mm", "final_emd_mm", "status"]


def shard_name(k: int) -> str:
    return f"episode_{k:05d}.npz"


def run_episode_transitions(env, planner, seed: int) -> dict:
    """One episode of ``env`` (a :class:`~sandsim.envs.ShapingEnv`) from ``reset(seed=seed)``, driven by
    ``PlannerPolicy(planner, seed=seed)``; returns the shard's arrays."""
    from sandsim.envs import PlannerPolicy

    obs, info = env.reset(seed=seed)
    initial_emd_mm = info["emd_mm"]
    policy = PlannerPolicy(planner, seed=seed, env=env)
    cols = {k: [] for k in ("height_before", "height_after", "action", "sweep_m", "emd_before_mm", "emd_after_mm",
                            "iou_before", "iou_after", "reward", "plan_ms", "terminated", "truncated")}
    status = "truncated"
    done = False
    while not done:
        t0 = time.perf_counter()
        try:
            action = policy(obs)
        except PlannerError as exc:  # the CLI stops its episode here too
            status = "target_reached" if isinstance(exc, TargetReached) else "planner_stopped"
            break
        plan_ms = 1000.0 * (time.perf_counter() - t0)
        before, before_info = obs, info
        obs, reward, terminated, truncated, info = env.step(action)
        for key, value in (("height_before", before["height"]), ("height_after", obs["height"]),
                           ("action", np.asarray(action, dtype=np.float64)), ("sweep_m", info["sweep_m"]),
                           ("emd_before_mm", before_info["emd_mm"]), ("emd_after_mm", info["emd_mm"]),
                           ("iou_before", before_info["iou"]), ("iou_after", info["iou"]), ("reward", reward),
                           ("plan_ms", plan_ms), ("terminated", terminated), ("truncated", truncated)):
            cols[key].append(value)
        done = terminated or truncated
        if terminated:
            status = "terminated"
    base = env.unwrapped
    nx, ny = base.grid.shape
    shapes = {"height_before": (0, nx, ny), "height_after": (0, nx, ny), "action": (0, 4), "sweep_m": (0, 4)}
    dtypes = {"height_before": np.float32, "height_after": np.float32, "terminated": bool, "truncated": bool}
    arrays = {k: (np.asarray(v, dtype=dtypes.get(k, np.float64)) if v else
                  np.zeros(shapes.get(k, (0,)), dtype=dtypes.get(k, np.float64))) for k, v in cols.items()}
    arrays.update(target=base.target.heights_m.astype(np.float32), seed=np.int64(seed), status=np.str_(status),
                  initial_emd_mm=np.float64(initial_emd_mm),
                  final_emd_mm=np.float64(info["emd_mm"]), sweep_width_m=np.float64(base.width_m),
                  resolution_m=np.float64(base.grid.resolution_m), origin_m=np.asarray(base.grid.origin_m, dtype=float))
    return arrays


def _episode_config(cfg: DictConfig) -> DictConfig:
    out = cfg.copy()
    with open_dict(out):
        for key in DATASET_KEYS:
            out.pop(key, None)
    return out


def _read_shard(path: Path, k: int, seed: int) -> dict | None:
    """The index row of a finished shard, or ``None`` when it is missing, unreadable or of another seed."""
    try:
        with np.load(path) as z:
            if int(z["seed"]) != seed or int(z["episode"]) != k:
                return None
            return {"episode": k, "file": path.name, "seed": seed, "transitions": int(len(z["action"])),
                    "initial_emd_mm": float(z["initial_emd_mm"]), "final_emd_mm": float(z["final_emd_mm"]),
                    "status": str(z["status"])}
    except (OSError, ValueError, KeyError, EOFError):
        return None


def _check_folder(out: Path, config: dict, resume: bool) -> None:
    manifest = out / "dataset.json"
    if not manifest.is_file() or not resume:
        return
    try:
        stored = json.loads(manifest.read_text(encoding="utf-8")).get("config") or {}
    except (OSError, ValueError):
        return
    diff = config_differences(comparable_config(stored), comparable_config(config))
    if diff:
        raise ConfigError(f"{out} holds a dataset of a different configuration ({'; '.join(diff[:5])}); it is kept "
                          "as it is: use a new hydra.run.dir, or resume=false to replace it")


def write_dataset(cfg: DictConfig, out_dir) -> dict:
    """Write (or complete) the dataset of ``cfg`` (conf/dataset.yaml) into ``out_dir``; returns the
    manifest (``dataset.json``)."""
    from sandsim.envs import ShapingEnv

    episodes = cfg.get("episodes")
    if not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes={episodes!r} must be a positive number of episodes")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ep_cfg = _episode_config(cfg)
    config = OmegaConf.to_container(ep_cfg, resolve=True)
    resume = bool(cfg.get("resume", True))
    _check_folder(out, config, resume)
    env = ShapingEnv(cfg=ep_cfg, success_emd_mm=float(cfg.get("success_emd_mm", 1.0)))
    rows: list[dict] = []
    failed: list[dict] = []
    written = skipped = 0
    try:
        for k in range(episodes):
            seed = int(cfg.seed) + k
            path = out / shard_name(k)
            row = _read_shard(path, k, seed) if resume else None
            if row is not None:
                skipped += 1
                rows.append(row)
                print(f"skipped (finished earlier): episode {k} seed {seed}  -> {path}", flush=True)
                continue
            try:
                arrays = run_episode_transitions(env, cfg.planner, seed)
            except WorldError as exc:
                failed.append({"episode": k, "seed": seed, "error": str(exc)})
                print(f"sandsim.dataset: episode {k} seed {seed} failed: {exc}", file=sys.stderr, flush=True)
                continue
            arrays["episode"] = np.int64(k)
            atomic_save_npz(path, **arrays)
            written += 1
            row = _read_shard(path, k, seed)
            rows.append(row)
            print(f"episode {k} seed {seed}: {row['transitions']} transitions, EMD {row['initial_emd_mm']:.2f} -> "
                  f"{row['final_emd_mm']:.2f} mm [{row['status']}]  -> {path}", flush=True)
            _write_index(out, rows, failed, config, episodes)
    finally:
        env.close()
    manifest = _write_index(out, rows, failed, config, episodes)
    print(f"sandsim dataset {out}: {len(rows)} of {episodes} episodes ({written} written, {skipped} skipped, "
          f"{len(failed)} failed), {sum(r['transitions'] for r in rows)} transitions", flush=True)
    return manifest


def _write_index(out: Path, rows: list[dict], failed: list[dict], config: dict, episodes: int) -> dict:
    lines = [",".join(INDEX_HEADER)]
    lines += [",".join(str(r[h]) if not isinstance(r[h], float) else repr(round(r[h], 9)) for h in INDEX_HEADER)
              for r in sorted(rows, key=lambda r: r["episode"])]
    atomic_write_text(out / "index.csv", "\n".join(lines) + "\n")
    manifest = {"episodes": episodes, "finished": len(rows), "failed": failed,
                "transitions": sum(r["transitions"] for r in rows), "config": config,
                "shards": [r["file"] for r in sorted(rows, key=lambda r: r["episode"])]}
    atomic_write_json(out / "dataset.json", manifest)
    return manifest


@hydra.main(version_base="1.3", config_path="../conf", config_name="dataset")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    try:
        manifest = write_dataset(cfg, HydraConfig.get().runtime.output_dir)
    except ConfigError as exc:
        print(f"sandsim.dataset: error: {exc}", file=sys.stderr)
        sys.exit(2)
    if manifest["failed"]:
        sys.exit(1)


def check_or_exit(argv: list[str]) -> None:
    """The CLI's check for mistyped keys (:mod:`sandsim.experiment.cli_checks`), knowing the dataset's own keys."""
    from sandsim.experiment.cli_checks import config_error_message

    msg = config_error_message([a for a in argv if a.split("=", 1)[0].lstrip("+~") not in DATASET_KEYS])
    if msg:
        print(f"sandsim.dataset: error: {msg} The dataset's own keys: {', '.join(DATASET_KEYS)}.", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    check_or_exit(sys.argv[1:])
    main()
