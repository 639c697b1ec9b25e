"""One generated kernel module per combination of effects: the scene's laws, fused.

From a :class:`~particlesim.system.System` this module builds a :class:`Plan`: the law record of
every force (``Force.law()``) and post-step effect (``Collider.law()``), and the flat parameter
tuple ``prm`` the kernels read. From the plan it writes the Python source of one module:

* each law function bound as a compiled twin (:func:`compiled_law`: ``numba.njit`` of the very
  function in the effect's file, its helpers compiled the same way; the pair laws' rows
  inlined by numba, the others called);
* ``accel(x, v, m, inv_m, prm, out) -> power``: one evaluation of F/m into out (d, n): every
  point law fused into one pass over the particles (blocks of :data:`BLOCK`, split over threads),
  then the array laws, then the pair laws (receivers over threads, each receiver's sum a SIMD
  loop over the sources in order), then the division by m;
* ``post_pass`` (the post-step laws, per particle, in order), ``nc_power``, ``energies``;
* for scenes of point laws only and an explicit tableau, ``rk_fused``: the whole step of one
  particle in registers (straight-line code from the tableau's nonzero coefficients), the
  post-step candidates flagged in the same pass and answered in a second pass over the block
  while it is in cache;
* the generic loops of :mod:`particlesim.fast.loops` (its text, appended).

The module is written to the cache folder under the SHA-256 of its own text plus the full text
of every source file it is built from (each law's module, the generator's files, loops.py), then
imported; its functions are compiled with ``cache=True``, so a later run loads them. Editing any
effect changes the hash: a stale kernel is never loaded. Two variants exist per plan: serial and
``parallel=True`` (prange); per-block partial sums are added in block order, so both give
bit-identical results for any thread count.

This module ties the pieces together, one job each:

* :mod:`particlesim.fast.plan`: :class:`Plan`, :func:`make_plan`, :class:`Unsupported`;
* :mod:`particlesim.fast.twins`: :func:`compiled_law` (the compiled twins), :func:`law_sources`;
* :mod:`particlesim.fast.lines`: the parameter slots and the lines the kernels share;
* :mod:`particlesim.fast.writer`: the module's text, kernel by kernel;
* :mod:`particlesim.fast.kernel_cache`: :func:`source_key`, :func:`cache_dir`, :func:`load`.

Nothing in these files imports numba at import time; :func:`load` does.
"""

from __future__ import annotations

from typing import Any

from particlesim.fast.kernel_cache import cache_dir, load, source_key
from particlesim.fast.plan import BLOCK, Plan, Unsupported, make_plan
from particlesim.fast.twins import CONTROL, CONTROL_FUNCTIONS, compiled_law, law_sources
from particlesim.fast.writer import ModuleWriter

__all__ = [
    "BLOCK",
    "CONTROL",
    "CONTROL_FUNCTIONS",
    "Plan",
    "Unsupported",
    "cache_dir",
    "compiled_law",
    "law_sources",
    "load",
    "make_plan",
    "module_source",
    "source_key",
]


def module_source(plan: Plan, parallel: bool, compensated: bool, tableau: Any) -> str:
    """The generated module's text (fills ``plan.prm``: call once per plan)."""
    plan.prm.clear()
    plan.bindings.clear()
    plan.functions.clear()
    return ModuleWriter(plan, parallel, compensated, tableau).module()
