"""Constants of the 15th-order Gauss–Radau integrator (IAS15), checked at import.

Everston's RADAU scheme as made into IAS15 by Rein & Spiegel (2015, MNRAS 446, 1424, section 2
and appendix): within a step of length dt the acceleration is a polynomial of degree 7 in the
step fraction h in [0, 1],

    a(h) = a0 + b0 h + b1 h^2 + ... + b6 h^7                                   (power form)
         = a0 + g0 h + g1 h (h - h1) + ... + g6 h (h - h1) ... (h - h6)        (Newton form)

collocated at the eight Gauss–Radau spacings h0 = 0 < h1 < ... < h7 < 1, the nodes of the
8-point Radau quadrature on [0, 1] that includes the left end. They are the roots of
(P_7 + P_8)(2h - 1) (Legendre polynomials P_k; the sum vanishes at s = -1 since
P_k(-1) = (-1)^k), so the quadrature, and the integrator at convergence, is exact for
polynomials of degree 2 * 8 - 2 = 14: order 15 (Hairer, Nørsett & Wanner, *Solving ODEs I*,
II.7; Everhart 1985, in *Dynamics of Comets*, p. 185).

Tables (decimal values as published by Rein & Spiegel and in REBOUND's integrator_ias15.c;
indices zero-based here):

* ``H[i]``: the spacings h_i (H[0] = 0);
* ``C[k, j]`` (k < j, C[j, j] = 1): b_k = sum_j C[k, j] g_j, i.e. C[k, j] is the coefficient of
  h^k in (h - h1) ... (h - hj);
* ``D``: its inverse, g_k = sum_j D[k, j] b_j;
* ``W[i]``: the Radau quadrature weights on [0, 1] (sum 1), for integrating the dissipated power;
* ``RR[n, j] = h_n - h_j`` (j < n), the divided-difference denominators.

:func:`check` runs at import and recomputes everything from the Legendre polynomials in exact
rational arithmetic (each float spacing taken exactly as the rational it is): the spacings must
be the polynomial's roots to within a unit in the last place, C, D, W and RR must agree with
what those spacings give to round-off (2e-15 relative, entry by entry). A typo in any digit fails there.
"""

from __future__ import annotations

from fractions import Fraction
from math import comb

import numpy as np

ORDER = 15
NODES = 8  # h0 .. h7, h0 = 0

# Rein & Spiegel (2015), eq. (16) / REBOUND's h[]
_H = (
    "0.0",
    "0.0562625605369221464656521910318",
    "0.180240691736892364987579942780",
    "0.352624717113169637373907769648",
    "0.547153626330555383001448554766",
    "0.734210177215410531523210605558",
    "0.885320946839095768090359771030",
    "0.977520613561287501891174488626",
)
# C[k, j] for j = 1 .. 6 (the columns above the diagonal), column by column, rows k < j
_C = (
    "-0.0562625605369221464656522",
    "0.0101408028300636299864818",
    "-0.2365032522738145114532321",
    "-0.0035758977292516175949345",
    "0.0935376952594620658957485",
    "-0.5891279693869841488271399",
    "0.0019565654099472210769006",
    "-0.0547553868890686864408084",
    "0.4158812000823068616886219",
    "-1.1362815957175395318285885",
    "-0.0014365302363708915424460",
    "0.0421585277212687077072973",
    "-0.3600995965020568122897665",
    "1.2501507118406910258505441",
    "-1.8704917729329500633517991",
    "0.0012717903090268677492943",
    "-0.0387603579159067703699046",
    "0.3609622434528459832253398",
    "-1.4668842084004269643701553",
    "2.9061362593084293014237913",
    "-2.7558127197720458314421588",
)
# D[k, j], same layout
_D = (
    "0.0562625605369221464656522",
    "0.0031654757181708292499905",
    "0.2365032522738145114532321",
    "0.0001780977692217433881125",
    "0.0457929855060279188954539",
    "0.5891279693869841488271399",
    "0.0000100202365223291272096",
    "0.0084318571535257015445000",
    "0.2535340690545692665214616",
    "1.1362815957175395318285885",
    "0.0000005637641639318207610",
    "0.0015297840025004658189490",
    "0.0978342365324440053653648",
    "0.8752546646840910912297246",
    "1.8704917729329500633517991",
    "0.0000000317188154017613665",
    "0.0002762930909826476593130",
    "0.0360285539837364596003871",
    "0.5767330002770787313544596",
    "2.2485887607691597933926895",
    "2.7558127197720458314421588",
)
# Radau weights on [-1, 1] (REBOUND's w[], which sum to 2); halved below for [0, 1]
_W2 = (
    "0.03125",
    "0.185358154802979278540728972807180754479812609",
    "0.304130620646785128975743291458180383736715043",
    "0.376517545389118556572129261157225608762708603",
    "0.391572167452493593082499533303669362149363727",
    "0.347014795634501068709955597003528601733139176",
    "0.249647901329864963257869294715235590174262844",
    "0.114508814744257199342353731044292225247093225",
)


