format: bt_companion.scenario/1
name: street_clutter
description: >-
  a group of three (one of them a child) walks along a pavement lined with person-sized
  clutter: lamp posts and sign poles on the kerb, a bollard row, bins and a bike stand by the
  shop fronts, and a bus stop where one person waits among the poles; two passers-by. The
  poles, bins and bollards must not become people, the person at the bus stop must.
duration_s: 36
# The pavement runs along x; the shop fronts are the wall at y = 5, the kerb line is y = -3.4
# and the road (the wall at y = -6) beyond it.
world: {bounds_m: {x: [-5, 45], y: [-6, 5]}, wall_height_m: 3.0}
robot: {start: [-0.5, -1.6, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, path: [[34, 0.8]], group: companion}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, path: [[34, 0.0]], group: companion, height_m: 1.2, radius_m: 0.16}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, path: [[34, -0.8]], group: companion}
  # waiting for the bus among the stop's poles, the shelter posts and the bin
  - {id: 20, start: [24.9, -3.9], speed_mps: 1.0, path: [[24.9, -3.9]]}
  # passers-by: one coming the other way, one strolling by the shop fronts whom the group overtakes
  - {id: 30, start: [40, 1.9], speed_mps: 1.2, path: [[20, 1.9], [-3, 1.9]], appears_s: 3}
  - {id: 31, start: [5.0, 2.8], speed_mps: 0.8, path: [[42, 2.8]]}
obstacles:
  # kerb side: lamp posts every 10 m (r 0.1 m, 4.5 m tall)
  - {cylinder: {center: [4.0, -3.4], radius: 0.10, height_m: 4.5}}
  - {cylinder: {center: [14.0, -3.4], radius: 0.11, height_m: 4.8}}
  - {cylinder: {center: [29.0, -3.4], radius: 0.09, height_m: 4.2}}
  - {cylinder: {center: [39.0, -3.4], radius: 0.10, height_m: 4.5}}
  # kerb side: sign poles (no parking, a street name, a one-way sign)
  - {cylinder: {center: [7.5, -3.3], radius: 0.04, height_m: 2.5}}
  - {cylinder: {center: [19.0, -3.3], radius: 0.035, height_m: 2.3}}
  - {cylinder: {center: [33.5, -3.3], radius: 0.05, height_m: 2.7}}
  # a bollard row, 1.5 m apart (r 0.1 m, 0.9 m tall)
  - {cylinder: {center: [9.5, -3.2], radius: 0.10, height_m: 0.9}}
  - {cylinder: {center: [11.0, -3.2], radius: 0.10, height_m: 0.9}}
  - {cylinder: {center: [12.5, -3.2], radius: 0.09, height_m: 0.85}}
  - {cylinder: {center: [15.5, -3.2], radius: 0.10, height_m: 0.9}}
  - {cylinder: {center: [17.0, -3.2], radius: 0.12, height_m: 1.0}}
  # the bus stop: its sign pole, the shelter's two front posts, a bin
  - {cylinder: {center: [23.4, -3.5], radius: 0.045, height_m: 2.7}}
  - {cylinder: {center: [24.3, -4.6], radius: 0.05, height_m: 2.5}}
  - {cylinder: {center: [26.5, -4.6], radius: 0.05, height_m: 2.5}}
  - {cylinder: {center: [26.2, -3.6], radius: 0.30, height_m: 1.0}}
  # kerb side: a parking meter (person-high)
  - {cylinder: {center: [36.0, -3.3], radius: 0.10, height_m: 1.35}}
  # shop side: bins (r 0.25-0.35 m, 0.9-1.2 m tall) and a post box
  - {cylinder: {center: [6.0, 3.8], radius: 0.30, height_m: 1.0}}
  - {cylinder: {center: [17.5, 3.9], radius: 0.27, height_m: 1.2}}
  - {cylinder: {center: [27.0, 3.9], radius: 0.25, height_m: 1.1}}
  - {cylinder: {center: [31.0, 3.8], radius: 0.34, height_m: 0.95}}
  # shop side: a sign pole and a bike stand (four Sheffield stands, 0.8 m tall, 5 cm tubes)
  - {cylinder: {center: [11.5, 3.7], radius: 0.04, height_m: 2.2}}
  - {box: {center: [20.5, 3.9], size: [0.05, 0.7], height_m: 0.8}}
  - {box: {center: [21.3, 3.9], size: [0.05, 0.7], height_m: 0.8}}
  - {box: {center: [22.1, 3.9], size: [0.05, 0.7], height_m: 0.8}}
  - {box: {center: [22.9, 3.9], size: [0.05, 0.7], height_m: 0.8}}
randomize: {position_m: 0.1, speed_frac: 0.08, start_delay_s: 0.5, body_height_m: [1.1, 2.0], lidar_dropout: 0.05}
