"""One Hydra job: resume check, the Rerun recording, the episode, one summary line.

Hydra's launchers do the looping (basic: in order; ``hydra/launcher=joblib``: local processes;
``hydra/launcher=slurm`` / ``submitit_local``: submitit). Each job calls :func:`run_job`, which

1. in a multirun, skips the job when its folder already holds a finished run of the same
   configuration (``summary.json``; ``resume=false`` turns this off), so re-running a multirun into the
   same ``hydra.sweep.dir`` redoes only what is missing. A finished run of a *different* configuration
   in the folder is never overwritten: the job is refused, and ``refused.json`` beside it says why;
2. adds the :class:`~sandsim.experiment.rerun_log.RerunLogger` when ``rerun.enabled`` (writes ``run.rrd``);
3. runs the episode (:func:`sandsim.experiment.episode.run`) and prints one line per finished job.

A failed job in a multirun leaves ``failed.json`` (the world failed, the configuration was invalid, or
the episode raised) and the multirun goes on; :class:`MultirunTally` prints the count of finished,
refused, failed and unfinished jobs at the end and exits non-zero when any was refused, failed or is
unfinished.
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from sandsim.experiment.config_compare import (METRIC_ONLY_KEYS, NON_RESULT_KEYS,  # noqa: F401
                                    comparable_config, config_differences)
from tabletop.io import atomic_write_json

__all__ = ["run_job", "finished_summary", "ResumeError", "MultirunTally", "comparable_config",
           "SKIPPED", "FINISHED", "FAILED"]

SKIPPED, FINISHED, FAILED = "skipped", "finished", "failed"
#: written beside a job folder's summary.json when a multirun refuses to resume it (ResumeError)
REFUSED_FILE = "refused.json"


class ResumeError(RuntimeError):
    """The run folder holds a finished run of a different configuration."""


def _config_dict(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)


def finished_summary(out_dir, cfg: DictConfig) -> dict | None:
    """The summary of the finished run in ``out_dir`` when it ran ``cfg``; ``None`` when there is none.

    Raises :class:`ResumeError` when ``out_dir/summary.json`` belongs to another configuration.
    A ``summary.json`` that cannot be read (not JSON) counts as unfinished and is redone."""
    path = Path(out_dir) / "summary.json"
    if not path.is_file():
        return None
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        print(f"sandsim: {path} is unreadable; running the job again", file=sys.stderr)
        return None
    stored = comparable_config(summary.get("config") or {})
    current = comparable_config(_config_dict(cfg))
    diff = config_differences(stored, current)
    if diff:
        raise ResumeError(
            f"{out_dir} holds a finished run of a different configuration ({'; '.join(diff[:5])}); "
            "it is kept as it is: use a new hydra.sweep.dir for a different grid, or resume=false to "
            "replace it")
    return summary


def with_rerun(cfg: DictConfig, out_dir) -> DictConfig:
    """``cfg`` with the Rerun logger added to ``callbacks`` when ``rerun.enabled`` is true."""
    from sandsim.experiment.episode import ConfigError

    opts = cfg.get("rerun")
    if opts is not None and not isinstance(opts, DictConfig):
        raise ConfigError(f"rerun={opts!r} must be a group of settings (rerun.enabled=true|false, ...)")
    enabled = opts.get("enabled", False) if opts is not None else False
    if not isinstance(enabled, bool):
        raise ConfigError(f"rerun.enabled={enabled!r} must be true or false")
    if not enabled:
        return cfg
    cfg = cfg.copy()
    extra = {k: v for k, v in OmegaConf.to_container(opts, resolve=True).items() if k != "enabled"}
    with open_dict(cfg):
        if cfg.get("callbacks") is None:
            cfg.callbacks = {}
        cfg.callbacks["rerun"] = {"_target_": "sandsim.experiment.rerun_log.RerunLogger",
                                  "path": str(Path(out_dir) / "run.rrd"), **extra}
    return cfg


def run_job(cfg: DictConfig, out_dir, multirun: bool = False) -> tuple[str, dict | None]:
    """Run (or, in a multirun, skip) the job for ``cfg`` in ``out_dir``.

    Returns ``(status, summary)`` with status :data:`SKIPPED`, :data:`FINISHED` or :data:`FAILED`.
    In a single run, errors propagate (the CLI turns them into exit codes); in a multirun they are
    written to ``failed.json`` and printed, so the other jobs go on."""
    from sandsim.experiment.episode import ConfigError, one_line, run
    from sandsim.world import WorldError

    out = Path(out_dir)
    if multirun and cfg.get("resume", True):
        try:
            done = finished_summary(out, cfg)
        except ResumeError as exc:
            print(f"sandsim: error: {exc}", file=sys.stderr)
            # the other configuration's summary.json stays; the tally counts the job as refused
            atomic_write_json(out / REFUSED_FILE, {"status": "refused", "error": str(exc)})
            return FAILED, None
        if done is not None:
            (out / REFUSED_FILE).unlink(missing_ok=True)
            print(f"skipped (finished earlier): {one_line(done)}  -> {out}", flush=True)
            return SKIPPED, done
    if multirun:
        # a rerun replaces an earlier failure; stale files must not outlive it
        for stale in ("failed.json", "summary.json", REFUSED_FILE):
            (out / stale).unlink(missing_ok=True)
    if multirun and "sandsim.world.sim.runtime" in sys.modules:
        # a reused worker keeps its Taichi runtime (and its compiled kernels) from job to job; a job on
        # another backend.arch restarts it
        sys.modules["sandsim.world.sim.runtime"].allow_restart(True)
    try:
        try:
            job_cfg = with_rerun(cfg, out)
            summary = run(job_cfg, out)
        except RuntimeError as exc:
            if not (multirun and is_taichi_launch_glitch(exc)):
                raise
            # Taichi 1.7 in a reused worker, rarely: the first kernel launch of a fresh runtime fails
            # with "argument not found" (README, "Known limits"); nothing was simulated yet, so the job
            # starts over once on another fresh runtime
            print(f"sandsim: Taichi failed to launch its first kernel ({exc}); retrying the job once on a "
                  f"fresh Taichi runtime  -> {out}", file=sys.stderr, flush=True)
            sys.modules["sandsim.world.sim.runtime"].reset_taichi()
            summary = run(job_cfg, out)
    except WorldError as exc:  # the episode wrote failed.json and its metrics so far
        print(f"sandsim: the episode stopped: {exc} (metrics so far are in {out})", file=sys.stderr)
        if not multirun:
            raise
        _fresh_taichi_after_a_failure()
        return FAILED, None
    except Exception as exc:  # ConfigError or a crash: in a multirun, record it and go on
        if not multirun or is_job_interrupted(exc):
            raise
        _fresh_taichi_after_a_failure()
        status = "config_error" if isinstance(exc, ConfigError) else "error"
        _write_failure(out, cfg, status, exc)
        print(f"sandsim: job failed ({status}): {exc}  -> {out}/failed.json", file=sys.stderr, flush=True)
        return FAILED, None
    print(one_line(summary) + f"  -> {out}", flush=True)
    return FINISHED, summary


def _fresh_taichi_after_a_failure() -> None:
    """The next job of this worker starts on a fresh Taichi runtime (whatever the failed one left)."""
    if "sandsim.world.sim.runtime" in sys.modules:
        sys.modules["sandsim.world.sim.runtime"].reset_taichi()


def is_job_interrupted(exc: BaseException) -> bool:
    """submitit stopping the job at its time-limit signal (``UncompletedJobError`` raised from its
    signal handler): the run is unfinished, not failed, and its folder gets no ``failed.json``."""
    return type(exc).__name__ == "UncompletedJobError" and type(exc).__module__.startswith("submitit")


def is_taichi_launch_glitch(exc: BaseException) -> bool:
    """Taichi's ``RuntimeError: argument not found`` from a kernel launch (raised in
    ``taichi/lang/kernel_impl.py`` while setting an ndarray argument)."""
    if not isinstance(exc, RuntimeError) or str(exc).strip() != "argument not found":
        return False
    tb = traceback.extract_tb(exc.__traceback__)
    return "sandsim.world.sim.runtime" in sys.modules and any("taichi" in f.filename and "kernel_impl" in f.filename
                                                        for f in tb)


def _write_failure(out: Path, cfg: DictConfig, status: str, exc: BaseException) -> None:
    record: dict[str, Any] = {"status": status, "error": f"{type(exc).__name__}: {exc}",
                              "traceback": traceback.format_exc(limit=20)}
    try:
        record["config"] = _config_dict(cfg)
    except Exception as cfg_exc:  # the config itself may not resolve
        record["config_error"] = str(cfg_exc)
    for k in ("task", "planner", "init"):
        node = cfg.get(k) if k in cfg else None
        try:
            record[k] = node.get("name") if node is not None else None
        except Exception:
            record[k] = None
    record["seed"] = cfg.get("seed")
    atomic_write_json(out / "failed.json", record)


def tally(sweep_dir) -> dict[str, list[str]]:
    """Job folders under ``sweep_dir`` by state: refused (refused.json: it holds a finished run of
    another configuration, kept), finished (summary.json), failed (failed.json), unfinished (a Hydra
    job folder with none of them)."""
    out: dict[str, list[str]] = {FINISHED: [], "refused": [], FAILED: [], "unfinished": []}
    root = Path(sweep_dir)
    if not root.is_dir():
        return out
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if (d / REFUSED_FILE).is_file():
            out["refused"].append(d.name)
        elif (d / "summary.json").is_file():
            out[FINISHED].append(d.name)
        elif (d / "failed.json").is_file():
            out[FAILED].append(d.name)
        elif (d / ".hydra").is_dir() or (d / "metrics.csv").is_file():
            out["unfinished"].append(d.name)
    return out


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra is a dependency
    _HydraCallback = object


class MultirunTally(_HydraCallback):
    """Hydra callback (``hydra.callbacks``): after a multirun, print how many jobs finished, failed or
    are unfinished (a cluster job cancelled or stopped at its time limit), and how to make the report;
    exit with status 1 when any job failed or is unfinished."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = config.hydra.sweep.dir
        t = tally(sweep_dir)
        refused = f"{len(t['refused'])} refused, " if t["refused"] else ""
        print(f"sandsim multirun {sweep_dir}: {len(t[FINISHED])} finished, {refused}{len(t[FAILED])} failed, "
              f"{len(t['unfinished'])} unfinished. Report: python -m sandsim.report {sweep_dir}", flush=True)
        for name in t["refused"]:
            print(f"  refused: {name} holds a finished run of another configuration (see "
                  f"{Path(sweep_dir) / name / REFUSED_FILE}; a new hydra.sweep.dir, or resume=false to replace it)",
                  flush=True)
        for name in t[FAILED]:
            print(f"  failed: {name} (see {Path(sweep_dir) / name / 'failed.json'})", flush=True)
        for name in t["unfinished"]:
            print(f"  unfinished: {name} (the same command with hydra.sweep.dir={sweep_dir} runs it again)",
                  flush=True)
        if t[FAILED] or t["unfinished"] or t["refused"]:
            sys.exit(1)
