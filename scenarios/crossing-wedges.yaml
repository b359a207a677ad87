# Safety gallery: two wedges of three cross at right angles, their leaders reaching the
# crossing at the same time; every robot is a body of radius 0.1 m (defaults throughout).
name: crossing-wedges
description: >
  Group east drives along the x axis, group north along the y axis, both at 0.8 m/s, both
  leaders due at the origin at t = 10 s. The groups pass through each other and re-form.
robots:
  - {name: east, initial_state: {x: -8.0, y: 0.0, speed: 0.8}}
  - {name: east-left, initial_state: {x: -8.6, y: 1.04, speed: 0.8}}
  - {name: east-right, initial_state: {x: -8.6, y: -1.04, speed: 0.8}}
  - name: north
    initial_state: {x: 0.0, y: -8.0, heading_deg: 90.0, speed: 0.8}
    reference: {type: line, start: [0.0, -8.0], heading_deg: 90.0, speed: 0.8}
  - {name: north-left, initial_state: {x: -1.04, y: -8.6, heading_deg: 90.0, speed: 0.8}}
  - {name: north-right, initial_state: {x: 1.04, y: -8.6, heading_deg: 90.0, speed: 0.8}}
formation:
  followers:
    - {name: east-left, leader: east, distance: 1.2, angle_deg: 30.0}
    - {name: east-right, leader: east, distance: 1.2, angle_deg: 150.0}
    - {name: north-left, leader: north, distance: 1.2, angle_deg: 30.0}
    - {name: north-right, leader: north, distance: 1.2, angle_deg: 150.0}
leader_reference: {type: line, start: [-8.0, 0.0], speed: 0.8}
simulation: {duration: 30.0}
