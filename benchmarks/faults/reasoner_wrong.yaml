format: bt_companion.faults/1
description: "reasoner answers in 8-20 s name a stranger, drop a member, or pick an unsafe, out-of-grid or far cell"
faults:
  - {kind: reasoner_wrong, t_s: [8, 20]}
