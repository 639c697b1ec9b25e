"""Butcher tableaux with exact rational coefficients that check themselves when built.

An explicit s-stage Runge–Kutta method (Hairer, Nørsett & Wanner, *Solving ODEs I*, II.1):

    k_i = f(t + c_i h, y + h sum_{j<i} a_ij k_j),    y_{n+1} = y_n + h sum_i b_i k_i

A tableau verifies on construction that it is explicit, that c_i = sum_j a_ij, and the
order conditions (rooted trees) up to its declared order (implemented up to order 5), so a
typo in a coefficient fails at import, not in a long run.

An :class:`EmbeddedPair` adds a second weight vector ``b_hat`` (and optionally a third, ``b_low``)
on one tableau, for the error estimate of adaptive step size (:mod:`particlesim.solvers.adaptive`).
The types live here; the coefficients of the shipped methods in
:mod:`particlesim.solvers.coefficients`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property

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

    @cached_property
    def float_terms(
        self,
    ) -> tuple[list[float], list[list[tuple[int, float]]], list[tuple[int, float]]]:
        """The nonzero coefficients as floats, in the order the steppers add them: (c, a rows
        as [(j, a_ij)], b as [(j, b_j)]). Cached: every stepper of this tableau, numpy or
        compiled, takes them from here."""
        return (
            [float(ci) for ci in self.c],
            [
                [(j, float(aij)) for j, aij in enumerate(row[:i]) if aij != 0]
                for i, row in enumerate(self.a)
            ],
            [(j, float(bj)) for j, bj in enumerate(self.b) if bj != 0],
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


# -- order conditions of any order: all rooted trees --------------------------------------------
Tree = tuple  # a rooted tree: the (canonically sorted) tuple of its root's subtrees; () = a node

_TREES: dict[int, list[Tree]] = {1: [()]}


def _tree_key(t: Tree) -> tuple:
    return (tree_order(t), tuple(_tree_key(u) for u in t))


def tree_order(t: Tree) -> int:
    """Number of nodes of the rooted tree ``t``."""
    return 1 + sum(tree_order(u) for u in t)


def tree_density(t: Tree) -> int:
    """gamma(t) = |t| prod gamma(subtrees): the condition for ``t`` is b . Phi(t) = 1/gamma(t)."""
    g = tree_order(t)
    for u in t:
        g *= tree_density(u)
    return g


def _forests(total: int, bound: tuple | None) -> list[tuple[Tree, ...]]:
    """Multisets of trees of ``total`` nodes, each tree's key <= bound, in non-increasing order."""
    if total == 0:
        return [()]
    out: list[tuple[Tree, ...]] = []
    for k in range(1, total + 1):
        for t in rooted_trees(k):
            key = _tree_key(t)
            if bound is not None and key > bound:
                continue
            for rest in _forests(total - k, key):
                out.append((t, *rest))
    return out


def rooted_trees(order: int) -> list[Tree]:
    """All rooted trees with ``order`` nodes (1, 1, 2, 4, 9, 20, 48, 115, 286 for orders 1-9);
    each is one order condition (Butcher; Hairer, Nørsett & Wanner, *Solving ODEs I*, II.2)."""
    if order < 1:
        raise ValueError("trees have at least one node")
    if order not in _TREES:
        _TREES[order] = [tuple(f) for f in _forests(order - 1, None)]
    return _TREES[order]


def order_residuals(a: Sequence[Sequence], b: Sequence, order: int) -> list[tuple[Tree, object]]:
    """b . Phi(t) - 1/gamma(t) for every rooted tree t of 1 .. ``order`` nodes.

    Generic in the number type: exact with :class:`~fractions.Fraction` entries (a decimal
    coefficient given as a string is exact as a Fraction too), fast with floats. Phi(t) is the
    stage vector prod_u (A Phi(u)) over the subtrees u (Phi(node) = 1), so the row sums of A play
    the role of c; check c = A 1 separately.
    """
    exact = isinstance(b[0], Fraction)
    dtype = object if exact else np.float64
    A = np.array([list(row) for row in a], dtype=dtype)
    w = np.array(list(b), dtype=dtype)
    one = Fraction(1) if exact else 1.0
    phi: dict[Tree, np.ndarray] = {(): np.array([one] * len(w), dtype=dtype)}
    a_phi: dict[Tree, np.ndarray] = {}
    out: list[tuple[Tree, object]] = []
    for p in range(1, order + 1):
        for t in rooted_trees(p):
            if t not in phi:
                v = np.array([one] * len(w), dtype=dtype)
                for u in t:
                    if u not in a_phi:
                        a_phi[u] = A.dot(phi[u])
                    v = v * a_phi[u]
                phi[t] = v
            value = w.dot(phi[t])
            out.append(
                (t, value - (Fraction(1, tree_density(t)) if exact else 1.0 / tree_density(t)))
            )
    return out


def max_order_residual(a: Sequence[Sequence], b: Sequence, order: int) -> float:
    """max |b . Phi(t) - 1/gamma(t)| over the trees of 1 .. ``order`` nodes (see above)."""
    return max(abs(float(r)) for _, r in order_residuals(a, b, order))  # type: ignore[arg-type]


