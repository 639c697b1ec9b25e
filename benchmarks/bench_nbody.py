"""Target 3: one direct n-body force evaluation at n = 500 and 2000, against REBOUND
``gravity="basic"`` (its direct O(n^2) sum; timed as one leapfrog step, whose drift and kick are
O(n) and negligible next to the O(n^2) force).

particlesim's compiled kernel loops over pairs without temporaries (memory O(n)); its numpy
reference works in row blocks of about 1.5 MB. ``python -m benchmarks.bench_nbody [--smoke]``.
"""

from __future__ import annotations

import numpy as np

from benchmarks._common import have, interleaved, main, ratio, report
from particlesim.fast import force_program
from particlesim.fast.kernels import derivative
from particlesim.forces.nbody import NBodyGravity
from particlesim.system import System


def run(smoke: bool = False) -> str:
    sizes = [50, 200] if smoke else [500, 2000]
    rounds = 3 if smoke else 9
    rows = []
    for n in sizes:
        rng = np.random.default_rng(1)
        x = rng.normal(size=(3, n))
        m = rng.uniform(0.5, 1.5, n) / n
        eps = 0.01
        system = System([NBodyGravity(1.0, eps, m)], m, 3)
        y = np.zeros((2, 3, n))
        y[0] = x
        out = np.empty_like(y)
        prog = force_program(system)
        assert prog is not None
        args = prog.args()

        def compiled(y=y, out=out, system=system, args=args):
            derivative(y, system.m, system.inv_m, args, out)

        def numpy_ref(y=y, out=out, system=system):
            system.derive(0.0, y, out)

        compiled()
        check = out[1].copy()
        numpy_ref()
        np.testing.assert_allclose(check, out[1], rtol=0, atol=1e-12 * np.abs(out[1]).max())
        variants = {"particlesim compiled": compiled, "particlesim numpy (blocks)": numpy_ref}
        if have("rebound"):
            import rebound

            sim = rebound.Simulation()
            sim.gravity = "basic"
            sim.integrator = "leapfrog"
            sim.softening = eps
            sim.dt = 1e-12
            for i in range(n):
                sim.add(m=m[i], x=x[0, i], y=x[1, i], z=x[2, i])

            def reb(sim=sim):
                sim.steps(1)

            variants["REBOUND basic"] = reb
        med = interleaved(variants, rounds)
        ref = med.get("REBOUND basic")
        for name, t in med.items():
            rows.append([n, name, t * 1e3, ratio(t, ref, "n/a (rebound not installed)")])
    return report(
        "Target 3: one n-body force evaluation (ms); target ≤ 1.0× REBOUND basic",
        ["n", "variant", "ms", "× REBOUND basic"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
