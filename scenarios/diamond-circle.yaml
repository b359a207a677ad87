# Gallery: a diamond (left, right, back) with a tail behind `back`, around a circle of 10 m
# radius at 1 m/s. No mpc section: the defaults.
name: diamond-circle
description: A diamond with a tail around a 10 m circle.
robots:
  - {name: leader, initial_state: {x: 0.0, y: -10.0, speed: 1.0}}
  - {name: left, initial_state: {x: -1.0, y: -8.5, speed: 1.0}}
  - {name: right, initial_state: {x: -1.0, y: -11.5, speed: 1.0}}
  - {name: back, initial_state: {x: -2.0, y: -10.0, speed: 1.0}}
  - {name: tail, initial_state: {x: -3.5, y: -10.0, speed: 1.0}}
formation:
  followers:
    - {name: left, leader: leader, distance: 1.802776, angle_deg: 33.690068}
    - {name: right, leader: leader, distance: 1.802776, angle_deg: 146.309932}
    - {name: back, leader: leader, distance: 2.0, angle_deg: 90.0}
    - {name: tail, leader: back, distance: 1.5, angle_deg: 90.0}
leader_reference: {type: circle, center: [0.0, 0.0], radius: 10.0, speed: 1.0, start_angle_deg: -90.0}
simulation: {dt: 0.05, duration: 30.0}
