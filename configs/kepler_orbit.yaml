name: kepler_orbit
description: >
  The two-body Kepler orbit of kepler.yaml (G = 1, m1 = m2 = 0.5, a = 1, e = 0.5, starting at
  pericentre) for 0.7 of a period: the default scene of `particlesim convergence`, judged
  against the closed-form solution. Not a whole period: after exactly one orbit the O(h) error
  of symplectic Euler cancels to O(h^2) (it is conjugate to Stormer-Verlet), which would hide its
  first order. h = duration / 256, so halving it gives 512, 1024, ... steps.
duration: 4.39822971502571
h: 0.01718058482431918
solver: rk4
particles:
  - {position: [-0.25, 0.0], velocity: [0.0, -0.8660254037844386], mass: 0.5}
  - {position: [0.25, 0.0], velocity: [0.0, 0.8660254037844386], mass: 0.5}
forces:
  - {type: nbody, G: 1.0}
output:
  every: 16
reference: {type: kepler}
