"""Fitting model parameters to measured bending angle against voltage.

Weighted least squares (scipy.optimize.least_squares, trust-region reflective) in the logarithm of
each free parameter, so bounds are natural and the parameters' scales do not matter. The
covariance is (JᵀWJ)⁻¹ with the given σ taken as absolute (not rescaled by χ²): with honest σ,
1σ intervals hold the truth about 68 % of the time (tested over many seeds); χ²/dof and its
p-value say whether the σ and the model are honest. Points above the model's failure voltage are
compared with the model's maximum angle, so the objective stays continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from .errors import InputError
from .held import held_value, settled
from .actuator import Actuator, ActuatorError
from .curve import analyse, intact_angles

FITTABLE = ("shear_modulus", "spring_rate", "spring_bending_stiffness", "relative_permittivity", "breakdown_field",
            "prestretch_long", "prestretch_circ", "precompression", "spring_modulus", "film_thickness", "gent_limit")
DEFAULT_BOUNDS = {"shear_modulus": (1e3, 1e7), "spring_rate": (1e-3, 1e6), "spring_bending_stiffness": (1e-9, 10.0),
                  "relative_permittivity": (1.0, 20.0), "breakdown_field": (1e6, 1e9), "prestretch_long": (1.0, 10.0),
                  "prestretch_circ": (1.0, 10.0), "precompression": (0.05, 1.0), "spring_modulus": (1e6, 1e12),
                  "film_thickness": (1e-5, 1e-2), "gent_limit": (1.0, 1e8)}


class FitError(InputError):
    """The data cannot support the fit asked for, and why."""


@dataclass
class FitResult:
    names: list[str]
    values: np.ndarray
    sigmas: np.ndarray
    correlation: np.ndarray
    chi2: float
    dof: int
    p_value: float
    n_points: int
    success: bool
    message: str
    actuator: Actuator
    predicted_failure_voltage: float
    predicted_failure_sigma: float
    predicted_failure_mode: str
    observed_failure_voltage: float | None = None
    fitted_angle: np.ndarray = field(default_factory=lambda: np.empty(0))
    lower: np.ndarray = field(default_factory=lambda: np.empty(0))  # profile-likelihood 68 % interval
    upper: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def reduced_chi2(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    def to_json_dict(self) -> dict:
        return _finite({
            "parameters": {n: {"value": float(v), "sigma": float(s), "lower": float(lo), "upper": float(hi)}
                           for n, v, s, lo, hi in zip(self.names, self.values, self.sigmas, self.lower, self.upper)},
            "correlation": self.correlation.tolist(),
            "chi2": self.chi2, "dof": self.dof, "reduced_chi2": self.reduced_chi2, "p_value": self.p_value,
            "n_points": self.n_points, "success": self.success, "message": self.message,
            "predicted_failure": {"voltage": self.predicted_failure_voltage, "sigma": self.predicted_failure_sigma,
                                  "mode": self.predicted_failure_mode},
            "observed_failure_voltage": self.observed_failure_voltage,
        })


def _finite(x):
    """JSON has no NaN or infinity: non-finite numbers become null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def model_angles(a: Actuator, volts: np.ndarray) -> np.ndarray:
    """Model angle at each voltage of a film that held (analysis.curve.intact_angles)."""
    return intact_angles(a, volts)


def _actuator(base: Actuator, names: list[str], logp: np.ndarray) -> Actuator:
    return base.with_(**{n: float(np.exp(x)) for n, x in zip(names, logp)})


