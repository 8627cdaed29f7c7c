# OURS exactly as in the paper (Sec. III-E, IV-C): candidates start at the sampled cell, sweeps down to
# one cell, the full transport map. For reproducing the paper; planner=ours adds measured extensions.
_target_: planners.OursPlanner
name: ours_paper
alpha_plus: 1.0        # weight of forward agreement max(n_fw . t_edge, 0)
alpha_minus: 100.0     # weight of the overshoot penalty min(n_fw . t_error, 0)
alpha_minus_grade: 100.0 # the paper has no grading sweeps: the same weight when a task grades
carry_through: false   # ... and its sweeps end where the transport map sends them
carry_margin_m: 0.02   # (unused without carry_through)
n_samples: 10          # L, edges sampled from T
delta_refine_m: 0.02   # spacing of interpolated sweep ends, m
delta_min_m: null      # shortest sweep, m (null: one cell; the paper leaves it open)
width_m: 0.07          # spatula width, m
solver: pot            # pot (network simplex) | highs | clarabel
ot_mode: full          # full (the paper) | excess (same cost, no zero-length 'stay' edges)
back_offsets_m: [0.0]  # candidates start at the sampled cell X_S,i
along_walls_m: 0.0     # sweeps beside a wall as sampled (planner=ours runs them parallel to it)
wall_clearance_m: 0.002  # (unused without along_walls_m)
