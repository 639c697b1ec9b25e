name: projectile_drag
description: The same throw as projectile.yaml, slowed by linear air drag (F = -k v).
duration: 2.0
h: 1.0e-3
solver: rk4
particles:
  - {position: [0.0, 0.0], velocity: [7.0, 7.0], mass: 1.0}
forces:
  - {type: gravity, g: [0.0, -9.81]}
  - {type: drag, k: 0.5}
output:
  every: 10
reference: {type: projectile}
