format: bt_companion.scenario/1
name: s4_member_joins
description: >-
  two people walk together; a third waits ahead on the robot's side, steps in beside them at
  about x = 13 m (t ~ 11-13 s), where the robot walks, and goes on with the group; a
  passer-by crosses later
duration_s: 40
world: {bounds_m: {x: [-5, 45], y: [-8, 8]}}
robot: {start: [-0.5, -1.4, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, path: [[32, 0.8]], group: companion}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, path: [[32, 0.0]], group: companion}
  - {id: 4, start: [12.0, -3.4], speed_mps: 1.2,
     path: [{to: [12.1, -3.3], wait_s: 8.0}, [14.5, -0.8], [32, -0.8]]}
  - {id: 9, start: [24, 7.0], speed_mps: 1.0, path: [[26, -7.0]], appears_s: 14}
events:
  - {t_s: 12, person: 4, joins: companion}
randomize: {position_m: 0.1, speed_frac: 0.08, start_delay_s: 0.5}
