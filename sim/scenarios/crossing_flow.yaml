format: bt_companion.scenario/1
name: crossing_flow
description: >-
  a group of three walks across a plaza and meets two crowded crossing flows: at each
  crossing a wave of six or seven strangers crosses its way from both sides at once, passing
  through each other just ahead of the group; one more crosses behind it. Every crosser must
  be tracked through the crowd, and nobody merged with anybody.
duration_s: 36
world: {bounds_m: {x: [-5, 42], y: [-13, 13]}}
robot: {start: [-0.5, -1.6, 0.0]}
people:
  - {id: 1, start: [1.0, 0.8], speed_mps: 1.1, path: [[36, 0.8]], group: companion}
  - {id: 2, start: [1.0, 0.0], speed_mps: 1.1, path: [[36, 0.0]], group: companion}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.1, path: [[36, -0.8]], group: companion}
  # crossers appear at |y| >= 10 (beyond the 8 m the evaluation scores), are timed to reach the
  # group's line y = 0 1-3 s before the group (1.1 m/s) comes to their lanes, so the group
  # walks into the stream's middle and tail, and are gone at |y| = 11 on the far side, again
  # out of range. Opposite flows keep lanes 0.7 m apart: the social-force model only slows
  # two people who meet dead ahead, and their bodies would otherwise pass through each other
  # the first crossing (x 15-18), as the group comes up to it
  - {id: 10, start: [15.0, 10.0], speed_mps: 1.3, path: [[15.0, -11.0]], appears_s: 2.8, vanishes_s: 20.5}
  - {id: 11, start: [16.4, 10.4], speed_mps: 1.25, path: [[16.4, -11.0]], appears_s: 2.5, vanishes_s: 21.1}
  - {id: 12, start: [17.8, 10.2], speed_mps: 1.3, path: [[17.8, -11.0]], appears_s: 3.3, vanishes_s: 21.1}
  - {id: 13, start: [16.4, 11.8], speed_mps: 1.25, path: [[16.4, -11.0]], appears_s: 2.7, vanishes_s: 22.4}
  - {id: 14, start: [15.7, -10.0], speed_mps: 1.3, path: [[15.7, 11.0]], appears_s: 2.9, vanishes_s: 20.6}
  - {id: 15, start: [17.1, -10.5], speed_mps: 1.25, path: [[17.1, 11.0]], appears_s: 2.6, vanishes_s: 21.3}
  - {id: 16, start: [15.7, -11.6], speed_mps: 1.3, path: [[15.7, 11.0]], appears_s: 2.9, vanishes_s: 21.8}
  # the second crossing (x 28-30)
  - {id: 17, start: [28.0, 10.0], speed_mps: 1.3, path: [[28.0, -11.0]], appears_s: 14.8, vanishes_s: 32.5}
  - {id: 18, start: [29.4, 10.6], speed_mps: 1.2, path: [[29.4, -11.0]], appears_s: 14.1, vanishes_s: 33.6}
  - {id: 19, start: [28.0, 11.6], speed_mps: 1.3, path: [[28.0, -11.0]], appears_s: 14.8, vanishes_s: 33.7}
  - {id: 20, start: [28.7, -10.2], speed_mps: 1.25, path: [[28.7, 11.0]], appears_s: 14.5, vanishes_s: 33.0}
  - {id: 21, start: [30.1, -10.4], speed_mps: 1.3, path: [[30.1, 11.0]], appears_s: 15.1, vanishes_s: 33.1}
  - {id: 22, start: [28.7, -11.7], speed_mps: 1.25, path: [[28.7, 11.0]], appears_s: 14.5, vanishes_s: 34.2}
  # one crossing alone, behind the group
  - {id: 23, start: [8.0, 10.0], speed_mps: 1.1, path: [[8.0, -11.0]], appears_s: 1.9, vanishes_s: 22.5}
randomize: {position_m: 0.15, speed_frac: 0.08, start_delay_s: 0.5, body_height_m: [1.1, 2.0], lidar_dropout: 0.1}
