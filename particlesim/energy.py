"""The energy observer: a run's energy statistics, over every step.

The stepper tracks the energy after every accepted step (the contract in
:mod:`particlesim.solvers.base`: ``start_energy_tracking``, ``energy_now`` and the running
maxima; compiled steppers do it inside their loops). This observer switches that on before the
first step, gives each recorded frame its (kinetic, potential) energy for the writer to store,
and turns the running maxima into the summary's statistics:

* ``max_relative_energy_error`` = max over every step of |E − E0| / |E0|, E = K + U (relative to
  the largest |K| + |U| of the run when E0 is exactly 0);
* ``max_relative_energy_balance_error``: the same for K + U + D (D: the energy the
  non-conservative effects took out).

A stepper that cannot track every step (``tracks_every_step = False``) is fed the recorded
frames instead, so its statistics cover those. The observer computes; the writer only writes.
"""

from __future__ import annotations

import numpy as np

from particlesim.solvers.base import Stepper
from particlesim.state import FloatArray


def relative_energy_error(
    abs_error: float | np.ndarray, e0: float, magnitude: float
) -> float | np.ndarray:
    """|E - E0| / |E0|, or / magnitude when E0 == 0 (0 when both are 0); arrays elementwise."""
    scale = abs(e0) if e0 != 0 else magnitude
    if scale == 0:
        return abs_error * 0.0
    return abs_error / scale


class EnergyObserver:
    """Observer of one run (record it before the writer): energies per frame, statistics over
    every step. ``frame_energies`` is (K, U) at the latest recorded frame (J)."""

    def __init__(self, stepper: Stepper):
        self.stepper = stepper
        self.frame_energies = stepper.start_energy_tracking()
        self.energy_initial = stepper.energy_e0
        self.every_step = bool(stepper.tracks_every_step)

    def record(self, step: int, t: float, y: FloatArray) -> None:
        st = self.stepper
        if y is not st.y:  # a state other than the stepper's own: compute it (rare)
            ke, pe = (
                float(st.system.kinetic_energy(y)),
                float(st.system.potential_energy(y)),
            )
            st.note_energy(ke, pe)
        elif self.every_step and st.energy_now is not None:
            ke, pe = st.energy_now
        else:
            ke, pe = st.energies()
            st.note_energy(ke, pe)
        self.frame_energies = (ke, pe)

    def energies(self, y: FloatArray) -> tuple[float, float]:
        """(K, U) of the frame just recorded (what the writer stores; ``y`` is that frame)."""
        return self.frame_energies

    @property
    def energy_final(self) -> float:
        """K + U at the latest recorded frame (J)."""
        ke, pe = self.frame_energies
        return ke + pe

    @property
    def max_relative_energy_error(self) -> float:
        st = self.stepper
        return float(
            relative_energy_error(st.energy_max_deviation, st.energy_e0, st.energy_max_scale)
        )

    @property
    def max_relative_energy_balance_error(self) -> float:
        st = self.stepper
        return float(
            relative_energy_error(
                st.energy_max_balance_deviation, st.energy_e0, st.energy_max_scale
            )
        )
