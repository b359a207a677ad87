# Gallery: a V of seven on an S-shaped waypoint path with corners of 50-55 deg, rounded with
# arcs of 6 m (a formation 6.4 m wide cannot turn a sharp corner without its inner robots
# reversing: docs/FORMATIONS.md). No mpc section: the defaults.
name: v7-waypoints
description: A V of seven (every follower follows the leader) on an S-shaped waypoint path.
robots:
  - {name: leader, initial_state: {x: 0.0, y: 0.0, speed: 1.0}}
  - {name: l1, initial_state: {x: -1.0607, y: 1.0607, speed: 1.0}}
  - {name: l2, initial_state: {x: -2.1213, y: 2.1213, speed: 1.0}}
  - {name: l3, initial_state: {x: -3.1820, y: 3.1820, speed: 1.0}}
  - {name: r1, initial_state: {x: -1.0607, y: -1.0607, speed: 1.0}}
  - {name: r2, initial_state: {x: -2.1213, y: -2.1213, speed: 1.0}}
  - {name: r3, initial_state: {x: -3.1820, y: -3.1820, speed: 1.0}}
formation:
  followers:
    - {name: l1, leader: leader, distance: 1.5, angle_deg: 45.0}
    - {name: l2, leader: leader, distance: 3.0, angle_deg: 45.0}
    - {name: l3, leader: leader, distance: 4.5, angle_deg: 45.0}
    - {name: r1, leader: leader, distance: 1.5, angle_deg: 135.0}
    - {name: r2, leader: leader, distance: 3.0, angle_deg: 135.0}
    - {name: r3, leader: leader, distance: 4.5, angle_deg: 135.0}
leader_reference:
  type: waypoints
  speed: 1.0
  turn_radius: 6.0
  points: [[0.000, 0.000], [8.000, 0.000], [13.142, 6.128], [21.112, 5.431], [26.254, -0.697], [36.254, -0.697]]
simulation: {dt: 0.05, duration: 40.0}
