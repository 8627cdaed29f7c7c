"""Limits checked before a run (issue 13, large worksites): the grid's size and the memory its
transport problems need.

* :func:`check_grid_size`: at most :data:`MAX_GRID_CELLS` cells (1000 x 1000), whatever the memory.
* :func:`check_memory`: the worst-case peak memory of one planning step and of the episode's EMD
  metric (:func:`planners.ot.ot_memory_bytes`; the metric's solver is
  :func:`planners.metrics.metric_solver`: exact POT up to 50 x 50 cells, the 32-neighbour stencil above)
  must fit the memory available: the environment variable ``SANDSIM_MEMORY_LIMIT_GB`` when set (a cap,
  e.g. a cluster job's share), else ``MemAvailable`` of ``/proc/meminfo``; where neither can be read
  the check is skipped.

Both raise ``ValueError`` with one line naming the settings (``workspace.size_m``,
``workspace.resolution_m``, ``planner.solver``) and what would fit; :func:`sandsim.experiment.episode.build` turns
it into a :class:`~sandsim.experiment.episode.ConfigError`.
"""

from __future__ import annotations

import math
import os

from planners.metrics import metric_solver
from planners.ot import ot_memory_bytes
from tabletop.heightmap import Grid

__all__ = ["MAX_GRID_CELLS", "MEMORY_ENV", "available_memory_bytes", "check_grid_size", "check_memory"]

#: The largest height map an episode accepts (1000 x 1000 cells; issue 13 asks for 200 x 200).
MAX_GRID_CELLS = 1_000_000
#: Environment variable capping the memory the check allows, in GB (10^9 bytes).
MEMORY_ENV = "SANDSIM_MEMORY_LIMIT_GB"


def available_memory_bytes() -> tuple[int | None, str]:
    """``(bytes, where the number comes from)``: ``SANDSIM_MEMORY_LIMIT_GB`` when set, else
    ``MemAvailable`` of ``/proc/meminfo``; ``(None, "unknown")`` where neither is there."""
    cap = os.environ.get(MEMORY_ENV)
    if cap:
        try:
            gb = float(cap)
        except ValueError:
            gb = float("nan")
        if not (gb > 0 and math.isfinite(gb)):
            raise ValueError(f"the environment variable {MEMORY_ENV}={cap!r} must be a positive number of GB")
        return int(gb * 1e9), f"{MEMORY_ENV}={cap}"
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "MemAvailable in /proc/meminfo"
    except (OSError, ValueError, IndexError):
        pass
    return None, "unknown"


def _where(size_m, resolution_m: float, grid: Grid) -> str:
    nx, ny = grid.shape
    return (f"workspace.size_m=[{size_m[0]:g}, {size_m[1]:g}] at workspace.resolution_m={resolution_m:g} "
            f"({nx} x {ny} = {grid.n_cells} cells)")


def check_grid_size(size_m, resolution_m: float) -> None:
    """Refuse a workspace of more than :data:`MAX_GRID_CELLS` cells (checked before the grid exists:
    ``size_m`` and ``resolution_m`` positive and finite, else :class:`~planners.heightmap.Grid`'s own
    checks answer)."""
    try:
        sx, sy = (float(s) for s in size_m)
        res = float(resolution_m)
    except (TypeError, ValueError):
        return
    if not all(math.isfinite(v) and v > 0 for v in (sx, sy, res)):
        return
    n = (sx / res) * (sy / res)
    if not n <= MAX_GRID_CELLS:
        res_min = math.sqrt(sx) * math.sqrt(sy) / math.sqrt(MAX_GRID_CELLS)
        raise ValueError(f"workspace.size_m=[{sx:g}, {sy:g}] at workspace.resolution_m={res:g} makes "
                         f"{n:.3g} cells, more than the {MAX_GRID_CELLS:,} a height map may have: use a coarser "
                         f"workspace.resolution_m (>= {_round_up(res_min)} for this size) or a smaller "
                         "workspace.size_m")


def _round_up(x: float) -> str:
    """``x`` rounded up to 2 significant digits, as text."""
    if not (x > 0 and math.isfinite(x)):
        return f"{x:.2g}"
    step = 10 ** (math.floor(math.log10(x)) - 1)
    return f"{math.ceil(x / step - 1e-9) * step:.2g}"


def _gb(nbytes: float) -> str:
    return f"{nbytes / 1e9:.3g} GB"


def check_memory(grid: Grid, size_m, resolution_m: float, planner) -> None:
    """Refuse a run whose transport problems need more memory than is available (see the module
    docstring). The need is the largest of the EMD metric's and of each problem the planner solves
    per step (``planner.ot_problems()``, ``(solver, mode)`` pairs), as they run one after the other."""
    available, source = available_memory_bytes()
    if available is None:
        return
    n = grid.n_cells
    where = _where(size_m, resolution_m, grid)
    metric = ot_memory_bytes(n, metric_solver(n), "excess")
    if metric > available:
        # the largest grid whose metric fits: the stencil's need is linear in the cells; the dense
        # one grows with floor(n/2) * ceil(n/2) cell pairs
        n_max = int(n * available / metric) if metric_solver(n) != "pot" else \
            int(2 * math.sqrt(available / (metric / max((n // 2) * (n - n // 2), 1))))
        res_min = math.sqrt(float(size_m[0])) * math.sqrt(float(size_m[1])) / math.sqrt(max(n_max, 1))
        raise ValueError(f"{where}: the EMD metric ({metric_solver(n)} on the excess and lack maps) needs up to "
                         f"{_gb(metric)} of memory there, more than the {_gb(available)} available ({source}); "
                         f"at most {n_max} cells fit: use a coarser workspace.resolution_m "
                         f"(>= {_round_up(res_min)} for this size) or a smaller workspace.size_m")
    problems = planner.ot_problems() if hasattr(planner, "ot_problems") else []
    for solver, mode in problems:
        need = ot_memory_bytes(n, solver, mode)
        if need > available:
            stencil = ot_memory_bytes(n, "stencil", mode)
            fix = (f"use planner.solver=stencil or auto (the 16-neighbour stencil needs {_gb(stencil)} here), "
                   "or a coarser workspace.resolution_m") if stencil <= available else \
                "use a coarser workspace.resolution_m or a smaller workspace.size_m"
            raise ValueError(f"planner.solver={solver} ({mode} mode, dense cost matrix) needs up to {_gb(need)} of "
                             f"memory on {where}, more than the {_gb(available)} available ({source}): {fix}")
