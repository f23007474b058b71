"""The model fitted in measurement space: parameters → angle → bent surface → laser reading.

What the laser measured is compared with what the model says it should have read, so the active
length La and everything geometric follow the parameters being fitted (the prior actuator only
starts the search). Nuisance parameters are fitted beside them, not hidden as constants:

- the laser's zero ``z`` (the reading at rest), one per run, constrained by the 0 V readings as
  any other point: its error is common to every level, and the covariance carries it;
- the spot's distance from the clamp at each laser position, with its measured uncertainty as a
  Gaussian prior (the protocol's ``distance_sigma``).

Failure is censored data: breakdown scatters about where the film gives way (a 3 % σ, as the
simulated world draws it; analysis.curve.rupture: electrical breakdown, EMI or the stretch bound, the
first along the curve continued past loss of tension, which wrinkles the film but breaks nothing, and
which made a kink in the objective where it traded places with breakdown), and a run says only that
it fell between the top intact level and the level that broke (or above the top intact level, if
none broke). That probability P is one likelihood term a run, as a deviance residual
±√(−2 ln(P/P_best)) (P_best: the most any failure voltage could give the bracket; the sign that of
the model's failure voltage less the likeliest one). A level that held above the model's failure
voltage is compared with the curve continued past it, through breakdown (a strength, which
scatters) and loss of tension, to where the equilibrium ends, and held there
(analysis.curve.intact_angles); so the objective stays continuous and has no kink where the model's
failure voltage crosses a level. (``censoring="hinge"``, the earlier rule: a one-sided penalty for
each intact level above the model's failure, the observed breakdown unused; kept so the two can be
measured side by side.)

Global before local: a grid over the free parameters in log space (±1.3 decades about the start,
the zero solved in closed form at each node), then least squares from each basin's lowest node
(three or more parameters: the lowest nodes as well, up to PICKS). A fit whose
χ² is improbable (p < 0.001) is reported as a misfit (``success`` false), never as a tiny σ; a
degeneracy is diagnosed from the Jacobian at the solution.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from .actuator import Actuator
from .errors import InputError
from .curve import RUPTURES, analyse, curve_end_voltage, intact_angles, rupture
from .fit import DEFAULT_BOUNDS, FITTABLE, FitError, FitResult, _finite, _profile_intervals
from .geometry import deflection

HINGE = 0.03  # relative voltage scale of the censoring penalty: breakdown scatters by a few % about the model
GRID_SPAN = 1.3  # decades either side of the start
MISFIT_P = 1e-3
DEGENERATE = 1e-7  # smallest/largest singular value of the unit-column Jacobian below which the fit is refused:
# measured, well-posed fits ~2e-5 ((μ, k, B0) with B0 at its floor included), μ, ε, k and B0 together 1.5e-8
# (the angles see μ/ε, k/μ and B0/μ; only the breakdown tells μ from ε), and adding Ec 3e-20
PICKS = 6  # at most this many grid nodes polished by least squares: one per basin (see _basins)


@dataclass
class Readings:
    """What a fit needs of a run, in measurement space (SI)."""

    volts: np.ndarray  # V per point (0 V points pin the zero)
    reading: np.ndarray  # m: mean laser reading per point (not zeroed)
    sigma: np.ndarray  # m: its 1σ
    position: np.ndarray  # int: which laser position each point was taken at
    distances: np.ndarray  # m: nominal spot distance of each position
    distance_sigma: np.ndarray  # m: their 1σ (the prior)
    surface: str = "active"
    sign: float = 1.0
    observed_failure: float | None = None  # V: where the film broke down, if it did
    run: np.ndarray | None = None  # int per point: which run (each has its own laser zero); None: one run
    length: float | None = None  # m: the active length as measured at 0 V (a prior on the model's La)
    length_sigma: float = 0.5e-3  # m
    times: np.ndarray | None = None  # s per point: when it was read (the mean time of its samples)
    drive: tuple[np.ndarray, np.ndarray] | None = None  # (s, V): the run's voltage, piecewise linear
    not_of_the_arc: int = 0  # samples left out as readings of the end face, the far side or past the tip


@dataclass
class MeasurementFit(FitResult):
    """A fit in measurement space: FitResult's parameters and goodness of fit, and beside them the
    nuisance parameters, the censoring and the residual diagnostics."""

    nuisance: dict = field(default_factory=dict)  # name -> {"value", "sigma", "units", "prior"}
    censored: dict = field(default_factory=dict)  # what the censoring used
    fitted_reading: np.ndarray = field(default_factory=lambda: np.empty(0))
    off_arc: int = 0  # points whose model spot is past the arc's end (end cap or miss)
    starts: int = 0  # grid nodes polished
    runs_p: float = 1.0  # runs test of the residuals' signs (too few runs: a systematic misfit)
    material: str = "neo-hookean"  # the model tier fitted (analysis.curve.MATERIALS)
    layers: str = "uniform"  # analysis.curve.LAYERS
    n_params: int = 0  # every fitted number: parameters and nuisances (for AIC/BIC)
    viscoelastic: object | None = None  # analysis.dynamics.Viscoelastic when the dynamics tier was fitted
    sigma_linear: np.ndarray = field(default_factory=lambda: np.empty(0))  # from the Jacobian alone
    lower95: np.ndarray = field(default_factory=lambda: np.empty(0))  # the 95 % profile interval
    upper95: np.ndarray = field(default_factory=lambda: np.empty(0))
    at_bound: dict = field(default_factory=dict)  # name -> "lower"/"upper": its 68 % interval runs to the fit's bound
    curve_end: tuple | None = None  # (V, σ V, the nearest measured level V) where the model's curve ends near a level

    def to_json_dict(self) -> dict:
        doc = super().to_json_dict()
        model = {"material": self.material, "layers": self.layers,
                 "dynamics": "equilibrium" if self.viscoelastic is None else "viscoelastic"}
        if self.viscoelastic is not None:
            model.update(modulus_ratio=list(self.viscoelastic.modulus_ratio),
                         relaxation_time=list(self.viscoelastic.relaxation_time), relaxation_time_units="s",
                         inertia="left out (massless: a staircase is slow against the actuator's resonance)")
        if self.material == "gent":
            from .curve import gent_limit
            model["gent_limit"] = gent_limit(self.actuator)
        for n, sl, lo, hi in zip(self.names, self.sigma_linear, self.lower95, self.upper95):
            doc["parameters"][n].update(_finite({"sigma_linear": float(sl), "lower95": float(lo), "upper95": float(hi)}))
            if n in self.at_bound:
                doc["parameters"][n]["interval_reaches_bound"] = self.at_bound[n]
        if self.curve_end is not None:
            doc["curve_end_near_a_level"] = _finite({"voltage": self.curve_end[0], "sigma": self.curve_end[1],
                                                     "level": self.curve_end[2]})
        doc.update(_finite({"nuisance": self.nuisance, "censoring": self.censored, "off_arc_points": self.off_arc,
                            "space": "laser reading (m)", "starts": self.starts, "runs_test_p": self.runs_p,
                            "model": model, "n_fitted": self.n_params}))
        return doc


class _Model:
    def __init__(self, base: Actuator, free: list[str], data: Readings, material: str = "neo-hookean",
                 layers: str = "uniform", viscoelastic=None, censoring: str = "interval"):
        self.base, self.free, self.d, self.material, self.layers = base, free, data, material, layers
        self.visco, self.censoring = viscoelastic, censoring
        self.n_free, self.n_pos = len(free), data.distances.size
        self.V = np.asarray(data.volts, float)
        self.run = np.zeros(self.V.size, dtype=int) if data.run is None else np.asarray(data.run, int)
        self.n_zero = int(self.run.max()) + 1 if self.run.size else 1
        self._angles: dict[bytes, tuple] = {}  # the physics at recent parameters (see _physics)
        self._best: dict[tuple, tuple] = {}  # each bracket's likeliest failure voltage (see _likeliest)

    def actuator(self, logp: np.ndarray) -> Actuator:
        return self.base.with_(**{n: float(np.exp(x)) for n, x in zip(self.free, logp)})

    def predict(self, p: np.ndarray, flag: bool = True):
        """(model readings, censoring residuals, off-arc mask (None if not ``flag``), analysis) for the
        full parameter vector."""
        z = p[self.n_free:self.n_free + self.n_zero][self.run]
        x = p[self.n_free + self.n_zero:][self.d.position]
        a, res, theta = self._physics(p[:self.n_free])
        defl, on = deflection(theta, x, res.length, a.spring_outer_radius, self.d.surface, flag)
        if self.censoring == "hinge":  # the earlier rule, as it was: against the paper's failure voltage
            vf = res.failure.voltage
            hinge = np.where(self.V > vf, (self.V - vf) / (HINGE * np.maximum(self.V, 1.0)), 0.0)
        else:  # the breakdown a run sees: where the film gives way (loss of tension breaks nothing)
            hinge = self._interval(rupture(res)[1].voltage)
        return z + self.d.sign * defl, hinge, (~on & (theta > 0)) if flag else None, res

    def _physics(self, logp: np.ndarray):
        """(actuator, analysis, angle at each point) for the physical parameters. Kept for the last few: a
        finite-difference column of a nuisance (a zero, a spot distance) leaves them unchanged, and
        tier 4 integrates the whole run for each (the same inputs give the same numbers)."""
        key = np.ascontiguousarray(logp, float).tobytes()
        hit = self._angles.get(key)
        if hit is not None:
            return hit
        a = self.actuator(logp)
        res = analyse(a, self.V, self.material, self.layers)
        if self.visco is None:  # an intact level past the nominal breakdown is on the curve still
            theta = intact_angles(a, self.V, self.material, self.layers, res)
        else:  # tier 4: the angle when each point was read, after the run's whole voltage history; the
            # censoring stays the relaxed model's failure voltage (breakdown scatters about it), so a
            # level that held is compared at its angle and the objective stays continuous
            from .dynamics import angles_at

            theta, _ = angles_at(a, self.visco, self.d.times, self.d.drive[0], self.d.drive[1], self.material,
                                 rtol=1e-10, breakdown=False, layers=self.layers)
            theta = np.where(np.isfinite(theta), theta, res.failure.angle)  # past the stretch bound
        if len(self._angles) >= 8:
            self._angles.pop(next(iter(self._angles)))
        self._angles[key] = (a, res, theta)
        return a, res, theta

    def _interval(self, vf: float) -> np.ndarray:
        """The breakdown, drawn about ``vf`` (where the film gives way) with a 3 % σ, fell between each run's
        top intact level and the level that broke (or above the top intact level, if none broke): one
        deviance residual per run, ±√(−2 ln(P/P_best)), so that the sum of squares is the censored
        likelihood's up to a constant that does not depend on the parameters.

        A bracket's residual carries the sign of vf − v* (v*: the failure voltage that makes the bracket
        likeliest, P_best = P(v*)), as a GLM's deviance residual carries sign(y − μ). Unsigned, it had a
        kink at its zero, where a fit ends: the forward differences there straddled it, gave a column of
        ~0, and the linearised covariance lost the breakdown (Ec fitted beside μ and ε: σ 3e4 times Ec).
        A run that never broke (survival only) is monotone in vf and stays positive."""
        from scipy.special import log_ndtr

        out = np.zeros(self.n_zero)
        if not math.isfinite(vf):
            return out
        for j in range(self.n_zero):
            v = self.V[(self.run == j) & (self.V > 0)]
            if v.size == 0:
                continue
            top = float(v.max())
            hi = self.d.observed_failure if self.n_zero == 1 else None  # several runs: survival only (coarser)
            if hi is not None and hi <= top:
                hi = None  # no bracket (it broke on the way down): what the run says is that it held to its top
            if hi is None:
                out[j] = math.sqrt(max(-2.0 * float(log_ndtr(-(top - vf) / (HINGE * max(vf, 1.0)))), 0.0))
                continue
            v_best, lp_best = self._likeliest(top, hi)
            dev = max(-2.0 * (_log_bracket(vf, top, hi) - lp_best), 0.0)
            out[j] = math.copysign(math.sqrt(dev), vf - v_best)
        return out

    def _likeliest(self, top: float, hi: float) -> tuple[float, float]:
        """(v*, ln P(v*)): the failure voltage that makes the bracket (top, hi] likeliest, and that
        probability (σ ∝ vf, so v* sits a little off the bracket's middle); kept per bracket."""
        key = (top, hi)
        hit = self._best.get(key)
        if hit is None:
            sol = optimize.minimize_scalar(lambda x: -_log_bracket(x, top, hi), bounds=(top, hi), method="bounded",
                                           options={"xatol": 1e-10 * hi})
            hit = self._best[key] = (float(sol.x), -float(sol.fun))
        return hit

    def residuals(self, p: np.ndarray) -> np.ndarray:
        try:
            m, hinge, _, _ = self.predict(p, flag=False)
        except InputError:  # an infeasible parameter set (an ActuatorError, a Gent limit below the prestretch)
            n_c = self.V.size if self.censoring == "hinge" else self.n_zero
            return np.full(self.V.size + n_c + self.n_pos + (self.d.length is not None), 1e6)
        prior = (p[self.n_free + self.n_zero:] - self.d.distances) / self.d.distance_sigma
        extra = [] if self.d.length is None else [(self._length0(p) - self.d.length) / self.d.length_sigma]
        out = np.concatenate([(m - self.d.reading) / self.d.sigma, hinge, prior, extra])
        return np.where(np.isfinite(out), out, 1e6)

    def jacobian(self, p: np.ndarray, step: float, hi: np.ndarray | None = None) -> np.ndarray:
        """∂residuals/∂p: forward differences for the physical parameters (one model evaluation each,
        ``step`` relative, as least_squares' own '2-point' rule, backwards at an upper bound), and the
        nuisances in closed form or on the geometry alone: the physics does not depend on them, so
        differencing them through the whole model (as a generic Jacobian does) costs evaluations for
        nothing. A fit's Jacobians were three quarters of its time."""
        r0 = self.residuals(p)
        J = np.zeros((r0.size, p.size))
        k, nz, nd = self.n_free, self.n_zero, self.V.size
        for i in range(k):
            h = step * max(1.0, abs(float(p[i])))
            if hi is not None and p[i] + h > hi[i]:
                h = -h
            q = p.copy()
            q[i] += h
            J[:, i] = (self.residuals(q) - r0) / h
        bad = np.abs(r0) >= 1e6  # residuals() marks infeasible parameters and non-finite rows so
        if bad.all():  # an infeasible parameter set: no physics to differentiate the nuisances on
            return J
        J[np.arange(nd), k + self.run] = 1.0 / self.d.sigma  # each run's zero shifts its readings
        a, res, theta = self._physics(p[:k])
        x = p[k + nz:][self.d.position]
        hx = 1e-6 * np.maximum(np.abs(x), 1e-3)
        up, _ = deflection(theta, x + hx, res.length, a.spring_outer_radius, self.d.surface, False)
        dn, _ = deflection(theta, x - hx, res.length, a.spring_outer_radius, self.d.surface, False)
        dd = self.d.sign * (up - dn) / (2.0 * hx) / self.d.sigma
        J[np.arange(nd), k + nz + self.d.position] = np.where(np.isfinite(dd), dd, 0.0)
        n_c = nd if self.censoring == "hinge" else nz
        j = np.arange(self.n_pos)
        J[nd + n_c + j, k + nz + j] = 1.0 / self.d.distance_sigma  # the distances' priors
        J[bad, k:] = 0.0  # a marked row is a constant
        return J

    def _length0(self, p: np.ndarray) -> float:
        return self._physics(p[:self.n_free])[1].length  # La = λ1i L1, the rest state's (cached)

    def best_zero(self, logp: np.ndarray) -> tuple[np.ndarray, float]:
        """Each run's zero in closed form at nominal distances, and the χ² there (the grid's objective)."""
        p = np.concatenate([logp, np.zeros(self.n_zero), self.d.distances])
        try:
            m, hinge, _, _ = self.predict(p, flag=False)
        except InputError:  # an infeasible parameter set (an ActuatorError, a Gent limit below the prestretch)
            return np.zeros(self.n_zero), math.inf
        w = 1.0 / self.d.sigma**2
        z = np.array([np.sum((w * (self.d.reading - m))[self.run == j]) / max(np.sum(w[self.run == j]), 1e-300)
                      for j in range(self.n_zero)])
        r = (m + z[self.run] - self.d.reading) / self.d.sigma
        chi2 = float(np.sum(r**2) + np.sum(hinge**2))
        return z, chi2 if math.isfinite(chi2) else math.inf


def fit_readings(base: Actuator, data: Readings, free: list[str], bounds: dict | None = None,
                 grid: int = 9, profile: bool = True, material: str = "neo-hookean",
                 layers: str = "uniform", progress=None, viscoelastic=None,
                 censoring: str = "interval") -> MeasurementFit:
    """Fit the ``free`` parameters of ``base`` (the prior) to laser readings, with nuisance parameters,
    with the film ``material`` ("neo-hookean" or "gent": Gent's limit from the prior or its default);
    with ``viscoelastic`` (an analysis.dynamics.Viscoelastic, its branches held fixed) the model is
    tier 4, each point compared at the time it was read after the run's voltage history."""
    if viscoelastic is not None:
        if data.times is None or data.drive is None or data.run is not None:
            raise FitError("--dynamics viscoelastic needs one run's reading times and voltage history")
    if material == "gent" and base.gent_limit is None:
        from .curve import gent_limit
        base = base.with_(gent_limit=gent_limit(base))
    for n in free:
        if n not in FITTABLE:
            raise FitError(f"--free: {n!r} cannot be fitted (one of {', '.join(FITTABLE)})")
    if len(set(free)) != len(free) or not free:
        raise FitError("--free: give one or more distinct parameters")
    ok = np.isfinite(data.volts) & np.isfinite(data.reading) & np.isfinite(data.sigma) & (data.sigma > 0)
    data = Readings(data.volts[ok], data.reading[ok], data.sigma[ok], data.position[ok], data.distances,
                    data.distance_sigma, data.surface, data.sign, data.observed_failure,
                    None if data.run is None else np.asarray(data.run)[ok], data.length, data.length_sigma,
                    None if data.times is None else np.asarray(data.times)[ok], data.drive)
    n_on = int(np.count_nonzero(data.volts > 0))
    if n_on < len(free) + 1:
        raise FitError(f"too few valid points above 0 V: {n_on} for {len(free)} free parameter(s)")
    if censoring not in ("interval", "hinge"):
        raise FitError(f"censoring: 'interval' or 'hinge', got {censoring!r}")
    model = _Model(base, free, data, material, layers, viscoelastic, censoring)
    for j in range(model.n_zero):
        if not np.any((data.volts == 0) & (model.run == j)):
            raise FitError("no 0 V readings" + (f" in run {j}" if model.n_zero > 1 else "") +
                           ": the laser's zero cannot be fitted")
    bnds = {**DEFAULT_BOUNDS, **(bounds or {})}
    lo_p = np.log([bnds[n][0] for n in free])
    hi_p = np.log([bnds[n][1] for n in free])
    start = []
    for n, lo_, hi_ in zip(free, lo_p, hi_p):
        v = getattr(base, n)
        v = (base.k if n == "spring_rate" else base.B0) if v is None else v
        start.append(float(np.clip(math.log(v), lo_ + 1e-4, hi_ - 1e-4)))
    start = np.array(start)
    # ---- global: a grid in log space, the zero in closed form at each node ----
    axis = np.linspace(-GRID_SPAN, GRID_SPAN, grid) * math.log(10.0)
    nodes = []
    for offs in itertools.product(axis, repeat=len(free)):
        logp = np.clip(start + np.array(offs), lo_p + 1e-4, hi_p - 1e-4)
        z, chi2 = model.best_zero(logp)
        nodes.append((chi2, logp, z))
    picks = _basins(nodes, grid, len(free))
    if len(free) >= 3:  # a valley this long and flat that one polish can crawl along it: more starts
        ranked = sorted((nd for nd in nodes if math.isfinite(nd[0])), key=lambda t: t[0])
        picks += [nd for nd in ranked if all(nd is not q for q in picks)][:max(PICKS - len(picks), 0)]
    picks = picks or [(math.inf, start, np.zeros(model.n_zero))]
    # ---- local: least squares from the best nodes, over parameters and nuisances ----
    span = 10.0 * data.distance_sigma  # a spot 10σ from where it was put is a blunder, not a nuisance
    nz = model.n_zero
    lo = np.concatenate([lo_p, np.full(nz, -np.inf), data.distances - span])
    hi = np.concatenate([hi_p, np.full(nz, np.inf), data.distances + span])
    xs = np.concatenate([np.ones(len(free)), np.full(nz, 1e-4), np.full(data.distances.size, 1e-3)])
    # an adaptive integrator's answer moves by ~rtol as the parameters move (its steps change): the
    # finite differences of tier 4 step far above that (1e-5 against rtol 1e-10), or its Jacobian is noise
    ds, ds_profile = (1e-8, 1e-7) if viscoelastic is None else (1e-5, 1e-5)
    def jac(x: np.ndarray) -> np.ndarray:
        return model.jacobian(x, ds, hi)

    best = None
    for _, logp, z in picks:  # each basin's floor, loosely; then the best one to the last digits
        x0 = np.concatenate([logp, z, data.distances])
        sol = optimize.least_squares(model.residuals, x0, jac=jac, bounds=(lo, hi), method="trf", x_scale=xs,
                                     xtol=1e-6, ftol=1e-6, gtol=1e-6, max_nfev=50 * x0.size)
        if best is None or sol.cost < best.cost:
            best = sol
    sol = optimize.least_squares(model.residuals, best.x, jac=jac, bounds=(lo, hi), method="trf", x_scale=xs,
                                 xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200 * best.x.size)
    if sol.cost > best.cost:
        sol = best
    # degeneracy is collinearity, not scale: each column to unit length first. A parameter whose estimate
    # sits at zero has a vanishing column in log space (∂r/∂ln B0 = B0 ∂r/∂B0), which made the raw condition
    # number ~1e10 and refused 31 of 600 seeded (μ, k, B0) runs whose B0 ran to its floor: the tail of the
    # estimates where the truth is missed, so the coverage of the rest was inflated (68 % intervals 74 %)
    J = sol.jac
    norm = np.linalg.norm(J, axis=0)
    norm = np.where(norm > 0, norm, 1.0)
    Jn = J / norm
    sv = np.linalg.svd(Jn, compute_uv=False)
    if sv[-1] <= DEGENERATE * sv[0]:
        raise FitError(f"the data cannot separate {', '.join(free)} (with the laser's zero and spot distances "
                       f"beside them): the Jacobian at the solution is singular (condition number "
                       f"{sv[0] / max(sv[-1], 1e-300):.2g}, its columns scaled to unit length); fix one of them")
    cov = np.linalg.inv(Jn.T @ Jn) / np.outer(norm, norm)
    k = len(free)
    vals = np.exp(sol.x[:k])
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    sig = vals * sd[:k]
    corr = cov[:k, :k] / np.outer(np.maximum(sd[:k], 1e-300), np.maximum(sd[:k], 1e-300))
    m, hinge, off, res = model.predict(sol.x)
    chi2 = float(np.sum(sol.fun**2))
    bracketed = (censoring == "interval" and nz == 1 and data.observed_failure is not None
                 and data.volts.size > 0 and data.observed_failure > float(data.volts.max()))  # as _interval
    dof = int(data.volts.size - k - nz + (data.length is not None) + bracketed)
    # a distance prior: a residual and a parameter each; the measured length: a residual; a breakdown
    # bracketed between two levels: a datum
    p = float(stats.chi2.sf(chi2, dof)) if dof > 0 else math.nan
    a_fit = model.actuator(sol.x[:k])
    grad = np.zeros(sol.x.size)
    for i in range(k):
        h = 1e-6
        xp, xm = sol.x.copy(), sol.x.copy()
        xp[i] += h
        xm[i] -= h
        try:
            grad[i] = (analyse(model.actuator(xp[:k]), (), material, layers).failure.voltage
                       - analyse(model.actuator(xm[:k]), (), material, layers).failure.voltage) / (2 * h)
        except InputError:  # an infeasible parameter set (an ActuatorError, a Gent limit below the prestretch)
            grad[i] = math.nan
    vf_sigma = float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    curve_end = _end_near_a_level(model, sol.x[:k], cov[:k, :k], data, material, layers)
    sig_lin = sig.copy()
    if profile:
        def prof_jac(x: np.ndarray) -> np.ndarray:
            return model.jacobian(x, ds_profile, hi)

        lower, upper = _profile_intervals(model.residuals, sol.x, lo, hi, sd, float(np.sum(sol.fun**2)), only=k,
                                          x_scale=xs, progress=progress, diff_step=ds_profile,
                                          jac=prof_jac)
        # σ is the larger of the linearised σ and the 68 % profile interval's wider half (Δχ² = 1: the two
        # agree where the likelihood is quadratic; the wider half guards a likelihood that is not, the
        # linearised σ an interval cut short by a bound). Measured over 200 seeded runs a case, every case
        # on target (README, fits). The half-width alone (the rule before) fell to ±2σ 88 % for (μ, k, B0)
        # once the fits whose B0 ran to its floor were no longer refused: their intervals end at the floor.
        lo95, hi95 = _profile_intervals(model.residuals, sol.x, lo, hi, sd, float(np.sum(sol.fun**2)), only=k,
                                        x_scale=xs, rise=4.0, diff_step=ds_profile,
                                        jac=prof_jac)
        sig = np.maximum(sig_lin, np.maximum(np.exp(upper) - vals, vals - np.exp(lower)))
    else:  # the linearised intervals, cut at the fit's bounds (an estimate at zero has an enormous σ in log space)
        lower, upper = np.maximum(sol.x[:k] - sd[:k], lo[:k]), np.minimum(sol.x[:k] + sd[:k], hi[:k])
        lo95, hi95 = np.maximum(sol.x[:k] - 2 * sd[:k], lo[:k]), np.minimum(sol.x[:k] + 2 * sd[:k], hi[:k])
    # an interval that runs to the fit's bound: the data bound that parameter from one side only, and the
    # others' profiles were minimised with it held at that bound (measured: in 49 of 200 seeded (μ, k, B0)
    # runs B0's interval ran to its floor, and there the 68 % intervals held the truth in 35-39 %; in the
    # other 151, 82 %; together 70-72 %)
    at_bound = {n: ("lower" if lower[i] <= lo[i] else "upper") for i, n in enumerate(free)
                if lower[i] <= lo[i] or upper[i] >= hi[i]}
    nuisance = {(f"laser_zero_{j}" if nz > 1 else "laser_zero"): {"value": float(sol.x[k + j]), "sigma": float(sd[k + j]),
                                                                  "units": "m", "prior": None} for j in range(nz)}
    for j, (x_nom, xs) in enumerate(zip(data.distances, data.distance_sigma)):
        nuisance[f"spot_distance_{j}"] = {"value": float(sol.x[k + nz + j]), "sigma": float(sd[k + nz + j]),
                                          "units": "m", "prior": {"value": float(x_nom), "sigma": float(xs)}}
    if data.length is not None:
        nuisance["active_length"] = {"value": float(analyse(a_fit, (), material).length), "sigma": None, "units": "m",
                                     "prior": {"value": float(data.length), "sigma": float(data.length_sigma)},
                                     "note": "the model's La at the fit, against the measured one"}
    intact = data.volts[data.volts > 0]
    gives_mode, gives = rupture(res)
    censored = {"intact_levels_up_to": float(intact.max()) if intact.size else None,
                "levels_above_model_failure": int(np.count_nonzero(data.volts > res.failure.voltage)),
                "model_breakdown": float(gives.voltage), "model_breakdown_mode": gives_mode,
                "observed_breakdown": data.observed_failure, "units": "V",
                "method": censoring,
                "rule": (f"interval-censored: the breakdown is drawn about the model's breakdown (where the film "
                         f"gives way: {'/'.join(RUPTURES)}, loss of tension breaks nothing) with a "
                         f"{HINGE:.0%} σ and fell between the top intact level and the level that broke (above "
                         "the top intact level if none broke; several runs: survival only); one likelihood term "
                         "a run" if censoring == "interval" else
                         f"an intact level bounds the model's failure voltage from below (a hinge penalty on a "
                         f"{HINGE:.0%} scale, the scatter of breakdown about the model); the observed breakdown "
                         "is reported, not fitted")}
    runs_p = _runs_p((m - data.reading) / data.sigma)
    success = bool(sol.success) and (not math.isfinite(p) or p >= MISFIT_P) and runs_p >= MISFIT_P
    message = str(sol.message)
    if math.isfinite(p) and p < MISFIT_P:
        message = (f"MISFIT: chi2/dof = {chi2:.4g}/{dof} (p = {p:.2g}): the model or the stated uncertainties do "
                   "not describe these data; the σ below are not to be trusted")
    elif runs_p < MISFIT_P:
        message = (f"MISFIT: the residuals run in long stretches of one sign (runs test p = {runs_p:.2g}): the "
                   "model misses a systematic effect (a lag, drift, a wrong geometry); the σ below are not to be "
                   "trusted")
    if at_bound:
        others = [n for n in free if n not in at_bound]
        message += (f"; ONE-SIDED: the 68 % {'profile' if profile else 'linearised'} interval of " + ", ".join(
            f"{n} runs to the fit's {side} bound ({bnds[n][0 if side == 'lower' else 1]:.3g})"
            for n, side in at_bound.items()) + ": the data bound it from one side only"
            + (f", and the intervals of {', '.join(others)} end where it reaches that bound (they can miss "
               "the truth)" if others else "") + "; fix it, or fit fewer parameters")
    if curve_end is not None:
        message += (f"; NEAR THE CURVE'S END: the model's equilibrium ends at {curve_end[0] / 1e3:.4g} ± "
                    f"{curve_end[1] / 1e3:.2g} kV, within {NEAR_END_SIGMAS:g} σ of the level at "
                    f"{curve_end[2] / 1e3:.4g} kV; past the end the angle is held, so the likelihood has a kink "
                    "there and the σ may be too small (leave that level out, or add levels below it)")
    return MeasurementFit(list(free), vals, sig, corr, chi2, dof, p, int(data.volts.size), success, message, a_fit,
                          res.failure.voltage, vf_sigma, res.failure_mode, data.observed_failure,
                          lower=np.exp(lower), upper=np.exp(upper), nuisance=nuisance, censored=censored,
                          sigma_linear=sig_lin, lower95=np.exp(lo95), upper95=np.exp(hi95),
                          fitted_reading=m, off_arc=int(np.count_nonzero(off)), starts=len(picks), runs_p=runs_p,
                          material=material, layers=layers, n_params=int(sol.x.size), viscoelastic=viscoelastic,
                          at_bound=at_bound, curve_end=curve_end)


NEAR_END_SIGMAS = 3.0  # a measured level this close to the model's curve end (in its σ) is flagged


def _end_near_a_level(model, x, cov, data, material: str, layers: str) -> tuple | None:
    """(end V, its σ, the nearest measured level) if the fitted curve ends within NEAR_END_SIGMAS σ
    (at least 1 V) of a measured level, else None. σ from the covariance by central differences."""
    a = model.actuator(x)
    v_end = curve_end_voltage(a, material, layers)
    levels = np.unique(data.volts[data.volts > 0])
    if v_end is None or levels.size == 0:
        return None
    grad = np.zeros(x.size)
    for i in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[i] += 1e-6
        xm[i] -= 1e-6
        ends = [curve_end_voltage(model.actuator(y), material, layers) for y in (xp, xm)]
        if any(e is None for e in ends):
            return None
        grad[i] = (ends[0] - ends[1]) / 2e-6
    sigma = float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    nearest = float(levels[np.argmin(np.abs(levels - v_end))])
    if abs(nearest - v_end) > max(NEAR_END_SIGMAS * sigma, 1.0):
        return None
    return v_end, sigma, nearest


def _log_bracket(vf: float, top: float, hi: float) -> float:
    """ln P(top < breakdown ≤ hi) for a breakdown drawn about ``vf`` with a HINGE relative σ, computed in
    the tail that does not cancel."""
    from scipy.special import log_ndtr

    s = HINGE * max(vf, 1.0)
    a, b = (top - vf) / s, (hi - vf) / s
    if a > 0:  # both bounds above vf: the upper tails
        la, lb = float(log_ndtr(-a)), float(log_ndtr(-b))
    else:
        la, lb = float(log_ndtr(b)), float(log_ndtr(a))
    return la + math.log1p(-math.exp(min(lb - la, 0.0))) if lb < la else -1e3


def _basins(nodes: list, grid: int, k: int) -> list:
    """The grid's local minima (no lower node among the 3^k - 1 around it, diagonals included, so a
    valley across the axes is one basin, not a string of them), best first, at most PICKS: one start
    per basin, where the lowest nodes overall mostly lie in one valley and polish to one answer."""
    chi = np.array([nd[0] for nd in nodes]).reshape((grid,) * k)
    finite = np.isfinite(chi)
    padded = np.pad(np.where(finite, chi, np.inf), 1, constant_values=np.inf)
    lowest = np.full(chi.shape, True)
    for off in itertools.product((-1, 0, 1), repeat=k):
        if any(off):
            sl = tuple(slice(1 + o, 1 + o + grid) for o in off)
            lowest &= chi <= padded[sl]
    idx = np.flatnonzero((lowest & finite).reshape(-1))
    idx = idx[np.argsort(chi.reshape(-1)[idx])][:PICKS]
    return [nodes[i] for i in idx]


def _runs_p(resid: np.ndarray) -> float:
    """One-sided Wald-Wolfowitz runs test on the residuals' signs in time order: the probability of
    this few runs (or fewer) if the residuals were independent. Too few runs is a systematic misfit
    that χ² alone can hide when there are many points."""
    r = np.asarray(resid, float)
    r = r[np.isfinite(r)]
    pos = r > 0
    n1, n2 = int(pos.sum()), int((~pos).sum())
    n = n1 + n2
    if n1 == 0 or n2 == 0 or n < 20:
        return 1.0
    runs = 1 + int(np.count_nonzero(pos[1:] != pos[:-1]))
    mu = 2.0 * n1 * n2 / n + 1.0
    var = (mu - 1.0) * (mu - 2.0) / (n - 1.0)
    return float(stats.norm.cdf((runs - mu) / math.sqrt(var))) if var > 0 else 1.0
