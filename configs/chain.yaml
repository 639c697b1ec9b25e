name: chain
description: A chain of 12 beads joined by damped springs, its first bead anchored, falling from horizontal under gravity.
duration: 5.0
h: 1.0e-3
solver: rk4
particles:
  - {position: [0.0, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.1, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.2, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.3, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.4, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.5, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.6, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.7, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.8, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [0.9, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [1.0, 0.0], velocity: [0.0, 0.0], mass: 0.1}
  - {position: [1.1, 0.0], velocity: [0.0, 0.0], mass: 0.1}
forces:
  - {type: gravity, g: [0.0, -9.81]}
  - {type: spring, pairs: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10], [10, 11]], k: 400.0, damping: 0.2}
  - {type: anchor, particles: [0], point: [0.0, 0.0], k: 4000.0, damping: 2.0}
output:
  every: 10
