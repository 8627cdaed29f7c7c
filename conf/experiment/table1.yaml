# @package _global_
# The paper's Table I (GATHER): 5 initial distributions x 10 random targets x 4 planners (OURS, MAX-OT,
# DIFF-MAP, OURS as in the paper) = 200 runs, with the paper's budgets (sweeps=null: 30 for blob1/blob2/gaussian, 50 for
# blob4/uniform).
# Target k is drawn from the run seed k (task.seed=null), so every init and planner sees the same
# 10 disk centres; the seed also jitters the initial piles and drives the planners' sampling.
#   python -m sandsim -m +experiment=table1 hydra/launcher=joblib
#   python -m sandsim.report <the printed sweep dir>
defaults:
  - /task: gather

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_table1
  sweeper:
    params:
      init: blob1,blob2,blob4,gaussian,uniform
      seed: range(10)
      planner: ours,max_ot,diff_map,ours_paper
