# How much position noise the paper's formation stands: every robot's measured poses (its
# own, and its leader's as its followers see it) carry Gaussian noise of standard deviation
# 0 to 5 cm, with ten noise seeds drawn once (the same ten at every level).
#   formcli sweep scenarios/sweeps/paper-noise.yaml --out paper-noise
#   formcli plot paper-noise --metric max_abs_final_distance_error_m
scenario: ../paper.yaml
grid:
  noise.position_m: [0.0, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05]
samples:
  n: 10
  seed: 1
  params:
    noise.seed: {randint: [0, 1000000]}
