# @package _global_
# The nominal SEP2 target of the paper's hardware experiments: fixed, symmetric disk centres
# (task.nominal=true, sandsim.tasks.nominal_centres) instead of a seeded random layout.
defaults:
  - /task: sep2

task:
  nominal: true
