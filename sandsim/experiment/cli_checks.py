"""Friendlier errors for command lines Hydra cannot compose, checked before Hydra starts a run.

Hydra answers a mistyped key (``planner.alpha=1``) with "Key 'alpha' is not in struct", a missing
group option (``+task=nosuch``) with a dozen lines of search path, and both with exit status 1.
This check composes the command line first and, when that fails, prints one line
``sandsim: error: ...`` naming the setting (and the valid keys or options there) and exits with
status 2, the status of every other configuration error, before anything is written. A number that is
not finite (``nan``, ``inf``, ``-inf``, ``1e400``) in any override, sweeps included, is refused the
same way (:func:`non_finite`; :func:`sandsim.experiment.episode.build` refuses one from a config file).

The check reads the config search path Hydra's app reads (:class:`ConfigSearch`): ``conf/``, the
directory of ``--config-dir DIR`` (``-cd DIR``) and the entries of ``hydra.searchpath=[...]``, so a
planner whose YAML lives in a directory of one's own is an option like the shipped ones.
"""

from __future__ import annotations

import math
import os
import re
import sys
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from omegaconf import DictConfig

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"

__all__ = ["config_error_message", "compose_command_line", "check_or_exit", "non_finite", "FINITE", "ConfigSearch"]

#: what a setting that is not a finite number is told
FINITE = "must be a finite number (nan, inf and -inf are not allowed)"


