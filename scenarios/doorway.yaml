# Gallery (issue 21): a wedge of five meets a wall with a 1.2 m opening. After 3 m it becomes
# a column in trail mode (1, 2, 3 and 4 m behind the leader along the leader's path), passes
# the opening, and re-forms the wedge once the leader has travelled 18.5 m (the last robot is
# then past the wall). Slots are assigned optimally at every change. No mpc section: the
# defaults. Each column slot trails the leader itself, not the robot ahead: a chain of trail
# slots (w2 behind w1 ...) makes each robot retrace the crossings of every robot ahead of it
# into the column, and its last robot settled only 29 s after the change and reversed at
# -0.43 m/s (docs/FORMATIONS.md).
name: doorway
description: A wedge of five becomes a column to pass a 1.2 m opening in a wall, then re-forms.
robots:
  - {name: leader, initial_state: {x: 0.0, y: 0.0, speed: 0.5}}
  - {name: w1, initial_state: {x: -1.06, y: 1.06, speed: 0.5}}
  - {name: w2, initial_state: {x: -1.06, y: -1.06, speed: 0.5}}
  - {name: w3, initial_state: {x: -2.12, y: 2.12, speed: 0.5}}
  - {name: w4, initial_state: {x: -2.12, y: -2.12, speed: 0.5}}
formation:
  assign: optimal
  followers: &wedge  # wings 1.5 m and 3 m back at 45 deg
    - {name: w1, leader: leader, distance: 1.5, angle_deg: 45.0}
    - {name: w2, leader: leader, distance: 1.5, angle_deg: 135.0}
    - {name: w3, leader: leader, distance: 3.0, angle_deg: 45.0}
    - {name: w4, leader: leader, distance: 3.0, angle_deg: 135.0}
  schedule:
    - at: {distance_m: 3.0}
      followers:  # a column on the leader's path, 1 m apart
        - {name: w1, leader: leader, distance: 1.0, angle_deg: 90.0, mode: trail}
        - {name: w2, leader: leader, distance: 2.0, angle_deg: 90.0, mode: trail}
        - {name: w3, leader: leader, distance: 3.0, angle_deg: 90.0, mode: trail}
        - {name: w4, leader: leader, distance: 4.0, angle_deg: 90.0, mode: trail}
    - at: {distance_m: 18.5}
      followers: *wedge
obstacles:  # the wall at x = 14 m, its opening 1.2 m wide between y = -0.6 and 0.6
  - {type: wall, points: [[14.0, -6.0], [14.0, -0.65]], thickness: 0.1}
  - {type: wall, points: [[14.0, 0.65], [14.0, 6.0]], thickness: 0.1}
leader_reference: {type: line, speed: 0.5}
simulation: {dt: 0.05, duration: 70.0}
