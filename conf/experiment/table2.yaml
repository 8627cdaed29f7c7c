# @package _global_
# The paper's Table II (separation): SEP-2, SEP-3, SEP-4 x 3 random targets each (9 targets) x 5 initial
# distributions x 4 planners (OURS, MAX-OT, DIFF-MAP, OURS as in the paper) = 180 runs, with the paper's
# budgets (30 or 50 sweeps by init).
# Target k of SEP-N is drawn from the run seed k (task.seed=null).
#   python -m sandsim -m +experiment=table2 hydra/launcher=joblib
defaults:
  - /task: sep2

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_table2
  sweeper:
    params:
      task: sep2,sep3,sep4
      init: blob1,blob2,blob4,gaussian,uniform
      seed: range(3)
      planner: ours,max_ot,diff_map,ours_paper
