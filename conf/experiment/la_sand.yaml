# @package _global_
# Issue 12: LOOKAHEAD against shipped OURS on sand, the issue's four task x init pairs (conf/la_task/),
# the paper's budgets, seeds 0-9 (target k drawn from seed k, as in table1/table2): 80 runs.
#   bash benchmarks/lookahead/run_study.sh      (all of issue 12's multiruns, resumable)
hydra:
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}_la_sand
    subdir: ${hydra.job.num}_${task.name}_${init.name}_${planner.name}_s${seed}
  sweeper:
    params:
      +la_task: gather_uniform,gather_blob4,sep2_blob1,sep4_uniform
      seed: range(10)
      planner: lookahead,ours
