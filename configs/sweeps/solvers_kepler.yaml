# CI gate: every seed solver on one orbit of the bundled Kepler scene (e = 0.5), three step
# sizes each, halving h. The checks fail the build when a solver's energy error converges more
# slowly than its declared order allows (observed order >= p - 0.2) or grows past its current
# level at the finest step (a factor 2 above the value measured when the gate was written).
# Run it with: particlesim sweep configs/sweeps/solvers_kepler.yaml
name: solvers_kepler
description: Energy-error convergence of every seed solver on one Kepler orbit.
scene: ../kepler.yaml
set:
  duration: 6.283185307179586   # one orbit (period 2 pi)
  output.every: 10              # energy error is measured on recorded frames
grid:
  - {solver: [euler, symplectic_euler], h: [4.0e-4, 2.0e-4, 1.0e-4]}
  - {solver: [midpoint, verlet], h: [2.0e-3, 1.0e-3, 5.0e-4]}
  - {solver: [rk3, rk4], h: [8.0e-3, 4.0e-3, 2.0e-3]}
checks:
  - {metric: observed_order, of: max_relative_energy_error, min: 0.8, where: {solver: euler}}
  - {metric: observed_order, of: max_relative_energy_error, min: 0.8, where: {solver: symplectic_euler}}
  - {metric: observed_order, of: max_relative_energy_error, min: 1.8, where: {solver: midpoint}}
  - {metric: observed_order, of: max_relative_energy_error, min: 1.8, where: {solver: verlet}}
  - {metric: observed_order, of: max_relative_energy_error, min: 2.8, where: {solver: rk3}}
  - {metric: observed_order, of: max_relative_energy_error, min: 3.8, where: {solver: rk4}}
  - {metric: max_relative_energy_error, max: 6.0e-3, where: {solver: euler, h: 1.0e-4}}
  - {metric: max_relative_energy_error, max: 3.0e-4, where: {solver: symplectic_euler, h: 1.0e-4}}
  - {metric: max_relative_energy_error, max: 2.0e-6, where: {solver: midpoint, h: 5.0e-4}}
  - {metric: max_relative_energy_error, max: 1.5e-6, where: {solver: verlet, h: 5.0e-4}}
  - {metric: max_relative_energy_error, max: 3.5e-7, where: {solver: rk3, h: 2.0e-3}}
  - {metric: max_relative_energy_error, max: 4.0e-11, where: {solver: rk4, h: 2.0e-3}}
  - {metric: force_evaluations, max: 25200, where: {solver: rk4, h: 2.0e-3}}
