# @package _global_
# The paper's hardware protocol in simulation (Sec. V-E/F): the nominal targets of GATHER, SEP-2, SEP-4
# and the letters E, T, H (+nominal=..., fixed layouts, no random targets) from blob1, on all four
# materials, x 3 planners x 3 seeds (the seed jitters the pile and drives the planners' sampling)
# = 6 x 4 x 3 x 3 = 216 runs, 30 sweeps for gather/sep (blob1's budget), 50 for the letters.
#   python -m sandsim -m +experiment=materials hydra/launcher=joblib
#   python -m sandsim.report <the printed sweep dir>      # grouped by material
defaults:
  - override /init: blob1      # the task comes from +nominal (conf/nominal/)

hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_materials
    subdir: ${hydra.job.num}_${task.name}_${planner.name}_${material.name}_s${seed}
  sweeper:
    params:
      +nominal: gather,sep2,sep4,letter_E,letter_T,letter_H
      material: sand,gravel,grit,wood_chips
      planner: ours,max_ot,diff_map
      seed: range(3)
