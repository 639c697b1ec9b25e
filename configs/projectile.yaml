name: projectile
description: A ball thrown at 45 degrees in uniform gravity, no air resistance.
duration: 2.0
h: 1.0e-3
solver: rk4
particles:
  - {position: [0.0, 0.0], velocity: [7.0, 7.0], mass: 1.0}
forces:
  - {type: gravity, g: [0.0, -9.81]}
output:
  every: 10
reference: {type: projectile}
