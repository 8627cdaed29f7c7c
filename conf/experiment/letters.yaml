# @package _global_
# The paper's letters: E, T, H, A, S, L from blob1, 50 sweeps each (the letter task's budget), x 4 planners
# (OURS, MAX-OT, DIFF-MAP, OURS as in the paper) = 24 runs (seed 0).
#   python -m sandsim -m +experiment=letters hydra/launcher=joblib
defaults:
  - /task: letter
  - override /init: blob1

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_letters
  sweeper:
    params:
      task.letter: E,T,H,A,S,L
      planner: ours,max_ot,diff_map,ours_paper
