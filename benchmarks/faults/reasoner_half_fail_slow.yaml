format: bt_companion.faults/1
description: "the reasoner fails half its calls and answers the rest 3 s late (8-20 s)"
faults:
  - {kind: reasoner_error, t_s: [8, 20], rate: 0.5}
  - {kind: reasoner_latency, t_s: [8, 20], extra_s: 3.0}
