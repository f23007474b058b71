"""Speed against error for every solver approach, side by side in one run.

For one curve of 1000 voltages with failure analysis: a naive per-voltage scipy.optimize.fsolve on
eqs. 21-22 (as a lab script would write it), numpy.roots on the notes' quartics, and the project's
solver; each against an independent 60-digit reference (tests/reference_model.py). Errors are
reported on a linear grid (0.1 %-99.9 % of the failure voltage) and on a log grid from 1 mV (the
small-voltage hard case). Then the design-sweep throughput.

    python bench/model_speed_vs_error.py [--designs 1000000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mpmath as mp
import numpy as np
from scipy.optimize import fsolve

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.actuator import Actuator  # noqa: E402
from analysis.curve import analyse  # noqa: E402
from analysis.sweep import sweep  # noqa: E402
from tests.support.model_cases import CONSISTENT  # noqa: E402
from tests.support.reference_gent import GentReference  # noqa: E402
from tests.support.reference_model import Reference  # noqa: E402


def naive_fsolve(a: Actuator, volts: np.ndarray):
    """What a typical lab script does: eqs. 21-22 in (λ, D) solved by fsolve at each voltage."""
    S0, S1, ak, aB, l2p, lf = a.S0, a.S1, a.alpha_k, a.alpha_B, a.prestretch_circ, a.lambda_free
    l1i = fsolve(lambda x: (x - l2p**-2 * x**-3) * S0 + ak * (x - lf), 1.0, xtol=1e-14)[0]

    def eqs(x, phi_t):
        lam, D = x
        e21 = l2p**-2 * lam**-3 * D**2 * S1 - ((lam - l2p**-2 * lam**-3) * S0 + ak / 2 * (lam + l1i - 2 * lf)
                                                + aB * (lam - l1i))
        e22 = phi_t - l2p**-2 * lam**-2 * D
        return [e21, e22]

    lam = np.empty(volts.size)
    guess = [l1i, 0.0]
    for i, V in enumerate(volts):
        sol = fsolve(eqs, guess, args=(V / a.voltage_scale,), xtol=1e-14)
        lam[i] = sol[0]
        guess = sol
    # failure: each criterion with eq. 21, solved for (λ, D) from a guess near the top of the curve
    def eq21(lam, D):
        return l2p**-2 * lam**-3 * D**2 * S1 - ((lam - l2p**-2 * lam**-3) * S0 + ak / 2 * (lam + l1i - 2 * lf)
                                                + aB * (lam - l1i))
    Ect = a.breakdown_field_tilde
    crits = {"EB": lambda lam, D: D - Ect * lam * l2p, "LT1": lambda lam, D: D**2 - (lam**4 * l2p**2 - 1),
             "LT2": lambda lam, D: D**2 - (lam**2 * l2p**4 - 1)}
    found = {}
    for m, c in crits.items():
        sol, info, ier, _ = fsolve(lambda x: [eq21(*x), c(*x)], [0.5 * (l1i + lf), 10.0], full_output=True, xtol=1e-14)
        if ier == 1 and l1i < sol[0] <= min(a.stretch_limit, lf):
            found[m] = sol[0]
    found["STRETCH"] = min(a.stretch_limit, lf)
    mode = min(found, key=found.get)
    lam_f = found[mode]
    D_f = np.sqrt(l2p**2 * lam_f**3 * ((lam_f - l2p**-2 * lam_f**-3) * S0 + ak / 2 * (lam_f + l1i - 2 * lf)
                                       + aB * (lam_f - l1i)) / S1)
    v_fail = D_f * l2p**-2 * lam_f**-2 * a.voltage_scale
    return (lam - l1i) * a.angle_scale, v_fail, l1i


def numpy_roots(a: Actuator, volts: np.ndarray):
    """A general-purpose polynomial root finder on the notes' quartics, one voltage at a time."""
    S0, S1, ak, aB, l2p, lf = a.S0, a.S1, a.alpha_k, a.alpha_B, a.prestretch_circ, a.lambda_free
    c0 = S0 / l2p**2

    def pos_root(coeffs, lower):
        r = np.roots(coeffs)
        r = r[(np.abs(r.imag) < 1e-9) & (r.real > lower)].real
        return r.min() if r.size else np.nan

    l1i = pos_root([S0 + ak, -ak * lf, 0, 0, -c0], 0)
    A = S0 + ak / 2 + aB
    b = ak / 2 * (l1i - 2 * lf) - aB * l1i
    Ect = a.breakdown_field_tilde
    lam_c = min(a.stretch_limit, lf)
    cands = [pos_root([A, b, -S1 * Ect**2, 0, -c0], l1i),
             pos_root([(A - S1) * l2p**2, b * l2p**2, 0, 0, S1 - S0], l1i),
             pos_root([A * l2p**2, b * l2p**2, -S1 * l2p**4, 0, S1 - S0], l1i), lam_c]
    lam_f = min(c for c in cands if np.isfinite(c) and c <= lam_c)
    f = lambda lam: (lam - l2p**-2 * lam**-3) * S0 + ak / 2 * (lam + l1i - 2 * lf) + aB * (lam - l1i)  # noqa: E731
    v_fail = np.sqrt(f(lam_f) / (lam_f * l2p**2 * S1)) * a.voltage_scale
    lam = np.array([pos_root([A - (V / a.voltage_scale) ** 2 * l2p**2 * S1, b, 0, 0, -c0], l1i - 1e-12)
                    for V in volts])
    return (lam - l1i) * a.angle_scale, v_fail, l1i


