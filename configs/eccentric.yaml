name: eccentric
description: >
  Two equal masses (G = 1, M = 1) on a Kepler orbit of eccentricity 0.9 (semi-major axis 1,
  period 2 pi), starting at pericentre, for 3 orbits, with the adaptive Dormand-Prince 5(4)
  solver: steps shrink at pericentre (distance 0.1) and grow at apocentre.
duration: 18.84955592153876
h: 1.0e-3
solver: {name: rk45, rtol: 1.0e-9, atol: 1.0e-12}
particles:
  - {position: [-0.04999999999999999, 0.0], velocity: [0.0, -2.179449471770337], mass: 0.5}
  - {position: [0.04999999999999999, 0.0], velocity: [0.0, 2.179449471770337], mass: 0.5}
forces:
  - {type: nbody, G: 1.0}
output:
  every: 5
