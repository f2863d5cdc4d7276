format: bt_companion.faults/1
description: "half the returns (oracle: half the tracks) lost and a third of the scans missing, 8-20 s"
faults:
  - {kind: lidar_dropout, t_s: [8, 20], fraction: 0.5, missing: 0.3}
