name: harmonic_floor
description: >-
  x'' = -4 x (omega = 2 rad/s) from rest at x = 1 for 1 s, about a third of a period (not a whole
  one, where the errors of symmetric methods cancel): the scene for round-off floors, e.g.
  particlesim convergence configs/harmonic_floor.yaml --solver rk4 --solver rk4:compensated=true
duration: 1.0
h: 1.5625e-2  # 2^-6 s
solver: rk4
particles:
  - {position: [1.0], velocity: [0.0], mass: 1.0}
forces:
  - {type: anchor, point: [0.0], k: 4.0}
output:
  every: 16
reference: {type: harmonic}
