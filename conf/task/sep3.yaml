# SEP-3: 3 equal, non-overlapping disks at seeded random centres.
_target_: sandsim.tasks.Separate
name: sep3
n: 3
radius_m: 0.055
gap_m: 0.04          # smallest gap between disks, m
margin_m: 0.02
seed: null
nominal: false       # true: the fixed, symmetric layout of the paper's hardware runs (sandsim.tasks.nominal_centres)
