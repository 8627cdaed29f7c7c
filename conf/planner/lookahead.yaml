# LOOKAHEAD: OURS's candidates plus excess-to-lack pairs, each predicted with an adaptive sweep model
# (residue layer, side spill, avalanching; fitted online to the sweeps observed so far) and scored by the
# predicted EMD to the target (planners/lookahead.py). Material-agnostic: it learns from height maps only.
_target_: planners.LookaheadPlanner
name: lookahead
n_candidates: 40          # OURS candidates kept, highest proxy score first
n_excess_candidates: 10   # start ~ excess map, end ~ lack map (each also backed off)
horizon: 1                # 1: greedy on the predicted EMD; 2: two-step receding horizon
beam: 4                   # first sweeps expanded when horizon=2
margin_mm: auto           # keep the proxy-best (OURS) sweep unless another is predicted this much better (auto: the model's recent error)
adaptive: true            # fit the sweep model to the observed sweeps (false: the prior throughout)
memory: 20                # observed sweeps the fit uses
wall_band_m: 0.02         # cells this close to the grid's edge are against a wall (a blade cannot follow grains there)
trap_weight: 10.0         # weight of the predicted new material in that band x its distance to the target (0: off)
heap: ahead               # where the model lands a sweep's load: ahead (end line or 2 cm beyond, fitted) or wedge (end line or a pushed wedge, fitted)
prior: null               # sweep-model parameters before any observation (null: planners.sweep_model.DEFAULT_PRIOR)
# OURS's candidate generation (as planner=ours)
alpha_plus: 1.0
alpha_minus: 100.0
n_samples: 10
delta_refine_m: 0.02
delta_min_m: 0.03
ot_mode: excess
back_offsets_m: [0.0, 0.04, 0.08, 0.16, 0.32]
solver: auto              # pot up to 50 x 50, the stencil above (planner/ours.yaml)
width_m: 0.07
