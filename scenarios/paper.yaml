# The paper's experiment (§IV, Table I): one leader, two followers, same robot.
# Choices the paper leaves open are marked CHOICE; docs/DESIGN.md §4-5 explains the readings.
name: paper
description: >
  Leader-follower formation of three torque-driven robots; the leader tracks a straight
  section then the parabola y = a (x - x1)^2 at 1 m/s along x, the followers keep
  L = 2.1 m at 16.7 and 163.3 deg.

robots:
  - name: leader
    mass: 2.0          # kg
    wheel_radius: 0.05 # m
    half_axle: 0.05    # m
    inertia: 1.0       # kg m^2
    # CHOICE: the leader starts on its path below cruise speed (0.85 of 1 m/s), so it
    # accelerates (the paper's leader torques reach ~0.146 N m on both wheels at once).
    initial_state: {x: 0.0, y: 0.0, heading_deg: 0.0, speed: 0.85, omega: 0.0}
  # CHOICE: the followers start in their formation slots at the leader's speed. A
  # lateral start error costs large torques on this robot (I_z = 1 kg m^2 gives only
  # 1 rad/s^2 of turn per N m), far above the paper's reported ranges.
  - name: follower1
    initial_state: {x: -0.6, y: 2.01, heading_deg: 0.0, speed: 0.85, omega: 0.0}
  - name: follower2
    initial_state: {x: -0.6, y: -2.01, heading_deg: 0.0, speed: 0.85, omega: 0.0}

formation:
  # CHOICE: angles measured from the leader's lateral axis (a symmetric wedge, followers
  # 0.6 m behind and 2.0 m to either side).
  convention: lateral
  # The paper's information and references, pinned (the defaults are the controller of
  # docs/FORMATIONS.md): followers extrapolate their leader from its measured positions and
  # track their slots as they are, with the leader's heading.
  information: positions
  approach: null
  slot_heading: leader
  followers:
    - {name: follower1, leader: leader, distance: 2.1, angle_deg: 16.7}
    - {name: follower2, leader: leader, distance: 2.1, angle_deg: 163.3}

leader_reference:
  type: straight_quadratic
  start: [0.0, 0.0]
  speed_x: 1.0          # m/s along x (paper)
  curve_start_x: 5.0    # m, CHOICE: 5 s of straight line
  curvature: 0.00625    # 1/m, CHOICE: gives the leader's reported peak 0.0125 rad/s

mpc:
  # N, CHOICE (missing from the printed Table I): 1 s look-ahead. N = 10 (0.5 s) lets
  # the followers oscillate after the leader's acceleration; 20 tracks to < 1 mm.
  horizon: 20
  control_horizon: 3    # Nu, CHOICE
  Q: [100.0, 500.0, 0.1]  # Table I
  R: [0.1, 0.1]           # Table I
  torque_limits: {min: [-0.5, -0.5], max: [0.5, 0.5]}  # N m, CHOICE
  linearise: shifted
  # The paper's QP, pinned: world x/y/heading errors, Nu consecutive moves, no speed or
  # terminal terms, one QP per step (real-time iteration).
  move_blocking: none
  error_frame: world
  speed_weights: [0.0, 0.0]
  terminal_weights: [0.0, 0.0, 0.0, 0.0, 0.0]
  sqp_iterations: 1

simulation:
  dt: 0.05        # s, paper
  duration: 20.0  # s, CHOICE

solver:
  name: sdn
  on_failure: abort   # an unsolved QP stops the run (exit 3): its answer is not applied
