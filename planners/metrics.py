"""Episode metrics: EMD (W1, in mm) and IoU of occupancy masks (paper Sec. IV-E).

* ``emd_mm``: W1 between the normalised current and target maps with Euclidean ground cost in metres
  (eq. 4 with p = 1), reported in millimetres. It is solved on the excess/lack pair, which for a
  metric cost equals the full problem's optimum (see :mod:`planners.ot`): exactly (POT) on maps of up
  to ``METRIC_EXACT_MAX_CELLS`` cells (50 x 50; the paper's 25 x 25 included), with the 32-neighbour
  stencil flow above (an upper bound at most 1.29 % above W1, 0.01-0.2 % measured; an exact dense
  solve needs ~48 bytes per cell pair, 19 GB at 200 x 200).
* ``iou``: intersection over union of the occupancy masks ``h > iou_threshold_m`` of the current and
  target maps. The default threshold, 2 mm, is about a quarter of a sand grain's diameter in the
  default scene: a cell counts as occupied once material lies in it, however thin.
* ``grade_errors``: the grading metrics of earthworks (issue 13) over every cell of the map: RMS and
  maximum absolute height error ``h - h_T`` in millimetres, and the fraction of cells within
  ``tolerance_m`` of the target (default 1 cm). Heights, not normalised masses: a levelling target
  holds the observed volume, so the errors are those a surveyor would measure.
"""

from __future__ import annotations

import numpy as np

from planners.ot import emd_m
from tabletop.heightmap import HeightMap

__all__ = ["emd_mm", "iou", "grade_errors", "metric_solver", "DEFAULT_IOU_THRESHOLD_M",
           "DEFAULT_GRADE_TOLERANCE_M", "METRIC_EXACT_MAX_CELLS"]

DEFAULT_IOU_THRESHOLD_M = 0.002
DEFAULT_GRADE_TOLERANCE_M = 0.01
#: The EMD metric is exact (POT) on maps of at most this many cells, the 32-neighbour stencil above.
METRIC_EXACT_MAX_CELLS = 2500


def metric_solver(n_cells: int) -> str:
    """The solver the EMD metric uses on a map of ``n_cells`` cells (see the module docstring)."""
    return "pot" if n_cells <= METRIC_EXACT_MAX_CELLS else "stencil32"


def emd_mm(current: HeightMap, target: HeightMap, solver: str | None = None) -> float:
    """Earth mover's distance W1(h~_S, h~_T) in millimetres (``solver=None``: :func:`metric_solver`)."""
    if solver is None:
        solver = metric_solver(current.grid.n_cells)
    return 1000.0 * emd_m(current, target, solver=solver)


def iou(current: HeightMap, target: HeightMap, threshold_m: float = DEFAULT_IOU_THRESHOLD_M) -> float:
    """IoU of ``h > threshold_m`` masks; 1.0 when both masks are empty."""
    if not current.same_grid(target):
        raise ValueError("iou: height maps are on different grids")
    if not threshold_m >= 0:
        raise ValueError(f"iou threshold_m must be non-negative metres, got {threshold_m!r}")
    a = current.heights_m > threshold_m
    b = target.heights_m > threshold_m
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b) / union)


def grade_errors(current: HeightMap, target: HeightMap,
                 tolerance_m: float = DEFAULT_GRADE_TOLERANCE_M) -> dict[str, float]:
    """``{"rms_mm", "max_abs_mm", "within_tol"}``: RMS and maximum of ``|h - h_T|`` over all cells
    (millimetres) and the fraction of cells with ``|h - h_T| <= tolerance_m``."""
    if not current.same_grid(target):
        raise ValueError("grade_errors: height maps are on different grids")
    if not tolerance_m > 0:
        raise ValueError(f"grade tolerance_m must be positive metres, got {tolerance_m!r}")
    err = np.abs(current.heights_m - target.heights_m)
    return {"rms_mm": 1000.0 * float(np.sqrt(np.mean(err**2))), "max_abs_mm": 1000.0 * float(err.max()),
            "within_tol": float(np.mean(err <= tolerance_m + 1e-12))}
