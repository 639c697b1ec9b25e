"""Butcher tableaux with exact rational coefficients that check themselves when built.

An explicit s-stage Runge–Kutta method (Hairer, Nørsett & Wanner, *Solving ODEs I*, II.1):

    k_i = f(t + c_i h, y + h sum_{j<i} a_ij k_j),    y_{n+1} = y_n + h sum_i b_i k_i

A tableau verifies on construction that it is explicit, that c_i = sum_j a_ij, and the
order conditions (rooted trees) up to its declared order (implemented up to order 5), so a
typo in a coefficient fails at import, not in a long run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

Number = Fraction | int


def _frac(x: Number | str) -> Fraction:
    return Fraction(x)


def _dot(u: Sequence[Fraction], w: Sequence[Fraction]) -> Fraction:
    return sum((a * b for a, b in zip(u, w, strict=True)), Fraction(0))


def _matvec(A: Sequence[Sequence[Fraction]], w: Sequence[Fraction]) -> list[Fraction]:
    return [_dot(row, w) for row in A]


def _mul(u: Sequence[Fraction], w: Sequence[Fraction]) -> list[Fraction]:
    return [a * b for a, b in zip(u, w, strict=True)]


def order_conditions(
    A: Sequence[Sequence[Fraction]], b: Sequence[Fraction], c: Sequence[Fraction], order: int
) -> list[tuple[str, Fraction, Fraction]]:
    """Each rooted-tree condition up to ``order`` (at most 5): (name, value, required)."""
    one = [Fraction(1)] * len(b)
    c2, c3 = _mul(c, c), _mul(_mul(c, c), c)
    Ac = _matvec(A, c)
    conds: list[tuple[str, Sequence[Fraction], Fraction]] = [("b.1", one, Fraction(1))]
    if order >= 2:
        conds.append(("b.c", c, Fraction(1, 2)))
    if order >= 3:
        conds += [("b.c^2", c2, Fraction(1, 3)), ("b.Ac", Ac, Fraction(1, 6))]
    if order >= 4:
        conds += [
            ("b.c^3", c3, Fraction(1, 4)),
            ("b.(c*Ac)", _mul(c, Ac), Fraction(1, 8)),
            ("b.Ac^2", _matvec(A, c2), Fraction(1, 12)),
            ("b.AAc", _matvec(A, Ac), Fraction(1, 24)),
        ]
    if order >= 5:
        Ac2 = _matvec(A, c2)
        AAc = _matvec(A, Ac)
        conds += [
            ("b.c^4", _mul(c3, c), Fraction(1, 5)),
            ("b.(c^2*Ac)", _mul(c2, Ac), Fraction(1, 10)),
            ("b.(Ac*Ac)", _mul(Ac, Ac), Fraction(1, 20)),
            ("b.(c*Ac^2)", _mul(c, Ac2), Fraction(1, 15)),
            ("b.(c*AAc)", _mul(c, AAc), Fraction(1, 30)),
            ("b.Ac^3", _matvec(A, c3), Fraction(1, 20)),
            ("b.A(c*Ac)", _matvec(A, _mul(c, Ac)), Fraction(1, 40)),
            ("b.AAc^2", _matvec(A, Ac2), Fraction(1, 60)),
            ("b.AAAc", _matvec(A, AAc), Fraction(1, 120)),
        ]
    if order > 5:
        raise ValueError("order conditions are implemented up to order 5")
    return [(name, _dot(b, vec), req) for name, vec, req in conds]


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit RK method: ``a`` (s x s, strictly lower), ``b`` (s,), ``c`` (s,), exact."""

    name: str
    order: int
    a: tuple[tuple[Fraction, ...], ...]
    b: tuple[Fraction, ...]
    c: tuple[Fraction, ...]
    source: str = ""
    check: bool = True

    @classmethod
    def from_rows(
        cls,
        name: str,
        order: int,
        a: Sequence[Sequence[Number | str]],
        b: Sequence[Number | str],
        c: Sequence[Number | str],
        source: str = "",
        check: bool = True,
    ) -> ButcherTableau:
        s = len(b)
        rows = tuple(
            tuple(_frac(a[i][j]) if j < len(a[i]) else Fraction(0) for j in range(s))
            for i in range(s)
        )
        return cls(
            name, order, rows, tuple(_frac(x) for x in b), tuple(_frac(x) for x in c), source, check
        )

    def __post_init__(self) -> None:
        if not self.check:
            return
        s = len(self.b)
        if len(self.a) != s or len(self.c) != s or any(len(r) != s for r in self.a):
            raise ValueError(f"{self.name}: inconsistent tableau sizes")
        for i in range(s):
            if any(self.a[i][j] != 0 for j in range(i, s)):
                raise ValueError(f"{self.name}: not explicit (a[{i}][j>={i}] must be 0)")
            if sum(self.a[i]) != self.c[i]:
                raise ValueError(
                    f"{self.name}: c[{i}] = {self.c[i]} but row sum is {sum(self.a[i])}"
                )
        for cond, value, required in order_conditions(self.a, self.b, self.c, self.order):
            if value != required:
                raise ValueError(
                    f"{self.name}: order condition {cond} = {value}, needs {required} for order {self.order}"
                )

    @property
    def stages(self) -> int:
        return len(self.b)

    def stability_polynomial(self) -> np.ndarray:
        """Coefficients (lowest first) of R(z) = 1 + z b.(I - zA)^-1 1 for explicit A."""
        s = self.stages
        A = np.array(self.a, dtype=float)
        b = np.array(self.b, dtype=float)
        coeffs = [1.0]
        v = np.ones(s)
        for _ in range(s):
            coeffs.append(float(b @ v))
            v = A @ v
        return np.array(coeffs)

    def imaginary_stability_limit(self) -> float:
        """Largest y with |R(i w)| <= 1 for all 0 <= w <= y: 0 if none, inf if unbounded.

        Exact up to root finding: P(y) = |R(i y)|^2 - 1 is a real polynomial; the limit is 0 when
        its lowest non-vanishing coefficient is positive (Euler, explicit midpoint: unstable for
        every h on an undamped oscillator), else its smallest positive real root
        (rk4: 2 sqrt 2, rk3: sqrt 3).
        """
        c = self.stability_polynomial()
        r = np.array([c[j] * (1j**j) for j in range(len(c))])  # R(i y) as a polynomial in y
        P = np.polynomial.polynomial.polymul(r, np.conj(r)).real
        P[0] -= 1.0
        scale = np.max(np.abs(P))
        P[np.abs(P) < 1e-13 * scale] = 0.0
        nonzero = np.flatnonzero(P)
        if len(nonzero) == 0:
            return float("inf")
        if P[nonzero[0]] > 0:
            return 0.0
        roots = np.polynomial.polynomial.polyroots(P[nonzero[0] :])
        positive = [z.real for z in roots if abs(z.imag) < 1e-9 and z.real > 1e-12]
        return float(min(positive)) if positive else float("inf")


# -- the classic methods ------------------------------------------------------------------------
EULER = ButcherTableau.from_rows(
    "euler", 1, [[]], [1], [0], source="Euler (1768); explicit Euler, 1 stage"
)
MIDPOINT = ButcherTableau.from_rows(
    "midpoint",
    2,
    [[], ["1/2"]],
    [0, 1],
    [0, "1/2"],
    source="explicit midpoint rule (Runge 1895), 2 stages",
)
RK3 = ButcherTableau.from_rows(
    "rk3",
    3,
    [[], ["1/2"], [-1, 2]],
    ["1/6", "2/3", "1/6"],
    [0, "1/2", 1],
    source="Kutta (1901) third order: k3 at y - h k1 + 2 h k2; Hairer-Norsett-Wanner Table II.1.1",
)
RK4 = ButcherTableau.from_rows(
    "rk4",
    4,
    [[], ["1/2"], [0, "1/2"], [0, 0, 1]],
    ["1/6", "1/3", "1/3", "1/6"],
    [0, "1/2", "1/2", 1],
    source="classic Runge-Kutta (Kutta 1901), 4 stages",
)
