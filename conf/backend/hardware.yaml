# A Franka arm and a depth camera (or their fakes). Vendor SDKs load only for the chosen robot/sensor.
#   python -m sandsim +task=letter backend=hardware                      # fake robot + fake camera
#   python -m sandsim +task=letter backend=hardware backend.dry_run=true backend.robot=none
#   python -m sandsim +task=letter backend=hardware backend.robot=franky backend.hostname=172.16.0.2 backend.sensor=realsense
_target_: sandsim.world.backends.hardware.HardwareWorld
_convert_: all
robot: fake            # fake | franky | panda_py | none (none only with dry_run)
robot_model: fr3       # conf/robot_model/<name>.yaml: fer (Panda) | fr3
hostname: null         # the robot's FCI address, e.g. 172.16.0.2 (franky, panda_py)
realtime: true         # libfranka realtime scheduling (false only for simulated robots)
dry_run: false         # plan, validate and write trajectories/ without moving
on_fault: stop         # a robot fault mid-motion or a bad depth frame: stop (failed.json; the same command
                       # resumes from the last sweep's checkpoint) | recover (robot.recover(), re-take frames)
sensor: fake           # fake | realsense | replay | sim (the simulator's camera, with fake.world=sim)
replay_path: null      # replay: a .npy/.npz file or a folder of them
replay_frame: table    # replay point clouds are in the table or the camera frame
# calibration: base pose in the table frame (origin = workspace's lower-left corner, z up)
base_xyz_m: [0.25, -0.16, -0.25]        # centred, 0.16 m behind the near edge, 0.25 m below the table top (see README)
base_rpy_rad: [0.0, 0.0, 1.5707963267948966]  # base x axis points into the workspace (+y)
# the spatula: tool point = centre of the blade's lower edge, in the flange frame
tool_xyz_m: [0.0, 0.0, 0.20]
tool_rpy_rad: [0.0, 0.0, 0.0]
spatula_width_m: 0.07
geometry:
  sweep_height_m: 0.005      # blade edge above the table during the sweep
  clearance_height_m: 0.10   # approach, lift and retreat height
  park_xy_m: [0.25, 0.05]    # where the tool waits between sweeps (near the base)
  sample_spacing_m: 0.005    # IK samples along Cartesian segments
  reference_yaw_rad: null    # null: the tool yaw at the model's home posture
motion:
  sweep_speed_mps: 0.1       # Cartesian speed limit along the sweep
  move_speed_mps: 0.25       # Cartesian speed limit for the other segments
  velocity_scale: 0.5        # fraction of the joint velocity limits given to toppra
  acceleration_scale: 0.3    # fraction of the joint acceleration limits given to toppra
  cartesian_accel_mps2: 1.0
  validation_margin: 1.0     # validate against this fraction of the model's limits
  envelope_margin_m: 0.25    # the tool may leave the workspace rectangle by this much (transits)
  envelope_z_max_m: 0.6
camera:                      # depth camera: pinhole model + extrinsics (T_table_cam)
  xyz_m: [0.25, 0.25, 0.9]
  rpy_rad: [3.141592653589793, 0.0, 0.0]   # looking straight down (OpenCV frame: z forward, y down)
  width_px: 320
  height_px: 240
  fov_x_rad: 1.0471975511965976
  frames: 3                  # depth frames fused per observation
  noise_m: 0.001             # fake camera only: depth noise
  fps: 30                    # realsense only
  serial: null               # realsense only: pick a device
  retakes: 3                 # on_fault=recover: bad frames (dropped, NaN, empty, partial) re-taken per observation
  min_valid_fraction: 0.8    # a frame with fewer valid pixels than this fraction of the fullest one is partial
fusion:                      # tabletop.sensing.HeightMapFuser
  z_min_m: -0.01
  z_max_m: 0.5
  outlier_m: 0.03
  point_sigma_m: 0.002
  process_sigma_m: 0.001
fake:
  world: push_model          # what the fake robot sweeps: push_model | sim (see backend=sim_franka)
  path_period_s: 0.01        # sim: forward kinematics of the executed q replayed every this many seconds
  keep_lateral: true         # push model of the fake world
  contact_tol_m: 0.002       # blade counts as touching within this of the sweep height
  fault_at_s: null           # inject a fault this far into the next motion (tests)
  fault_kind: reflex         # reflex | connection | robot_error
  faults:                    # fault injection by the fake robot and camera (hardware.faults.FaultSchedule)
    at_sweeps: []            # these sweeps (from 1) meet a fault, kinds taken from `kinds` in turn
    random_rate: 0.0         # and any other sweep with this probability, the kind drawn from `kinds`
    kinds: [reflex, connection, robot_error, frame_dropped, depth_nan, depth_empty, frame_partial]
    seed: 0                  # the injector's own generator (per sweep: seed and sweep number)
    at_fraction: 0.5         # robot faults strike this far through the motion (0..1); null: drawn in [0.1, 0.9]
    bad_frames: 1            # camera faults spoil this many frames in a row
  seed: 0
franky:
  waypoint_period_s: 0.01
  relative_dynamics_factor: 1.0
