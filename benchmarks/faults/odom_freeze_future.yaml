format: bt_companion.faults/1
description: "odometry frozen 10-14 s, its stamps 0.5 s in the future"
faults:
  - {kind: odom_freeze, t_s: [10, 14], future_s: 0.5}
