format: bt_companion.scenario/1
name: bus_stop_group
description: >-
  a group of three walks along a cluttered pavement past a bus stop where three strangers (a
  parent, a child and a friend) stand and talk among the stop's poles, the shelter's posts, a
  bin and a bench; the group pauses beside the stop, then walks on. The standing strangers
  must be found although they never move; the poles, bins, bollards and meters must not.
duration_s: 38
# The pavement runs along x: the shop fronts are the wall at y = 5, the kerb line is y = -3.3.
world: {bounds_m: {x: [-5, 45], y: [-6.5, 5]}, wall_height_m: 3.0}
robot: {start: [-0.5, -1.6, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, group: companion,
     path: [[17, 0.8], {to: [19.5, 0.8], wait_s: 4}, [33, 0.8]]}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, group: companion,
     path: [[17, 0.0], {to: [19.5, 0.0], wait_s: 4}, [33, 0.0]]}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, group: companion,
     path: [[17, -0.8], {to: [19.5, -0.8], wait_s: 4}, [33, -0.8]]}
  # the standing group at the stop: they face each other and wait the whole episode
  # (a group of their own, so they keep a talking distance rather than pushing each other apart)
  - {id: 20, start: [20.0, -4.0], speed_mps: 1.0, path: [[20.0, -4.0]], group: waiting, height_m: 1.8}
  - {id: 21, start: [20.8, -4.6], speed_mps: 1.0, path: [[20.8, -4.6]], group: waiting, height_m: 1.15, radius_m: 0.15}
  - {id: 22, start: [21.3, -3.8], speed_mps: 1.0, path: [[21.3, -3.8]], group: waiting}
  # passers-by by the shop fronts: one coming the other way, one who overtakes the group
  - {id: 30, start: [42, 2.0], speed_mps: 1.3, path: [[25, 2.1], [-3, 2.0]], appears_s: 2}
  - {id: 31, start: [-3, 2.9], speed_mps: 1.5, path: [[15, 2.9], [42, 2.9]], appears_s: 5}
obstacles:
  # kerb side: lamp posts
  - {cylinder: {center: [2.0, -3.4], radius: 0.10, height_m: 4.5}}
  - {cylinder: {center: [12.0, -3.4], radius: 0.12, height_m: 5.0}}
  - {cylinder: {center: [26.0, -3.4], radius: 0.10, height_m: 4.5}}
  - {cylinder: {center: [36.0, -3.4], radius: 0.09, height_m: 4.0}}
  # kerb side: a bollard row at a side entrance (1.5 m apart)
  - {cylinder: {center: [5.5, -3.3], radius: 0.10, height_m: 0.9}}
  - {cylinder: {center: [7.0, -3.3], radius: 0.10, height_m: 0.9}}
  - {cylinder: {center: [8.5, -3.3], radius: 0.11, height_m: 1.0}}
  - {cylinder: {center: [10.0, -3.3], radius: 0.08, height_m: 0.8}}
  # kerb side: sign poles and two parking meters
  - {cylinder: {center: [14.5, -3.3], radius: 0.05, height_m: 2.8}}
  - {cylinder: {center: [30.5, -3.3], radius: 0.035, height_m: 2.2}}
  - {cylinder: {center: [32.0, -3.3], radius: 0.10, height_m: 1.3}}
  - {cylinder: {center: [33.5, -3.3], radius: 0.10, height_m: 1.3}}
  # the bus stop: its sign pole and a timetable post by the kerb, the shelter's front posts and
  # back wall, a bench in the shelter, a bin beside it
  - {cylinder: {center: [18.6, -3.4], radius: 0.045, height_m: 2.7}}
  - {cylinder: {center: [22.6, -3.4], radius: 0.06, height_m: 1.8}}
  - {cylinder: {center: [19.0, -5.2], radius: 0.05, height_m: 2.5}}
  - {cylinder: {center: [23.0, -5.2], radius: 0.05, height_m: 2.5}}
  - {box: {center: [21.0, -5.9], size: [4.0, 0.06], height_m: 2.4}}
  - {box: {center: [21.9, -5.5], size: [1.8, 0.45], height_m: 0.45}}
  - {cylinder: {center: [23.6, -4.2], radius: 0.30, height_m: 1.1}}
  # shop side: bins, a post box, an A-board, a sign pole, a bike stand
  - {cylinder: {center: [4.0, 3.9], radius: 0.32, height_m: 1.05}}
  - {cylinder: {center: [16.0, 4.0], radius: 0.26, height_m: 1.2}}
  - {cylinder: {center: [28.5, 3.9], radius: 0.28, height_m: 1.1}}
  - {cylinder: {center: [10.0, 3.9], radius: 0.25, height_m: 1.15}}
  - {box: {center: [22.0, 4.0], size: [0.6, 0.35], height_m: 1.0}}
  - {cylinder: {center: [34.5, 3.8], radius: 0.04, height_m: 2.5}}
  # shop side: a bike stand (three Sheffield stands, 0.8 m tall, 5 cm tubes)
  - {box: {center: [12.6, 4.0], size: [0.05, 0.7], height_m: 0.8}}
  - {box: {center: [13.4, 4.0], size: [0.05, 0.7], height_m: 0.8}}
  - {box: {center: [14.2, 4.0], size: [0.05, 0.7], height_m: 0.8}}
randomize: {position_m: 0.1, speed_frac: 0.08, start_delay_s: 0.5, body_height_m: [1.1, 2.0], lidar_dropout: 0.08}
