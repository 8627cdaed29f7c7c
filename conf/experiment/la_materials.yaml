# @package _global_
# Issue 12: LOOKAHEAD against shipped OURS on gravel, grit and wood chips (no material setting reaches the
# planner): gather from uniform (50 sweeps) and sep2 from blob1 (30), seeds 0-4: 60 runs.
hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_la_materials
    subdir: ${hydra.job.num}_${task.name}_${init.name}_${planner.name}_${material.name}_s${seed}
  sweeper:
    params:
      +la_task: gather_uniform,sep2_blob1
      material: gravel,grit,wood_chips
      seed: range(5)
      planner: lookahead,ours
