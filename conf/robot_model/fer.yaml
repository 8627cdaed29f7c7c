# Franka Emika Robot (Panda, "FER"): modified (Craig) DH and limits from Franka's public
# documentation (see ../../shared/reference/hardware-notes.md). Loaded by hardware.kinematics.
name: fer
# one row per joint: [a_m, d_m, alpha_rad]; per link RotX(alpha) TransX(a) RotZ(q_i) TransZ(d)
dh:
  - [0.0,     0.333, 0.0]
  - [0.0,     0.0,  -1.5707963267948966]
  - [0.0,     0.316, 1.5707963267948966]
  - [0.0825,  0.0,   1.5707963267948966]
  - [-0.0825, 0.384, -1.5707963267948966]
  - [0.0,     0.0,   1.5707963267948966]
  - [0.088,   0.0,   1.5707963267948966]
flange_d_m: 0.107
q_min_rad: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
q_max_rad: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
dq_max_radps: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
ddq_max_radps2: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
dddq_max_radps3: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
cartesian_speed_max_mps: 1.7
cartesian_accel_max_mps2: 13.0
cartesian_jerk_max_mps3: 6500.0
# a comfortable posture: tool pointing down in front of the base
q_home_rad: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
