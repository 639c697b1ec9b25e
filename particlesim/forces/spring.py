"""Damped springs between particle pairs, in the Witkin–Baraff form.

For a pair (a, b) with l = x_a - x_b, |l| its length, r the rest length:

    F_a = -[k (|l| - r) + c (l_dot . l) / |l|] l / |l|,    F_b = -F_a

(Witkin & Baraff, *Physically Based Modeling*, SIGGRAPH course notes, "Particle System
Dynamics", damped spring). Elastic potential U = k/2 (|l| - r)^2 per pair.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from particlesim.config.errors import ParamError
from particlesim.config.strict import StrictModel
from particlesim.drawing import Drawable, Links
from particlesim.forces.base import BuildContext, Force, ForceParams, LinearizedForce
from particlesim.laws import ArrayLaw
from particlesim.selection import Selection, per_item
from particlesim.state import FloatArray


def springs_force(x, v, F, si, sj, k, c, r, damped):
    """The law on whole (d, n) arrays: adds each pair's F_a = f, F_b = -f into F, pair by pair
    in order; returns the damping power -sum c (l_dot . l/|l|)^2 (W), 0 unless ``damped``.
    Straight-line code in three components (the missing ones 0): with loops over d a spring
    of benchmarks/effects_cost.py's chain cost 46 ns a particle-evaluation, 33 ns so."""
    d = x.shape[0]
    power = 0.0
    for s in range(si.shape[0]):
        i = si[s]
        j = sj[s]
        l0 = x[0, i] - x[0, j]
        l1 = x[1, i] - x[1, j] if d > 1 else 0.0
        l2 = x[2, i] - x[2, j] if d > 2 else 0.0
        dist = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        safe = dist if dist > 0 else 1.0
        mag = k[s] * (dist - r[s])
        if damped:
            w0 = v[0, i] - v[0, j]
            w1 = v[1, i] - v[1, j] if d > 1 else 0.0
            w2 = v[2, i] - v[2, j] if d > 2 else 0.0
            rate = (w0 * l0 + w1 * l1 + w2 * l2) / safe
            mag = mag + c[s] * rate
            power -= c[s] * rate * rate
        w = -(mag / safe)
        F[0, i] += w * l0
        F[0, j] -= w * l0
        if d > 1:
            F[1, i] += w * l1
            F[1, j] -= w * l1
        if d > 2:
            F[2, i] += w * l2
            F[2, j] -= w * l2
    return power


def springs_potential(x, si, sj, k, c, r, damped):
    """U = sum k/2 (|l| - r)^2 (J)."""
    d = x.shape[0]
    u = 0.0
    for s in range(si.shape[0]):
        i = si[s]
        j = sj[s]
        l0 = x[0, i] - x[0, j]
        l1 = x[1, i] - x[1, j] if d > 1 else 0.0
        l2 = x[2, i] - x[2, j] if d > 2 else 0.0
        e = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2) - r[s]
        u += 0.5 * k[s] * e * e
    return u


