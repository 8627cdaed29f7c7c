# @package _global_
# The nominal GATHER target of the paper's hardware experiments: fixed, symmetric disk centres
# (task.nominal=true, sandsim.tasks.nominal_centres) instead of a seeded random layout.
defaults:
  - /task: gather

task:
  nominal: true
