# sandsim's root config. Compose with: python -m sandsim +task=<name> planner=<name> [init=..] [backend=..]
defaults:
  - init: blob1
  - planner: ours
  - backend: sim
  - material: sand
  - _self_

seed: 0             # seeds the initial distribution, the target and the planner's sampling
sweeps: null        # null: the paper's budget (30 for blob1/blob2/gaussian, 50 for blob4/uniform/letters) per 0.25 m^2 of workspace
volume_m3: 1.0e-3   # bulk volume of material laid out by the initial distribution, m^3 (1 litre)
progress: true      # a progress bar over the sweeps

workspace:
  size_m: [0.5, 0.5]     # the paper's 0.5 m x 0.5 m workspace
  resolution_m: 0.02     # the paper's 2 cm height map
  origin_m: [0.0, 0.0]   # table frame: origin at the workspace's lower-left corner

metrics:
  iou_threshold_m: 0.002 # a cell is occupied when its height exceeds this (see planners.metrics)
  grade_tolerance_m: 0.01 # grading: the fraction of cells within this of the target height (metrics.csv within_tol)

callbacks: {}            # loggers, each {_target_: ...}

rerun:                   # a Rerun recording run.rrd in each run folder (python -m sandsim); rerun.enabled=false: off
  enabled: true
  top_edges: 30          # heaviest transport edges drawn per sweep
  max_particles: 20000   # particles drawn at most (an evenly strided subset)
resume: true             # skip a job whose folder holds summary.json of the same config (multirun), and continue
                         # an interrupted episode from its folder's checkpoint.pkl (false: start over)
checkpoint:              # after every sweep, checkpoint.pkl in the run folder (sandsim.experiment.checkpoint)
  enabled: true
  keep: latest           # latest | all (all: also checkpoints/sweep_NNNN.pkl, one per sweep)

hydra:
  job:
    chdir: false
  callbacks:
    tally:               # after a multirun: finished / failed / unfinished counts
      _target_: sandsim.experiment.orchestration.MultirunTally
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${oc.select:task.name,no-task}_${planner.name}_${init.name}_s${seed}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${oc.select:task.name,no-task}_${planner.name}_${init.name}_s${seed}
