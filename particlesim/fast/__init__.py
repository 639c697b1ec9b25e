"""Compiled (numba) fast paths for the hot loops, chosen transparently at build time.

* :mod:`particlesim.fast.program`: which systems the kernels support, as flat arrays (no numba);
* :mod:`particlesim.fast.kernels`: the force kernels (gravity, drag, spring, anchor, nbody) on
  the coordinate-major (d, n) layout, and the fused fixed-step loops (any explicit RK tableau;
  splitting), all in one file so that numba's on-disk cache never mixes old and new code;
* :mod:`particlesim.fast.fieldgen`: the register-fused field-force kernel, generated per tableau;
* :mod:`particlesim.fast.steppers`: steppers with the numpy steppers' contract.

The numpy formulations in :mod:`particlesim.forces` and :mod:`particlesim.solvers` stay the
readable references; the tests check that both paths agree to round-off. ``PARTICLESIM_FAST=0``
forces the numpy path.
"""

from particlesim.fast.program import ENV_VAR, ForceProgram, fast_enabled, force_program, supported

__all__ = ["ENV_VAR", "ForceProgram", "fast_enabled", "force_program", "supported"]
