format: bt_companion.faults/1
description: "every tick takes 0.3 s longer, 8-20 s"
faults:
  - {kind: tick_overrun, t_s: [8, 20], extra_s: 0.3}
