"""``python -m sandsim +task=<name> planner=<name> [init=..] [seed=..] [sweeps=..] [backend=..]``."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig


def remove_unused_run_dir(out_dir, job_name: str) -> bool:
    """After a configuration error: remove the run folder Hydra made for this run when it holds
    only Hydra's own files (``.hydra/`` with the composed config, an empty ``<job>.log``), so a refused
    run leaves no folder. A folder with anything else in it (an earlier run's results) is kept."""
    import shutil
    from pathlib import Path

    out = Path(out_dir)
    try:
        entries = {p.name: p for p in out.iterdir()}
        log = entries.get(f"{job_name}.log")
        if set(entries) - {".hydra", f"{job_name}.log"} or (log is not None and log.stat().st_size > 0):
            return False
        hydra_dir = entries.get(".hydra")
        if hydra_dir is not None:
            if not hydra_dir.is_dir() or {p.name for p in hydra_dir.iterdir()} - {
                    "config.yaml", "hydra.yaml", "overrides.yaml"}:
                return False
            shutil.rmtree(hydra_dir)
        if log is not None:
            log.unlink()
        out.rmdir()
    except OSError:
        return False
    return True


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from sandsim.episode import ConfigError
    from sandsim.orchestration import run_job
    from sandsim.world import WorldError

    hc = HydraConfig.get()
    try:
        run_job(cfg, hc.runtime.output_dir, multirun=hc.mode == RunMode.MULTIRUN)
    except ConfigError as exc:
        print(f"sandsim: error: {exc}", file=sys.stderr)
        if hc.mode != RunMode.MULTIRUN:
            remove_unused_run_dir(hc.runtime.output_dir, hc.job.name)
        sys.exit(2)
    except WorldError:
        sys.exit(3)


if __name__ == "__main__":
    from sandsim.cli_checks import check_or_exit

    check_or_exit(sys.argv[1:])
    main()