def project(a: Actuator, volts: np.ndarray):
    r = analyse(a, volts)
    return r.angle, r.failure.voltage, r.lambda_1i


def worst_error(angles, v_fail, l1i, ref, ref_angles, ref_fail):
    errs = [abs(float((mp.mpf(v_fail) - ref_fail) / ref_fail)), abs(float((mp.mpf(l1i) - ref.lam1i) / ref.lam1i))]
    for x, y in zip(angles, ref_angles):
        errs.append(float(abs(mp.mpf(x) - y) / abs(y)) if y != 0 else abs(x))
    return max(errs)


def timed(fn, *args, repeat: int):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--designs", type=int, default=1_000_000)
    args = ap.parse_args()
    a = CONSISTENT
    ref = Reference(a)
    _, ref_fail, _, _ = ref.failure()
    vf = float(ref_fail)
    grids = {"linear": np.linspace(1e-3 * vf, 0.999 * vf, 1000), "log from 1 mV": np.geomspace(1e-3, 0.999 * vf, 1000)}
    refs = {g: [(ref.lam_at(V) - ref.lam1i) * ref.angle_scale for V in v] for g, v in grids.items()}
    print(f"actuator: Table 1 with mu = 15 kPa, k = 200 N/m (failure {vf / 1e3:.4f} kV); 1000 voltages per curve")
    print(f"{'approach':<34}{'time / curve':>14}{'vs project':>12}{'worst rel. err (linear)':>26}{'(log from 1 mV)':>18}")
    rows = []
    for name, fn, rep in (("naive fsolve per voltage (eqs 21-22)", naive_fsolve, 3),
                          ("numpy.roots per voltage (quartics)", numpy_roots, 2),
                          ("project (Hermite + Newton in δ)", project, 200)):
        t, out = timed(fn, a, grids["linear"], repeat=rep)
        e_lin = worst_error(*out, ref, refs["linear"], ref_fail)
        e_log = worst_error(*fn(a, grids["log from 1 mV"]), ref, refs["log from 1 mV"], ref_fail)
        rows.append((name, t, e_lin, e_log))
    t_proj = rows[-1][1]
    for name, t, e_lin, e_log in rows:
        print(f"{name:<34}{t * 1e3:>11.3f} ms{t / t_proj:>11.0f}x{e_lin:>26.2e}{e_log:>18.2e}")

    gent_tier(a, t_proj)
    layer_tier(a, t_proj)

    rng = np.random.default_rng(0)
    n = args.designs
    kw = dict(prestretch_long=rng.uniform(1, 5, n), prestretch_circ=rng.uniform(1, 5, n),
              precompression=rng.uniform(0.4, 1, n))
    sweep(a, **{k: v[:1000] for k, v in kw.items()})  # warm-up
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        res = sweep(a, **kw)
        best = min(best, time.perf_counter() - t)
    m = 300
    t = time.perf_counter()
    for i in range(m):
        analyse(a.with_(**{k: float(v[i]) for k, v in kw.items()}))
    per_design_loop = (time.perf_counter() - t) / m
    print(f"\ndesign sweep, {n:,} random designs (λ1p, λ2p ∈ [1, 5], λs ∈ [0.4, 1]), one core:")
    print(f"  vectorised sweep: {n / best:,.0f} designs/s  ({best:.3f} s)")
    print(f"  one analyse() per design in a Python loop: {1 / per_design_loop:,.0f} designs/s "
          f"(sweep is {per_design_loop * n / best:.0f}x faster)")
    names, counts = np.unique(res.mode_names(), return_counts=True)
    print("  failure modes: " + ", ".join(f"{k} {c / n:.1%}" for k, c in zip(names, counts)))
    for material, layers, m_t in (("gent", "uniform", 300), ("neo-hookean", "per-layer", 100),
                                  ("gent", "per-layer", 100)):  # no vectorised sweep: one analyse() a design
        t = time.perf_counter()
        for i in range(m_t):
            analyse(a.with_(**{k: float(v[i]) for k, v in kw.items()}), (), material, layers)
        per = (time.perf_counter() - t) / m_t
        print(f"  {material}, {layers} (tiers 2-3), one analyse() per design: {1 / per:,.0f} designs/s")