def fit_angles(base: Actuator, volts, angles, sigmas, free: list[str], bounds: dict | None = None,
               observed_failure: float | None = None, profile: bool = True) -> FitResult:
    """Fit the ``free`` parameters of ``base`` to angles (rad) ± sigmas at voltages (V)."""
    V, y, s = (np.asarray(x, dtype=float).reshape(-1) for x in (volts, angles, sigmas))
    if not (V.size == y.size == s.size):
        raise FitError("voltages, angles and sigmas must have the same length")
    ok = np.isfinite(V) & np.isfinite(y) & np.isfinite(s) & (s > 0)
    V, y, s = V[ok], y[ok], s[ok]
    for n in free:
        if n not in FITTABLE:
            raise FitError(f"--free: {n!r} cannot be fitted (one of {', '.join(FITTABLE)})")
    if len(set(free)) != len(free) or not free:
        raise FitError("--free: give one or more distinct parameters")
    if V.size < len(free) + 2:
        raise FitError(f"too few valid points: {V.size} for {len(free)} free parameter(s) (need at least {len(free) + 2})")
    if np.count_nonzero(V > 0) < len(free) + 1:
        raise FitError("too few points above 0 V to constrain the fit")
    bnds = {**DEFAULT_BOUNDS, **(bounds or {})}
    start = []
    for n in free:
        v = getattr(base, n)
        if v is None:  # spring_rate / B0 from the formulas
            v = base.k if n == "spring_rate" else base.B0
        lo, hi = bnds[n]
        start.append(min(max(float(v), lo * 1.0001), hi * 0.9999))
    x0 = np.log(start)
    lo = np.log([bnds[n][0] for n in free])
    hi = np.log([bnds[n][1] for n in free])

    def resid(x):
        try:
            return (model_angles(_actuator(base, free, x), V) - y) / s
        except ActuatorError:
            return np.full(y.size, 1e6)

    sol = optimize.least_squares(resid, x0, bounds=(lo, hi), method="trf", x_scale=1.0, diff_step=1e-7,
                                 xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400 * len(free))
    J = sol.jac
    at_bound = [n for n, x, a, b in zip(free, sol.x, lo, hi) if x <= a + 1e-9 or x >= b - 1e-9]
    if at_bound:  # a minimum on the box is no answer (and its Jacobian column is cut off there)
        raise FitError(f"the fit ran to the bound of {', '.join(at_bound)} "
                       f"({', '.join(f'{math.exp(x):.4g}' for n, x in zip(free, sol.x) if n in at_bound)}): no "
                       "minimum inside the bounds from this start; start nearer, or fix a parameter")
    sv = np.linalg.svd(J, compute_uv=False)
    if sv[-1] <= 1e-7 * sv[0]:
        raise FitError(f"the data cannot separate {', '.join(free)}: the bending curve depends on μ/ε, k/μ and "
                       "B0/μ only (the failure point adds Ec), so fix one of them (condition number "
                       f"{sv[0] / max(sv[-1], 1e-300):.2g})")
    cov_log = np.linalg.inv(J.T @ J)
    vals = np.exp(sol.x)
    sig = vals * np.sqrt(np.clip(np.diag(cov_log), 0, None))
    d = np.sqrt(np.clip(np.diag(cov_log), 1e-300, None))
    corr = cov_log / np.outer(d, d)
    chi2 = float(np.sum(sol.fun**2))
    dof = y.size - len(free)
    a_fit = _actuator(base, free, sol.x)
    res = analyse(a_fit)
    # failure voltage's uncertainty, propagated through the same log-parameter covariance
    grad = np.empty(len(free))
    for i in range(len(free)):
        h = 1e-6
        xp, xm = sol.x.copy(), sol.x.copy()
        xp[i] = min(xp[i] + h, hi[i])
        xm[i] = max(xm[i] - h, lo[i])
        try:
            grad[i] = (analyse(_actuator(base, free, xp)).failure.voltage
                       - analyse(_actuator(base, free, xm)).failure.voltage) / (xp[i] - xm[i])
        except ActuatorError:
            grad[i] = math.nan
    vf_sigma = float(np.sqrt(max(grad @ cov_log @ grad, 0.0)))
    sig_log = np.sqrt(np.clip(np.diag(cov_log), 0, None))
    if profile:
        lower, upper = _profile_intervals(resid, sol.x, lo, hi, sig_log, chi2)
    else:
        lower, upper = sol.x - sig_log, sol.x + sig_log
    return FitResult(list(free), vals, sig, corr, chi2, dof, float(stats.chi2.sf(chi2, dof)) if dof > 0 else math.nan,
                     int(y.size), bool(sol.success), str(sol.message), a_fit, res.failure.voltage, vf_sigma,
                     res.failure_mode, observed_failure, model_angles(a_fit, V), np.exp(lower), np.exp(upper))


