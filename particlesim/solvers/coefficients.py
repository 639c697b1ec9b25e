"""The coefficients of every Runge–Kutta method particlesim ships, each with its source.

Data only: the types that hold them and check their order conditions when they are built
(:class:`~particlesim.solvers.tableau.ButcherTableau`, :class:`~particlesim.solvers.tableau.
EmbeddedPair`) live in :mod:`particlesim.solvers.tableau`; the steppers that run them in
:mod:`particlesim.solvers.explicit_rk` and :mod:`particlesim.solvers.adaptive`; the registry
(:mod:`particlesim.solvers`) names them. A typo here fails at import.
"""

from __future__ import annotations

from fractions import Fraction

from particlesim.solvers.tableau import ButcherTableau, EmbeddedPair, Number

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


# Dormand & Prince, "A family of embedded Runge-Kutta formulae", J. Comput. Appl. Math. 6 (1980)
# 19-26; Hairer, Norsett & Wanner, Solving ODEs I, Table II.5.2 (DOPRI5): 7 stages, FSAL.
DORMAND_PRINCE_54 = EmbeddedPair.from_rows(
    "rk45",
    5,
    4,
    a=[
        [],
        ["1/5"],
        ["3/40", "9/40"],
        ["44/45", "-56/15", "32/9"],
        ["19372/6561", "-25360/2187", "64448/6561", "-212/729"],
        ["9017/3168", "-355/33", "46732/5247", "49/176", "-5103/18656"],
        ["35/384", 0, "500/1113", "125/192", "-2187/6784", "11/84"],
    ],
    b=["35/384", 0, "500/1113", "125/192", "-2187/6784", "11/84", 0],
    b_hat=["5179/57600", 0, "7571/16695", "393/640", "-92097/339200", "187/2100", "1/40"],
    c=[0, "1/5", "3/10", "4/5", "8/9", 1, 1],
    source="Dormand & Prince (1980), DOPRI5; Hairer-Norsett-Wanner I, Table II.5.2",
)


