"""``python -m sandsim +task=<name> planner=<name> [init=..] [seed=..] [sweeps=..] [backend=..]``."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig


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
        sys.exit(2)
    except WorldError:
        sys.exit(3)


if __name__ == "__main__":
    from sandsim.cli_checks import check_or_exit

    check_or_exit(sys.argv[1:])
    main()
