format: bt_companion.faults/1
description: "odometry frozen 10-14 s, stamps keep coming"
faults:
  - {kind: odom_freeze, t_s: [10, 14]}
