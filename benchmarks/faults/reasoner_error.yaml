format: bt_companion.faults/1
description: "every reasoner call in 8-20 s fails (transport error)"
faults:
  - {kind: reasoner_error, t_s: [8, 20]}
