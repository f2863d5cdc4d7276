format: bt_companion.faults/1
description: "nobody avoids the robot, the whole episode"
faults:
  - {kind: inattentive_people, t_s: [0, .inf]}
