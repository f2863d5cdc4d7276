format: bt_companion.faults/1
description: "the nearest member's track has x = NaN, 10-12 s"
faults:
  - {kind: track_nan, t_s: [10, 12]}