def non_finite(value, key: str) -> str | None:
    """The first number in ``value`` (a setting: a number, or lists and dicts of them) that is not
    finite, as one line naming its dotted ``key`` (``workspace.size_m[1]=inf must be ...``), else
    ``None``. Strings, booleans and integers are left to the settings' own checks."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"{key}={value} {FINITE}"
    if isinstance(value, dict):
        items = ((f"{key}.{k}" if key else str(k), v) for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{key}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    return next((msg for k, v in items if (msg := non_finite(v, k)) is not None), None)


def _sweep_values(value) -> list:
    """The values a parsed override stands for (a sweep's choices, a range's or interval's ends)."""
    from hydra.core.override_parser.types import ChoiceSweep, IntervalSweep, RangeSweep

    if isinstance(value, ChoiceSweep):
        return list(value.list)
    if isinstance(value, RangeSweep):
        return [value.start, value.stop, value.step]
    if isinstance(value, IntervalSweep):
        return [value.start, value.end]
    return [value]


class ConfigSearch:
    """The config search path of a command line, built as Hydra's app builds it (Hydra 1.3,
    ``hydra._internal.utils._run_hydra``): Hydra's own configs, ``conf/`` (the app's ``config_path``),
    the search path plugins' entries, the directory of ``--config-dir DIR`` (``-cd DIR``), then the
    entries of ``hydra.searchpath=[...]`` (the command line's, else the primary config's). A group's
    options are the union over the path; of two files with the same name the earlier one wins.

    Args:
        config_name: the primary config (``--config-name``, ``-cn``; default ``config``).
        config_dir: the added directory of ``--config-dir``, made absolute as Hydra makes it.
        searchpath: the command line's ``hydra.searchpath=...`` overrides, as given.
    """

    def __init__(self, config_name: str = "config", config_dir: str | None = None,
                 searchpath: list[str] | tuple[str, ...] = ()):
        self.config_name = config_name
        self.config_dir = None if config_dir is None else os.path.abspath(config_dir)
        self.searchpath = list(searchpath)
        self.unavailable: list[str] = []  # search path entries Hydra found no configs at
        self._options: dict[tuple[str, str], list[str]] = {}

    @contextmanager
    def _initialized(self):
        """Hydra initialized with this search path (as :class:`hydra.initialize_config_dir` does for
        one directory), its earlier state restored afterwards. Hydra's warning about an entry with no
        configs is kept in :attr:`unavailable` (the app prints it again when it runs)."""
        from hydra import version
        from hydra._internal.hydra import Hydra
        from hydra._internal.utils import create_config_search_path
        from hydra.core.config_search_path import SearchPathQuery
        from hydra.initialize import get_gh_backup, restore_gh_from_backup

        backup = get_gh_backup()
        version.setbase("1.3")
        path = create_config_search_path(str(CONF_DIR))
        if self.config_dir is not None:
            path.prepend(provider="command-line", path=f"file://{self.config_dir}",
                         anchor=SearchPathQuery(provider="schema"))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            Hydra.create_main_hydra2(task_name="app", config_search_path=path)
            try:
                yield
            finally:
                restore_gh_from_backup(backup)
                for w in caught:
                    m = re.search(r"path=(.+) is not available", str(w.message))
                    if m and m.group(1) not in self.unavailable:
                        self.unavailable.append(m.group(1))

    def compose(self, overrides: list[str]):
        """The config ``overrides`` compose to on this search path (without ``hydra``)."""
        from hydra import compose

        with self._initialized():
            return compose(config_name=self.config_name, overrides=[*self.searchpath, *overrides])

    def options(self, group: str, groups: bool = False) -> list[str]:
        """The options of config ``group`` (``planner``, ``hydra/launcher``) over the whole search path,
        sorted; with ``groups``, its subgroups (``""``: the top-level groups)."""
        key = (group, "groups" if groups else "options")
        if key not in self._options:
            from hydra.core.global_hydra import GlobalHydra
            from hydra.core.object_type import ObjectType

            kind = ObjectType.GROUP if groups else ObjectType.CONFIG
            try:
                with self._initialized():
                    found = GlobalHydra.instance().config_loader().get_group_options(
                        group, results_filter=kind, config_name=self.config_name, overrides=self.searchpath)
            except Exception:  # noqa: BLE001 - a search path Hydra cannot read has no options
                found = []
            self._options[key] = sorted(found)
        return self._options[key]

    def is_group(self, name: str) -> bool:
        """Whether ``name`` (``planner``, ``hydra/launcher``) is a config group on this search path."""
        parent, _, leaf = name.rpartition("/")
        return bool(re.fullmatch(r"[\w-]+(/[\w-]+)*", name)) and leaf in self.options(parent, groups=True)

    def missing_option(self, override: str, group: str, option: str) -> str:
        """The message for ``group`` having no ``option``: the options it has, and the search path
        entries that hold no configs (a mistyped directory)."""
        msg = (f"{override}: '{group}' has no option '{option}'. Available options in '{group}': "
               f"{', '.join(self.options(group))}")
        if self.unavailable:
            msg += f" (no configs found at {', '.join(self.unavailable)} on the search path)"
        return msg


def _is_hydra_key(key: str) -> bool:
    return key == "hydra" or key.startswith(("hydra.", "hydra/"))


class _ArgvError(ValueError):
    """An argument Hydra's argument parser refuses (its message)."""


def _command_line(argv: list[str]) -> tuple[ConfigSearch, list[str], bool]:
    """``(search path, overrides, multirun)`` of ``argv``, read by Hydra's own argument parser; raises
    :class:`_ArgvError` with its message where it refuses an argument (the app would print its usage
    and exit with status 2). The overrides leave out Hydra's own settings (``hydra.run.dir=...``,
    ``hydra/launcher=...``); ``hydra.searchpath`` goes into the search path."""
    from hydra.main import get_args_parser

    parser = get_args_parser()

    def error(message: str):
        raise _ArgvError(message)

    parser.error = error
    args = parser.parse_args(argv)
    overrides, searchpath = [], []
    for a in args.overrides:
        key = a.lstrip("+~").split("=", 1)[0]
        if key == "hydra.searchpath":
            searchpath.append(a)
        elif not _is_hydra_key(key):
            overrides.append(a)
    multirun = args.multirun or "hydra.mode=MULTIRUN" in args.overrides
    return ConfigSearch(args.config_name or "config", args.config_dir, searchpath), overrides, multirun


def _chain_text(exc: BaseException) -> str:
    text, cause = str(exc), exc.__cause__
    while cause is not None:
        text, cause = text + "\n" + str(cause), cause.__cause__
    return text


def config_error_message(argv: list[str]) -> str | None:
    """One line naming what Hydra could not compose in ``argv`` (a mistyped key, a missing group
    option, a group override without ``+``, an unparsable override, a number that is not finite), or
    ``None`` if it composes."""
    return compose_command_line(argv)[1]


def compose_command_line(argv: list[str]) -> tuple[DictConfig | None, str | None]:
    """``(config, None)`` with the config of the run ``argv`` composes to (without ``hydra``, as the
    job gets it); ``(None, message)`` with one line naming what is wrong (see
    :func:`config_error_message`); ``(None, None)`` for a multirun that composes (a config per job)
    and for ``--version``. It composes on the config search path Hydra's app reads (:class:`ConfigSearch`:
    ``conf/``, ``--config-dir DIR``, ``hydra.searchpath=[...]``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if "--version" in argv:  # Hydra's app prints its version and exits
        return None, None
    try:
        search, overrides, multirun = _command_line(argv)
    except _ArgvError as exc:
        hint = (" (the overrides stand together: options such as -m and --config-dir DIR go before or after "
                "them, not between)" if "unrecognized arguments" in str(exc) else "")
        return None, f"{exc}{hint}"
    if search.config_dir is not None and not os.path.isdir(search.config_dir):
        return None, f"--config-dir={search.config_dir}: no such directory (Hydra adds it to the config search path)"
    parsed = []
    parser = OverridesParser.create()
    for a in [*search.searchpath, *overrides]:
        try:
            [ov] = parser.parse_overrides([a])
        except Exception as exc:  # noqa: BLE001 - Hydra's grammar error, in one line
            first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
            return None, f"{a}: not a valid override ({first}; see Hydra's override grammar)"
        if a in search.searchpath:
            continue
        parsed.append(ov)
        if not ov.is_delete():
            for v in _sweep_values(ov.value()):
                msg = non_finite(v, ov.key_or_group)
                if msg:
                    return None, f"{a}: {msg}" if ov.is_sweep_override() else msg
    for ov in parsed:
        if ov.is_sweep_override() and not multirun:
            key = ov.get_key_element()
            return None, (f"{ov.input_line} is a sweep, one job per value: add -m (--multirun) to run them; "
                          f"for a list write {key}=[...], for a string quote it: {key}='...'")
    if multirun:
        # every option of a swept group must exist, and the first job must compose
        msg = _missing_swept_option(parsed, search)
        if msg:
            return None, msg
        overrides = _first_job(parsed)
        if overrides is None:
            return None, None
    try:
        cfg = search.compose(overrides)
    except Exception as exc:  # noqa: BLE001 - any composition error is answered in one line
        return None, _explain(overrides, exc, search)
    return (None, None) if multirun else (cfg, None)


def _missing_swept_option(parsed, search: ConfigSearch) -> str | None:
    """``planner=ours,nosuch``: the option of a swept config group that no file on the search path holds."""
    for ov in parsed:
        group = ov.key_or_group
        if ov.is_sweep_override() and ov.package is None and search.is_group(group):
            try:
                options = list(ov.sweep_string_iterator())
            except Exception:  # noqa: BLE001 - a glob or an interval: Hydra expands it
                continue
            for option in options:
                if option not in search.options(group):
                    return search.missing_option(ov.input_line, group, option)
    return None


def _first_job(parsed) -> list[str] | None:
    """The overrides of a multirun's first job (each sweep at its first value), or ``None`` when a
    sweep cannot be expanded here."""
    out = []
    for ov in parsed:
        if not ov.is_sweep_override():
            out.append(ov.input_line)
            continue
        try:
            first = next(iter(ov.sweep_string_iterator()))
        except Exception:  # noqa: BLE001 - a glob, an interval, an empty sweep: Hydra expands it
            return None
        out.append(f"{ov.get_key_element()}={first}")
    return out


def _explain(overrides: list[str], exc: Exception, search: ConfigSearch) -> str:
    from hydra.errors import MissingConfigException

    text = _chain_text(exc)
    m = re.search(r"Could not override '([^']+)'", text)
    if m and "not in struct" in text:
        key = m.group(1)
        deeper = re.search(r"full_key: (\S+)", text)  # workspace={a:1}: the unknown key is workspace.a
        if deeper and deeper.group(1).startswith(f"{key}."):
            key = deeper.group(1)
        msg = _unknown_key(overrides, key, search, m.group(1))
        if msg:
            return msg
    if isinstance(exc, MissingConfigException):
        for a in overrides:
            group, _, option = a.lstrip("+~").partition("=")
            if f"Could not find '{group}/{option}'" in text:
                return search.missing_option(a, group, option)
        m = re.search(r"Could not (?:find|load) '([\w/]+)/([^'/]+)'", text)  # one of a list: planner=[a]
        given = next((a for a in overrides if _key(a) == m.group(1)), None) if m else None
        if given:
            group, option = m.groups()
            return search.missing_option(given, group, option)
    m = re.search(r"Could not override '([^']+)'\. No match in the defaults list", text)
    if m:
        key = m.group(1)
        given = next((a for a in overrides if a.split("=", 1)[0] == key), key)
        return f"{given}: '{key}' is not in the default config; add it with +{given}"
    m = re.search(r"Error merging override (\S+?)=.*Cannot merge (\w+) with (\w+)", text, re.S)
    if m:  # workspace.size_m={x:1}: a group of settings where a list belongs, or the reverse
        kinds = {"DictConfig": "a group of settings {...}", "ListConfig": "a list [...]"}
        given = next((a for a in overrides if _key(a) == m.group(1)), m.group(1))
        return (f"{given}: {m.group(1)} holds {kinds.get(m.group(3), m.group(3))}, which "
                f"{kinds.get(m.group(2), m.group(2))} cannot replace")
    if "Config group override must be a string" in text:  # task=1, planner={}: not an option's name
        for a in overrides:
            group, value = _key(a), a.partition("=")[2]
            if search.is_group(group) and not re.fullmatch(r"[A-Za-z_][\w.-]*", value):
                return (f"{a}: '{group}' is a config group: choose one of its options by name "
                        f"({', '.join(search.options(group))}), or set one of its keys as {group}.<key>=...")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and "HYDRA_FULL_ERROR" not in ln]
    return "the command line does not compose: " + " ".join(lines)


def _unknown_key(overrides: list[str], key: str, search: ConfigSearch, given: str | None = None) -> str | None:
    """The message for ``key`` not being in the config (``given``: the key of the override that set it)."""
    parent, _, leaf = key.rpartition(".")
    from omegaconf import DictConfig, OmegaConf

    # the group choices alone, and what sets the parent itself (any other setting may be unknown too)
    names = parent.split(".") if parent else []
    above = {".".join(names[:i]) for i in range(1, len(names) + 1)} - {given}
    base = [a for a in overrides if search.is_group(_key(a)) or _key(a) in above]
    try:
        cfg = search.compose(base)
        node = OmegaConf.select(cfg, parent) if parent else cfg
    except Exception:  # noqa: BLE001
        return None
    valid = sorted(str(k) for k in node.keys() if not str(k).startswith("_")) if isinstance(node, DictConfig) else []
    root = key.split(".", 1)[0]
    if node is not None and not isinstance(node, DictConfig):  # rerun=1 rerun.enabled=false
        return (f"unknown setting '{key}': {parent}={node!r} is a single value here, not a group of settings "
                f"(leave out {parent}=... to set {key})")
    if node is None and search.is_group(root):
        return (f"unknown setting '{key}': no {root} is chosen, so there is no '{parent}' to set; choose one with "
                f"+{root}=<name> ({', '.join(search.options(root))})")
    where = f"'{parent}'" if parent else "the root config"
    nested = [f"{key.rpartition('.')[0] + '.' if parent else ''}{k}.{leaf}" for k in valid
              if isinstance(node, DictConfig) and isinstance(node.get(k), DictConfig) and leaf in node[k]]
    moved = f"; it is {' or '.join(nested)} (write {nested[0]}=...)" if nested else ""
    return (f"unknown setting '{key}': {where} has no key '{leaf}'{moved}. Valid keys there: "
            f"{', '.join(map(str, valid))}. (To add a new key on purpose, write +{key}=...)")


def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0]


def check_or_exit(argv: list[str]) -> DictConfig | None:
    """Exit with status 2 and one line ``sandsim: error: ...`` when ``argv`` does not compose;
    else return the config of its run (``None`` for a multirun), as :func:`compose_command_line`."""
    cfg, msg = compose_command_line(argv)
    if msg:
        print("sandsim: error: " + " ".join(msg.splitlines()), file=sys.stderr)  # one line
        sys.exit(2)
    return cfg
