# Gallery: the paper's wedge with both followers starting off their slots, at other speeds
# and headings (follower1 1.0 m and 25 deg off at 0.6 m/s, follower2 1.0 m closer to the
# leader, 25 deg off at 1.2 m/s). No mpc section: the default controller (docs/FORMATIONS.md).
name: offslot
description: The paper's wedge with both followers starting off their slots.
robots:
  - name: leader
    initial_state: {x: 0.0, y: 0.0, heading_deg: 0.0, speed: 0.85}
  - name: follower1
    initial_state: {x: -1.4, y: 2.61, heading_deg: 25.0, speed: 0.6}
  - name: follower2
    initial_state: {x: -0.6, y: -1.01, heading_deg: 25.0, speed: 1.2}
formation:
  followers:
    - {name: follower1, leader: leader, distance: 2.1, angle_deg: 16.7}
    - {name: follower2, leader: leader, distance: 2.1, angle_deg: 163.3}
leader_reference: {type: straight_quadratic}
simulation: {dt: 0.05, duration: 20.0}
