name: fountain
description: >
  A fountain: 300 droplets shot up from a nozzle at the bottom of a 2 m x 2.5 m box, in gravity
  with quadratic air drag, bouncing off the walls (restitution 0.7, friction 0.2) until they
  come to rest on the floor.
duration: 4.0
h: 1.0e-3
solver: rk4
particles:
  - generate:
      count: 300
      seed: 7
      position: {distribution: ball, center: [0.0, 0.1], radius: 0.05}
      velocity: {distribution: normal, mean: [0.0, 6.0], std: [1.0, 0.6]}
      mass: 0.01
forces:
  - {type: gravity, g: [0.0, -9.81]}
  - {type: quadratic_drag, c: 1.0e-4}
colliders:
  - {type: plane, point: [0.0, 0.0], normal: [0.0, 1.0], restitution: 0.7, friction: 0.2}
  - {type: plane, point: [-1.0, 0.0], normal: [1.0, 0.0], restitution: 0.7, friction: 0.2}
  - {type: plane, point: [1.0, 0.0], normal: [-1.0, 0.0], restitution: 0.7, friction: 0.2}
  - {type: plane, point: [0.0, 2.5], normal: [0.0, -1.0], restitution: 0.7, friction: 0.2}
output:
  every: 20
