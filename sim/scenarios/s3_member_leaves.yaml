format: bt_companion.scenario/1
name: s3_member_leaves
description: >-
  a group of three walks; member 3, on the robot's side, turns away at x = 12 m and leaves
  the group (ground truth from t = 14 s); the robot must stay with 1 and 2, not follow 3
duration_s: 40
world: {bounds_m: {x: [-5, 45], y: [-10, 10]}}
robot: {start: [0.0, -1.8, 0.0]}
people:
  - {id: 1, start: [1.0, 0.0], speed_mps: 1.1, path: [[30, 0]], group: companion}
  - {id: 2, start: [1.0, 0.8], speed_mps: 1.1, path: [[30, 0.8]], group: companion}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, path: [[12, -0.8], [20, -8]], group: companion}
  - {id: 9, start: [25, 5], speed_mps: 1.0, path: [[0, 5]], appears_s: 5}
events:
  - {t_s: 14, person: 3, leaves: companion}
randomize: {position_m: 0.15, speed_frac: 0.1, start_delay_s: 0.5}
