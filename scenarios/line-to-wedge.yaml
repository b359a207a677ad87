# Gallery (issue 21): a line abreast of four becomes a wedge at t = 20 s on a straight path.
# The wedge's slots are named across the line (b, on the right, is named for the left wing):
# with assign: optimal each robot takes the nearest slot instead and no one crosses.
# No mpc section: the defaults.
name: line-to-wedge
description: A line abreast of four that becomes a wedge at t = 20 s, slots assigned optimally.
robots:
  - {name: leader, initial_state: {x: 0.0, y: 0.0, speed: 0.5}}
  - {name: a, initial_state: {x: 0.0, y: 1.5, speed: 0.5}}
  - {name: b, initial_state: {x: 0.0, y: -1.5, speed: 0.5}}
  - {name: c, initial_state: {x: 0.0, y: 3.0, speed: 0.5}}
formation:
  assign: optimal
  followers:  # the line: a 1.5 m and c 3 m to the leader's left, b 1.5 m to its right
    - {name: a, leader: leader, distance: 1.5, angle_deg: 0.0}
    - {name: b, leader: leader, distance: 1.5, angle_deg: 180.0}
    - {name: c, leader: leader, distance: 3.0, angle_deg: 0.0}
  schedule:
    - at: {time_s: 20.0}
      followers:  # the wedge: wings 1.5 m back at 45 deg, c behind the left wing
        - {name: b, leader: leader, distance: 1.5, angle_deg: 45.0}
        - {name: a, leader: leader, distance: 1.5, angle_deg: 135.0}
        - {name: c, leader: leader, distance: 3.0, angle_deg: 45.0}
leader_reference: {type: line, speed: 0.5}
simulation: {dt: 0.05, duration: 40.0}