class DampedSprings(LinearizedForce):
    kind = "spring"
    has_potential = True

    def __init__(self, i: np.ndarray, j: np.ndarray, k: FloatArray, c: FloatArray, r: FloatArray):
        self.i, self.j = i, j  # (P,) particle indices
        self.k, self.c, self.r = k, c, r  # (P,) stiffness N/m, damping N s/m, rest length m
        self.velocity_dependent = bool(np.any(c != 0))  # type: ignore[misc]

    def _geometry(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        l = x[:, self.i] - x[:, self.j]  # (d, P)
        dist = np.sqrt(np.einsum("dp,dp->p", l, l))
        safe = np.where(dist > 0, dist, 1.0)
        return l, dist, safe

    def pair_forces(self, x: FloatArray, v: FloatArray) -> FloatArray:
        """Force on the first particle of each pair, shape (d, P)."""
        l, dist, safe = self._geometry(x)
        mag = self.k * (dist - self.r)
        if self.velocity_dependent:
            ldot = v[:, self.i] - v[:, self.j]
            mag = mag + self.c * np.einsum("dp,dp->p", ldot, l) / safe
        f: FloatArray = -(mag / safe) * l
        return f

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        f = self.pair_forces(x, v)
        for c in range(F.shape[0]):
            np.add.at(F[c], self.i, f[c])
            np.subtract.at(F[c], self.j, f[c])

    def _jvp(
        self,
        x: FloatArray,
        v: FloatArray,
        dx: FloatArray,
        dv: FloatArray,
        out: FloatArray,
        definite: bool,
    ) -> None:
        """Analytic (dF/dx) dx + (dF/dv) dv of the damped springs (Baraff & Witkin 1998, sec. 5).

        ``definite``: clamp the transverse stiffness 1 - r/|l| at 0 and drop the damping's
        position derivative (the last two terms), for :meth:`Force.definite_jvp`. With u = l/|l|, dl = dx_a - dx_b, dl_dot = dv_a - dv_b and du = (dl - u (u . dl))/|l|:
        df_a = -k [(1 - r/|l|) dl + (r/|l|) u (u . dl)]
               - c [u (u . dl_dot) + du (u . l_dot) + u (du . l_dot)],   df_b = -df_a.
        """
        l, dist, safe = self._geometry(x)
        u = l / safe
        dl = dx[:, self.i] - dx[:, self.j]
        u_dl = np.einsum("dp,dp->p", u, dl)
        ratio = self.r / safe
        transverse = np.maximum(1 - ratio, 0.0) if definite else 1 - ratio
        df = -self.k * (transverse * dl + (1 - transverse) * u * u_dl)
        if self.velocity_dependent:
            dldot = dv[:, self.i] - dv[:, self.j]
            df -= self.c * (u * np.einsum("dp,dp->p", u, dldot))
            if not definite:
                ldot = v[:, self.i] - v[:, self.j]
                du = (dl - u * u_dl) / safe
                df -= self.c * (
                    du * np.einsum("dp,dp->p", u, ldot) + u * np.einsum("dp,dp->p", du, ldot)
                )
        for c in range(out.shape[0]):
            np.add.at(out[c], self.i, df[c])
            np.subtract.at(out[c], self.j, df[c])

    def accumulate_power(self, x: FloatArray, v: FloatArray, F: FloatArray) -> float:
        """Adds the forces; returns the damping power -sum c (l_dot . l/|l|)^2 (W)."""
        self.accumulate(x, v, F)
        if not self.velocity_dependent:
            return 0.0
        l, _, safe = self._geometry(x)
        rate = np.einsum("dp,dp->p", v[:, self.i] - v[:, self.j], l) / safe
        return -float(np.sum(self.c * rate * rate))

    def cost_class(self, n: int) -> str:
        return f"O(pairs) = {len(self.i)}"

    def law(self) -> ArrayLaw:
        f = np.ascontiguousarray
        params = (
            f(self.i, np.int64),
            f(self.j, np.int64),
            f(np.broadcast_to(self.k, self.i.shape), np.float64),
            f(np.broadcast_to(self.c, self.i.shape), np.float64),
            f(np.broadcast_to(self.r, self.i.shape), np.float64),
            bool(self.velocity_dependent),
        )
        return ArrayLaw(springs_force, params, springs_potential)

    def potential(self, x: FloatArray) -> float:
        _, dist, _ = self._geometry(x)
        return float(0.5 * np.sum(self.k * (dist - self.r) ** 2))

    def _gershgorin(self, coef: FloatArray, m: FloatArray) -> float:
        """Upper bound on the largest eigenvalue of M^-1/2 C M^-1/2, C = sum_p coef_p u u^T.

        Written as B B^T with one column sqrt(coef_p) (e_i/sqrt(m_i) - e_j/sqrt(m_j)) per pair,
        the eigenvalue is that of the pair-space matrix B^T B, whose diagonal is coef_p / mu_p
        (mu_p the reduced mass) and whose off-diagonal entries couple pairs sharing a particle
        by sqrt(coef_p coef_q) / m_shared. Gershgorin's bound on B^T B is exact for one pair
        (coef/mu) and for a uniform chain gives 4 coef/m (the long-chain limit).
        """
        if not len(self.i):
            return 0.0
        mi, mj = m[self.i], m[self.j]
        root = np.sqrt(coef)
        node = np.bincount(self.i, root, len(m)) + np.bincount(self.j, root, len(m))
        row = coef * (1 / mi + 1 / mj) + root * (
            (node[self.i] - root) / mi + (node[self.j] - root) / mj
        )
        return float(np.max(row))

    def max_frequency(self, m: FloatArray) -> float:
        """Upper bound on sqrt(eig(M^-1/2 K M^-1/2)) of the linearized springs (see _gershgorin).

        Exact for one pair (sqrt(k/mu), mu the reduced mass); 2 sqrt(k/m) for a uniform chain.
        """
        return float(np.sqrt(self._gershgorin(self.k, m)))

    def max_damping_rate(self, m: FloatArray) -> float:
        """Gershgorin bound on eig(M^-1/2 C M^-1/2) of the spring dampers (1/s)."""
        return self._gershgorin(self.c, m) if self.velocity_dependent else 0.0


class SpringTopology(StrictModel):
    """``{lattice: cloth, links: [structural, shear, bending]}``: springs along a lattice."""

    lattice: str
    links: list[Literal["structural", "shear", "bending"]] = Field(min_length=1)


class SpringParams(ForceParams):
    """``{type: spring, pairs: [[0, 1], ...], k: 100, damping: 0.5, rest_length: 1.0}``.

    ``k``, ``damping`` and ``rest_length`` take one value or one per pair; ``rest_length``
    defaults to the initial distance of each pair.
    """

    type: Literal["spring"]
    pairs: list[tuple[int, int]] | None = Field(None, min_length=1)
    # instead of pairs: the links of a lattice particle entry (see particlesim.lattice)
    topology: SpringTopology | None = None
    k: float | list[float]
    damping: float | list[float] = 0.0
    rest_length: float | list[float] | None = None

    @field_validator("k", "damping", "rest_length")
    @classmethod
    def _non_negative(cls, v: float | list[float] | None) -> float | list[float] | None:
        vals = [] if v is None else ([v] if isinstance(v, (int, float)) else v)
        if any(x < 0 for x in vals):
            raise ValueError("must not be negative")
        return v

    @model_validator(mode="after")
    def _pairs_or_topology(self) -> SpringParams:
        if (self.pairs is None) == (self.topology is None):
            raise ValueError("give either pairs or topology (the links of a lattice), not both")
        return self

    def _pair_array(self, ctx: BuildContext) -> np.ndarray:
        if self.topology is not None:
            return _topology_pairs(self.topology, ctx)
        assert self.pairs is not None
        return np.asarray(self.pairs, dtype=np.int64).reshape(len(self.pairs), 2)

    def build(self, ctx: BuildContext) -> Force:
        ij = self._pair_array(ctx)
        p = len(ij)
        for q, (a, b) in enumerate(ij):
            for s, idx in enumerate((a, b)):
                if not 0 <= idx < ctx.n:
                    raise ParamError(
                        ("pairs", q, s),
                        f"particle index {int(idx)} out of range (scene has {ctx.n} particle{'s' if ctx.n != 1 else ''})",
                    )
            if a == b:
                raise ParamError(
                    ("pairs", q), f"a spring needs two different particles, got [{a}, {b}]"
                )
        k = per_item(self.k, p, "k")
        c = per_item(self.damping, p, "damping")
        r = per_item(self.rest_length, p, "rest_length")
        if r is None:
            d0 = ctx.x0[:, ij[:, 0]] - ctx.x0[:, ij[:, 1]]
            r = np.sqrt(np.sum(d0 * d0, axis=0))
        assert k is not None and c is not None
        return DampedSprings(ij[:, 0].copy(), ij[:, 1].copy(), k, c, r)

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`pairs: [[i, j], ..]` or `topology: {lattice: NAME, links: [structural, shear, bending]}` (the links of a `lattice:` entry), `k`, `damping` (default 0), `rest_length` (default: initial distance); each of `k`, `damping`, `rest_length` one value or one per pair",
        "law": "Witkin–Baraff damped spring: F_i = −[k(‖l‖ − r) + c (l̇·l)/‖l‖] l/‖l‖, F_j = −F_i, l = x_i − x_j",
        "potential": "k/2 (‖l‖ − r)²",
        "velocity_dependent": "when `damping` ≠ 0",
    }
    example: ClassVar[dict[str, Any]] = {
        "type": "spring",
        "pairs": [[0, 1], [1, 2]],
        "k": 10.0,
        "damping": 0.1,
    }

    def acts_on(self, who: Callable[[Selection], str], ctx: BuildContext) -> str:
        if self.topology is not None:
            links = "+".join(self.topology.links)
            return (
                f"{len(self._pair_array(ctx))} pairs ({links} of lattice {self.topology.lattice!r})"
            )
        return f"{len(self._pair_array(ctx))} pairs"

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        pairs = self._pair_array(ctx)
        return [Links(tuple((int(i), int(j)) for i, j in pairs), bonds="springs")]


def _topology_pairs(topology: SpringTopology, ctx: BuildContext) -> np.ndarray:
    """The (P, 2) particle pairs a spring ``topology:`` names (ParamError located under it)."""
    lattice = ctx.lattices.get(topology.lattice)
    if lattice is None:
        known = ", ".join(sorted(ctx.lattices)) or "none in this scene"
        raise ParamError(
            ("topology", "lattice"), f"unknown lattice {topology.lattice!r} (lattices: {known})"
        )
    parts = []
    for q, kind in enumerate(topology.links):
        if kind in topology.links[:q]:
            raise ParamError(("topology", "links", q), f"{kind!r} is listed twice")
        try:
            parts.append(lattice.links(kind))
        except ValueError as exc:
            raise ParamError(("topology", "links", q), str(exc)) from None
    ij = np.concatenate(parts)
    if not len(ij):
        raise ParamError(("topology",), f"lattice {topology.lattice!r} has no such links")
    return ij
