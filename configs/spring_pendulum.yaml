name: spring_pendulum
description: A bob on a damped elastic string (rest length 1 m) hung from the origin, swinging in gravity.
duration: 10.0
h: 1.0e-3
solver: rk4
particles:
  - {position: [1.0, -0.2], velocity: [0.0, 0.0], mass: 1.0}
forces:
  - {type: gravity, g: [0.0, -9.81]}
  - {type: anchor, particles: [0], point: [0.0, 0.0], k: 60.0, damping: 0.3, rest_length: 1.0}
output:
  every: 10
