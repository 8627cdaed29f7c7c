# Franka Research 3: same kinematic chain as the Panda (modified DH), different limits, from
# Franka's public FR3 datasheet / FCI documentation. Loaded by hardware.kinematics.
name: fr3
dh:
  - [0.0,     0.333, 0.0]
  - [0.0,     0.0,  -1.5707963267948966]
  - [0.0,     0.316, 1.5707963267948966]
  - [0.0825,  0.0,   1.5707963267948966]
  - [-0.0825, 0.384, -1.5707963267948966]
  - [0.0,     0.0,   1.5707963267948966]
  - [0.088,   0.0,   1.5707963267948966]
flange_d_m: 0.107
q_min_rad: [-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159]
q_max_rad: [2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159]
dq_max_radps: [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]
ddq_max_radps2: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
dddq_max_radps3: [5000.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0]
cartesian_speed_max_mps: 3.0
cartesian_accel_max_mps2: 9.0
cartesian_jerk_max_mps3: 4500.0
q_home_rad: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
