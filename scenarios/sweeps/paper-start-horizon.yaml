# Region of attraction of the paper's formation: follower1 starts from y = 0.0 to 4.0 m
# beside the leader (its slot is at y = 2.01 m), with MPC horizons of 5 to 40 steps.
#   formcli sweep scenarios/sweeps/paper-start-horizon.yaml --out paper-start-horizon
#   formcli plot paper-start-horizon
scenario: ../paper.yaml
grid:
  robots.follower1.initial_state.y: [0.0, 0.5, 1.0, 1.5, 1.8, 2.01, 2.2, 2.5, 3.0, 3.5, 4.0]
  mpc.horizon: [5, 10, 15, 20, 30, 40]
