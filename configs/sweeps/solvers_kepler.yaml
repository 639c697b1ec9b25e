# CI gate: every seed solver on 1.25 orbits of the bundled Kepler scene (e = 0.5, closed-form
# reference), three step sizes each, halving h. The checks fail the build when a solver
#  * converges more slowly than its declared order p allows: the observed order of the final
#    position error and of the energy error must be at least p - 0.2 (1.25 orbits, not a whole
#    number: at exactly one period symplectic Euler's first-order error cancels), or
#  * loses accuracy at the finest step: the error and the energy error must stay within a
#    factor 2 of the values measured when the gate was written.
# Run it with: particlesim sweep configs/sweeps/solvers_kepler.yaml
name: solvers_kepler
description: Accuracy and energy-error convergence of every seed solver on a Kepler orbit.
scene: ../kepler.yaml
set:
  duration: 7.853981633974483   # 1.25 orbits (period 2 pi)
  output.every: 10              # the energy error is measured on recorded frames
grid:
  - {solver: [euler, symplectic_euler], h: [4.0e-4, 2.0e-4, 1.0e-4]}
  - {solver: [midpoint, verlet], h: [2.0e-3, 1.0e-3, 5.0e-4]}
  - {solver: [rk3, rk4], h: [8.0e-3, 4.0e-3, 2.0e-3]}
checks:
  # observed order of the position error against the Kepler closed form
  - {metric: observed_order, of: error, min: 0.8, where: {solver: euler}}
  - {metric: observed_order, of: error, min: 0.8, where: {solver: symplectic_euler}}
  - {metric: observed_order, of: error, min: 1.8, where: {solver: midpoint}}
  - {metric: observed_order, of: error, min: 1.8, where: {solver: verlet}}
  - {metric: observed_order, of: error, min: 2.8, where: {solver: rk3}}
  - {metric: observed_order, of: error, min: 3.8, where: {solver: rk4}}
  # observed order of the energy error
  - {metric: observed_order, of: max_relative_energy_error, min: 0.8, where: {solver: euler}}
  - {metric: observed_order, of: max_relative_energy_error, min: 0.8, where: {solver: symplectic_euler}}
  - {metric: observed_order, of: max_relative_energy_error, min: 1.8, where: {solver: midpoint}}
  - {metric: observed_order, of: max_relative_energy_error, min: 1.8, where: {solver: verlet}}
  - {metric: observed_order, of: max_relative_energy_error, min: 2.8, where: {solver: rk3}}
  - {metric: observed_order, of: max_relative_energy_error, min: 3.8, where: {solver: rk4}}
  # accuracy at the finest step (measured: 7.1e-3, 1.8e-4, 1.5e-6, 3.3e-6, 3.5e-7, 1.3e-10 m)
  - {metric: error, max: 1.5e-2, where: {solver: euler, h: 1.0e-4}}
  - {metric: error, max: 3.5e-4, where: {solver: symplectic_euler, h: 1.0e-4}}
  - {metric: error, max: 3.0e-6, where: {solver: midpoint, h: 5.0e-4}}
  - {metric: error, max: 7.0e-6, where: {solver: verlet, h: 5.0e-4}}
  - {metric: error, max: 7.0e-7, where: {solver: rk3, h: 2.0e-3}}
  - {metric: error, max: 2.7e-10, where: {solver: rk4, h: 2.0e-3}}
  # energy error at the finest step (measured: 4.3e-3, 1.4e-4, 8.3e-7, 6.8e-7, 2.4e-7, 2.0e-11)
  - {metric: max_relative_energy_error, max: 8.6e-3, where: {solver: euler, h: 1.0e-4}}
  - {metric: max_relative_energy_error, max: 2.8e-4, where: {solver: symplectic_euler, h: 1.0e-4}}
  - {metric: max_relative_energy_error, max: 1.7e-6, where: {solver: midpoint, h: 5.0e-4}}
  - {metric: max_relative_energy_error, max: 1.4e-6, where: {solver: verlet, h: 5.0e-4}}
  - {metric: max_relative_energy_error, max: 4.8e-7, where: {solver: rk3, h: 2.0e-3}}
  - {metric: max_relative_energy_error, max: 4.0e-11, where: {solver: rk4, h: 2.0e-3}}
  # cost: rk4 takes 4 derivative evaluations per step (3927 steps)
  - {metric: force_evaluations, max: 15708, where: {solver: rk4, h: 2.0e-3}}
