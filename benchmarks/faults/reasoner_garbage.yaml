format: bt_companion.faults/1
description: "reasoner answers in 8-20 s are malformed JSON or instruction-like text"
faults:
  - {kind: reasoner_garbage, t_s: [8, 20]}