def _upper(flat: tuple[str, ...]) -> np.ndarray:
    """A unit upper-triangular 7 x 7 matrix from its strict upper part, column by column."""
    m = np.eye(NODES - 1)
    it = iter(flat)
    for j in range(1, NODES - 1):
        for k in range(j):
            m[k, j] = float(next(it))
    return m


H = np.array([float(x) for x in _H])  # (8,)
C = _upper(_C)  # (7, 7)
D = _upper(_D)  # (7, 7)
W = np.array([0.5 * float(x) for x in _W2])  # (8,), sum 1
# (8, 8): RR[n, j] = h_n - h_j, the float difference of the rounded spacings (off from the
# correctly rounded difference, REBOUND's rr[], by up to 3 units in the last place). Measured with
# the correctly rounded values instead (8 starts, epsilon 1e-9): Kepler e = 0.5 over 10^4 orbits
# 3.4e-14, energy growth exponent 0.66, against 2.4e-14 and 0.49 with these; Sun-Jupiter-Saturn
# over 10^5 orbits 4.2e-14 against 3.7e-14. So the float differences stay.
RR = H[:, None] - H[None, :]

# Taylor shift of the acceleration polynomial to the next step (Everhart's predictor): with
# q = dt_new / dt_old, e_k = q^(k+1) sum_{j >= k} binom(j + 1, k + 1) b_j
SHIFT = np.array([[comb(j + 1, k + 1) for j in range(NODES - 1)] for k in range(NODES - 1)], float)

# the series coefficients of x and v at the end of a step (h = 1), per b_k:
#   x1 = x0 + v0 dt + dt^2 (a0 / 2 + sum_k b_k / ((k + 2)(k + 3)))
#   v1 = v0 + dt (a0 + sum_k b_k / (k + 2))
X_END = np.array([1.0 / ((k + 2) * (k + 3)) for k in range(NODES - 1)])
V_END = np.array([1.0 / (k + 2) for k in range(NODES - 1)])
# the same as divisors: a step's end adds ((b_k / X_DIV[k]) dt) dt and (b_k / V_DIV[k]) dt, each
# quotient rounded once (as REBOUND). Multiplying by the rounded reciprocal 1/72 is off by the
# same relative amount in every step, a bias that grows the energy error faster than t^(1/2):
# Sun-Jupiter-Saturn over 10^5 orbits (8 starts, RMS, epsilon 1e-9) 1.0e-13 -> 3.7e-14, growth
# exponent 0.58 -> 0.55; REBOUND's IAS15 3.3e-14, 0.49 (benchmarks/bench_precision).
X_DIV = np.array([float((k + 2) * (k + 3)) for k in range(NODES - 1)])
V_DIV = np.array([float(k + 2) for k in range(NODES - 1)])


def _legendre(n: int) -> list[Fraction]:
    """Coefficients (ascending powers of s) of the Legendre polynomial P_n, exact."""
    p0, p1 = [Fraction(1)], [Fraction(0), Fraction(1)]
    if n == 0:
        return p0
    for k in range(1, n):  # (k + 1) P_{k+1} = (2k + 1) s P_k - k P_{k-1}
        nxt = [Fraction(0)] * (k + 2)
        for i, c in enumerate(p1):
            nxt[i + 1] += Fraction(2 * k + 1, k + 1) * c
        for i, c in enumerate(p0):
            nxt[i] -= Fraction(k, k + 1) * c
        p0, p1 = p1, nxt
    return p1


