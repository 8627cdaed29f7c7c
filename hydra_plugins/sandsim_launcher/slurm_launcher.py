"""``hydra/launcher=slurm``: submitit's SLURM launcher; a job at its time limit or preempted is requeued
and continues from its checkpoint, and jobs that end without a result are tolerated.

**Requeue.** SLURM sends a job submitit's warning signal (USR2) ``signal_delay_s`` before its time
limit (SLURM checks every 30 s, so it comes up to 30 s early or late; at the first check after the
start when the limit is shorter than ``signal_delay_s`` + 30 s, which kills a job still starting
Python) and, where the cluster is set up so, when it is preempted. In the job the signal
does not stop anything at once: the episode goes on to the end of the sweep in flight, writes that
sweep's checkpoint (:mod:`sandsim.experiment.checkpoint`, atomically), and stops there (a
:func:`sandsim.experiment.checkpoint.on_saved` hook raises :class:`Requeue`, a ``BaseException`` that unwinds
the episode with its files and world closed and no summary). Then, as submitit's own
``SignalHandler.checkpoint_and_try_requeue`` does, the job's submission is written again (the
launcher's ``checkpoint()``: the same Hydra job with the same overrides, so the same run folder) with
one timeout less left, ``scontrol requeue`` puts the job back in the queue and it exits; the requeued
job resumes from the run folder's checkpoint and ends bit-identical to an uninterrupted run. The
multirun waits for the last attempt's result: a requeued job is PENDING, not done, to submitit.

* ``max_num_timeout`` (``conf/hydra/launcher/slurm.yaml``: 3) caps the requeues at the time limit
  (a preemption does not count, as in submitit). With none left the signal is ignored: the job runs
  on, checkpointing every sweep, until SLURM stops it (TIMEOUT); the multirun counts its folder
  unfinished and the same command resumes it.
* Should no sweep end in time (a sweep longer than the signal's notice, or a simulator still
  compiling), the job is requeued anyway ``min(signal_delay_s, time left) - 10 s`` after the signal,
  from the run folder's last checkpoint: the sweep in flight is redone, and nothing half written is
  read back (checkpoints are renamed into place; ``metrics.csv`` and ``steps.jsonl`` are cut back to
  the checkpoint's rows). A time-limited job whose run folder holds no checkpoint
  (``checkpoint.enabled=false``, or still before its first sweep) is not requeued: it would start
  over under the same limit.

**Results.** hydra-submitit-launcher collects the jobs of a grid with ``job.results()``, which raises
for a job SLURM ended without a result (cancelled with ``scancel``, killed at its time limit, a node
failure): the whole multirun then ends in a traceback and the other jobs' outcome is never counted.
Here each such job is reported in one line, the multirun goes on, and
:class:`sandsim.experiment.orchestration.MultirunTally` counts its run folder as *unfinished* (the metrics so
far and its checkpoint are in it); the same command with the same ``hydra.sweep.dir`` re-runs exactly
the unfinished and failed jobs, the unfinished ones from their checkpoints.

Job states come from ``sacct``, so the cluster needs accounting (slurmdbd), as real clusters have;
``.ci/slurm-up`` sets up such a cluster on one machine.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, JobStatus, filter_overrides
from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher as _SubmititSlurmLauncher
from omegaconf import OmegaConf

__all__ = ["SlurmLauncher", "Requeue", "StopAtBoundary"]

log = logging.getLogger(__name__)


class Requeue(BaseException):
    """Raised at the first sweep boundary after SLURM's warning signal (see the module docstring). A
    ``BaseException``: the episode and :func:`sandsim.experiment.orchestration.run_job` catch ``Exception`` only,
    so it reaches :meth:`StopAtBoundary.armed` with nothing recorded as failed."""


#: seconds kept, before the time limit, for requeueing a job whose sweep in flight does not end in time
MARGIN_S = 10.0


def _say(msg: str) -> None:
    """One line on the job's stderr, written to the file descriptor: a signal handler must not write
    to ``sys.stderr``, which the interrupted code may be writing to (a reentrant buffered write)."""
    os.write(2, f"sandsim: {msg}\n".encode())


class StopAtBoundary:
    """The job's side of the requeue (see the module docstring): SLURM's warning signal arms it
    (:meth:`on_signal`), the next checkpoint stops the episode (:meth:`at_boundary`), and
    :meth:`requeue` writes the job's submission again and requeues it, as submitit's
    ``SignalHandler.checkpoint_and_try_requeue`` does; a watchdog requeues it from the last
    checkpoint should no sweep end within ``min(signal_delay_s, time left) - MARGIN_S`` seconds.

    ``handler`` is submitit's ``SignalHandler`` of this job (its submission, its paths, its start),
    ``env`` its ``JobEnvironment`` (``_requeue``), ``run_dir`` a function giving the run folder
    (``None`` while unknown)."""

    def __init__(self, env, handler, signal_delay_s: float, run_dir: Callable[[], Path | None],
                 exit: Callable[[int], Any] = os._exit):
        self.env, self.handler, self.signal_delay_s, self.run_dir = env, handler, float(signal_delay_s), run_dir
        self._exit = exit  # the watchdog's way out once it has requeued the job
        self._lock = threading.Lock()
        self.state = "running"  # -> "stopping" (signalled) -> "requeued"; or "ignored" (no requeue left)
        self.countdown: int | None = None
        self.timed_out = False
        self.watchdog: threading.Timer | None = None

    def time_left_s(self) -> float:
        """Seconds to the time limit, as submitit counts it (from this process's start)."""
        return self.handler._delayed._timeout_min * 60.0 - (time.time() - self.handler._start_time)

    def on_signal(self, signum: int, frame=None) -> None:
        name = signal.Signals(signum).name
        if self.state != "running":
            _say(f"{name} again: ignored (the job is {self.state})")
            return
        self.timed_out = bool(self.handler.has_timed_out())
        self.countdown = self.handler._delayed._timeout_countdown - int(self.timed_out)
        case = "its time limit is near" if self.timed_out else "it is preempted"
        if self.countdown < 0:
            self.state = "ignored"
            _say(f"{name}: {case}, and it was requeued max_num_timeout times already; it runs on until SLURM "
                 f"stops it (the run folder keeps its last checkpoint; the same command resumes it)")
            return
        self.state = "stopping"
        wait = max(0.0, min(self.signal_delay_s, self.time_left_s()) - MARGIN_S)
        _say(f"{name}: {case}; the job stops after the sweep in flight, with its checkpoint, and is requeued "
             f"({self.countdown} timeouts left; in {wait:.0f} s at the latest, from the last checkpoint)")
        self.watchdog = threading.Timer(wait, self._deadline)
        self.watchdog.daemon = True
        self.watchdog.start()

    def at_boundary(self, out_dir: Path, step: int) -> None:
        """A :func:`sandsim.experiment.checkpoint.on_saved` hook: stop the episode here once signalled."""
        if self.state == "stopping":
            _say(f"stopped after sweep {step}, its checkpoint in {out_dir}")
            raise Requeue

    def requeue(self) -> bool:
        """Write the job's submission again with one timeout less and requeue it (once: ``False``
        when the watchdog or the main thread has done it already)."""
        from submitit.core.job_environment import _checkpoint

        with self._lock:
            if self.state != "stopping":
                return False
            self.state = "requeued"
        if self.watchdog is not None:
            self.watchdog.cancel()
        reason = _checkpoint(self.handler._delayed, self.handler._job_paths.submitted_pickle, self.countdown)
        if reason:  # the launcher's checkpoint() returned no submission
            raise RuntimeError(f"the job cannot be requeued: {reason}")
        self.env._requeue(self.countdown)
        _say(f"requeued ({self.countdown} timeouts left)")
        return True

    def _deadline(self) -> None:
        """The watchdog: no sweep ended in time; requeue from the run folder's last checkpoint."""
        if self.state != "stopping":
            return
        out = self.run_dir()
        if self.timed_out and out is not None and not (Path(out) / "checkpoint.pkl").is_file():
            with self._lock:
                self.state = "ignored"
            _say(f"no sweep ended in time and {out} holds no checkpoint: not requeued (it would start over "
                 f"under the same time limit); the job runs on until SLURM stops it")
            return
        _say("no sweep ended in time: requeued from the run folder's last checkpoint (the sweep in flight is "
             "redone)")
        try:
            done = self.requeue()
        except Exception as exc:  # noqa: BLE001 - scontrol failed: nothing is lost by running on
            _say(f"the job could not be requeued ({type(exc).__name__}: {exc}); it runs on until SLURM stops it")
            return
        if done:
            sys.stdout.flush()
            sys.stderr.flush()
            self._exit(255)  # as submitit's sys.exit(-1); the main thread is mid-sweep

    def finish(self) -> None:
        """The episode ended (or stopped): no watchdog any more, and a late signal does nothing."""
        with self._lock:
            if self.state in ("running", "stopping"):
                self.state = "finished"
        if self.watchdog is not None:
            self.watchdog.cancel()

    @contextlib.contextmanager
    def armed(self, sig: int):
        """Within: ``sig`` arms the stop, every checkpoint is a boundary to stop at; a stop there
        requeues the job and ends the process as submitit does (``SystemExit(-1)``: no result file, so
        the multirun waits for the requeued job). Afterwards ``sig`` is ignored (``SIG_IGN``): a late
        signal must neither requeue a finished job nor kill it while it writes its result or exits
        (Python resets a handler of its own to the default, which terminates, as it shuts down)."""
        from sandsim.experiment import checkpoint as ckpt

        signal.signal(sig, self.on_signal)
        remove_hook = ckpt.on_saved(self.at_boundary)
        try:
            yield self
        except Requeue:
            if not self.requeue() and self.watchdog is not None:
                self.watchdog.join()  # the watchdog is requeueing the job; it ends the process
            raise SystemExit(-1) from None
        finally:
            signal.signal(sig, signal.SIG_IGN)
            self.finish()
            remove_hook()


def _hydra_run_dir() -> Path | None:
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except Exception:  # noqa: BLE001 - not set yet (the job is still loading its configuration)
        return None


class SlurmLauncher(_SubmititSlurmLauncher):
    """hydra-submitit-launcher 1.2's ``SlurmLauncher``, except for what a job does at SLURM's warning
    signal and how results are collected (see the module docstring)."""

    def __call__(self, *args: Any, **kwargs: Any) -> JobReturn:
        """In the job: run it, and at SLURM's warning signal stop it at the next sweep boundary and
        requeue it (see the module docstring)."""
        import submitit
        from submitit.core.job_environment import SignalHandler

        env = submitit.JobEnvironment()
        sig = env._usr_sig()
        submitit_handler = getattr(signal.getsignal(sig), "__self__", None)  # set by submitit's process_job
        if not isinstance(submitit_handler, SignalHandler):  # not started by submitit: nothing to requeue
            return super().__call__(*args, **kwargs)
        stop = StopAtBoundary(env, submitit_handler, self.params.get("signal_delay_s", 120), _hydra_run_dir)
        with stop.armed(sig):
            return super().__call__(*args, **kwargs)

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        import submitit

        assert self.config is not None
        params = self.params
        specific_init_keys = {"max_num_timeout"}
        init_params = {"folder": params["submitit_folder"],
                       **{f"{self._EXECUTOR}_{k}": v for k, v in params.items() if k in specific_init_keys}}
        executor = submitit.AutoExecutor(cluster=self._EXECUTOR, **init_params)
        baseparams = set(OmegaConf.structured(BaseQueueConf).keys())
        executor.update_parameters(**{k if k in baseparams else f"{self._EXECUTOR}_{k}": v for k, v in params.items()
                                      if k not in specific_init_keys | {"submitit_folder"}})
        log.info(f"Submitit '{self._EXECUTOR}' sweep output dir : {self.config.hydra.sweep.dir}")
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        if "mode" in self.config.hydra.sweep:
            os.chmod(sweep_dir, mode=int(str(self.config.hydra.sweep.mode), 8))
        job_params: list[Any] = []
        for idx, overrides in enumerate(job_overrides, start=initial_job_idx):
            log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
            job_params.append((list(overrides), "hydra.sweep.dir", idx, f"job_id_for_{idx}", Singleton.get_state()))
        jobs = executor.map_array(self, *zip(*job_params))
        return [self._result(job, idx, overrides)
                for job, idx, overrides in zip(jobs, range(initial_job_idx, initial_job_idx + len(jobs)), job_overrides)]

    @staticmethod
    def _result(job, idx: int, overrides) -> JobReturn:
        from submitit.core.utils import FailedJobError, UncompletedJobError

        try:
            ret = job.results()[0]
            if ret.status != JobStatus.FAILED:
                return ret
            reason = f"{type(ret._return_value).__name__}: {ret._return_value}"  # raised in the job, outside sandsim's run_job
        except (UncompletedJobError, FailedJobError) as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()] or [type(exc).__name__]
            reason = lines[-1] if isinstance(exc, FailedJobError) else lines[0]  # the error / the missing result
        print(f"sandsim: job #{idx} (SLURM job {job.job_id}, {job.state}) ended without a result; its run folder "
              f"counts as unfinished ({reason})", file=sys.stderr, flush=True)
        # the job's outcome is in its run folder; a failed JobReturn would end the whole multirun
        return JobReturn(overrides=list(overrides), status=JobStatus.COMPLETED, _return_value=None)
