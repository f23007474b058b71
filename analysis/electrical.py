"""Electrical properties of the actuator that the amplifier sees."""

from __future__ import annotations

import numpy as np

from .actuator import Actuator


def capacitance(a: Actuator, lam) -> np.ndarray:
    """Total capacitance (F) of the N active layers at longitudinal stretch λ.

    Layer n has area λL1·λ2p L2(n) and thickness L3/(λ λ2p), so C = ε λ² λ2p² L1 L2 S1 / L3
    (the same S1 as the model's charge sum: Q_total = C Φ).
    """
    lam = np.asarray(lam, dtype=float)
    return a.permittivity * lam**2 * a.prestretch_circ**2 * a.L1 * a.L2 * a.S1 / a.film_thickness
