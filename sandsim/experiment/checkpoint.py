"""Sweep-level checkpoints: an interrupted episode continues from its last completed sweep.

After every sweep :func:`sandsim.experiment.episode.run_episode` writes ``checkpoint.pkl`` into the run folder
(atomically: a temporary file, fsync, rename; a reader sees the previous checkpoint or the new one,
never a part). It holds everything the rest of the episode reads:

* the world's state (:meth:`sandsim.world.World.state`): for the simulator every particle array the
  solver carries (positions, velocities, sleep counters and anchors, neighbour lists and their
  penetration sums, the active list), its parameter vector and counters, and the camera's noise
  generator; for the push model the height map;
* the planner object itself (pickled: its settings and whatever it learnt, e.g. LOOKAHEAD's
  observed sweeps and fitted model) and the planner's random generator;
* the episode so far: the initial, target and current height maps, the initial metrics, the lost
  volume, and how many rows ``metrics.csv`` and ``steps.jsonl`` hold at that sweep;
* a fingerprint of the configuration (:func:`sandsim.experiment.config_compare.comparable_config`), so a
  checkpoint is never resumed under another configuration.

Running the same command into the same run folder resumes: ``metrics.csv`` and ``steps.jsonl`` are
cut back to the checkpoint's rows (a sweep that finished after the last checkpoint is redone), the
world and the planner are restored and the loop goes on. On the simulator and the push model the
resumed episode ends bit-identical to an uninterrupted one (``tests/test_checkpoint.py``). A world
without a state (``backend=hardware``) is observed afresh instead, and the interruption is recorded
in ``steps.jsonl``. ``resume=false`` starts over; ``checkpoint.enabled=false`` writes none;
``checkpoint.keep=all`` keeps every sweep's checkpoint under ``checkpoints/`` as well. The
checkpoint is removed when the episode finishes (``summary.json`` is then the record).

The moment a checkpoint is in place is the sweep boundary at which an episode can stop and lose
nothing: :func:`on_saved` hooks run there. ``hydra/launcher=slurm`` stops a job at the first one after
SLURM's warning signal (its time limit is near, or it is preempted) and requeues it
(``hydra_plugins/sandsim_launcher/slurm_launcher.py``); the requeued job resumes from this checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import logging
import pickle
from pathlib import Path
from typing import Callable

from tabletop.io import atomic_write_bytes

__all__ = ["FILE", "FORMAT", "CheckpointError", "fingerprint", "save", "load", "KEEP", "kill_point", "on_saved"]

FILE = "checkpoint.pkl"
#: bumped when the payload changes
FORMAT = 1
log = logging.getLogger("sandsim")

#: the values of ``checkpoint.keep``
KEEP = ("latest", "all")
#: called as ``hook(out_dir, step)`` after each checkpoint written in this process (see :func:`on_saved`)
_saved_hooks: list = []


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be resumed (another configuration, another format)."""


def kill_point(phase: str, step: int) -> None:
    """Kill this process with SIGKILL when ``$SANDSIM_KILL_AT`` names ``phase:step`` (the kill test,
    ``benchmarks/robustness/kill_test.py``, interrupts at chosen moments: ``sweep`` while the world executes
    sweep ``step``, ``sensing`` while it observes after it, ``checkpoint`` between writing the
    checkpoint of ``step`` and renaming it into place). Does nothing otherwise."""
    import os

    at = os.environ.get("SANDSIM_KILL_AT")
    if at and at == f"{phase}:{step}":
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def fingerprint(config: dict | None, meta: dict) -> str:
    """SHA-256 of the result-deciding configuration (or of the episode's meta without one)."""
    if config is not None:
        from sandsim.experiment.config_compare import comparable_config

        c = comparable_config(config)
        c.pop("checkpoint", None)
    else:
        c = meta
    return hashlib.sha256(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()


def save(out_dir, payload: dict, keep: str = "latest") -> int:
    """Write ``payload`` as the run folder's checkpoint; returns its size in bytes, or 0 when it
    cannot be pickled (a planner or world holding a lambda or an open handle): the episode then goes
    on without checkpoints, with a warning in its log."""
    try:
        data = pickle.dumps({"format": FORMAT, **payload}, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        log.warning("no checkpoint: the episode's state cannot be pickled (%s); it goes on without", exc)
        remove(out_dir)
        return 0
    out = Path(out_dir)
    atomic_write_bytes(out / FILE, data, before_replace=lambda: kill_point("checkpoint", int(payload["step"])))
    if keep == "all":
        atomic_write_bytes(out / "checkpoints" / f"sweep_{int(payload['step']):04d}.pkl", data)
    for hook in list(_saved_hooks):
        hook(out, int(payload["step"]))
    return len(data)


def on_saved(hook: Callable[[Path, int], None]) -> Callable[[], None]:
    """Call ``hook(out_dir, step)`` each time the checkpoint of sweep ``step`` is in place in this
    process, from now on (a sweep boundary: everything up to ``step`` is on disk). Whatever the hook
    raises ends the episode there, its files and its world closed; the run folder then resumes from
    that checkpoint. Returns the function that removes the hook."""
    _saved_hooks.append(hook)

    def remove_hook() -> None:
        if hook in _saved_hooks:
            _saved_hooks.remove(hook)

    return remove_hook


def load(out_dir, expected_fingerprint: str) -> dict | None:
    """The run folder's checkpoint, or ``None`` when it has none. Raises :class:`CheckpointError`
    when it belongs to another configuration or format, or cannot be read."""
    path = Path(out_dir) / FILE
    remove_partial(out_dir)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    try:
        payload = pickle.loads(data)
    except Exception as exc:  # noqa: BLE001 - written atomically, so this is not ours or is damaged
        raise CheckpointError(f"{path} cannot be read ({type(exc).__name__}: {exc}); remove it or run "
                              f"with resume=false to start over") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is of another checkpoint format; remove it or run with resume=false")
    if payload.get("fingerprint") != expected_fingerprint:
        raise CheckpointError(f"{path} belongs to a run of another configuration; use another run folder, or "
                              f"resume=false to start this one over")
    return payload


def remove(out_dir) -> None:
    """Remove the run folder's checkpoint and any temporary file an interrupted write left."""
    out = Path(out_dir)
    (out / FILE).unlink(missing_ok=True)
    remove_partial(out)


def remove_partial(out_dir) -> None:
    """Remove the temporary files of checkpoint writes that were interrupted (never read)."""
    for tmp in Path(out_dir).glob(f".{FILE}.*.tmp"):
        tmp.unlink(missing_ok=True)
