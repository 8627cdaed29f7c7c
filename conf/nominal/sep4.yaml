# @package _global_
# The nominal SEP4 target of the paper's hardware experiments: fixed, symmetric disk centres
# (task.nominal=true, sandsim.tasks.nominal_centres) instead of a seeded random layout.
defaults:
  - /task: sep4

task:
  nominal: true
