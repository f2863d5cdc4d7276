format: bt_companion.scenario/1
name: s5_formation_change
description: >-
  three members walk side by side, then the middle one goes ahead (a V with its apex about
  1.5 m ahead, x ~ 12-18 m, t ~ 10-15 s), then they fall into a line behind it (single
  file, from x ~ 22 m, t ~ 19 s) and walk on in line
duration_s: 42
world: {bounds_m: {x: [-5, 45], y: [-8, 8]}}
robot: {start: [-0.5, -1.6, 0.0]}
people:
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, group: companion,
     path: [[8, 0.0], {to: [17, 0.0], speed_mps: 1.45}, {to: [36, 0.0], speed_mps: 1.1}]}
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, group: companion,
     path: [[8, 0.8], [17, 0.7], {to: [22, 0.05], speed_mps: 1.1}, {to: [35, 0.0], speed_mps: 1.1}]}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, group: companion,
     path: [[8, -0.8], [17, -0.7], {to: [22, -0.05], speed_mps: 0.85}, {to: [34, 0.0], speed_mps: 1.1}]}
  - {id: 9, start: [40, 4.5], speed_mps: 1.2, path: [[-2, 4.0]], appears_s: 8}
randomize: {position_m: 0.1, speed_frac: 0.03, start_delay_s: 0.3}