def _radau_polynomial() -> list[Fraction]:
    """(P_7 + P_8)(2h - 1) as exact coefficients in ascending powers of h."""
    s_poly = [a + b for a, b in zip(_legendre(7) + [Fraction(0)], _legendre(8), strict=True)]
    out = [Fraction(0)] * len(s_poly)
    for i, c in enumerate(s_poly):  # expand c (2h - 1)^i
        for j in range(i + 1):
            out[j] += c * comb(i, j) * Fraction(2) ** j * Fraction(-1) ** (i - j)
    return out


def _eval(poly: list[Fraction], x: Fraction) -> Fraction:
    acc = Fraction(0)
    for c in reversed(poly):
        acc = acc * x + c
    return acc


def _close(got: float, want: Fraction, what: str, rel: float = 2e-15) -> None:
    """``got`` within ``rel`` of ``want``, relative to ``want`` itself (every entry, however
    small, carries its own digits: the largest round-off seen is 1.1e-15, in W[0])."""
    if abs(Fraction(got) - want) > Fraction(rel) * abs(want):
        raise AssertionError(f"Gauss-Radau constants: {what} = {got!r}, expected {float(want)!r}")


def check() -> None:
    """Recompute every table from the Legendre polynomials and compare (see the docstring)."""
    poly = _radau_polynomial()
    dpoly = [c * i for i, c in enumerate(poly)][1:]
    hs = [Fraction(float(x)) for x in H]
    if not all(a < b for a, b in zip(hs, hs[1:], strict=False)) or hs[0] != 0 or hs[-1] >= 1:
        raise AssertionError("Gauss-Radau constants: spacings must rise from 0 inside [0, 1)")
    ulp = Fraction(float(np.finfo(float).eps))
    for i, h in enumerate(hs):
        # one Newton step from the float spacing: how far is the true root?
        dist = abs(_eval(poly, h) / _eval(dpoly, h))
        if dist > ulp * max(Fraction(1, 4), h):
            raise AssertionError(
                f"Gauss-Radau constants: h{i} = {float(h)!r} is {float(dist):.2e} from a root of "
                "(P_7 + P_8)(2h - 1)"
            )
    # C[:, j]: the coefficients of (h - h1) ... (h - hj), exact in the float spacings
    n = NODES - 1
    c_exact = [[Fraction(int(k == j)) for j in range(n)] for k in range(n)]
    prod = [Fraction(1)]
    for j in range(1, n):
        nxt = [Fraction(0)] * (len(prod) + 1)
        for i, c in enumerate(prod):
            nxt[i + 1] += c
            nxt[i] -= hs[j] * c
        prod = nxt
        for k in range(j):
            c_exact[k][j] = prod[k]
    # D = C^-1 (unit upper triangular): D[k, j] = delta_kj - sum_{k <= i < j} D[k, i] C[i, j]
    d_exact = [[Fraction(0)] * n for _ in range(n)]
    for k in range(n):
        for j in range(k, n):
            acc = Fraction(int(k == j))
            for i in range(k, j):
                acc -= d_exact[k][i] * c_exact[i][j]
            d_exact[k][j] = acc
    for k in range(n):
        for j in range(k, n):
            _close(float(C[k, j]), c_exact[k][j], f"C[{k}, {j}]")
            _close(float(D[k, j]), d_exact[k][j], f"D[{k}, {j}]")
    # Radau weights: W_i = integral over [0, 1] of the Lagrange basis polynomial of node i
    for i in range(NODES):
        basis = [Fraction(1)]
        for j in range(NODES):
            if j != i:
                nxt = [Fraction(0)] * (len(basis) + 1)
                for p, c in enumerate(basis):
                    nxt[p + 1] += c / (hs[i] - hs[j])
                    nxt[p] -= c * hs[j] / (hs[i] - hs[j])
                basis = nxt
        integral = sum((c / (p + 1) for p, c in enumerate(basis)), Fraction(0))
        _close(float(W[i]), integral, f"W[{i}]")
    # the order: the weights integrate h^p exactly for p <= 14 (to round-off), not p = 15
    for p in range(2 * NODES):
        err = abs(float(np.dot(W, H**p)) - 1.0 / (p + 1))
        if (err > 1e-14) != (p == 2 * NODES - 1):
            raise AssertionError(
                f"Gauss-Radau constants: the quadrature fails on h^{p} ({err:.1e})"
            )


check()
