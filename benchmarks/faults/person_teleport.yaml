format: bt_companion.faults/1
description: "the first member jumps 3 m ahead at 10 s"
faults:
  - {kind: person_teleport, t_s: [10, 11]}
