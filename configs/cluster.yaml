name: cluster
description: A small star cluster of 64 equal masses drawn from seed 1 inside a unit ball, softened mutual gravity.
duration: 2.0
h: 1.0e-3
solver: verlet
particles:
  - generate:
      count: 64
      seed: 1
      position: {distribution: ball, center: [0.0, 0.0, 0.0], radius: 1.0}
      velocity: {distribution: normal, mean: [0.0, 0.0, 0.0], std: 0.1}
      mass: 0.015625
forces:
  - {type: nbody, G: 1.0, softening: 0.05}
output:
  every: 20
