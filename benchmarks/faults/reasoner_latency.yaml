format: bt_companion.faults/1
description: "every reasoner answer asked in 8-20 s arrives 3 s later"
faults:
  - {kind: reasoner_latency, t_s: [8, 20], extra_s: 3.0}
