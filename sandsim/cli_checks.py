"""Friendlier errors for mistyped config keys, checked before Hydra starts a run.

Hydra rejects ``planner.alpha=1`` (no such key) with "Key 'alpha' is not in struct"; this check says
which keys *are* valid at that place in the config, and exits with status 2 before anything is written.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def unknown_key_message(argv: list[str]) -> str | None:
    """A message naming the unknown key and the valid ones, or ``None`` if every key exists."""
    overrides = [a for a in argv if not a.startswith("-") and "=" in a and not a.lstrip("+~").startswith("hydra")]
    if not overrides or any(re.search(r"[,\[\]]|range\(|choice\(|glob\(|interval\(", a.split("=", 1)[1]) for a in overrides):
        return None  # sweeps and list values: leave them to Hydra
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            compose(config_name="config", overrides=overrides)
    except Exception as exc:  # noqa: BLE001 - any composition error; we only rewrite one kind
        text, cause = str(exc), exc.__cause__
        while cause is not None:
            text, cause = text + "\n" + str(cause), cause.__cause__
        m = re.search(r"Could not override '([^']+)'", text)
        if not m or "not in struct" not in text:
            return None
        key = m.group(1)
        parent, _, leaf = key.rpartition(".")
        base = [a for a in overrides if not a.startswith(f"{key}=")]
        try:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                cfg = compose(config_name="config", overrides=base)
            node = OmegaConf.select(cfg, parent) if parent else cfg
            valid = sorted(k for k in node.keys() if not str(k).startswith("_")) if node is not None else []
        except Exception:  # noqa: BLE001
            return None
        where = f"'{parent}'" if parent else "the root config"
        return (f"unknown setting '{key}': {where} has no key '{leaf}'. Valid keys there: {', '.join(map(str, valid))}. "
                f"(To add a new key on purpose, write +{key}=...)")
    return None


def check_or_exit(argv: list[str]) -> None:
    msg = unknown_key_message(argv)
    if msg:
        print(f"sandsim: error: {msg}", file=sys.stderr)
        sys.exit(2)
