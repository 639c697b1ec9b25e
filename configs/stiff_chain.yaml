name: stiff_chain
description: >
  Eight 1 kg beads joined by stiff springs (k = 1e4 N/m, omega up to 200 rad/s), the first one
  anchored, swinging down under gravity with h = 0.02 s (h omega = 4): explicit solvers are
  unstable here (try --solver rk4: it diverges, exit 4). The implicit midpoint rule is stable,
  its energy error (6% of the energy scale at this h) shrinks like h^2; backward_euler is stable
  too but damps (try it: it loses a third of the energy).
duration: 5.0
h: 0.02
solver: implicit_midpoint
particles:
  - {position: [0.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [0.5, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [1.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [1.5, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [2.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [2.5, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [3.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [3.5, 0.0], velocity: [0.0, 0.0], mass: 1.0}
forces:
  - {type: gravity, g: [0.0, -9.81]}
  - {type: spring, pairs: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7]], k: 1.0e4}
  - {type: anchor, particles: [0], point: [0.0, 0.0], k: 1.0e4}
output:
  every: 5
