# Safety gallery: a wedge whose two followers start on each other's side of their leader.
# They must cross the leader's wake to reach their slots; each keeps its body (radius 0.1 m)
# clear of the other's by safety.margin_m (defaults throughout).
name: swap-wedge
description: >
  A wedge of three whose wings start swapped: follower left starts on the right and follower
  right on the left; they pass each other behind the leader without touching.
robots:
  - name: leader
    initial_state: {x: 0.0, y: 0.0, speed: 1.0}
  - name: left
    initial_state: {x: -0.75, y: -1.3, speed: 1.0}
  - name: right
    initial_state: {x: -0.75, y: 1.3, speed: 1.0}
formation:
  followers:
    - {name: left, leader: leader, distance: 1.5, angle_deg: 30.0}
    - {name: right, leader: leader, distance: 1.5, angle_deg: 150.0}
leader_reference: {type: line, speed: 1.0}
simulation: {duration: 20.0}
