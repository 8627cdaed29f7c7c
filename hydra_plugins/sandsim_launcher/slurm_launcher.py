"""``hydra/launcher=slurm``: submitit's SLURM launcher, with jobs that end without a result tolerated.

hydra-submitit-launcher collects the jobs of a grid with ``job.results()``, which raises for a job
SLURM ended without a result (cancelled with ``scancel``, killed at its time limit, a node failure):
the whole multirun then ends in a traceback and the other jobs' outcome is never counted. Here each
such job is reported in one line, the multirun goes on, and
:class:`sandsim.orchestration.MultirunTally` counts its run folder as *unfinished* (the metrics so
far are in it); the same command with the same ``hydra.sweep.dir`` re-runs exactly the unfinished
and failed jobs.

A job runs until SLURM's time limit (``timeout_min``). submitit's warning signal (USR2,
``signal_delay_s`` before the limit, or at once when the limit is shorter than that) is ignored:
submitit would stop the job there to checkpoint and requeue it, but an episode has no checkpoint
to resume from, so stopping early only loses sweeps (with the defaults, a job with
``timeout_min=1`` was stopped 2 s after it started). The same signal announces a preemption: a
preempted job is not requeued either, it ends unfinished.

Job states come from ``sacct``, so the cluster needs accounting (slurmdbd), as real clusters have;
``.ci/slurm-up`` sets up such a cluster on one machine.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from pathlib import Path
from typing import Any, Sequence

from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, JobStatus, filter_overrides
from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher as _SubmititSlurmLauncher
from omegaconf import OmegaConf

__all__ = ["SlurmLauncher"]

log = logging.getLogger(__name__)


class SlurmLauncher(_SubmititSlurmLauncher):
    """hydra-submitit-launcher 1.2's ``SlurmLauncher.launch``, except for how results are collected
    (see the module docstring)."""

    def __call__(self, *args: Any, **kwargs: Any) -> JobReturn:
        """In the job: run it until SLURM's time limit (see the module docstring)."""
        import submitit

        sig = submitit.JobEnvironment()._usr_sig()
        signal.signal(sig, lambda signum, frame: print(
            f"sandsim: {signal.Signals(signum).name}: the time limit is near; the run goes on until SLURM "
            "stops it (an episode has no checkpoint to requeue from)", file=sys.stderr, flush=True))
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
