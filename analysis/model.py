"""The spring-roll bending model (paper eqs. 16-30) for one design or millions.

:class:`Design` holds the dimensionless inputs as 1-D arrays; :class:`Equilibrium` solves the
initial deformation and every failure criterion of each design (compiled in analysis.kernel) and
exposes the equilibrium curve, explicit in δ = λ − λ1i. The failure analysis is one compiled
function (kernel.design_modes) for a single actuator and a million-design sweep, so they agree to
the last digit; one actuator's voltage → state curve is solved in analysis.curve_kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernel
from .actuator import Actuator

MODES = ("EMI", "EB", "LT1", "LT2", "STRETCH")
"""Failure modes; on an exact tie the earlier one in this order is reported."""


def _arr(x) -> np.ndarray:
    return np.atleast_1d(np.asarray(x, dtype=float))


@dataclass(frozen=True)
class Design:
    """Dimensionless inputs of the model, each a contiguous 1-D float array of one length."""

    S0: np.ndarray
    S1: np.ndarray
    alpha_k: np.ndarray
    alpha_B: np.ndarray
    lam2p: np.ndarray
    lam_free: np.ndarray
    lam_m: np.ndarray
    Ec_tilde: np.ndarray
    voltage_scale: np.ndarray  # Φ = Φ̃ · voltage_scale
    angle_scale: np.ndarray  # θ = δ · angle_scale

    @classmethod
    def from_actuator(cls, a: Actuator) -> "Design":
        """From an Actuator whose fields are numbers or (broadcastable) arrays."""
        return cls.from_arrays(S0=a.S0, S1=a.S1, alpha_k=a.alpha_k, alpha_B=a.alpha_B, lam2p=a.prestretch_circ,
                               lam_free=a.lambda_free, lam_m=a.stretch_limit, Ec_tilde=a.breakdown_field_tilde,
                               voltage_scale=a.voltage_scale, angle_scale=a.angle_scale)

    @classmethod
    def from_arrays(cls, **kw) -> "Design":
        names = list(cls.__dataclass_fields__)
        arrays = np.broadcast_arrays(*(_arr(kw[n]) for n in names))
        return cls(*(np.ascontiguousarray(x.reshape(-1), dtype=float) for x in arrays))

    def __len__(self) -> int:
        return self.S0.size


class Equilibrium:
    """Initial deformation, failure criteria and the equilibrium curve of each design."""

    def __init__(self, d: Design):
        self.d = d
        n = len(d)
        lam = np.empty((n, 4))
        self._modes = np.empty((n, len(MODES)))
        kernel.solve_designs(d.S0, d.S1, d.alpha_k, d.alpha_B, d.lam2p, d.lam_free, d.lam_m, d.Ec_tilde,
                             lam, self._modes)
        self.lam1i, self.u, self.v, self.delta_c = (np.ascontiguousarray(lam[:, j]) for j in range(4))
        self.lam0 = d.lam2p ** -0.5
        self.c0 = d.S0 / d.lam2p**2
        self.A = d.S0 + 0.5 * d.alpha_k + d.alpha_B
        self.b = 0.5 * d.alpha_k * (self.lam1i - 2 * d.lam_free) - d.alpha_B * self.lam1i

    def mode_deltas(self) -> dict[str, np.ndarray]:
        """δ at which each failure mode is first met (0: at 0 V; NaN: not before the stretch limit)."""
        return {m: self._modes[:, j].copy() for j, m in enumerate(MODES)}

    def failure(self) -> tuple[np.ndarray, np.ndarray]:
        """(mode index into MODES, δ at failure): the first criterion met along the curve."""
        stack = np.where(np.isnan(self._modes), np.inf, self._modes)
        mode = np.argmin(stack, axis=1)  # argmin takes the first of equal values: MODES order
        return mode, stack[np.arange(stack.shape[0]), mode]

    # ---- the equilibrium curve, explicit in δ ----
    def phi_tilde_sq(self, delta, idx=None) -> np.ndarray:
        """Dimensionless voltage squared Φ̃² at λ = λ1i + δ (δ broadcast against the designs)."""
        d = self.d
        sel = slice(None) if idx is None else idx
        parts = np.broadcast_arrays(_arr(delta), self.lam1i[sel], self.A[sel], self.c0[sel], d.S1[sel],
                                    d.lam2p[sel])
        return kernel.phi_tilde_sq(*(np.ascontiguousarray(p) for p in parts))

    def voltage(self, delta, idx=None) -> np.ndarray:
        """Voltage (V) at λ = λ1i + δ."""
        sel = slice(None) if idx is None else idx
        return np.sqrt(self.phi_tilde_sq(delta, idx)) * self.d.voltage_scale[sel]

    def charge_tilde_sq(self, delta) -> np.ndarray:
        """D² = f λ³ λ2p² / S1 (dimensionless charge squared) at λ = λ1i + δ."""
        lam = self.lam1i + delta
        return self.phi_tilde_sq(delta) * lam**4 * self.d.lam2p**4


def emi_stretch(eq: Equilibrium) -> np.ndarray:
    """λ at which eq. 26 holds (f′λ = f, the maximum of Φ along the curve); inf where b ≤ 0.

    With b = (αk/2)(λ1i − 2λf) − αB λ1i, f′λ − f = 4 c0 λ⁻³ − b, so the criterion can only be met
    when λ1i > 2 λf: the spring rules EMI out otherwise (the paper's remark, tested).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(eq.b > 0, np.cbrt(4 * eq.c0 / eq.b), np.inf)
