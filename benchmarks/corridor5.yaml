# Five robots (a leader and two chains of two followers) in a corridor: the benchmark's
# scenario for MPC QPs with output limits (benchmarks/bench_speed.py). The leader's path
# curves up, so the outer upper follower presses against the corridor's upper wall (a soft
# output limit on y; x and the heading are unlimited).
name: corridor5
description: >
  Leader and four followers in a wedge of two chains; the corridor 4.5 m above the
  leader's start binds the outer upper follower once the path curves.

robots:
  - name: leader
    mass: 2.0
    wheel_radius: 0.05
    half_axle: 0.05
    inertia: 1.0
    initial_state: {x: 0.0, y: 0.0, heading_deg: 0.0, speed: 0.85, omega: 0.0}
  - name: follower1
    initial_state: {x: -0.6, y: 2.01, heading_deg: 0.0, speed: 0.85, omega: 0.0}
  - name: follower2
    initial_state: {x: -0.6, y: -2.01, heading_deg: 0.0, speed: 0.85, omega: 0.0}
  - name: follower3
    initial_state: {x: -1.2, y: 4.02, heading_deg: 0.0, speed: 0.85, omega: 0.0}
  - name: follower4
    initial_state: {x: -1.2, y: -4.02, heading_deg: 0.0, speed: 0.85, omega: 0.0}

formation:
  convention: lateral
  followers:
    - {name: follower1, leader: leader, distance: 2.1, angle_deg: 16.7}
    - {name: follower2, leader: leader, distance: 2.1, angle_deg: 163.3}
    - {name: follower3, leader: follower1, distance: 2.1, angle_deg: 16.7}
    - {name: follower4, leader: follower2, distance: 2.1, angle_deg: 163.3}

leader_reference:
  type: straight_quadratic
  start: [0.0, 0.0]
  speed_x: 1.0
  curve_start_x: 1.0
  curvature: 0.02

mpc:
  horizon: 20
  control_horizon: 5
  Q: [100.0, 500.0, 0.1]
  R: [0.1, 0.1]
  torque_limits: {min: [-0.5, -0.5], max: [0.5, 0.5]}
  torque_increment_limits: {min: [-0.2, -0.2], max: [0.2, 0.2]}
  output_limits: {min: [null, -4.5, null], max: [null, 4.5, null]}
  soft_output_limits: {penalty: 1000.0, linear_penalty: 100.0}

simulation:
  dt: 0.05
  duration: 7.5

solver:
  name: sdn
  on_failure: abort
