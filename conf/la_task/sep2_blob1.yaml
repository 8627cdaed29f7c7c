# @package _global_
# Issue 12's LOOKAHEAD-vs-OURS study (conf/experiment/la_*.yaml): sep2 from blob1, 30 sweeps (the paper's budget).
defaults:
  - /task: sep2
  - override /init: blob1
