# The benchmark's second scenario for QPs whose torque constraints bind
# (benchmarks/bench_active.py): a diamond with a tail around a 10 m circle, every follower
# 0.5-1.5 m off its slot and turned, under tight torque limits (+-0.2 N m) and
# torque-increment limits (+-0.05 N m per step). The default controller otherwise.
name: tight-diamond
description: A diamond around a circle, followers off their slots, torques tightly limited.
robots:
  - {name: leader, initial_state: {x: 0.0, y: -10.0, speed: 1.0}}
  - {name: left, initial_state: {x: -2.0, y: -8.0, heading_deg: -20.0, speed: 0.7}}
  - {name: right, initial_state: {x: -0.5, y: -12.0, heading_deg: 30.0, speed: 1.3}}
  - {name: back, initial_state: {x: -2.5, y: -10.8, heading_deg: 15.0, speed: 0.8}}
  - {name: tail, initial_state: {x: -4.5, y: -9.5, heading_deg: -10.0, speed: 1.1}}
formation:
  followers:
    - {name: left, leader: leader, distance: 1.802776, angle_deg: 33.690068}
    - {name: right, leader: leader, distance: 1.802776, angle_deg: 146.309932}
    - {name: back, leader: leader, distance: 2.0, angle_deg: 90.0}
    - {name: tail, leader: back, distance: 1.5, angle_deg: 90.0}
leader_reference: {type: circle, center: [0.0, 0.0], radius: 10.0, speed: 1.0, start_angle_deg: -90.0}
mpc:
  torque_limits: {min: [-0.2, -0.2], max: [0.2, 0.2]}
  torque_increment_limits: {min: [-0.05, -0.05], max: [0.05, 0.05]}
simulation: {dt: 0.05, duration: 15.0}
solver: {name: sdn, on_failure: abort}
