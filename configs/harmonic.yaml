name: harmonic
description: A 1-D harmonic oscillator, x'' = -(k/m) x, omega = 2 rad/s, over one period.
duration: 3.141592653589793
h: 1.0e-2
solver: rk4
particles:
  - {position: [1.0], velocity: [0.0], mass: 1.0}
forces:
  - {type: anchor, point: [0.0], k: 4.0}
output:
  every: 1
reference: {type: harmonic}
