# @package _global_
# A tiny grid for tests and demos: GATHER from blob1, OURS and MAX-OT x seeds 0, 1, 3 sweeps each (4 runs).
#   python -m sandsim -m +experiment=smoke backend=push_model
defaults:
  - /task: gather

sweeps: 3

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_smoke
  sweeper:
    params:
      planner: ours,max_ot
      seed: 0,1
