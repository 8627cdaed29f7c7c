# python -m sandsim.dataset +task=<name> planner=<name> episodes=N: the planner's episodes, driven through
# the Gymnasium environment (sandsim.envs), as transitions, one .npz shard per episode (sandsim.dataset).
defaults:
  - config
  - _self_

episodes: 10             # episodes k = 0 .. episodes-1, each with seed = seed + k
success_emd_mm: 1.0      # an episode also ends (terminated) once its EMD is at most this, mm
rerun:
  enabled: false         # no recordings for datasets

hydra:
  run:
    dir: outputs/datasets/${now:%Y-%m-%d}/${now:%H-%M-%S}_${oc.select:task.name,no-task}_${planner.name}_${init.name}_s${seed}
