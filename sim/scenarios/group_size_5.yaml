format: bt_companion.scenario/1
name: group_size_5
description: a group of 5 walks straight in rows of up to three; one passer-by comes the other way
duration_s: 40
world: {bounds_m: {x: [-8, 45], y: [-8, 8]}}
robot: {start: [-0.5, -1.8, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.0, path: [[32.0, 0.8]], group: companion}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.0, path: [[32.0, 0.0]], group: companion}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.0, path: [[32.0, -0.8]], group: companion}
  - {id: 4, start: [0.0, 0.4], speed_mps: 1.0, path: [[31.0, 0.4]], group: companion}
  - {id: 5, start: [0.0, -0.4], speed_mps: 1.0, path: [[31.0, -0.4]], group: companion}
  - {id: 99, start: [40, 4.5], speed_mps: 1.2, path: [[-5, 4.0]], appears_s: 5}
randomize: {position_m: 0.1, speed_frac: 0.05, start_delay_s: 0.3}
