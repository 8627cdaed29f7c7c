"""Taichi start-up for the simulator: ``ti.init`` happens here, on first use, never at import time.

The architecture comes from config (``backend.arch``): ``cpu`` (default), ``cuda``, ``vulkan`` or
``auto`` (Taichi picks the best available GPU and falls back to the CPU). One process runs one
Taichi runtime; asking for a second, different architecture in the same process is an error.
"""

from __future__ import annotations

import logging
import os

__all__ = ["ARCHS", "ensure_taichi", "current_arch", "cpu_threads", "reset_taichi", "allow_restart"]

log = logging.getLogger("sandsim.world.sim")

#: The architectures a config may name.
ARCHS = ("cpu", "cuda", "vulkan", "auto")

_state: dict = {"arch": None, "threads": None, "restartable": False}


def allow_restart(flag: bool = True) -> None:
    """Let :func:`ensure_taichi` restart the runtime on another architecture instead of refusing
    (multirun workers, whose jobs may ask for different ``backend.arch`` values)."""
    _state["restartable"] = bool(flag)


def ensure_taichi(arch: str = "cpu", cpu_threads: int | None = None, debug: bool = False,
                  kernel_profiler: bool = False) -> str:
    """Initialise Taichi once for this process; returns the architecture name in use.

    Args:
        arch: one of :data:`ARCHS`.
        cpu_threads: worker threads on the CPU backend (``None``: the environment variable
            ``SANDSIM_TAICHI_THREADS`` if set, else Taichi's default, all cores). Results do not
            depend on it (Jacobi passes); the test suite uses one thread per xdist worker.
        debug: Taichi's debug mode (bounds checks; slow).
        kernel_profiler: Taichi's kernel profiler (per parallel loop times; benchmarks/speed/bench_sim.py
            --profile).
    """
    if arch not in ARCHS:
        raise ValueError(f"backend.arch={arch!r} is not a Taichi architecture; valid: {', '.join(ARCHS)}")
    if _state["arch"] is not None:
        if arch not in ("auto", _state["arch"]):
            if not _state["restartable"]:
                raise ValueError(f"Taichi already runs on {_state['arch']!r} in this process; "
                                 f"backend.arch={arch!r} needs a new process")
            reset_taichi()
        else:
            return _state["arch"]
    import taichi as ti

    _short_source_positions()
    target = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "auto": ti.gpu}[arch]
    kwargs = dict(arch=target, default_fp=ti.f32, default_ip=ti.i32, debug=debug,
                  offline_cache=True, log_level=ti.WARN, kernel_profiler=kernel_profiler)
    if cpu_threads is None and os.environ.get("SANDSIM_TAICHI_THREADS"):
        cpu_threads = int(os.environ["SANDSIM_TAICHI_THREADS"])
    if cpu_threads:
        kwargs["cpu_max_num_threads"] = int(cpu_threads)
    try:
        ti.init(**kwargs)
    except Exception as exc:  # Taichi raises RuntimeError when an explicit GPU arch is missing
        if arch == "auto":
            ti.init(**{**kwargs, "arch": ti.cpu})
        else:
            raise ValueError(f"backend.arch={arch!r}: Taichi could not start on it ({exc})") from None
    used = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    used = "cpu" if used in ("x64", "arm64") else used
    if arch in ("cuda", "vulkan") and used != arch:
        raise ValueError(f"backend.arch={arch!r} is not available on this machine (Taichi fell back to {used})")
    _state["arch"] = used
    _state["threads"] = int(cpu_threads) if cpu_threads else (os.cpu_count() or 1)
    log.info("Taichi initialised on %s", used)
    return used


def current_arch() -> str | None:
    """The architecture Taichi runs on in this process, or ``None`` before :func:`ensure_taichi`."""
    return _state["arch"]


def cpu_threads() -> int:
    """Worker threads of Taichi's CPU backend in this process (1 before :func:`ensure_taichi`)."""
    return _state["threads"] or 1


def reset_taichi() -> None:
    """End this process's Taichi runtime (if any), so the next :func:`ensure_taichi` starts afresh.

    A multirun worker (Hydra's joblib launcher reuses processes) keeps its runtime from job to job:
    the solver holds only ``ti.ndarray`` data, freed with its scene, so a job needs no fresh runtime,
    and keeping it saves recompiling every kernel for every job. It is reset after a job that failed,
    and when a job asks for another architecture (:func:`allow_restart`)."""
    if _state["arch"] is None:
        return
    import taichi as ti

    ti.reset()
    _state["arch"] = None
    log.info("Taichi runtime reset for a new job")


def _short_source_positions() -> None:
    """Make Taichi's kernel compilation front end (the Python AST transform, which runs in every
    process, offline cache or not) cheaper: for every statement it formats a source excerpt with
    a caret line through ``textwrap`` for its error messages, 40-50 % of the transform's time
    (about 4 s per process for the solver's kernels on the 2-core machine). The short form keeps
    the file, line, function and the source line. Set ``SANDSIM_TAICHI_FULL_POSITIONS=1`` to keep
    Taichi's own. The compiled code does not change (debug strings only)."""
    if os.environ.get("SANDSIM_TAICHI_FULL_POSITIONS"):
        return
    try:
        from taichi.lang.ast import ast_transformer_utils as atu
    except ImportError:  # pragma: no cover - another Taichi layout: leave it alone
        return
    ctx = getattr(atu, "ASTTransformerContext", None)
    if ctx is None or getattr(ctx, "_sandsim_short", False) or not hasattr(ctx, "get_pos_info"):
        return

    def get_pos_info(self, node):
        line = node.lineno + self.lineno_offset
        try:
            src = self.src[node.lineno - 1].strip()
        except (IndexError, AttributeError, TypeError):
            src = ""
        return f'File "{self.file}", line {line}, in {self.func.func.__name__}:\n{src}\n'

    ctx.get_pos_info = get_pos_info
    ctx._sandsim_short = True
