format: bt_companion.faults/1
description: "every reasoner call made in 8-20 s hangs past its deadline"
faults:
  - {kind: reasoner_hang, t_s: [8, 20]}
