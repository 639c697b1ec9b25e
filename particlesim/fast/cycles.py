"""Where a compiled implicit step's time goes (``particlesim run --profile``): the processor's
cycle counter read inside the kernels (LLVM's ``readcyclecounter``: the time-stamp counter on
x86, a counter on other machines or 0 where there is none), and the phases it times.

The step kernels of :mod:`particlesim.fast.implicit_steps` add each phase's cycles into a
``prof`` array (:data:`SLOTS` int64) when one is given, and read no counter when ``prof`` is
empty, which is how every unprofiled run calls them. Timing reads the counter and nothing
else, so a profiled run's results are bit-identical to an unprofiled one's. The cycles are
turned into seconds by the kernel calls' own wall time (:func:`phase_seconds`), so the
counter's rate need not be known.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

# the phases of a step (backward Euler: one solve; implicit midpoint: one per Newton iteration)
FORCES, ASSEMBLY, SETUP, SOLVE, ENERGY, TOTAL = range(6)
SLOTS = 6
PHASES = (
    ("forces", "the forces (and, implicit midpoint, the Newton right-hand sides)"),
    ("assembly", "the 3x3 blocks of A (and backward Euler's K v)"),
    ("preconditioner set-up", "the preconditioner's numbers for each linearization"),
    ("conjugate gradients", "the iterations (V-cycles, products with A, vector steps)"),
    ("energy books", "the numerical and physical dissipation of each step"),
)


@intrinsic
def _read_counter(typingctx: Any) -> Any:  # pragma: no cover - compiled
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


_njit: Any = numba.njit
_inline = _njit(inline="always", cache=True, nogil=True)


@_inline
def clock(prof):  # pragma: no cover - compiled
    """The cycle counter when profiling (``prof`` not empty), else 0 (no read)."""
    return _read_counter() if prof.shape[0] > 0 else 0


@_inline
def lap(prof, slot, t0):  # pragma: no cover - compiled
    """Add the cycles since ``t0`` (a :func:`clock`) to ``prof[slot]`` when profiling; the
    counter now (0 when not profiling)."""
    if prof.shape[0] == 0:
        return 0
    now = _read_counter()
    prof[slot] += now - t0
    return now


def phase_seconds(prof: np.ndarray, wall_s: float) -> list[tuple[str, str, float]]:
    """The phases' seconds, (name, what it covers, seconds), from their cycles in ``prof``
    and the wall time of the kernel calls that counted them (``prof[TOTAL]`` cycles), then
    ``other``: the rest of those calls (state updates, checks, copies)."""
    total = int(prof[TOTAL])
    scale = wall_s / total if total > 0 else 0.0
    cg = max(0, int(prof[SOLVE]) - int(prof[SETUP]))
    cycles = [int(prof[FORCES]), int(prof[ASSEMBLY]), int(prof[SETUP]), cg, int(prof[ENERGY])]
    rows = [(name, what, c * scale) for (name, what), c in zip(PHASES, cycles, strict=True)]
    rest = max(0, total - sum(cycles))
    return [*rows, ("other", "state updates, checks and copies inside the kernel", rest * scale)]
