format: bt_companion.scenario/1
name: s1_baseline
description: a group of three walks side by side along a straight corridor; one passer-by comes the other way
duration_s: 35
world: {bounds_m: {x: [-5, 45], y: [-8, 8]}}
robot: {start: [-0.5, -1.6, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, path: [[32, 0.8]], group: companion}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, path: [[32, 0.0]], group: companion}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, path: [[32, -0.8]], group: companion}
  - {id: 9, start: [38, 4.0], speed_mps: 1.2, path: [[20, 3.5], [-2, 3.5]], appears_s: 4}
randomize: {position_m: 0.15, speed_frac: 0.08, start_delay_s: 0.5}
