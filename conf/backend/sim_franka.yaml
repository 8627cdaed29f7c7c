# backend=sim with the Franka in the loop: every sweep is planned, validated and written to
# trajectories/sweep_NNN.npz exactly as for backend=hardware, the fake robot "executes" it, and the
# simulator's spatula follows the forward kinematics of that joint trajectory (every
# fake.path_period_s). The simulator's settings are those of backend=sim, under backend.sim.
#   python -m sandsim +task=letter backend=sim_franka
#   python -m sandsim +task=letter backend=sim_franka backend.robot_model=fer backend.sim.arch=cuda
defaults:
  - hardware            # robot model, cell layout, motion limits, validation (conf/backend/hardware.yaml)
  - sim@sim             # the Taichi simulator (conf/backend/sim.yaml) as backend.sim
  - _self_
_recursive_: false      # backend.sim is built by the world itself (it needs the grid and volume)
robot: fake
sensor: sim             # the simulator's virtual depth camera
fake:
  world: sim
