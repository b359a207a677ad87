# Gallery (issue 21): a column of eight in trail mode, each robot 1.5 m behind the one ahead
# along its path, on waypoints with a left and a right corner of 90 deg and no turn radius.
# Rigid slots would swing outward at each corner (docs/FORMATIONS.md); trail slots lie on the
# path the robot ahead travelled. No mpc section and no solver section: the defaults (the
# SDN solves every QP, the corners' included).
name: trail-column8
description: A trail column of eight on 90 deg corners, every follower on its leader's path.
robots:
  - {name: r0, initial_state: {x: 0.0, speed: 1.0}}
  - {name: r1, initial_state: {x: -1.5, speed: 1.0}}
  - {name: r2, initial_state: {x: -3.0, speed: 1.0}}
  - {name: r3, initial_state: {x: -4.5, speed: 1.0}}
  - {name: r4, initial_state: {x: -6.0, speed: 1.0}}
  - {name: r5, initial_state: {x: -7.5, speed: 1.0}}
  - {name: r6, initial_state: {x: -9.0, speed: 1.0}}
  - {name: r7, initial_state: {x: -10.5, speed: 1.0}}
formation:
  followers:
    - {name: r1, leader: r0, distance: 1.5, angle_deg: 90.0, mode: trail}
    - {name: r2, leader: r1, distance: 1.5, angle_deg: 90.0, mode: trail}
    - {name: r3, leader: r2, distance: 1.5, angle_deg: 90.0, mode: trail}
    - {name: r4, leader: r3, distance: 1.5, angle_deg: 90.0, mode: trail}
    - {name: r5, leader: r4, distance: 1.5, angle_deg: 90.0, mode: trail}
    - {name: r6, leader: r5, distance: 1.5, angle_deg: 90.0, mode: trail}
    - {name: r7, leader: r6, distance: 1.5, angle_deg: 90.0, mode: trail}
leader_reference:
  type: waypoints
  points: [[0.0, 0.0], [12.0, 0.0], [12.0, 12.0], [24.0, 12.0]]
  turn_radius: 0.0
simulation: {dt: 0.05, duration: 48.0}
