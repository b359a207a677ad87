# Safety gallery: a wedge of three meets a disc that crosses its path from the left; every
# body keeps safety.margin_m from it (defaults throughout).
name: wedge-moving-obstacle
description: >
  A leader at 1 m/s along the x axis with two followers in a wedge; a disc of radius 0.3 m
  moves south at 0.75 m/s and crosses the x axis 1 m ahead of the leader at t = 6 s.
robots:
  - {name: leader, initial_state: {x: 0.0, y: 0.0, speed: 1.0}}
  - {name: left, initial_state: {x: -0.6, y: 1.04, speed: 1.0}}
  - {name: right, initial_state: {x: -0.6, y: -1.04, speed: 1.0}}
formation:
  followers:
    - {name: left, leader: leader, distance: 1.2, angle_deg: 30.0}
    - {name: right, leader: leader, distance: 1.2, angle_deg: 150.0}
leader_reference: {type: line, speed: 1.0}
obstacles:
  - {type: moving_circle, center: [7.0, 4.5], radius: 0.3, velocity: [0.0, -0.75]}
simulation: {duration: 25.0}