# Dormand-Prince 8(5,3), "DOP853": Hairer, Norsett & Wanner, Solving ODEs I (2nd ed.), II.10
# (pp. 181-185, the coefficients of Dormand & Prince's RK8(7)13M re-derived with the 5th- and
# 3rd-order estimators), as published in Hairer's Fortran code dop853.f (the same 30-digit
# decimals are in scipy.integrate._ivp.dop853_coefficients). The coefficients are irrational
# (c2..c5 involve sqrt 6), so they are the published decimals, exact as written; the order
# conditions hold to about 1e-28 in exact arithmetic on these decimals (tests/test_dop853.py)
# and are checked at import in float64. 12 stages give the 8th-order solution (c12 = 1); stage
# 13 is f(t + h, y1), the FSAL stage that is the next step's first one: 12 evaluations per step.
_DOP853_B: list[Number | str] = [
    "5.42937341165687622380535766363e-2", 0, 0, 0, 0,
    "4.45031289275240888144113950566", "1.89151789931450038304281599044",
    "-5.8012039600105847814672114227", "3.1116436695781989440891606237e-1",
    "-1.52160949662516078556178806805e-1", "2.01365400804030348374776537501e-1",
    "4.47106157277725905176885569043e-2", 0,
]  # fmt: skip
# err5 = h sum E5_i k_i (dop853.f: ER1, ER6 .. ER12): b_hat = b - E5 is of order 5
_DOP853_E5: list[Number | str] = [
    "0.1312004499419488073250102996e-1", 0, 0, 0, 0,
    "-0.1225156446376204440720569753e1", "-0.4957589496572501915214079952",
    "0.1664377182454986536961530415e1", "-0.3503288487499736816886487290",
    "0.3341791187130174790297318841", "0.8192320648511571246570742613e-1",
    "-0.2235530786388629525884427845e-1", 0,
]  # fmt: skip
# err3 = h sum (b_i - bhh_i) k_i (dop853.f: BHH1, BHH2, BHH3 at stages 1, 9, 12): order 3
_DOP853_BHH: list[Number | str] = [
    "0.244094488188976377952755905512", 0, 0, 0, 0, 0, 0, 0,
    "0.733846688281611857341361741547", 0, 0, "0.220588235294117647058823529412e-1", 0,
]  # fmt: skip
DOP853 = EmbeddedPair.from_rows(
    "dop853",
    8,
    5,
    a=[
        [],
        ["5.26001519587677318785587544488e-2"],
        ["1.97250569845378994544595329183e-2", "5.91751709536136983633785987549e-2"],
        ["2.95875854768068491816892993775e-2", 0, "8.87627564304205475450678981324e-2"],
        [
            "2.41365134159266685502369798665e-1",
            0,
            "-8.84549479328286085344864962717e-1",
            "9.24834003261792003115737966543e-1",
        ],
        [
            "3.7037037037037037037037037037e-2",
            0,
            0,
            "1.70828608729473871279604482173e-1",
            "1.25467687566822425016691814123e-1",
        ],
        [
            "3.7109375e-2",
            0,
            0,
            "1.70252211019544039314978060272e-1",
            "6.02165389804559606850219397283e-2",
            "-1.7578125e-2",
        ],
        [
            "3.70920001185047927108779319836e-2",
            0,
            0,
            "1.70383925712239993810214054705e-1",
            "1.07262030446373284651809199168e-1",
            "-1.53194377486244017527936158236e-2",
            "8.27378916381402288758473766002e-3",
        ],
        [
            "6.24110958716075717114429577812e-1",
            0,
            0,
            "-3.36089262944694129406857109825",
            "-8.68219346841726006818189891453e-1",
            "2.75920996994467083049415600797e1",
            "2.01540675504778934086186788979e1",
            "-4.34898841810699588477366255144e1",
        ],
        [
            "4.77662536438264365890433908527e-1",
            0,
            0,
            "-2.48811461997166764192642586468",
            "-5.90290826836842996371446475743e-1",
            "2.12300514481811942347288949897e1",
            "1.52792336328824235832596922938e1",
            "-3.32882109689848629194453265587e1",
            "-2.03312017085086261358222928593e-2",
        ],
        [
            "-9.3714243008598732571704021658e-1",
            0,
            0,
            "5.18637242884406370830023853209",
            "1.09143734899672957818500254654",
            "-8.14978701074692612513997267357",
            "-1.85200656599969598641566180701e1",
            "2.27394870993505042818970056734e1",
            "2.49360555267965238987089396762",
            "-3.0467644718982195003823669022",
        ],
        [
            "2.27331014751653820792359768449",
            0,
            0,
            "-1.05344954667372501984066689879e1",
            "-2.00087205822486249909675718444",
            "-1.79589318631187989172765950534e1",
            "2.79488845294199600508499808837e1",
            "-2.85899827713502369474065508674",
            "-8.87285693353062954433549289258",
            "1.23605671757943030647266201528e1",
            "6.43392746015763530355970484046e-1",
        ],
        _DOP853_B[:12],
    ],
    b=_DOP853_B,
    b_hat=[Fraction(b) - Fraction(e) for b, e in zip(_DOP853_B, _DOP853_E5, strict=True)],
    c=[
        0,
        "0.526001519587677318785587544488e-1",
        "0.789002279381515978178381316732e-1",
        "0.118350341907227396726757197510",
        "0.281649658092772603273242802490",
        "0.333333333333333333333333333333",
        "0.25",
        "0.307692307692307692307692307692",
        "0.651282051282051282051282051282",
        "0.6",
        "0.857142857142857142857142857142",
        1,
        1,
    ],  # fmt: skip
    source="Dormand-Prince 8(5,3) (DOP853): Hairer-Norsett-Wanner I, II.10; Hairer's dop853.f",
    check=False,
    b_low=_DOP853_BHH,
    low_order=3,
    tolerance=1e-13,
)
