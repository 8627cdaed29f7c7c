# SLURM through submitit (one array job per grid, one task per run):
#   python -m sandsim -m +experiment=table1 hydra/launcher=slurm hydra.launcher.partition=<your partition>
# Every field of submitit's SLURM launcher can be set the same way (hydra.launcher.<key>=...).
defaults:
  - submitit_slurm

# submitit's launcher, except that a job at its time limit or preempted stops after the sweep in
# flight, with its checkpoint, and is requeued (it resumes from the checkpoint), and that a job SLURM
# cancels or times out is counted unfinished instead of ending the multirun
# (hydra_plugins/sandsim_launcher/slurm_launcher.py); job states come from sacct, so the cluster needs
# accounting (slurmdbd)
_target_: hydra_plugins.sandsim_launcher.slurm_launcher.SlurmLauncher
timeout_min: 60          # wall-clock limit per run; a 50-sweep simulator episode fits easily
signal_delay_s: 120      # SLURM's warning signal this long before the limit: the job stops at the next sweep boundary
max_num_timeout: 3       # requeues at the time limit (0: none; the job then runs until SLURM stops it)
cpus_per_task: 2
mem_gb: 8
nodes: 1
tasks_per_node: 1
gpus_per_node: null      # e.g. 1 for the GPU simulator backend
partition: null          # your cluster's partition
array_parallelism: 64    # runs at the same time
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
