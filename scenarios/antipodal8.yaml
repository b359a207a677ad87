# Eight robots, each its own group, swap to the opposite points of a 4 m circle at 0.5 m/s
# (8 s in a straight line). Every path runs through the centre: the separation planes' turn
# to the right (docs/SAFETY.md) makes the crowd a roundabout, and the re-aimed goals
# (reference.reaim) do not ask a robot that gave way to sprint. With the defaults: no pair
# closer than 0.25 m (the bodies plus 0.05 m), all within 0.05 m of their goals by 12 s.
name: antipodal8
robots:
  - name: r0
    initial_state: {x: 2.0, y: 0.0, heading_deg: 180.0}
    reference: {type: goal, point: [-2.0, 0.0], speed: 0.5, reaim: true}
  - name: r1
    initial_state: {x: 1.414214, y: 1.414214, heading_deg: -135.0}
    reference: {type: goal, point: [-1.414214, -1.414214], speed: 0.5, reaim: true}
  - name: r2
    initial_state: {x: 0.0, y: 2.0, heading_deg: -90.0}
    reference: {type: goal, point: [0.0, -2.0], speed: 0.5, reaim: true}
  - name: r3
    initial_state: {x: -1.414214, y: 1.414214, heading_deg: -45.0}
    reference: {type: goal, point: [1.414214, -1.414214], speed: 0.5, reaim: true}
  - name: r4
    initial_state: {x: -2.0, y: 0.0, heading_deg: 0.0}
    reference: {type: goal, point: [2.0, 0.0], speed: 0.5, reaim: true}
  - name: r5
    initial_state: {x: -1.414214, y: -1.414214, heading_deg: 45.0}
    reference: {type: goal, point: [1.414214, 1.414214], speed: 0.5, reaim: true}
  - name: r6
    initial_state: {x: 0.0, y: -2.0, heading_deg: 90.0}
    reference: {type: goal, point: [0.0, 2.0], speed: 0.5, reaim: true}
  - name: r7
    initial_state: {x: 1.414214, y: -1.414214, heading_deg: 135.0}
    reference: {type: goal, point: [-1.414214, 1.414214], speed: 0.5, reaim: true}
simulation:
  duration: 16.0
