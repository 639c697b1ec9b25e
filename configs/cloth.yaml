name: cloth
description: >
  A 1 m square cloth of 24 x 24 particles (0.5 kg) held by two pinned corners, starting flat
  and swinging down in gravity onto a sphere it drapes over, in a light wind. Structural and
  shear springs resist stretching (k = 800 N/m), bending springs folding (k = 4 N/m).
  backward_euler takes Baraff and Witkin's large step, h = 1/60 s, where explicit solvers
  diverge (h omega is about 37). The wind is optional: drop its entry, or make it stronger,
  e.g. --set forces.3.velocity=[0,3,0].
duration: 3.0
h: 0.016666666666666666
solver: {name: backward_euler, jacobian: definite, cg_tol: 1.0e-8}
particles:
  - lattice:
      name: cloth
      shape: [24, 24]
      origin: [-0.5, -0.5, 0.6]
      span: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
      total_mass: 0.5
      fixed: [[0, 0], [0, -1]]        # the two corners of the edge x = -0.5
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, topology: {lattice: cloth, links: [structural, shear]}, k: 800.0, damping: 0.2}
  - {type: spring, topology: {lattice: cloth, links: [bending]}, k: 4.0, damping: 0.01}
  - {type: wind, velocity: [0.0, 1.5, 0.0], k: 0.0004}
colliders:
  - {type: sphere, center: [-0.2, 0.0, 0.0], radius: 0.3, friction: 0.4, restitution: 0.0}
output:
  every: 3
