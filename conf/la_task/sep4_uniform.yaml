# @package _global_
# Issue 12's LOOKAHEAD-vs-OURS study (conf/experiment/la_*.yaml): sep4 from uniform, 50 sweeps (the paper's budget).
defaults:
  - /task: sep4
  - override /init: uniform
