# @package _global_
# The simulator at 1 m x 1 m (issue 13): LEVEL from blob4 and gaussian on sand, 5.5 litres = 50 420
# particles of 2.5 mm radius (packing fraction 0.6), a 5.5 mm layer once level, the 2 cm map (50 x 50).
# The piles are twice as wide as on the 0.5 m table (blob1 at 5.5 litres would spawn 0.9 m high).
# Budgets: the paper's per 0.25 m^2 (sweeps=null), so 200 sweeps from blob4 and 120 from gaussian; the
# level task grades (task.blade=grade: the blade held at the plane).
# One run (benchmarks/RESULTS.md, "Simulator at 1 m x 1 m": about 2 s a sweep on one core):
#   python -m sandsim +experiment=sim_1m init=blob4 sweeps=2 rerun.enabled=false
# The grid, 3 planners x 2 inits x 5 seeds (30 runs):
#   python -m sandsim -m +experiment=sim_1m hydra/launcher=joblib
defaults:
  - /task: level
  - override /backend: sim

workspace:
  size_m: [1.0, 1.0]
  resolution_m: 0.02
volume_m3: 5.5e-3
init:
  pile_radius_m: 0.2   # blob inits: twice the 0.5 m table's 0.1 m (blob4: four piles of 0.12 m)
  sigma_m: 0.16        # gaussian: twice the 0.5 m table's 0.08 m

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_sim_1m
  sweeper:
    params:
      init: blob4,gaussian
      planner: ours,max_ot,diff_map
      seed: range(5)
