"""The spring-roll bending model (paper eqs. 16-30), vectorised and free of cancellation.

The formulation follows docs/model.md: the equilibrium curve is explicit in the stretch λ, every
failure criterion is one scalar equation in λ with a unique sign change, and every equation is
written in the increment δ = λ − λ1i with the zero-voltage margins computed in closed form, so that
a millivolt still gives the bending angle to full relative precision.

:class:`Design` holds 1-D arrays (one element per design), so one code path serves a single
actuator, a 1000-point curve and a million-design sweep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .actuator import Actuator
from .roots import bracketed_newton, take

MODES = ("EMI", "EB", "LT1", "LT2", "STRETCH")
"""Failure modes; on an exact tie the earlier one in this order is reported."""


def _arr(x) -> np.ndarray:
    return np.atleast_1d(np.asarray(x, dtype=float))


@dataclass(frozen=True)
class Design:
    """Dimensionless inputs of the model, each a 1-D array (or size 1 to broadcast)."""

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
        return cls(*(_arr(v) for v in (a.S0, a.S1, a.alpha_k, a.alpha_B, a.prestretch_circ, a.lambda_free,
                                       a.stretch_limit, a.breakdown_field_tilde, a.voltage_scale,
                                       a.angle_scale)))

    @classmethod
    def from_arrays(cls, **kw) -> "Design":
        names = list(cls.__dataclass_fields__)
        arrays = np.broadcast_arrays(*(_arr(kw[n]) for n in names))
        return cls(*(np.ascontiguousarray(x.reshape(-1)) for x in arrays))


class Equilibrium:
    """The initial deformation of each design, and its equilibrium curve as functions of δ."""

    def __init__(self, d: Design):
        self.d = d
        self.lam0 = d.lam2p ** -0.5  # film at zero stress
        self.c0 = d.S0 / d.lam2p**2  # S0 λ2p⁻² = S0 λ0⁴
        self.A = d.S0 + 0.5 * d.alpha_k + d.alpha_B
        self.lam1i, self.u, self.v = self._initial()
        self.lam_c = np.minimum(d.lam_m, d.lam_free)
        # room to bend before the stretch limit, δc = λc − λ1i, from the accurate margin v
        self.delta_c = np.minimum(d.lam_m - self.lam1i, self.v)
        self.b = 0.5 * d.alpha_k * (self.lam1i - 2 * d.lam_free) - d.alpha_B * self.lam1i
        # zero-voltage margins of the loss-of-tension criteria, without cancellation
        l0, l1 = self.lam0, self.lam1i
        self.m1 = self.u * (l1 + l0) * (l1 * l1 + l0 * l0)  # λ1i⁴ − λ2p⁻²
        s = np.expm1(1.5 * np.log1p(d.lam2p - 1.0)) + self.u * d.lam2p**2  # λ1i λ2p² − 1
        self.m2 = s * (l1 * d.lam2p**2 + 1.0)  # λ1i² λ2p⁴ − 1

    # ---- initial deformation (eq. 16) ----
    def _initial(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, l0 = self.d, self.lam0
        S0, ak, lf = d.S0, d.alpha_k, d.lam_free
        lo = np.minimum(l0, lf)
        hi = np.maximum(l0, lf)
        x0 = np.maximum(lo, ak * lf / (S0 + ak))  # root of h without its λ⁻³ term: a lower bound

        def h(lam, idx):
            S0_, ak_, lf_, l0_ = take(S0, idx), take(ak, idx), take(lf, idx), take(l0, idx)
            q = l0_**4 / lam**3
            return S0_ * (lam - q) + ak_ * (lam - lf_), S0_ * (1 + 3 * q / lam) + ak_

        shape = np.broadcast_shapes(S0.shape, ak.shape, lf.shape, l0.shape)
        lam = bracketed_newton(h, np.broadcast_to(lo, shape), np.broadcast_to(hi, shape),
                               np.broadcast_to(x0, shape))
        # margins u = λ1i − λ0 and v = λf − λ1i from S0·P·u = αk·v, u + v = λf − λ0
        P = (lam + l0) * (lam * lam + l0 * l0) / lam**3
        delta = lf - l0
        u = delta * ak / (S0 * P + ak)
        v = delta * S0 * P / (S0 * P + ak)
        return lam, u, v

    # ---- the equilibrium curve, explicit in δ ----
    def _F(self, lam, idx):
        """f(λ)/δ, a sum of positive terms."""
        l1 = take(self.lam1i, idx)
        return take(self.A, idx) + take(self.c0, idx) * (lam * lam + lam * l1 + l1 * l1) / (lam**3 * l1**3)

    def _fprime(self, lam, idx):
        return take(self.A, idx) + 3 * take(self.c0, idx) / lam**4

    def phi_tilde_sq(self, delta, idx=None):
        """Dimensionless voltage squared Φ̃² on the equilibrium curve at λ = λ1i + δ."""
        lam = take(self.lam1i, idx) + delta
        d = self.d
        return delta * self._F(lam, idx) / (lam * take(d.lam2p, idx) ** 2 * take(d.S1, idx))

    def voltage(self, delta, idx=None):
        """Voltage (V) on the equilibrium curve at λ = λ1i + δ."""
        return np.sqrt(self.phi_tilde_sq(delta, idx)) * take(self.d.voltage_scale, idx)

    def charge_tilde_sq(self, delta, idx=None):
        """D² = f λ³ λ2p² / S1 (dimensionless charge squared)."""
        lam = take(self.lam1i, idx) + delta
        d = self.d
        return delta * self._F(lam, idx) * lam**3 * take(d.lam2p, idx) ** 2 / take(d.S1, idx)

    # ---- residuals of the criteria in δ: (r, dr/dδ), r < 0 before the criterion is met ----
    def _r_inverse(self, e):
        def r(delta, idx):
            lam = take(self.lam1i, idx) + delta
            e_ = take(e, idx)
            return delta * self._F(lam, idx) - e_ * lam, self._fprime(lam, idx) - e_
        return r

    def _r_eb(self, delta, idx):
        lam = take(self.lam1i, idx) + delta
        f = delta * self._F(lam, idx)
        k = take(self.d.S1, idx) * take(self.d.Ec_tilde, idx) ** 2
        return lam * f - k, f + lam * self._fprime(lam, idx)

    def _r_lt1(self, delta, idx):
        l1 = take(self.lam1i, idx)
        lam = l1 + delta
        S1 = take(self.d.S1, idx)
        f = delta * self._F(lam, idx)
        r = lam**3 * f - S1 * delta * (lam + l1) * (lam * lam + l1 * l1) - S1 * take(self.m1, idx)
        dr = 3 * lam**2 * f + lam**3 * self._fprime(lam, idx) - 4 * S1 * lam**3
        return r, dr

    def _r_lt2(self, delta, idx):
        l1 = take(self.lam1i, idx)
        lam = l1 + delta
        S1, l2 = take(self.d.S1, idx), take(self.d.lam2p, idx)
        f = delta * self._F(lam, idx)
        r = lam**3 * f - S1 * l2**2 * delta * (lam + l1) - S1 * take(self.m2, idx) / l2**2
        dr = 3 * lam**2 * f + lam**3 * self._fprime(lam, idx) - 2 * S1 * l2**2 * lam
        return r, dr

    def _root_before_limit(self, residual, met_at_zero) -> np.ndarray:
        """δ at which a criterion is first met in [0, δc]; NaN where it is not met by then."""
        n = np.broadcast_shapes(self.lam1i.shape, self.delta_c.shape)
        dc = np.broadcast_to(np.maximum(self.delta_c, 0.0), n)
        out = np.full(n, np.nan)
        out[np.broadcast_to(met_at_zero, n)] = 0.0
        r_top, _ = residual(dc, None)
        todo = np.flatnonzero(~np.broadcast_to(met_at_zero, n) & (np.broadcast_to(r_top, n) >= 0) & (dc > 0))
        if todo.size:
            sub = lambda x, idx: residual(x, todo if idx is None else todo[idx])  # noqa: E731
            out[todo] = bracketed_newton(sub, np.zeros(todo.size), dc[todo], np.zeros(todo.size))
        return out

    def mode_deltas(self) -> dict[str, np.ndarray]:
        """δ at which each failure mode is first met (0: at 0 V; NaN: not before the stretch limit)."""
        n = self.lam1i.shape
        no_room = self.delta_c <= 0
        lam_emi = emi_stretch(self)
        emi = np.where(lam_emi <= self.lam1i, 0.0, lam_emi - self.lam1i)
        emi = np.where(emi <= np.maximum(self.delta_c, 0.0), emi, np.nan)
        return {
            "EMI": np.broadcast_to(emi, n).astype(float),
            "EB": self._root_before_limit(self._r_eb, np.zeros(n, bool)),
            "LT1": self._root_before_limit(self._r_lt1, self.m1 <= 0),
            "LT2": self._root_before_limit(self._r_lt2, self.m2 <= 0),
            "STRETCH": np.broadcast_to(np.where(no_room, 0.0, self.delta_c), n).astype(float),
        }

    def failure(self, deltas: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(mode index into MODES, δ at failure): the first criterion met along the curve."""
        deltas = self.mode_deltas() if deltas is None else deltas
        stack = np.stack([np.where(np.isnan(deltas[m]), np.inf, deltas[m]) for m in MODES])
        mode = np.argmin(stack, axis=0)  # argmin takes the first of equal values: MODES order
        return mode, np.take_along_axis(stack, mode[None], 0)[0]

    def delta_at_voltage(self, voltage, delta_fail) -> np.ndarray:
        """δ on the stable branch at each voltage (|V| below the failure voltage; NaN otherwise)."""
        V = np.abs(_arr(voltage))
        d = self.d
        e = (V / d.voltage_scale) ** 2 * d.lam2p**2 * d.S1
        V_fail = self.voltage(np.asarray(delta_fail))
        out = np.full(np.broadcast_shapes(V.shape, V_fail.shape), np.nan)
        ok = np.broadcast_to(V < V_fail, out.shape)
        idx = np.flatnonzero(ok)
        if idx.size:
            e_ok = np.broadcast_to(e, out.shape)[idx]
            top = np.broadcast_to(delta_fail, out.shape)[idx]
            base = self._r_inverse(e_ok)
            if np.size(self.lam1i) == 1:
                res = base
            else:
                def res(x, j, _idx=idx):
                    # design arrays are indexed by the element's position; e by the working set
                    jj = _idx if j is None else _idx[j]
                    lam = take(self.lam1i, jj) + x
                    ee = e_ok if j is None else e_ok[j]
                    return x * self._F(lam, jj) - ee * lam, self._fprime(lam, jj) - ee
            out[idx] = bracketed_newton(res, np.zeros(idx.size), top, np.zeros(idx.size))
        return out


def emi_stretch(eq: Equilibrium) -> np.ndarray:
    """λ at which eq. 26 holds (f′λ = f, the maximum of Φ along the curve); inf where b ≤ 0.

    With b = (αk/2)(λ1i − 2λf) − αB λ1i, f′λ − f = 4 c0 λ⁻³ − b, so the criterion can only be met
    when λ1i > 2 λf: the spring rules EMI out otherwise (the paper's remark, tested).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(eq.b > 0, np.cbrt(4 * eq.c0 / eq.b), np.inf)
