# OURS: the paper's OT next-best-sweep planner (Sec. III-E); paper defaults (Sec. IV-C).
_target_: planners.OursPlanner
name: ours
alpha_plus: 1.0        # weight of forward agreement max(n_fw . t_edge, 0)
alpha_minus: 100.0     # weight of the overshoot penalty min(n_fw . t_error, 0)
n_samples: 10          # L, edges sampled from T
delta_refine_m: 0.02   # spacing of interpolated sweep ends, m
delta_min_m: null      # shortest sweep, m (null: one cell)
width_m: 0.07          # spatula width, m
solver: pot            # pot (network simplex) | highs | clarabel
ot_mode: full          # full (the paper) | excess (same cost, smaller problem)
start_offset_m: 0.0    # start this far behind the sampled cell (0 in the paper), m
back_offsets_m: [0.0]  # also score candidates whose start is this far back along the edge, m ([0.0]: the paper)
