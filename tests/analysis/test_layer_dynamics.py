"""The richest tier: per-layer stretch with viscoelastic dynamics (each layer and half its own branch
states), against an independent Radau integration, and its limits: κ = 0 is the uniform tier 4,
a relaxed film is the per-layer equilibrium (tier 3), and the stepper follows the same equations."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from analysis.curve import analyse
from analysis.dynamics import (RHO_STEEL, RHO_VHB, Stepper, Viscoelastic, _params, _slots, angles_at,
                               run, simulate)
from lab.config import BENCHES, bench_from_toml

CRAWLER = bench_from_toml((BENCHES / "crawler.toml").read_text()).actuator


def _reference(a, v: Viscoelastic, t, vpp, freq):
    """docs/model.md's per-layer equations in numpy, direct λ form, every layer summed term by term
    (no slot bookkeeping), integrated by SciPy's Radau at rtol 1e-12."""
    res = analyse(a)
    l1, l2, N, c = res.lambda_1i, a.prestretch_circ, a.active_layers, a.c
    ak, aB, lf = a.alpha_k, a.alpha_B, a.lambda_free
    betas, taus = np.array(v.modulus_ratio), np.array(v.relaxation_time)
    n = np.arange(N + 2)
    w, s = 1 + n * c, n * c / 2
    act = (n >= 1) & (n <= N)
    D = 2 * a.spring_outer_radius - a.wire_diameter
    m = RHO_STEEL * math.pi * a.wire_diameter**2 / 4 * a.coils * math.pi * D + RHO_VHB * 2 * a.L1 * a.L2 * a.film_thickness * a.S0
    La = res.length
    M = v.inertia * (m * La**2 / 20 + v.end_cap_mass * La**2 / 4) * (a.L1 / (2 * a.spring_outer_radius)) ** 2
    C = a.shear_modulus * a.L1 * a.L2 * a.film_thickness
    K = betas.size

    def g(x):
        return x - l2**-2 * x**-3

    def rhs(tt, y):
        lam, vel = y[0], y[1]
        xa, xc = y[2:2 + K * (N + 2)].reshape(K, N + 2), y[2 + K * (N + 2):].reshape(K, N + 2)
        d = lam - l1
        la, lc = l1 + (1 + s) * d, l1 - s * d  # every layer of the active and the concave half
        V = 0.5 * vpp * (1 - math.cos(2 * math.pi * freq * tt))
        phi2 = (V / a.voltage_scale) ** 2
        f = np.sum(w * ((1 + s) * g(la) - s * g(lc))) + ak / 2 * (lam + l1 - 2 * lf) + aB * d
        E = np.sum((w * (1 + s) * la)[act])
        ea, ec = la / xa, lc / xc
        h = np.sum(betas[:, None] * w * ((1 + s) * (ea - ea**-3) / xa - s * (ec - ec**-3) / xc))
        dxa = xa * (ea**2 - ea**-2) / (4 * taus[:, None])
        dxc = xc * (ec**2 - ec**-2) / (4 * taus[:, None])
        return np.concatenate([[vel, -C / M * (f + h - phi2 * l2**2 * E)], dxa.ravel(), dxc.ravel()])

    y0 = np.concatenate([[l1, 0.0], np.full(2 * K * (N + 2), l1)])
    sol = solve_ivp(rhs, (0, t[-1]), y0, method="Radau", t_eval=t, rtol=1e-12, atol=1e-15)
    return (sol.y[0] - l1) * a.angle_scale


def test_against_an_independent_radau_integration():
    v = Viscoelastic()
    t = np.linspace(0, 0.3, 301)
    got = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), rtol=1e-10, layers="per-layer")
    ref = _reference(CRAWLER, v, t, 6000.0, 20.0)
    assert math.isnan(got.failure_time)
    assert got.xi.shape == (t.size, 2 * _slots(CRAWLER, "per-layer"))
    assert np.max(np.abs(got.angle - ref)) < 1e-8  # rad, the reference tolerance
    uniform = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), rtol=1e-10).angle
    assert np.max(np.abs(uniform - ref)) > 1e3 * np.max(np.abs(got.angle - ref))  # the layers matter


def test_kappa_zero_is_the_uniform_tier_4():
    """The per-layer equations with the correction switched off (κ = 0) integrate the uniform model's
    trajectory: every active slot at λ, the concave ones still."""
    v = Viscoelastic()
    t = np.linspace(0, 0.2, 201)
    uni = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), rtol=1e-10)
    p, l1 = _params(CRAWLER, v, "neo-hookean", "per-layer")
    pu, _ = _params(CRAWLER, v, "neo-hookean")
    p[15], p[6], p[9] = 0.0, 1.0, pu[9]
    nx = 2 * _slots(CRAWLER, "per-layer")
    y0 = np.concatenate([[0.0, 0.0], np.full(nx, l1)])
    out = np.empty((t.size, y0.size))
    atol = np.full(y0.size, 1e-13)
    atol[1] = 1e-13 * max(1.0, math.sqrt(p[10]))
    run(p, np.array(v.modulus_ratio), np.array(v.relaxation_time), y0, t, 1, np.zeros(1), np.zeros(1),
        6000.0, 20.0, 1e-10, atol, CRAWLER.breakdown_field_tilde, out, 1e-6)
    scale = np.max(np.abs(uni.angle))
    assert np.max(np.abs(out[:, 0] * CRAWLER.angle_scale - uni.angle)) < 1e-9 * scale


def test_a_relaxed_film_is_the_per_layer_equilibrium():
    """A slow ramp with a fast branch: the massless per-layer film is tier 3's equilibrium to O(τ/T)."""
    a = CRAWLER
    V = 0.9 * analyse(a, (), "neo-hookean", "per-layer").failure.voltage
    T = 10.0
    times = np.linspace(0.5, T, 20)
    errs = []
    for tau in (1e-3, 1e-4):
        v = Viscoelastic(modulus_ratio=(1.0,), relaxation_time=(tau,))
        th, tf = angles_at(a, v, times, [0.0, T], [0.0, V], rtol=1e-11, layers="per-layer")
        eq = analyse(a, V * times / T, "neo-hookean", "per-layer").angle
        assert math.isnan(tf)
        errs.append(np.max(np.abs(th - eq)))
    assert errs[1] < 0.2 * errs[0] and errs[1] < 1e-4 * np.max(eq), errs
    uniform_eq = analyse(a, V * times / T).angle
    assert np.max(np.abs(uniform_eq - eq)) > 100 * errs[0]  # what the layers change, far above


def test_the_stepper_follows_the_same_per_layer_equations():
    v = Viscoelastic()
    V = 4000.0
    tk, vk = [0.0, 2.0, 4.0], [0.0, V, V]
    times = np.linspace(0.25, 4.0, 16)
    ref, _ = angles_at(CRAWLER, v, times, tk, vk, rtol=1e-11, layers="per-layer")
    st, t, got = Stepper(CRAWLER, v, layers="per-layer"), 0.0, []
    for x in times:
        while t < x - 1e-12:
            dt = min(0.05, x - t)
            st.advance(dt, float(np.interp(t, tk, vk)), float(np.interp(t + dt, tk, vk)))
            t += dt
        got.append(st.angle)
    assert np.max(np.abs(np.array(got) - ref)) < 1e-7
