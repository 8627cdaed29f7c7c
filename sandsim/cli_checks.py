"""Friendlier errors for command lines Hydra cannot compose, checked before Hydra starts a run.

Hydra answers a mistyped key (``planner.alpha=1``) with "Key 'alpha' is not in struct", a missing
group option (``+task=nosuch``) with a dozen lines of search path, and both with exit status 1.
This check composes the command line first and, when that fails, prints one line
``sandsim: error: ...`` naming the setting (and the valid keys or options there) and exits with
status 2, the status of every other configuration error, before anything is written.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"

__all__ = ["config_error_message", "check_or_exit"]

_SWEEP = re.compile(r"[,\[\]]|range\(|choice\(|glob\(|interval\(")


def _overrides(argv: list[str]) -> list[str]:
    return [a for a in argv if not a.startswith("-") and "=" in a and not a.lstrip("+~").startswith("hydra")]


def _compose(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def _chain_text(exc: BaseException) -> str:
    text, cause = str(exc), exc.__cause__
    while cause is not None:
        text, cause = text + "\n" + str(cause), cause.__cause__
    return text


def config_error_message(argv: list[str]) -> str | None:
    """One line naming what Hydra could not compose in ``argv`` (a mistyped key, a missing group
    option, a group override without ``+``, an unparsable override), or ``None`` if it composes."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    overrides = _overrides(argv)
    for a in overrides:
        try:
            OverridesParser.create().parse_overrides([a])
        except Exception as exc:  # noqa: BLE001 - Hydra's grammar error, in one line
            first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
            return f"{a}: not a valid override ({first}; see Hydra's override grammar)"
    if not overrides or any(_SWEEP.search(a.split("=", 1)[1]) for a in overrides):
        return None  # sweeps and list values: leave them to Hydra
    try:
        _compose(overrides)
    except Exception as exc:  # noqa: BLE001 - any composition error is answered in one line
        return _explain(overrides, exc)
    return None


def _explain(overrides: list[str], exc: Exception) -> str:
    from hydra.errors import MissingConfigException

    text = _chain_text(exc)
    m = re.search(r"Could not override '([^']+)'", text)
    if m and "not in struct" in text:
        msg = _unknown_key(overrides, m.group(1))
        if msg:
            return msg
    if isinstance(exc, MissingConfigException):
        for a in overrides:
            group, _, option = a.lstrip("+~").partition("=")
            if f"Could not find '{group}/{option}'" in text:
                options = sorted(exc.options or _group_options(group))
                return f"{a}: '{group}' has no option '{option}'. Available options in '{group}': {', '.join(options)}"
    m = re.search(r"Could not override '([^']+)'\. No match in the defaults list", text)
    if m:
        key = m.group(1)
        given = next((a for a in overrides if a.split("=", 1)[0] == key), key)
        return f"{given}: '{key}' is not in the default config; add it with +{given}"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and "HYDRA_FULL_ERROR" not in ln]
    return "the command line does not compose: " + " ".join(lines)


def _unknown_key(overrides: list[str], key: str) -> str | None:
    parent, _, leaf = key.rpartition(".")
    from omegaconf import OmegaConf

    base = [a for a in overrides if not a.startswith(f"{key}=")]
    try:
        cfg = _compose(base)
        node = OmegaConf.select(cfg, parent) if parent else cfg
        valid = sorted(k for k in node.keys() if not str(k).startswith("_")) if node is not None else []
    except Exception:  # noqa: BLE001
        return None
    where = f"'{parent}'" if parent else "the root config"
    return (f"unknown setting '{key}': {where} has no key '{leaf}'. Valid keys there: {', '.join(map(str, valid))}. "
            f"(To add a new key on purpose, write +{key}=...)")


def _group_options(group: str) -> list[str]:
    return [p.stem for p in (CONF_DIR / group).glob("*.yaml")]


def check_or_exit(argv: list[str]) -> None:
    msg = config_error_message(argv)
    if msg:
        print(f"sandsim: error: {msg}", file=sys.stderr)
        sys.exit(2)