def gent_tier(a: Actuator, t_nh: float) -> None:
    """Tier 2 (Gent film): time per curve against tier 1, worst error against its own 60-digit
    reference (tests/support/reference_gent.py), and tier 1's error against it (what the
    neo-Hookean simplification costs), for Jm from the VHB default to close to the stretch reached."""
    print("\nGent tier (Jm), 1000 voltages per curve; error against its reference on 100 of them "
          "(linear) and 100 from 1 mV (log)")
    print(f"{'Jm':>8}{'failure':>12}{'time / curve':>14}{'vs tier 1':>11}{'worst rel. err':>16}{'(log)':>10}"
          f"{'tier 1 off by (max |dθ|)':>26}")
    nh_fail = analyse(a).failure
    jm_tight = None
    for Jm in (1e6, 120.0, 40.0, 20.0, "tight"):
        if Jm == "tight":  # the lock-up just beyond the failure stretch of Jm = 20: the stiffening at its sharpest
            lam_f = analyse(a.with_(gent_limit=20.0), (), "gent").failure.lam
            l2 = a.prestretch_circ
            Jm = jm_tight = float(lam_f**2 + l2**2 + 1 / (lam_f**2 * l2**2) - 3) * 1.001
        g = a.with_(gent_limit=Jm)
        ref = GentReference(g, Jm)
        _, ref_fail, _, _ = ref.failure()
        vf = float(ref_fail)
        lin = np.linspace(1e-3 * vf, 0.999 * vf, 1000)
        t, r = timed(lambda: analyse(g, lin, "gent"), repeat=200)
        sub = {"lin": np.linspace(1e-3 * vf, 0.999 * vf, 100), "log": np.geomspace(1e-3, 0.999 * vf, 100)}
        errs = {}
        for k, v in sub.items():
            rr = analyse(g, v, "gent")
            refv = [(ref.lam_at(V) - ref.lam1i) * ref.angle_scale for V in v]
            errs[k] = worst_error(rr.angle, rr.failure.voltage, rr.lambda_1i, ref, refv, ref_fail)
        nh = analyse(a, lin)
        both = np.isfinite(nh.angle) & np.isfinite(r.angle)
        d = float(np.max(np.abs(nh.angle[both] - r.angle[both])))
        label = f"{Jm:.4g}" + ("*" if Jm == jm_tight else "")
        print(f"{label:>8}{vf / 1e3:>9.4f} kV{t * 1e3:>11.3f} ms{t / t_nh:>10.1f}x{errs['lin']:>16.2e}"
              f"{errs['log']:>10.2e}{np.degrees(d):>22.3f} deg")
    print(f"  (tier 1 fails at {nh_fail.voltage / 1e3:.4f} kV; * Jm 0.1 % above what the Jm = 20 failure stretch uses)")


def layer_tier(a: Actuator, t_nh: float) -> None:
    """Tier 3 (each layer's own stretch): what the paper's uniform approximation costs as the number
    of layers grows (its "n less than 20" rule, measured), the time per curve, and the error against
    the tier's own 60-digit reference where that is affordable."""
    from tests.support.reference_layers import LayersReference

    print("\nper-layer tier against the uniform model (the paper's approximation), 1000 voltages per curve")
    print(f"{'N':>5}{'failure, uniform':>18}{'per-layer':>12}{'error':>9}{'max angle, uniform':>20}{'per-layer':>11}"
          f"{'time / curve':>14}{'vs tier 1':>11}{'vs reference':>14}{'Gent per layer':>16}{'vs tier 1':>11}")
    for N in (1, 5, 10, 20, 50, 100, 200, 500):
        b = a.with_(active_layers=N)
        u, pl = analyse(b), analyse(b, (), "neo-hookean", "per-layer")
        V = np.linspace(0, 0.999 * pl.failure.voltage, 1000)
        t, _ = timed(lambda: analyse(b, V, "neo-hookean", "per-layer"), repeat=200)  # best of 200, as tier 1 (of 20 varied by 1.5x)
        g = analyse(b, (), "gent", "per-layer")  # tiers 2 and 3 together, over its own curve
        Vg = np.linspace(0, 0.999 * g.failure.voltage, 1000)
        tg, _ = timed(lambda: analyse(b, Vg, "gent", "per-layer"), repeat=200)
        ref_err = ""
        if N in (1, 10, 50):
            ref = LayersReference(b)
            _, rv, _, _ = ref.failure()
            vs = [float(rv) * x for x in (1e-4, 0.5, 0.99)]
            rr = analyse(b, vs, "neo-hookean", "per-layer")
            e = [abs(float((mp.mpf(th / b.angle_scale) - (ref.lam_at(x) - ref.lam1i)) / (ref.lam_at(x) - ref.lam1i)))
                 for x, th in zip(vs, rr.angle)]
            ref_err = f"{max(e + [abs(float((mp.mpf(pl.failure.voltage) - rv) / rv))]):.1e}"
        print(f"{N:>5}{u.failure.voltage / 1e3:>13.4f} kV{pl.failure.voltage / 1e3:>9.4f} kV"
              f"{abs(u.failure.voltage / pl.failure.voltage - 1):>9.1%}{np.degrees(u.failure.angle):>19.1f}°"
              f"{np.degrees(pl.failure.angle):>10.1f}°{t * 1e3:>11.3f} ms{t / t_nh:>10.1f}x{ref_err:>14}"
              f"{tg * 1e3:>13.3f} ms{tg / t_nh:>10.1f}x")


if __name__ == "__main__":
    main()
