"""Tier 4 (viscoelastic dynamics) against a tightly-toleranced independent integrator, and its limits:
relaxed (error ∝ τ/T), instantaneous (frozen branch), and failure while held."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from analysis.curve import analyse
from analysis.dynamics import RHO_STEEL, RHO_VHB, Viscoelastic, frequency_response, simulate
from lab.config import BENCHES, bench_from_toml

CRAWLER = bench_from_toml((BENCHES / "crawler.toml").read_text()).actuator


def _reference(a, v: Viscoelastic, t, vpp, freq, Jm: float | None = None):
    """The equations of docs/model.md written out again in numpy, integrated by SciPy's Radau at
    rtol 1e-12: direct λ form (no increment rewriting), masses from the geometry. ``Jm``: a Gent
    film (docs/model.md tier 2: the film's stress gains G; the branches stay neo-Hookean), its rest
    state and length La from tier 2 (held to its own 60-digit reference elsewhere)."""
    res = analyse(a) if Jm is None else analyse(a, (), "gent")
    l1, l2, S0, S1 = res.lambda_1i, a.prestretch_circ, a.S0, a.S1
    ak, aB, lf = a.alpha_k, a.alpha_B, a.lambda_free
    betas, taus = np.array(v.modulus_ratio), np.array(v.relaxation_time)
    D = 2 * a.spring_outer_radius - a.wire_diameter
    m = RHO_STEEL * math.pi * a.wire_diameter**2 / 4 * a.coils * math.pi * D + RHO_VHB * 2 * a.L1 * a.L2 * a.film_thickness * S0
    La = res.length
    M = v.inertia * (m * La**2 / 20 + v.end_cap_mass * La**2 / 4) * (a.L1 / (2 * a.spring_outer_radius)) ** 2
    C = a.shear_modulus * a.L1 * a.L2 * a.film_thickness

    def rhs(tt, y):
        lam, w, xi = y[0], y[1], y[2:]
        V = 0.5 * vpp * (1 - math.cos(2 * math.pi * freq * tt))
        q = (V / a.voltage_scale) ** 2 * l2**2 * S1
        G = 1.0 if Jm is None else Jm / (Jm - (lam**2 + l2**2 + lam**-2 * l2**-2 - 3))
        f = G * (lam - l2**-2 * lam**-3) * S0 + ak / 2 * (lam + l1 - 2 * lf) + aB * (lam - l1)
        le = lam / xi
        h = np.sum(S0 * betas * (le - le**-3) / xi)
        return np.concatenate([[w, -C / M * (f + h - q * lam)], xi * (le**2 - le**-2) / (4 * taus)])

    sol = solve_ivp(rhs, (0, t[-1]), np.concatenate([[l1, 0.0], np.full(betas.size, l1)]), method="Radau",
                    t_eval=t, rtol=1e-12, atol=1e-15)
    return (sol.y[0] - l1) * a.angle_scale


def test_against_a_tightly_toleranced_independent_integrator():
    v = Viscoelastic()
    t = np.linspace(0, 0.3, 301)
    got = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), rtol=1e-10)
    ref = _reference(CRAWLER, v, t, 6000.0, 20.0)
    assert math.isnan(got.failure_time)
    assert np.max(np.abs(got.angle - ref)) < 1e-8  # rad, the reference tolerance


@pytest.mark.parametrize("Jm", [40.0, 120.0])
def test_a_gent_film_moves_with_the_inertia_of_its_own_rest_length(Jm):
    """28.2: tier 4 with a Gent film took its inertia from the neo-Hookean rest length (M 12.6 % too
    large at Jm = 40): near the 20 Hz resonance the peak angle was 1.55 rad off."""
    a = CRAWLER.with_(gent_limit=Jm)
    assert analyse(a, (), "gent").length != pytest.approx(analyse(a).length, rel=1e-3)  # the case bites
    v = Viscoelastic()
    t = np.linspace(0, 0.15, 151)  # three drive cycles, before the stiffer film's failure at Jm = 40
    got = simulate(a, v, t, ("sine", 6000.0, 20.0), material="gent", rtol=1e-10)
    ref = _reference(a, v, t, 6000.0, 20.0, Jm=Jm)
    assert np.all(np.isfinite(got.angle)) and np.max(np.abs(ref)) > 0.5  # rad: well into the motion
    assert np.max(np.abs(got.angle - ref)) < 1e-8


def _massless_error(T: float, tau: float) -> float:
    """Largest |θ − θ_relaxed equilibrium(V(t))| over the last of 4 drive periods."""
    v = Viscoelastic(modulus_ratio=(1.0,), relaxation_time=(tau,), inertia=0.0)
    t = np.linspace(0, 4 * T, 801)
    tr = simulate(CRAWLER, v, t, ("sine", 4000.0, 1.0 / T), rtol=1e-11)
    eq = analyse(CRAWLER, tr.voltage).angle
    last = t >= 3 * T
    return float(np.max(np.abs(tr.angle[last] - eq[last])))


def test_the_error_against_the_relaxed_equilibrium_falls_in_proportion_to_tau_over_T():
    tau = 1e-3
    Ts = [10 * tau, 100 * tau, 1000 * tau, 1e4 * tau]
    errs = [_massless_error(T, tau) for T in Ts]
    slopes = np.diff(np.log(errs)) / np.diff(np.log(Ts))
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:])), errs
    assert np.all(np.abs(slopes[1:] + 1.0) < 0.1), (slopes, errs)  # ∝ τ/T once T ≫ τ
    assert errs[-1] < 1e-3 * np.max(analyse(CRAWLER, [4000.0]).angle)


def test_without_inertia_the_first_instants_are_the_frozen_branch_equilibrium():
    """A step to 4 kV (in 1 µs) with τ = 100 s: at t ≪ τ the branch has not flowed (ξ = λ1i) and
    the state solves f + h(λ, λ1i) = qλ, the equilibrium with the instantaneous stiffness."""
    beta, tau, V = 1.5, 100.0, 4000.0
    a = CRAWLER
    v = Viscoelastic(modulus_ratio=(beta,), relaxation_time=(tau,), inertia=0.0)
    t = np.array([0.0, 1e-3, 1e-2, 1e-1])
    tr = simulate(a, v, t, ("table", [0.0, 1e-6, 10.0], [0.0, V, V]), rtol=1e-12)
    res = analyse(a)
    l1, l2 = res.lambda_1i, a.prestretch_circ
    q = (V / a.voltage_scale) ** 2 * l2**2 * a.S1

    def balance(lam):
        f = (lam - l2**-2 * lam**-3) * a.S0 + a.alpha_k / 2 * (lam + l1 - 2 * a.lambda_free) + a.alpha_B * (lam - l1)
        le = lam / l1
        return f + a.S0 * beta * (le - le**-3) / l1 - q * lam
    frozen = (brentq(balance, l1, l1 + 1.0, xtol=1e-15) - l1) * a.angle_scale
    err = np.abs(tr.angle[1:] - frozen) / frozen
    assert err[0] < 1e-4 and err[1] > 5 * err[0] and err[2] > 5 * err[1]  # departs as t/τ grows
    relaxed = analyse(a, [V]).angle[0]
    assert frozen < relaxed  # the unrelaxed film is stiffer


def test_a_hold_between_the_instantaneous_and_relaxed_breakdown_fails_by_creep():
    a = CRAWLER.with_(breakdown_field=60e6)
    v = Viscoelastic(modulus_ratio=(1.0,), relaxation_time=(2.0,), inertia=0.0)
    vr = analyse(a).modes["EB"].voltage  # relaxed equilibrium breakdown
    V = vr * 1.02
    t = np.linspace(0, 60, 601)
    tr = simulate(a, v, t, ("table", [0.0, 0.01, 100.0], [0.0, V, V]))
    assert 0.1 < tr.failure_time < 30, tr.failure_time  # survives the step, fails as the film creeps
    assert np.isnan(tr.angle[-1]) and np.isfinite(tr.angle[1])


def test_the_frequency_response_shows_a_resonance_and_a_phase_lag_that_grows():
    r = frequency_response(CRAWLER, Viscoelastic(), [1.0, 5.0, 30.0, 60.0], 3000.0, cycles=10)
    lags = [x["phase_lag_deg"] for x in r]
    amps = [x["angle_pp"] for x in r]
    assert not any(x["failed"] for x in r)
    assert lags[0] < lags[1] < lags[2] and lags[2] > 90  # past the resonance the angle lags by > 90°
    assert amps[3] < amps[0]  # far above resonance the film cannot follow


@pytest.mark.parametrize("f", [50.0, 100.0])
def test_above_resonance_the_response_is_the_steady_state_of_a_long_integration(f):
    """28.3: 12 cycles from rest left the free oscillation in: 5.26° at 50 Hz and 7.20° at 100 Hz where
    the steady state is 3.77° and 0.867°. The response now runs until the last cycle stops changing."""
    r, = frequency_response(CRAWLER, Viscoelastic(), [f], 6000.0)
    assert r["steady"] and r["cycles"] > 12
    n, cycles = 256, 768  # the reference: a long run, its last cycle sampled finely
    t = np.concatenate([np.arange(cycles - 1) / f, (cycles - 1) / f + np.linspace(0, 1 / f, n + 1)])
    th = simulate(CRAWLER, Viscoelastic(), t, ("sine", 6000.0, f), rtol=1e-9).angle[-n - 1:]
    # within 1 %: after the free oscillation, the branches' slow creep under the mean voltage still
    # grows the amplitude by ~0.1 % a doubling (50 Hz: 192 → 1536 cycles, +0.4 %)
    assert r["angle_pp"] == pytest.approx(float(np.max(th) - np.min(th)), rel=1e-2)


def test_bad_dynamics_input_is_a_clear_error():
    from analysis.errors import InputError

    with pytest.raises(InputError, match="relaxation_time"):
        simulate(CRAWLER, Viscoelastic(relaxation_time=(0.0, 1.0)), [0.0, 1.0], ("sine", 1e3, 1.0))
    with pytest.raises(InputError, match="increasing"):
        simulate(CRAWLER, Viscoelastic(), [1.0, 0.5], ("sine", 1e3, 1.0))


def test_a_table_drive_is_stepped_kink_to_kink():
    """Steps stop at the drive's kinks, not at collinear knots: a ramp-and-hold table gives what two
    separate integrations across its two pieces give (the Stepper, restarted at the kink), and an
    extra knot on the ramp's line changes nothing."""
    from analysis.dynamics import Stepper, angles_at

    v = Viscoelastic(inertia=0.0)
    tk, vk = [0.0, 0.2, 0.5], [0.0, 4000.0, 4000.0]
    times = np.array([0.1, 0.2, 0.35, 0.5])
    th, _ = angles_at(CRAWLER, v, times, tk, vk, rtol=1e-11)
    th3, _ = angles_at(CRAWLER, v, times, [0.0, 0.07, 0.2, 0.5], [0.0, 1400.0, 4000.0, 4000.0], rtol=1e-11)
    assert np.max(np.abs(th3 - th)) < 1e-12
    s = Stepper(CRAWLER, v)
    pieces = [s.advance(0.1, 0.0, 2000.0), s.advance(0.1, 2000.0, 4000.0), s.advance(0.15, 4000.0, 4000.0),
              s.advance(0.15, 4000.0, 4000.0)]
    assert np.max(np.abs(np.array(pieces) - th)) < 1e-9  # the Stepper's own rtol is 1e-10


def test_random_tables_are_integrated_to_their_end():
    """A step clipped to a kink or to the end lands on it exactly (t is set to it, not to t + h, which
    can fall an ulp short and leave a step too small to take): every reading of 40 random tables is
    computed, and the last agrees with a run asked for that time alone."""
    rng = np.random.default_rng(1)
    v = Viscoelastic(inertia=0.0)
    for _ in range(40):
        tk = np.concatenate([[0.0], np.sort(rng.uniform(0, 3, 6)), [3.0]])
        vk = np.concatenate([[0.0], rng.uniform(0, 4000, 7)])
        t = np.linspace(0, 3.0, 31)
        tr = simulate(CRAWLER, v, t, ("table", tk, vk), breakdown=False, rtol=1e-10)
        assert np.all(np.isfinite(tr.angle)), (tk, vk)
        alone = simulate(CRAWLER, v, np.array([0.0, 3.0]), ("table", tk, vk), breakdown=False, rtol=1e-10)
        assert abs(alone.angle[-1] - tr.angle[-1]) < 1e-8
