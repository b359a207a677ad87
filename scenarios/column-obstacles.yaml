# Safety gallery: a column of five drives through a field of round obstacles, two of them on
# its path; every body (radius 0.1 m) keeps safety.margin_m from them (defaults throughout).
name: column-obstacles
description: >
  A leader on a straight line at 1 m/s with four followers in a column 1 m apart; seven
  circular obstacles lie on and beside the line. The column bends around them and closes up.
robots:
  - {name: r0, initial_state: {x: 0.0, speed: 1.0}}
  - {name: r1, initial_state: {x: -1.0, speed: 1.0}}
  - {name: r2, initial_state: {x: -2.0, speed: 1.0}}
  - {name: r3, initial_state: {x: -3.0, speed: 1.0}}
  - {name: r4, initial_state: {x: -4.0, speed: 1.0}}
formation:
  followers:
    - {name: r1, leader: r0, distance: 1.0, angle_deg: 90.0}
    - {name: r2, leader: r1, distance: 1.0, angle_deg: 90.0}
    - {name: r3, leader: r2, distance: 1.0, angle_deg: 90.0}
    - {name: r4, leader: r3, distance: 1.0, angle_deg: 90.0}
leader_reference: {type: line, speed: 1.0}
obstacles:
  - {type: circle, center: [6.0, 0.0], radius: 0.3}
  - {type: circle, center: [8.0, 1.2], radius: 0.4}
  - {type: circle, center: [9.0, -1.0], radius: 0.3}
  - {type: circle, center: [12.0, 0.15], radius: 0.25}
  - {type: circle, center: [14.0, -1.3], radius: 0.5}
  - {type: circle, center: [16.0, 1.0], radius: 0.3}
  - {type: circle, center: [19.0, -0.6], radius: 0.3}
simulation: {duration: 35.0}
