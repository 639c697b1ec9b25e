"""The force contract.

A force term adds its contribution into a force accumulator. All arrays are coordinate-major:
``x``, ``v`` and ``F`` have shape ``(d, n)`` (see :mod:`particlesim.state`). A force declares

* ``velocity_dependent``: whether F depends on v (symplectic solvers refuse such scenes);
* ``has_potential``: whether it has a potential energy U(x) with F_conservative = -grad U
  (a damped spring has one for its elastic part; its damping is the non-conservative rest).

Each force type has a pydantic ``Params`` model (its scene keys, with ``type`` as the
discriminator) whose ``build`` makes the force for a given scene. A force is built only when
the scene lists it; nothing else is constructed or evaluated.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from particlesim.config.strict import StrictModel
from particlesim.drawing import Drawable
from particlesim.laws import Law
from particlesim.selection import Selection
from particlesim.state import FloatArray

FD_STEP = float(np.finfo(np.float64).eps) ** (1 / 3)  # central differences: balances h^2 and eps/h


@dataclass(frozen=True)
class BuildContext:
    """What a force builder may know about the scene: sizes, masses, initial state."""

    n: int
    d: int
    m: FloatArray  # (n,)
    x0: FloatArray  # (d, n) initial positions
    v0: FloatArray  # (d, n) initial velocities
    q: FloatArray | None = None  # (n,) charges (C); None: every particle neutral
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # name -> particle indices
    lattices: dict[str, Any] = field(default_factory=dict)  # name -> particlesim.lattice.Lattice
    fixed: np.ndarray | None = None  # (n,) bool: pinned particles; None: none pinned

    def charges(self) -> FloatArray:
        """Charges (n,) in coulombs (zeros when the scene gives none)."""
        return np.zeros(self.n) if self.q is None else self.q


class Force(ABC):
    """One physical law, evaluated over the particles it names."""

    kind: ClassVar[str]
    velocity_dependent: ClassVar[bool] = False
    has_potential: ClassVar[bool] = False
    # U linear in x (a uniform field): a collider's first-order estimate of the potential
    # energy its correction changes is then exact (see System.after_step)
    linear_potential: ClassVar[bool] = False

    @abstractmethod
    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        """Add this force, shape ``(d, n)`` in newtons, into ``F`` in place."""

    def potential(self, x: FloatArray) -> float:
        """Potential energy U(x) in joules (only where ``has_potential``)."""
        raise NotImplementedError(f"{self.kind} has no potential energy")

    def max_frequency(self, m: FloatArray) -> float:
        """Largest natural angular frequency this force imposes (rad/s); 0 if none/unknown."""
        return 0.0

    def max_damping_rate(self, m: FloatArray) -> float:
        """Largest damping rate gamma (1/s) of the linearized velocity terms, -df/dv / m (a bound).

        Used by the stability diagnosis with :meth:`max_frequency`: the stiffest mode is taken
        as x'' = -omega^2 x - gamma x'. 0 for forces that do not depend on velocity.
        """
        return 0.0

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """Add the Jacobian–vector product (dF/dx) dx + (dF/dv) dv, shape (d, n) in N, into out.

        Implicit solvers call this. The default is a central finite difference of
        :meth:`accumulate` (two force evaluations, error O(eps^(2/3)) relative), so every force
        works with them; forces override it with the analytic product where they can.
        """
        scale = max(float(np.max(np.abs(dx), initial=0.0)), float(np.max(np.abs(dv), initial=0.0)))
        if scale == 0.0:
            return
        size = max(
            1.0, float(np.max(np.abs(x), initial=0.0)), float(np.max(np.abs(v), initial=0.0))
        )
        eps = FD_STEP * size / scale
        plus = np.zeros_like(out)
        minus = np.zeros_like(out)
        self.accumulate(x + eps * dx, v + eps * dv, plus)
        self.accumulate(x - eps * dx, v - eps * dv, minus)
        plus -= minus
        out += plus / (2 * eps)

    @property
    def dissipative(self) -> bool:
        """Whether this force does non-conservative work (no potential, or velocity-dependent)."""
        return self.velocity_dependent or not self.has_potential

    def accumulate_power(self, x: FloatArray, v: FloatArray, F: FloatArray) -> float:
        """Add the force into ``F`` like :meth:`accumulate`; return its non-conservative power (W).

        The power is sum_i F_nc,i . v_i over the particles, where F_nc is the part of the force
        without a potential. The default is right for forces without a potential (all of F is
        non-conservative); a force with a potential *and* a velocity-dependent part (damping)
        overrides it to return the power of that part only.
        """
        if self.has_potential and self.velocity_dependent:
            raise NotImplementedError(f"{self.kind} must report the power of its damping part")
        own = getattr(self, "_power_scratch", None)
        if own is None or own.shape != F.shape:
            own = np.empty_like(F)
            self._power_scratch = own
        own.fill(0.0)
        self.accumulate(x, v, own)
        F += own
        return 0.0 if self.has_potential else float(np.einsum("dn,dn->", own, v))

    def cost_class(self, n: int) -> str:
        """How the cost of one evaluation grows (for ``particlesim explain``)."""
        return "O(n)"

    def law(self) -> Law | None:
        """The compiled form of this force (:mod:`particlesim.laws`), or None when it has none
        (the compiled engine then runs the scene on numpy and says why)."""
        return None

    def definite_jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """Like :meth:`jvp`, with a symmetric negative semi-definite approximation of dF/dx.

        Implicit solvers fall back to it when conjugate gradients meet a Jacobian that is not
        definite (a compressed spring's transverse stiffness is negative). The default is the
        exact product; springs and anchors clamp their transverse stiffness at 0 and drop the
        non-symmetric position derivative of their damping (Baraff & Witkin 1998, sec. 5;
        Choi & Ko, SIGGRAPH 2002, sec. 4).
        """
        self.jvp(x, v, dx, dv, out)

    def force(self, x: FloatArray, v: FloatArray) -> FloatArray:
        """Convenience: this force alone, shape ``(d, n)``."""
        F = np.zeros_like(x)
        self.accumulate(x, v, F)
        return F


class LinearizedForce(Force):
    """A force with an analytic Jacobian–vector product written once, in :meth:`_jvp`.

    :meth:`jvp` is ``_jvp(..., definite=False)`` (the exact product) and :meth:`definite_jvp`
    is ``_jvp(..., definite=True)`` (the force's symmetric negative semi-definite
    approximation), so the two share their geometry and cannot drift apart. Forces without an
    analytic product derive from :class:`Force` and keep its finite-difference :meth:`jvp`.
    """

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        self._jvp(x, v, dx, dv, out, definite=False)

    def definite_jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        self._jvp(x, v, dx, dv, out, definite=True)

    @abstractmethod
    def _jvp(
        self,
        x: FloatArray,
        v: FloatArray,
        dx: FloatArray,
        dv: FloatArray,
        out: FloatArray,
        definite: bool,
    ) -> None:
        """Add (dF/dx) dx + (dF/dv) dv, (d, n) in N, into ``out``; ``definite``: the
        approximation of :meth:`Force.definite_jvp`."""


class ForceParams(StrictModel):
    """Base of every force's scene keys (unknown keys, ``.nan``/``.inf`` are errors)."""

    type: str

    def build(self, ctx: BuildContext) -> Force:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- what a force tells the rest of particlesim about itself ----------------------------
    # Read through the registry (FORCE_PARAMS), never by name: the README's forces table
    # (``readme``: its "keys", "law", "potential" and "velocity_dependent" cells), the
    # registry-walking tests (``example``: a valid entry for the 2-D, three-particle scene of
    # particlesim.registry.EXAMPLE_SCENE), ``particlesim explain`` (:meth:`acts_on`) and
    # ``particlesim animate`` (:meth:`drawing`). A force that declares no ``readme`` or
    # ``example`` fails the tests.
    readme: ClassVar[dict[str, str]] = {}
    example: ClassVar[dict[str, Any]] = {}

    def acts_on(self, who: Callable[[Selection], str], ctx: BuildContext) -> str:
        """The "acts on" column of ``explain``; ``who`` renders a ``particles:`` selection
        ("all 3", "group 'g' (2)", "[0, 1] (2)")."""
        return who(getattr(self, "particles", None))

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        """What ``particlesim animate`` draws for it (:mod:`particlesim.drawing`); none."""
        return []

    def describe(self) -> dict[str, Any]:
        return self.model_dump()
