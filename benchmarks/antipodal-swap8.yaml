# The crowded case of benchmarks/bench_active.py: eight robots on a circle of 4 m diameter,
# each its own group driving to the antipode at 0.5 m/s, all meeting near the centre. Every QP
# carries speed, turn-rate and separation rows (defaults), and many of them bind at once.
name: antipodal-swap8
description: Eight robots, each its own group, swap to the antipodes of a 4 m circle.
robots:
  - {name: a0, initial_state: {x: 2.000000, y: 0.000000, heading_deg: 180.000}}
  - {name: a1, initial_state: {x: 1.414214, y: 1.414214, heading_deg: 225.000}, reference: {type: goal, point: [-1.414214, -1.414214], speed: 0.5}}
  - {name: a2, initial_state: {x: 0.000000, y: 2.000000, heading_deg: 270.000}, reference: {type: goal, point: [-0.000000, -2.000000], speed: 0.5}}
  - {name: a3, initial_state: {x: -1.414214, y: 1.414214, heading_deg: 315.000}, reference: {type: goal, point: [1.414214, -1.414214], speed: 0.5}}
  - {name: a4, initial_state: {x: -2.000000, y: 0.000000, heading_deg: 360.000}, reference: {type: goal, point: [2.000000, -0.000000], speed: 0.5}}
  - {name: a5, initial_state: {x: -1.414214, y: -1.414214, heading_deg: 405.000}, reference: {type: goal, point: [1.414214, 1.414214], speed: 0.5}}
  - {name: a6, initial_state: {x: -0.000000, y: -2.000000, heading_deg: 450.000}, reference: {type: goal, point: [0.000000, 2.000000], speed: 0.5}}
  - {name: a7, initial_state: {x: 1.414214, y: -1.414214, heading_deg: 495.000}, reference: {type: goal, point: [-1.414214, 1.414214], speed: 0.5}}
formation: {followers: []}
leader_reference: {type: goal, point: [-2.000000, -0.000000], speed: 0.5}
simulation: {duration: 20.0}
