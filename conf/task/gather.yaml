# GATHER: one disk at a seeded random centre.
_target_: sandsim.tasks.Gather
name: gather
radius_m: 0.08
margin_m: 0.02
seed: null           # null: drawn from the run's seed; set it to fix the target across runs
nominal: false       # true: the fixed, symmetric layout of the paper's hardware runs (sandsim.tasks.nominal_centres)
