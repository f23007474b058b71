"""The crawler from physics: the friction ratchet against an independent regularised integration,
its limits (a perfect ratchet, no anisotropy, no ground), the arch's geometry, and the fit to the
paper's speeds that the shipped coefficients come from."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from analysis.crawler_model import (DEFAULT_FEET, G, Bending, Feet, arch, bending, crawl, fit_feet,
                                    ratchet, stride)
from analysis.dynamics import Viscoelastic
from analysis.errors import InputError
from lab.config import BENCHES, bench_from_toml

CRAWLER = bench_from_toml((BENCHES / "crawler.toml").read_text()).actuator


def _synthetic(freq: float, swing: float, normal: float, mass: float, cycles: int = 8, per_cycle: int = 4000):
    """A prescribed chord c = c0 − swing (1 − cos ωt)/2 and a constant load per foot."""
    n = cycles * per_cycle
    t = np.linspace(0.0, cycles / freq, n + 1)
    w = 2 * math.pi * freq
    chord = 0.07 - 0.5 * swing * (1 - np.cos(w * t))
    cdot = -0.5 * swing * w * np.sin(w * t)
    return Bending(freq, 6e3, float(t[1] - t[0]), chord, cdot, np.full(n + 1, normal), mass, per_cycle, 4, False)


def _regularised_stride(b: Bending, feet: Feet, v_s: float) -> float:
    """The same mechanics with friction smoothed, μ(v) tanh(v/v_s), integrated by Radau (an ODE in the
    rear foot's velocity); as v_s → 0 it tends to the set-valued law the ratchet solves exactly."""
    w = 2 * math.pi * b.frequency
    swing = float(np.ptp(b.chord))
    N, M = float(b.normal[0]), b.mass

    def fr(v):
        return -N * (feet.mu_forward if v > 0 else feet.mu_backward) * math.tanh(v / v_s)

    def rhs(t, y):
        cd = -0.5 * swing * w * math.sin(w * t)
        cdd = -0.5 * swing * w * w * math.cos(w * t)
        v = y[1]
        return [v, (fr(v) + fr(v + cd) - 0.5 * M * cdd) / M]

    T = 1.0 / b.frequency
    cycles = (b.chord.size - 1) // b.per_cycle
    ts = [(cycles - b.measured) * T, cycles * T]
    sol = solve_ivp(rhs, (0.0, ts[1]), [0.0, 0.0], method="Radau", t_eval=ts, rtol=1e-10, atol=1e-13,
                    max_step=T / 200)
    chord = lambda t: 0.07 - 0.5 * swing * (1 - math.cos(w * t))  # noqa: E731
    x = sol.y[0] + 0.5 * np.array([chord(t) for t in ts])
    return float(x[1] - x[0]) / b.measured


@pytest.mark.parametrize("freq,mu_f,mu_b", [(20.0, 0.02, 0.1), (40.0, 0.2, 0.6)])
def test_the_ratchet_agrees_with_an_independent_regularised_integration(freq, mu_f, mu_b):
    b = _synthetic(freq, 1.5e-3, 0.5 * 0.036 * G, 0.036)
    got = stride(b, Feet(mu_f, mu_b)).stride
    refs = [_regularised_stride(b, Feet(mu_f, mu_b), v_s) for v_s in (1e-4, 3e-5)]
    assert abs(refs[1] - refs[0]) < 0.01 * abs(refs[1]) + 1e-7  # the reference has converged in v_s
    assert got == pytest.approx(refs[1], rel=0.01, abs=2e-6)


def test_a_slow_drive_on_grippy_feet_is_a_perfect_ratchet():
    b = _synthetic(0.5, 1.5e-3, 0.5 * 0.036 * G, 0.036)
    c = stride(b, Feet(0.3, 3.0))
    assert c.stride == pytest.approx(1.5e-3, rel=1e-4)  # the stride is the chord's swing
    assert c.chord_swing == pytest.approx(1.5e-3, rel=1e-6)


def test_no_anisotropy_or_no_ground_goes_nowhere():
    b = _synthetic(10.0, 1.5e-3, 0.5 * 0.036 * G, 0.036)
    assert abs(stride(b, Feet(0.3, 0.3 + 1e-12)).stride) < 1e-9
    off = Bending(b.frequency, b.vpp, b.h, b.chord, b.cdot, np.zeros_like(b.normal), b.mass, b.per_cycle,
                  b.measured, False)
    assert abs(stride(off, Feet(0.1, 1.0)).stride) < 1e-12  # airborne: no friction, the centre stays
    assert stride(off, Feet(0.1, 1.0)).airborne == 1.0


def test_the_arch_is_exact_and_continuous_through_its_series():
    La, ratio = 0.07, 0.9
    th = np.array([0.0, 5e-5, 9.9999e-5, 1.00001e-4, 0.01, 0.7, 2.0])
    c, z = arch(th, La, ratio)
    for t, ci, zi in zip(th[1:], c[1:], z[1:]):
        R = La / t
        assert ci == pytest.approx(2 * R * math.sin(t / 2), rel=1e-12)
        assert zi == pytest.approx(ratio * R * (math.sin(t / 2) / (t / 2) - math.cos(t / 2)), rel=1e-6)
    assert c[0] == La and z[0] == 0.0


def test_the_shipped_coefficients_are_the_fit_to_the_papers_speeds():
    fit = fit_feet(CRAWLER, Viscoelastic())
    assert fit.feet.mu_forward == pytest.approx(DEFAULT_FEET.mu_forward, rel=2e-3)
    assert fit.feet.mu_backward == pytest.approx(DEFAULT_FEET.mu_backward, rel=2e-3)
    assert fit.rms_relative < 0.03  # the misfit the README states (about 1 %)
    for f, measured, model in fit.speeds:
        assert model == pytest.approx(measured, rel=0.03)
    lo, hi = fit.mu_forward_range
    assert lo <= fit.feet.mu_forward <= hi


def test_the_model_predicts_the_papers_trends_outside_the_fitted_frequencies():
    """Slower at 5 Hz than at 10 (the paper: 'the speed ... at low frequency ... is lower'); at 25 Hz
    the feet are off the ground for much of each cycle (the paper: 'oscillate severely')."""
    v = Viscoelastic()
    c5, c10, c25 = (crawl(CRAWLER, v, DEFAULT_FEET, f) for f in (5.0, 10.0, 25.0))
    assert c5.speed < c10.speed and c5.airborne == 0.0
    assert c25.airborne > 0.3


def test_bad_crawler_input_is_a_clear_error():
    with pytest.raises(InputError, match="mu_forward < mu_backward"):
        crawl(CRAWLER, Viscoelastic(), Feet(0.5, 0.2), 10.0)
    with pytest.raises(InputError, match="frequency"):
        bending(CRAWLER, Viscoelastic(), 0.0)
    with pytest.raises(InputError, match="speeds"):
        fit_feet(CRAWLER, Viscoelastic(), data=[(10.0, 15e-3)])


def test_the_ratchet_kernel_fills_what_it_is_given():
    x = ratchet(1e-4, np.zeros(11), np.ones(11), 0.04, 0.1, 0.5, np.full(11, np.nan))
    assert np.all(x == 0.0)  # no chord change, nothing moves
