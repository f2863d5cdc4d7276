format: bt_companion.faults/1
description: "odometry jumps 1 m forward and 0.2 rad at 10 s"
faults:
  - {kind: odom_jump, t_s: [10, 40], dx_m: 1.0, dyaw_rad: 0.2}
