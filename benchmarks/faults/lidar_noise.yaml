format: bt_companion.faults/1
description: "30 cm of range (oracle: position) noise, 8-20 s"
faults:
  - {kind: lidar_noise, t_s: [8, 20], std_m: 0.3}
