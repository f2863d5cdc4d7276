format: bt_companion.faults/1
description: "the first member sprints at 3 m/s, 10-14 s"
faults:
  - {kind: person_sprint, t_s: [10, 14]}
