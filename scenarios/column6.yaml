# Gallery: a column of six, each robot 1 m behind the one ahead (a chain five deep), on the
# paper's path; the leader accelerates from 0.85 to 1 m/s. No mpc section: the defaults.
name: column6
description: A column of six, each robot 1 m behind the one ahead, on the paper's path.
robots:
  - {name: leader, initial_state: {x: 0.0, speed: 0.85}}
  - {name: c1, initial_state: {x: -1.0, speed: 0.85}}
  - {name: c2, initial_state: {x: -2.0, speed: 0.85}}
  - {name: c3, initial_state: {x: -3.0, speed: 0.85}}
  - {name: c4, initial_state: {x: -4.0, speed: 0.85}}
  - {name: c5, initial_state: {x: -5.0, speed: 0.85}}
formation:
  followers:
    - {name: c1, leader: leader, distance: 1.0, angle_deg: 90.0}
    - {name: c2, leader: c1, distance: 1.0, angle_deg: 90.0}
    - {name: c3, leader: c2, distance: 1.0, angle_deg: 90.0}
    - {name: c4, leader: c3, distance: 1.0, angle_deg: 90.0}
    - {name: c5, leader: c4, distance: 1.0, angle_deg: 90.0}
leader_reference: {type: straight_quadratic}
simulation: {dt: 0.05, duration: 20.0}
