name: kepler
description: >
  Two equal masses (G = 1, M = 1) on a Kepler orbit of eccentricity 0.5 and semi-major axis 1,
  starting at pericentre, for 10 orbits (period 2 pi). Centre of mass at rest at the origin.
duration: 62.83185307179586
h: 1.0e-3
solver: rk4
particles:
  - {position: [-0.25, 0.0], velocity: [0.0, -0.8660254037844386], mass: 0.5}
  - {position: [0.25, 0.0], velocity: [0.0, 0.8660254037844386], mass: 0.5}
forces:
  - {type: nbody, G: 1.0}
output:
  every: 50
reference: {type: kepler}
