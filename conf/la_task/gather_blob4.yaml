# @package _global_
# Issue 12's LOOKAHEAD-vs-OURS study (conf/experiment/la_*.yaml): gather from blob4, 50 sweeps (the paper's budget).
defaults:
  - /task: gather
  - override /init: blob4
