# MAX-OT baseline: sweep along the strongest non-trivial edge of the transport map (Sec. IV-C).
_target_: planners.MaxOTPlanner
name: max_ot
width_m: 0.07
solver: auto           # pot | highs | clarabel | stencil | stencil32 | auto (planners/ot.py; see planner/ours.yaml)
