# OURS: the paper's OT next-best-sweep planner (Sec. III-E) with the paper's alpha_plus, alpha_minus,
# L and delta_refine (Sec. IV-C), plus measured extensions (benchmarks/RESULTS.md, "Planners"):
# candidates also start further back along each sampled edge, sweeps are at least 3 cm long, the
# transport map is solved between the excess and lack maps (same W1), and sweeps beside a wall run
# parallel to it, and the early sweeps are scored by the transport they save (proxy=gain, until 65 % of
# the material is in place, or until the W1 stalls; benchmarks/headroom/README.md), and of the 10 best
# candidates the one a learned sweep model predicts closest to the target runs (model_pick), where it
# predicts a W1 at least 2 % below the proxy's best's (model_margin).
# planner=ours_paper is the paper verbatim; proxy=paper restores the paper's score throughout.
_target_: planners.OursPlanner
name: ours
alpha_plus: 1.0        # weight of forward agreement max(n_fw . t_edge, 0)
alpha_minus: 100.0     # weight of the overshoot penalty min(n_fw . t_error, 0)
alpha_minus_grade: 1.0 # the overshoot weight while sweeps grade (+task=level): a grading blade fills lows instead of piling
carry_through: true    # while sweeps grade: run the chosen sweep on past its end while the predicted height error falls
carry_margin_m: 0.02   # ... stopping this far short of the workspace boundary, m
n_samples: 10          # L, edges sampled from T
delta_refine_m: 0.02   # spacing of interpolated sweep ends, m
delta_min_m: 0.03      # shortest sweep, m (null: one cell; the paper leaves it open)
width_m: 0.07          # spatula width, m
solver: auto           # pot | highs | clarabel | stencil | stencil32 | auto (pot up to 2500 cells = 50 x 50,
                       # the 16-neighbour stencil above; runs stored with pot on such grids are the same runs)
ot_mode: excess        # full (the paper) | excess (same cost, no zero-length 'stay' edges)
back_offsets_m: [0.0, 0.04, 0.08, 0.16, 0.32]  # also start this far back along each edge, m ([0.0]: the paper)
along_walls_m: 0.03    # a sweep whose blade side starts this close to a wall and runs within 37 deg of it runs
                       # parallel to it, side at wall_clearance_m (no wedge to spill into; 0: off, the paper)
wall_clearance_m: 0.002  # the tool's clearance beside a wall, m (the simulator's backend.spatula.wall_clearance_m)
proxy: gain            # the candidates' score: paper (g(T, a)) | gain (transport cost the push model saves)
gain_overshoot: 0.0    # ... lambda: a push past the target along the sweep costs 1 + lambda per metre (0: 1)
gain_overlap: 0.65     # ... gain only while less than this share of the material is in place, then paper (1: always)
gain_stall_sweeps: 3   # ... and, for good, paper once the observed W1 fell by less than gain_stall_drop over this many sweeps (0: off)
gain_stall_drop: 0.05  # ... that fraction
model_pick: 10         # the learned pick: of this many best distinct-start candidates, run the one whose map the learned
                       # sweep model predicts closest to the target (0: off; planners/learned_model.py, issue 25)
model_weights: null    # ... the model's weight file (null: planners/models/sweep_mlp.npz)
model_margin: 0.02     # ... the model overrules the proxy's best only where it predicts a W1 this fraction lower (0: any)
