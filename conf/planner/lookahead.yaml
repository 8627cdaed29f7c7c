# LOOKAHEAD: OURS's candidates plus excess-to-lack pairs, each predicted with an adaptive sweep model
# (residue layer, side spill, avalanching; fitted online to the sweeps observed so far) and scored by the
# predicted EMD to the target (planners/lookahead.py). Material-agnostic: it learns from height maps only.
# It is built on OURS: planner.ours is planner=ours's config (conf/planner/ours.yaml; set its keys as
# planner.ours.n_samples=20, or choose another OURS with planner@planner.ours=ours_paper), and its
# candidates, proxy score, blade width (planner.ours.width_m) and solver are that OURS's.
defaults:
  - /planner@ours: ours
  - _self_
_target_: planners.LookaheadPlanner
name: lookahead
ours:                     # as planner=ours, except:
  carry_through: false    # LOOKAHEAD's grading sweeps end where its chosen candidate ends (its behaviour since it exists)
  proxy: paper            # its candidates ranked by the paper's g(T, a), as since it exists (the gain is not measured with it)
  model_pick: 0           # LOOKAHEAD chooses by its own sweep model (OURS's learned pick does not act inside it)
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