def _profile_intervals(resid, x_best, lo, hi, sig_log, chi2_min, only: int | None = None,
                       x_scale=None, progress=None, rise: float = 1.0,
                       diff_step: float = 1e-7, jac=None) -> tuple[np.ndarray, np.ndarray]:
    """Profile-likelihood interval of each parameter: where min over the others of χ² rises by ``rise``
    (1: the 68 % interval; 4: the 95 % one). ``jac``: the full Jacobian's function, if the caller has
    a cheaper one than finite differences of ``resid`` (its columns for the others are used).

    The model is nonlinear in the spring rate, so the linearised σ alone under-covers (measured:
    54 % for k over 150 seeds); the profile interval is the honest one and is what ``lower``/``upper``
    report.
    """
    n = x_best.size
    m = n if only is None else only  # profile the first ``only`` parameters (the rest are nuisances)
    low, up = np.empty(m), np.empty(m)
    for i in range(m):
        if progress is not None:
            progress(i, m)  # a caller's progress bar: parameter i of m
        others = [j for j in range(n) if j != i]

        def excess(t: float) -> float:
            if not others:
                x = x_best.copy()
                x[i] = t
                return float(np.sum(resid(x) ** 2)) - chi2_min - rise

            def full(z):
                x = x_best.copy()
                x[i] = t
                x[others] = z
                return x

            def r_sub(z):
                return resid(full(z))
            j_sub = "2-point" if jac is None else (lambda z: jac(full(z))[:, others])
            sub = optimize.least_squares(r_sub, x_best[others], jac=j_sub, bounds=(lo[others], hi[others]),
                                         method="trf", diff_step=diff_step, xtol=1e-10, ftol=1e-10,
                                         x_scale=1.0 if x_scale is None else np.asarray(x_scale)[others])
            return float(2 * sub.cost) - chi2_min - rise

        for sign, store in ((-1, low), (1, up)):
            edge = lo[i] if sign < 0 else hi[i]
            step = max(sig_log[i], 1e-6) if np.isfinite(sig_log[i]) else 0.1
            a, b = x_best[i], x_best[i] + sign * step
            if (b - edge) * sign >= 0:  # a first step past the bound (σ in log space is huge for an estimate at
                b = edge                # zero): the bound itself, not "the interval reaches it" unexamined
            fb = excess(b)
            k = 0
            while fb < 0 and k < 30:
                a, b = b, x_best[i] + sign * step * 2 ** (k + 1)
                if (b - edge) * sign >= 0:
                    b = edge
                    fb = excess(b)
                    break
                fb = excess(b)
                k += 1
            if not np.isfinite(fb) or fb < 0:
                store[i] = edge  # the interval reaches the bound
            else:
                store[i] = optimize.brentq(excess, a, b, xtol=1e-6 * max(1.0, abs(a)))
    return low, up


def level_means(command, angle, segment, settle_fraction: float = 0.5,
                min_samples: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per level of a staircase: (voltage, mean angle, σ of the mean) from the settled part of each
    level (its last ``1 - settle_fraction``; of each stretch where pieces dip, :mod:`analysis.held`),
    where at least ``min_samples`` valid angles exist."""
    cmd, th, seg = (np.asarray(x) for x in (command, angle, segment))
    V, m, e = [], [], []
    for k in np.unique(seg):
        idx = np.flatnonzero(seg == k)
        level = held_value(cmd[idx])
        if level is None:
            continue
        idx = settled(idx, cmd, level, settle_fraction)
        vals = th[idx][np.isfinite(th[idx])]
        if vals.size < min_samples:
            continue
        V.append(level)
        m.append(float(np.mean(vals)))
        e.append(float(np.std(vals, ddof=1) / math.sqrt(vals.size)))
    return np.array(V), np.array(m), np.array(e)
