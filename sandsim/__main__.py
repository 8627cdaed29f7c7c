"""``python -m sandsim +task=<name> planner=<name> [init=..] [seed=..] [sweeps=..] [backend=..]``."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    from sandsim.episode import ConfigError, one_line, run
    from sandsim.world import WorldError

    out_dir = HydraConfig.get().runtime.output_dir
    try:
        summary = run(cfg, out_dir)
    except ConfigError as exc:
        print(f"sandsim: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except WorldError as exc:
        print(f"sandsim: the episode stopped: {exc} (metrics so far are in {out_dir})", file=sys.stderr)
        sys.exit(3)
    print(one_line(summary) + f"  -> {out_dir}")


if __name__ == "__main__":
    from sandsim.cli_checks import check_or_exit

    check_or_exit(sys.argv[1:])
    main()