# -- embedded pairs: two weight vectors on one tableau (adaptive step size) ------------------
@dataclass(frozen=True)
class EmbeddedPair:
    """An embedded explicit RK pair: ``tableau`` (a, c, b: order p) and ``b_hat`` (order q);
    optionally a second embedded solution ``b_low`` (order ``low_order``) for the combined
    estimator of DOP853 (see the module docstring)."""

    tableau: ButcherTableau
    b_hat: tuple[Fraction, ...]
    error_order: int  # q
    source: str = ""
    b_low: tuple[Fraction, ...] = ()
    low_order: int = 0

    @classmethod
    def from_rows(
        cls,
        name: str,
        order: int,
        error_order: int,
        a: Sequence[Sequence[Number | str]],
        b: Sequence[Number | str],
        b_hat: Sequence[Number | str],
        c: Sequence[Number | str],
        source: str = "",
        check: bool = True,
        b_low: Sequence[Number | str] = (),
        low_order: int = 0,
        tolerance: float | None = None,
    ) -> EmbeddedPair:
        """Build and check a pair. ``check``: the exact checks (shape, explicitness, c = row
        sums, order conditions up to 5). ``tolerance``: for coefficients published as decimals,
        instead check c = row sums and ALL order conditions of b (order p), b_hat (q) and b_low
        (q3) in float64 to within ``tolerance`` (then ``check`` must be False)."""
        if tolerance is not None and check:
            raise ValueError(f"{name}: give either exact checks or a tolerance, not both")
        # the tableau checks shape, explicitness and c = row sums; order conditions up to 5 here
        tab = ButcherTableau.from_rows(name, min(order, 5), a, b, c, source, check=check)
        if order > 5:
            tab = ButcherTableau(tab.name, order, tab.a, tab.b, tab.c, source, check=False)
        pair = cls(
            tab,
            tuple(Fraction(x) for x in b_hat),
            error_order,
            source,
            tuple(Fraction(x) for x in b_low),
            low_order,
        )
        if tolerance is not None:
            pair.check_numerically(tolerance)
        if check:
            if len(pair.b_hat) != tab.stages:
                raise ValueError(f"{name}: b_hat has {len(pair.b_hat)} entries, need {tab.stages}")
            for cond, value, required in order_conditions(
                tab.a, pair.b_hat, tab.c, min(error_order, 5)
            ):
                if value != required:
                    raise ValueError(
                        f"{name}: embedded order condition {cond} = {value}, needs {required}"
                    )
            if pair.b_hat == tab.b:
                raise ValueError(f"{name}: b_hat equals b, so there is no error estimate")
        return pair

    def check_numerically(self, tolerance: float) -> None:
        """Raise ValueError unless, in float64, the tableau is explicit with c = row sums and b,
        b_hat, b_low satisfy every rooted-tree order condition up to p, q, q3 within
        ``tolerance``."""
        tab, s = self.tableau, self.tableau.stages
        a = [[float(x) for x in row] for row in tab.a]
        if len(tab.c) != s or len(self.b_hat) != s or (self.b_low and len(self.b_low) != s):
            raise ValueError(f"{self.name}: inconsistent tableau sizes")
        for i in range(s):
            if any(a[i][j] != 0 for j in range(i, s)):
                raise ValueError(f"{self.name}: not explicit (a[{i}][j>={i}] must be 0)")
            if abs(sum(a[i]) - float(tab.c[i])) > tolerance * max(1.0, sum(map(abs, a[i]))):
                raise ValueError(f"{self.name}: c[{i}] = {float(tab.c[i])} but row sum differs")
        weights = [("b", tab.b, self.order), ("b_hat", self.b_hat, self.error_order)]
        if self.b_low:
            weights.append(("b_low", self.b_low, self.low_order))
        for label, w, p in weights:
            r = max_order_residual(a, [float(x) for x in w], p)
            if not r <= tolerance:
                raise ValueError(
                    f"{self.name}: {label} misses an order-{p} condition by {r:.3g} "
                    f"(tolerance {tolerance:g})"
                )
        if self.b_hat == tab.b or self.b_low == tab.b:
            raise ValueError(f"{self.name}: an embedded solution equals b: no error estimate")

    @cached_property
    def float_terms(
        self,
    ) -> tuple[
        list[float],
        list[list[tuple[int, float]]],
        list[tuple[int, float]],
        list[tuple[int, float]],
        list[tuple[int, float]],
    ]:
        """The nonzero coefficients as floats, in the order the steppers add them: (c, a rows
        as [(j, a_ij)], b as [(j, b_j)], e = b - b_hat, e_low = b - b_low (empty without
        b_low)). Cached: converting the Fractions would cost more than a short run."""
        tab = self.tableau

        def diff(w: tuple[Fraction, ...]) -> list[tuple[int, float]]:
            return [
                (j, float(bj - wj))
                for j, (bj, wj) in enumerate(zip(tab.b, w, strict=True))
                if bj != wj
            ]

        c, a, b = tab.float_terms
        return c, a, b, diff(self.b_hat), diff(self.b_low) if self.b_low else []

    @property
    def estimate_order(self) -> int:
        """The error estimate behaves like C h^(estimate_order + 1): min(p, q) for one
        embedded solution, min(p, 2q - q3) for the combined estimator (7 for DOP853)."""
        if self.b_low:
            return min(self.order, 2 * self.error_order - self.low_order)
        return min(self.order, self.error_order)

    @property
    def name(self) -> str:
        return self.tableau.name

    @property
    def order(self) -> int:
        return self.tableau.order

    @property
    def stages(self) -> int:
        return self.tableau.stages

    @property
    def fsal(self) -> bool:
        """Last stage evaluated at the new solution: row s of a equals b and c_s = 1."""
        t = self.tableau
        return t.a[-1][:-1] == t.b[:-1] and t.b[-1] == 0 and t.c[-1] == 1

    @property
    def evals_per_step(self) -> int:
        """Derivative evaluations per accepted step (without rejections)."""
        return self.stages - 1 if self.fsal else self.stages
