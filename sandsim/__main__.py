"""``python -m sandsim +task=<name> planner=<name> [init=..] [seed=..] [sweeps=..] [backend=..]``."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from sandsim.experiment.cli_checks import CONF_DIR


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


def run_command(cfg: DictConfig, output_dir, job_name: str = "__main__", multirun: bool = False) -> None:
    """The job of ``python -m sandsim`` in the run folder ``output_dir`` Hydra made for it (no Hydra
    state is read here): runs the episode; a configuration error prints one line ``sandsim: error:``,
    removes the folder when it holds only Hydra's own files (not in a multirun) and exits with status
    2; a world error exits with status 3."""
    from sandsim.experiment.episode import ConfigError
    from sandsim.experiment.orchestration import run_job
    from sandsim.world import WorldError

    try:
        run_job(cfg, output_dir, multirun=multirun)
    except ConfigError as exc:
        print("sandsim: error: " + " ".join(str(exc).splitlines()), file=sys.stderr)  # one line
        if not multirun:
            remove_unused_run_dir(output_dir, job_name)
        sys.exit(2)
    except WorldError:
        sys.exit(3)


# an absolute path: a relative one resolves against this module's package when main() is called from
# another module (``from sandsim.__main__ import cli``), where Hydra finds no config
@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hc = HydraConfig.get()
    run_command(cfg, hc.runtime.output_dir, hc.job.name, multirun=hc.mode == RunMode.MULTIRUN)


def cli(argv: list[str] | None = None) -> None:
    """The command line ``python -m sandsim ARGS``: ``cli(ARGS)`` checks ``argv`` (default
    ``sys.argv[1:]``) and runs Hydra's app on it in this process; it ends, as the command does, with
    :class:`SystemExit` on an error (status 2: a configuration error, one ``sandsim: error:`` line)."""
    from sandsim.experiment.cli_checks import check_or_exit

    argv = sys.argv[1:] if argv is None else list(argv)
    check_or_exit(argv)
    saved, sys.argv = sys.argv, [sys.argv[0] if sys.argv else "sandsim", *argv]
    try:  # Hydra's app reads its command line from sys.argv
        main()
    finally:
        sys.argv = saved


if __name__ == "__main__":
    cli()
