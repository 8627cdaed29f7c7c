"""sandsim's planners: optimal transport on height maps and sweep planning (numpy, scipy, POT, OR-tools; no Taichi).

Usable as a library without the simulator::

    from planners import HeightMap, OursPlanner
    sweep = OursPlanner()(current, target, np.random.default_rng(0))
"""

from planners.base import NoReachableSweep, Planner, PlannerError, TargetReached
from planners.baselines import DiffMapPlanner, MaxOTPlanner
from planners.metrics import DEFAULT_GRADE_TOLERANCE_M, DEFAULT_IOU_THRESHOLD_M, emd_mm, grade_errors, iou
from planners.ot import SOLVERS, TransportPlan, emd_m, transport_plan
from planners.learned_model import LearnedSweepModel
from planners.lookahead import LookaheadPlanner
from planners.ours import OursPlanner, score_sweeps
from planners.push_model import predicted_ends_m, push
from planners.sweep_model import SweepModel, SweepModelParams
from tabletop.heightmap import DEFAULT_SPATULA_WIDTH_M, EmptyHeightMapError, Grid, HeightMap, Sweep

__all__ = [
    "Grid", "HeightMap", "Sweep", "EmptyHeightMapError", "DEFAULT_SPATULA_WIDTH_M",
    "TransportPlan", "transport_plan", "emd_m", "SOLVERS",
    "emd_mm", "iou", "grade_errors", "DEFAULT_IOU_THRESHOLD_M", "DEFAULT_GRADE_TOLERANCE_M",
    "Planner", "PlannerError", "TargetReached", "NoReachableSweep", "OursPlanner", "MaxOTPlanner", "DiffMapPlanner",
    "score_sweeps", "push", "predicted_ends_m", "LookaheadPlanner", "SweepModel", "SweepModelParams",
    "LearnedSweepModel",
]
