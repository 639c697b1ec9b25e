name: binary_star
description: >
  Test particles on circular orbits around an equal-mass binary star (G = 1, masses 1, separation 1,
  period 4.44). Only the two stars attract (nbody sources: stars): the 48 test particles feel them
  and exert nothing, so the cost is O(n x 2), not O(n^2). Orbits beyond about 2.3 separations are
  stable around such a binary (Holman & Wiegert 1999, AJ 117, 621); the inner ring is perturbed.
duration: 40.0
h: 2.0e-3
solver: verlet
groups:
  stars: [0, 1]
particles:
  - {position: [-0.5, 0.0], velocity: [0.0, -0.7071067811865476], mass: 1.0}
  - {position: [0.5, 0.0], velocity: [0.0, 0.7071067811865476], mass: 1.0}
  - {position: [1.829222, 1.704097], velocity: [-0.609676, 0.654442], mass: 1.0e-6, group: disc}
  - {position: [0.732104, 2.390402], velocity: [-0.855216, 0.261926], mass: 1.0e-6, group: disc}
  - {position: [-0.561180, 2.436201], velocity: [-0.871602, -0.200774], mass: 1.0e-6, group: disc}
  - {position: [-1.704097, 1.829222], velocity: [-0.654442, -0.609676], mass: 1.0e-6, group: disc}
  - {position: [-2.390402, 0.732104], velocity: [-0.261926, -0.855216], mass: 1.0e-6, group: disc}
  - {position: [-2.436201, -0.561180], velocity: [0.200774, -0.871602], mass: 1.0e-6, group: disc}
  - {position: [-1.829222, -1.704097], velocity: [0.609676, -0.654442], mass: 1.0e-6, group: disc}
  - {position: [-0.732104, -2.390402], velocity: [0.855216, -0.261926], mass: 1.0e-6, group: disc}
  - {position: [0.561180, -2.436201], velocity: [0.871602, 0.200774], mass: 1.0e-6, group: disc}
  - {position: [1.704097, -1.829222], velocity: [0.654442, 0.609676], mass: 1.0e-6, group: disc}
  - {position: [2.390402, -0.732104], velocity: [0.261926, 0.855216], mass: 1.0e-6, group: disc}
  - {position: [2.436201, 0.561180], velocity: [-0.200774, 0.871602], mass: 1.0e-6, group: disc}
  - {position: [1.864830, 2.349981], velocity: [-0.639584, 0.507542], mass: 1.0e-6, group: disc}
  - {position: [0.440000, 2.967558], velocity: [-0.807667, 0.119753], mass: 1.0e-6, group: disc}
  - {position: [-1.102728, 2.789980], velocity: [-0.759336, -0.300125], mass: 1.0e-6, group: disc}
  - {position: [-2.349981, 1.864830], velocity: [-0.507542, -0.639584], mass: 1.0e-6, group: disc}
  - {position: [-2.967558, 0.440000], velocity: [-0.119753, -0.807667], mass: 1.0e-6, group: disc}
  - {position: [-2.789980, -1.102728], velocity: [0.300125, -0.759336], mass: 1.0e-6, group: disc}
  - {position: [-1.864830, -2.349981], velocity: [0.639584, -0.507542], mass: 1.0e-6, group: disc}
  - {position: [-0.440000, -2.967558], velocity: [0.807667, -0.119753], mass: 1.0e-6, group: disc}
  - {position: [1.102728, -2.789980], velocity: [0.759336, 0.300125], mass: 1.0e-6, group: disc}
  - {position: [2.349981, -1.864830], velocity: [0.507542, 0.639584], mass: 1.0e-6, group: disc}
  - {position: [2.967558, -0.440000], velocity: [0.119753, 0.807667], mass: 1.0e-6, group: disc}
  - {position: [2.789980, 1.102728], velocity: [-0.300125, 0.759336], mass: 1.0e-6, group: disc}
  - {position: [1.741499, 3.035981], velocity: [-0.655710, 0.376128], mass: 1.0e-6, group: disc}
  - {position: [-0.009809, 3.499986], velocity: [-0.755926, -0.002118], mass: 1.0e-6, group: disc}
  - {position: [-1.758488, 3.026173], velocity: [-0.653592, -0.379798], mass: 1.0e-6, group: disc}
  - {position: [-3.035981, 1.741499], velocity: [-0.376128, -0.655710], mass: 1.0e-6, group: disc}
  - {position: [-3.499986, -0.009809], velocity: [0.002118, -0.755926], mass: 1.0e-6, group: disc}
  - {position: [-3.026173, -1.758488], velocity: [0.379798, -0.653592], mass: 1.0e-6, group: disc}
  - {position: [-1.741499, -3.035981], velocity: [0.655710, -0.376128], mass: 1.0e-6, group: disc}
  - {position: [0.009809, -3.499986], velocity: [0.755926, 0.002118], mass: 1.0e-6, group: disc}
  - {position: [1.758488, -3.026173], velocity: [0.653592, 0.379798], mass: 1.0e-6, group: disc}
  - {position: [3.035981, -1.741499], velocity: [0.376128, 0.655710], mass: 1.0e-6, group: disc}
  - {position: [3.499986, 0.009809], velocity: [-0.002118, 0.755926], mass: 1.0e-6, group: disc}
  - {position: [3.026173, 1.758488], velocity: [-0.379798, 0.653592], mass: 1.0e-6, group: disc}
  - {position: [1.449431, 3.728156], velocity: [-0.659051, 0.256226], mass: 1.0e-6, group: disc}
  - {position: [-0.608834, 3.953394], velocity: [-0.698868, -0.107628], mass: 1.0e-6, group: disc}
  - {position: [-2.503963, 3.119322], velocity: [-0.551423, -0.442642], mass: 1.0e-6, group: disc}
  - {position: [-3.728156, 1.449431], velocity: [-0.256226, -0.659051], mass: 1.0e-6, group: disc}
  - {position: [-3.953394, -0.608834], velocity: [0.107628, -0.698868], mass: 1.0e-6, group: disc}
  - {position: [-3.119322, -2.503963], velocity: [0.442642, -0.551423], mass: 1.0e-6, group: disc}
  - {position: [-1.449431, -3.728156], velocity: [0.659051, -0.256226], mass: 1.0e-6, group: disc}
  - {position: [0.608834, -3.953394], velocity: [0.698868, 0.107628], mass: 1.0e-6, group: disc}
  - {position: [2.503963, -3.119322], velocity: [0.551423, 0.442642], mass: 1.0e-6, group: disc}
  - {position: [3.728156, -1.449431], velocity: [0.256226, 0.659051], mass: 1.0e-6, group: disc}
  - {position: [3.953394, 0.608834], velocity: [-0.107628, 0.698868], mass: 1.0e-6, group: disc}
  - {position: [3.119322, 2.503963], velocity: [-0.442642, 0.551423], mass: 1.0e-6, group: disc}
forces:
  - {type: nbody, G: 1.0, sources: stars}
output:
  every: 50
