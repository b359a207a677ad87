# The benchmark's scenario for QPs whose torque constraints bind (benchmarks/bench_active.py):
# the paper's wedge with both followers off their slots, under tight torque limits
# (+-0.2 N m) and torque-increment limits (+-0.05 N m per step). The default controller
# otherwise (docs/FORMATIONS.md): N = 60, Nu = 6, 12 variables, 24 rows.
name: tight-offslot
description: The paper's wedge, followers off their slots, torques and increments tightly limited.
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
mpc:
  torque_limits: {min: [-0.2, -0.2], max: [0.2, 0.2]}
  torque_increment_limits: {min: [-0.05, -0.05], max: [0.05, 0.05]}
simulation: {dt: 0.05, duration: 20.0}
solver: {name: sdn, on_failure: abort}
