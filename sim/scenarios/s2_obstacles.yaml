format: bt_companion.scenario/1
name: s2_obstacles
description: >-
  a group of three walks past a pillar and squeezes through a 1.8 m passage between two
  blocks (they fall into single file), then spreads out again
duration_s: 40
world: {bounds_m: {x: [-5, 45], y: [-8, 8]}}
robot: {start: [-0.5, -1.6, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, group: companion,
     path: [[10, 0.6], [14.5, 0.1], [19.5, 0.1], [24, 0.8], [34, 0.8]]}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, group: companion,
     path: [[10, 0.0], [14.5, 0.0], [19.5, 0.0], [24, 0.0], [34, 0.0]]}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, group: companion,
     path: [[10, -0.6], [14.5, -0.1], [19.5, -0.1], [24, -0.8], [34, -0.8]]}
  - {id: 9, start: [40, -6.0], speed_mps: 1.2, path: [[30, -6.0], [0, -6.0]], appears_s: 6}
obstacles:
  - {cylinder: {center: [7.5, -2.6], radius: 0.3}}           # a pillar beside the robot's side
  - {box: {center: [17, 2.9], size: [5, 4.0], yaw: 0}}         # the passage: y from -2.0 to 2.0 minus
  - {box: {center: [17, -2.9], size: [5, 4.0], yaw: 0}}        # the blocks' inner faces at +-0.9
  - {box: {center: [28, -3.0], size: [2, 1.0], yaw: 0.3}}
randomize: {position_m: 0.1, speed_frac: 0.08, start_delay_s: 0.5}
