"""Which scenes the compiled kernels can run, and the flat arrays they read.

A :class:`ForceProgram` is the System's list of forces re-expressed as a fixed set of flat arrays
(one group per force kind), so that ONE compiled derivative serves every supported combination.
It is built per force, from the force objects' own parameter attributes, and only when every force
of the system is of a kind (exact class) with a kernel *and* carries exactly the attributes that
kernel knows: a force class that later gains a parameter (a particle selection, say) falls back to
the numpy path automatically instead of being evaluated wrongly. Nothing here imports numba.

:func:`program_for` raises :class:`Unsupported` with the reason when a system has no compiled
form; the implementation chooser (:mod:`particlesim.implementation`) then runs numpy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from particlesim.forces.anchor import Anchor
from particlesim.forces.base import Force
from particlesim.forces.drag import LinearDrag
from particlesim.forces.gravity import UniformGravity
from particlesim.forces.nbody import NBodyGravity
from particlesim.forces.spring import DampedSprings
from particlesim.state import FloatArray
from particlesim.system import System

IntArray = np.ndarray


class Unsupported(Exception):
    """The compiled engine cannot run this scene, solver or option; the message says why."""


@dataclass
class ForceProgram:
    """All supported forces of a system as flat arrays (d = dimension, n = particles).

    * ``g`` (d,): sum of uniform fields (m/s^2); F = m g.
    * ``drag``: sum of linear drag coefficients (kg/s); F = -drag v.
    * anchors on all particles, A of them: ``an_pt`` (A, d), ``an_k``, ``an_c``, ``an_r`` (A,).
    * anchors on listed particles, E entries (one per particle and anchor): ``ai_p`` (E,) int64,
      ``ai_pt`` (E, d), ``ai_k``, ``ai_c``, ``ai_r`` (E,).
    * springs, P pairs over all spring forces: ``sp_i``, ``sp_j`` (P,) int64, ``sp_k``, ``sp_c``
      (damping, 0 where the force is undamped), ``sp_r`` (P,).
    * n-body terms, Q of them: ``nb_gm`` (Q, n) = G m_j, ``nb_eps2`` (Q,) softening squared.
    """

    d: int
    n: int
    g: FloatArray
    drag: float = 0.0
    an_pt: FloatArray = field(default_factory=lambda: np.zeros((0, 1)))
    an_k: FloatArray = field(default_factory=lambda: np.zeros(0))
    an_c: FloatArray = field(default_factory=lambda: np.zeros(0))
    an_r: FloatArray = field(default_factory=lambda: np.zeros(0))
    ai_p: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    ai_pt: FloatArray = field(default_factory=lambda: np.zeros((0, 1)))
    ai_k: FloatArray = field(default_factory=lambda: np.zeros(0))
    ai_c: FloatArray = field(default_factory=lambda: np.zeros(0))
    ai_r: FloatArray = field(default_factory=lambda: np.zeros(0))
    sp_i: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    sp_j: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    sp_k: FloatArray = field(default_factory=lambda: np.zeros(0))
    sp_c: FloatArray = field(default_factory=lambda: np.zeros(0))
    sp_r: FloatArray = field(default_factory=lambda: np.zeros(0))
    nb_gm: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    nb_eps2: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def local(self) -> bool:
        """True when every force acts on each particle alone (gravity, drag, all-particle
        anchors): a step can then be computed block by block in cache (the fused kernel)."""
        return len(self.ai_p) == 0 and len(self.sp_i) == 0 and len(self.nb_eps2) == 0

    @property
    def linear_field(self) -> bool:
        """True when every force is a per-coordinate affine law F_c = m g_c + kp_c - stiff x_c -
        damp v_c (fields, drag, rest-length-0 anchors on every particle): the fused kernel."""
        return self.local and not np.any(self.an_r != 0)

    def field_coefficients(self) -> tuple[FloatArray, FloatArray, float, float]:
        """(g (d,), kp (d,), damp, stiff) of the summed affine law (see :attr:`linear_field`)."""
        pt = self.an_pt.reshape(-1, self.d)
        kp = np.sum(self.an_k[:, None] * pt, axis=0) if len(self.an_k) else np.zeros(self.d)
        return (
            np.ascontiguousarray(self.g, np.float64),
            np.ascontiguousarray(kp, np.float64),
            float(self.drag + np.sum(self.an_c)),
            float(np.sum(self.an_k)),
        )

    def args(self) -> tuple:
        """The arrays in the order the compiled kernels unpack them (fixed types, contiguous)."""
        f = np.ascontiguousarray
        return (
            f(self.g, np.float64),
            float(self.drag),
            f(self.an_pt, np.float64).reshape(-1, self.d),
            f(self.an_k, np.float64),
            f(self.an_c, np.float64),
            f(self.an_r, np.float64),
            f(self.ai_p, np.int64),
            f(self.ai_pt, np.float64).reshape(-1, self.d),
            f(self.ai_k, np.float64),
            f(self.ai_c, np.float64),
            f(self.ai_r, np.float64),
            f(self.sp_i, np.int64),
            f(self.sp_j, np.int64),
            f(self.sp_k, np.float64),
            f(self.sp_c, np.float64),
            f(self.sp_r, np.float64),
            f(self.nb_gm, np.float64).reshape(-1, self.n),
            f(self.nb_eps2, np.float64),
        )


# -- per-force adapters: exact class -> (the attributes it must have, how to add it) ------------
Adder = Callable[[ForceProgram, Force, System], None]


def _add_gravity(p: ForceProgram, f: Force, system: System) -> None:
    assert isinstance(f, UniformGravity)
    if f.idx is not None:  # a field on selected particles only: not a kernel of its own (yet)
        raise Unsupported("a particle selection has no compiled kernel yet")
    g = np.asarray(f.g, dtype=np.float64)
    # the force precomputes m g; accept it only if it is exactly that for this system's masses
    if g.shape != (p.d,) or not np.array_equal(f.mg, g[:, None] * system.m[None, :]):
        raise Unsupported("its precomputed m g does not match the masses")
    p.g = p.g + g


def _add_drag(p: ForceProgram, f: Force, system: System) -> None:
    assert isinstance(f, LinearDrag)
    if f.idx is not None:
        raise Unsupported("a particle selection has no compiled kernel yet")
    p.drag += float(f.k)


def _add_anchor(p: ForceProgram, f: Force, system: System) -> None:
    assert isinstance(f, Anchor)
    pt = np.asarray(f.point, dtype=np.float64).reshape(p.d)
    k, c, r = float(f.k), float(f.c), float(f.r)
    if f.idx is None:
        p.an_pt = np.vstack([p.an_pt.reshape(-1, p.d), pt[None, :]])
        p.an_k, p.an_c, p.an_r = (
            np.append(a, v) for a, v in ((p.an_k, k), (p.an_c, c), (p.an_r, r))
        )
        return
    idx = np.asarray(f.idx, dtype=np.int64)
    e = len(idx)
    p.ai_p = np.concatenate([p.ai_p, idx])
    p.ai_pt = np.vstack([p.ai_pt.reshape(-1, p.d), np.tile(pt, (e, 1))])
    p.ai_k = np.concatenate([p.ai_k, np.full(e, k)])
    p.ai_c = np.concatenate([p.ai_c, np.full(e, c)])
    p.ai_r = np.concatenate([p.ai_r, np.full(e, r)])


def _add_springs(p: ForceProgram, f: Force, system: System) -> None:
    assert isinstance(f, DampedSprings)
    count = len(f.i)
    # the reference adds the damping term only when the force is velocity dependent
    c = np.asarray(f.c, float) if f.velocity_dependent else np.zeros(count)
    p.sp_i = np.concatenate([p.sp_i, np.asarray(f.i, np.int64)])
    p.sp_j = np.concatenate([p.sp_j, np.asarray(f.j, np.int64)])
    p.sp_k = np.concatenate([p.sp_k, np.broadcast_to(np.asarray(f.k, float), (count,))])
    p.sp_c = np.concatenate([p.sp_c, np.broadcast_to(c, (count,))])
    p.sp_r = np.concatenate([p.sp_r, np.broadcast_to(np.asarray(f.r, float), (count,))])


def _add_nbody(p: ForceProgram, f: Force, system: System) -> None:
    assert isinstance(f, NBodyGravity)
    # mutual gravity of all pairs only (no ``particles:`` / ``sources:`` selection)
    if f.kernel.receivers is not None or f.kernel.sources is not None:
        raise Unsupported("particles: / sources: selections have no compiled kernel yet")
    m = np.asarray(f.m, dtype=np.float64)
    if m.shape != (p.n,):
        raise Unsupported("its masses do not match the system")
    p.nb_gm = np.vstack([p.nb_gm.reshape(-1, p.n), (f.G * m)[None, :]])
    p.nb_eps2 = np.append(p.nb_eps2, float(f.eps2))


ADAPTERS: dict[type, tuple[frozenset[str], Adder]] = {
    UniformGravity: (frozenset({"g", "idx", "mg"}), _add_gravity),
    LinearDrag: (frozenset({"k", "idx"}), _add_drag),
    Anchor: (frozenset({"idx", "sel", "point", "k", "c", "r", "velocity_dependent"}), _add_anchor),
    DampedSprings: (frozenset({"i", "j", "k", "c", "r", "velocity_dependent"}), _add_springs),
    NBodyGravity: (frozenset({"G", "eps2", "m", "kernel"}), _add_nbody),
}


def supported(force: Force) -> bool:
    """True when ``force`` has a compiled kernel: its exact class is known and it carries exactly
    the parameter attributes that kernel reads (nothing more, nothing less)."""
    entry = ADAPTERS.get(type(force))
    return entry is not None and set(vars(force)) == entry[0]


def program_for(system: System) -> ForceProgram:
    """The compiled form of ``system``'s forces; :class:`Unsupported` (with the force and the
    reason) when one has no kernel (decided per force, see :func:`supported`)."""
    for i, f in enumerate(system.forces):
        if not supported(f):
            raise Unsupported(f"forces[{i}] ({f.kind}) has no compiled kernel yet")
    prog = ForceProgram(d=system.d, n=system.n, g=np.zeros(system.d))
    for i, f in enumerate(system.forces):
        try:
            ADAPTERS[type(f)][1](prog, f, system)
        except Unsupported as exc:
            raise Unsupported(f"forces[{i}] ({f.kind}): {exc}") from None
    return prog


def force_program(system: System) -> ForceProgram | None:
    """:func:`program_for`, or None when the system has post-step effects or no compiled form."""
    if system.post_step:
        return None
    try:
        return program_for(system)
    except Unsupported:
        return None
