"""Tier 4 when stiff: Rodas5's parts (the arrowhead Jacobian, its solve, the quintic Hermite output)
checked against plain numerics, and the switch from DOP853 against independent Radau integrations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.dynamics import Viscoelastic, _params, simulate
from analysis.rodas import hermite5
from analysis.visco_rhs import _rhs, arrow_solve, jacobian, second_derivative
from tests.analysis.test_dynamics import CRAWLER, _reference
from tests.analysis.test_layer_dynamics import _reference as _layers_reference

STIFF = Viscoelastic(modulus_ratio=(1.0, 0.5), relaxation_time=(1e-5, 20.0))


def _system(material: str, layers: str, v: Viscoelastic = STIFF):
    p, l1 = _params(CRAWLER, v, material, layers)
    betas, taus = np.asarray(v.modulus_ratio, float), np.asarray(v.relaxation_time, float)
    m = betas.size * (2 * CRAWLER.active_layers + 3 if layers == "per-layer" else 1)
    rng = np.random.default_rng(1)
    y = np.concatenate([[0.08, 0.3], l1 + 0.08 * rng.uniform(0.0, 1.0, m)])  # a bent state, branches lagging
    return p, betas, taus, y


def _dense(J: tuple, Jx: np.ndarray, n: int) -> np.ndarray:
    M = np.zeros((n, n))
    M[0, 1] = 1.0
    M[1, 0] = J[0]
    M[1, 2:] = Jx[0]
    M[2:, 0] = Jx[1]
    M[np.arange(2, n), np.arange(2, n)] = Jx[2]
    return M


@pytest.mark.parametrize("material,layers", [("neo-hookean", "uniform"), ("gent", "per-layer")])
def test_the_arrowhead_jacobian_is_the_right_hand_sides_and_its_solve_is_exact(material, layers):
    p, betas, taus, y = _system(material, layers)
    drive = (0, np.array([0.0, 0.01, 0.03]), np.array([0.0, 4000.0, 1000.0]), 0.0, 0.0)  # a table, kink at 10 ms
    n = y.size
    Jx = np.empty((3, n - 2))
    t = 0.01
    J = jacobian(t, y, p, betas, taus, *drive, Jx)
    M = _dense(J, Jx, n)

    def f(tt, yy):
        out = np.empty(n)
        _rhs(tt, yy, out, p, betas, taus, *drive)
        return out

    fd = np.empty((n, n))
    for i in range(n):
        e = 1e-6 * max(abs(y[i]), 1e-2)
        up, dn = y.copy(), y.copy()
        up[i] += e
        dn[i] -= e
        fd[:, i] = (f(t, up) - f(t, dn)) / (2 * e)
    scale = np.abs(fd).max(axis=1, keepdims=True)
    assert np.max(np.abs(M - fd) / scale) < 1e-6
    # zeros where the arrowhead says so: each ξ's flow depends on δ and on itself alone
    assert np.max(np.abs(fd[2:, 2:] - np.diag(np.diag(fd[2:, 2:])))) < 1e-9 * scale[2:].max()
    # ∂f/∂t from the right and from the left of the kink: the drive's two slopes
    dt = 1e-7
    right = (f(t + dt, y) - f(t, y))[1] / dt
    left = (f(t, y) - f(t - dt, y))[1] / dt
    assert J[1] == pytest.approx(right, rel=1e-5) and J[2] == pytest.approx(left, rel=1e-5)
    assert abs(J[1] - J[2]) > 0.5 * abs(J[2])
    # the O(n) solve against a dense one
    r = np.random.default_rng(2).normal(size=n)
    for alpha in (1e2, 1e4, 1e5, 1e8):
        k = np.empty(n)
        arrow_solve(alpha, J[0], Jx, r, k, n)
        W = alpha * np.eye(n) - M
        assert np.allclose(k, np.linalg.solve(W, r), rtol=1e-11, atol=0)
        assert np.max(np.abs(W @ k - r)) < 1e-14 * (np.abs(W).sum(axis=1).max() * np.abs(k).max() + np.abs(r).max())
    s = np.empty(n)
    second_derivative(f(t, y), J[0], J[1], Jx, s, n)
    assert np.allclose(s, M @ f(t, y) + np.eye(n)[1] * J[1], rtol=1e-12, atol=0)


def test_the_quintic_hermite_output_is_exact_for_a_quintic():
    c = np.array([0.3, -1.2, 2.0, 0.7, -3.1, 1.9])  # y(t) = Σ c_k t^k on [0.4, 0.9]
    y = np.polynomial.Polynomial(c)
    t0, t1 = 0.4, 0.9
    ends = [np.array([P(t0)]) for P in (y, y.deriv(), y.deriv(2))], [np.array([P(t1)]) for P in (y, y.deriv(), y.deriv(2))]
    out = np.empty(1)
    for x in np.linspace(0, 1, 11):
        hermite5(ends[0][0], ends[1][0], ends[0][1], ends[1][1], ends[0][2], ends[1][2], t1 - t0, x, out, 1)
        assert out[0] == pytest.approx(y(t0 + x * (t1 - t0)), abs=1e-14)


def test_a_stiff_branch_switches_to_rodas5_and_keeps_the_reference_tolerance():
    t = np.linspace(0, 0.06, 121)
    got = simulate(CRAWLER, STIFF, t, ("sine", 6000.0, 20.0), rtol=1e-10)
    ref = _reference(CRAWLER, STIFF, t, 6000.0, 20.0)
    explicit = simulate(CRAWLER, STIFF, t, ("sine", 6000.0, 20.0), rtol=1e-10, stiff=False)
    assert got.stiff_steps > 0.8 * got.steps and explicit.stiff_steps == 0  # DOP853 for the first ~30
    assert got.steps < explicit.steps / 3  # DOP853 is held to h ≲ 6τ; Rodas5 is not
    assert np.max(np.abs(got.angle - ref)) < 1e-8  # rad, the reference tolerance
    assert np.max(np.abs(got.angle - explicit.angle)) < 1e-8


def test_a_fast_but_not_stiff_branch_stays_with_dop853():
    v = Viscoelastic(modulus_ratio=(1.0, 0.5), relaxation_time=(1e-3, 20.0))  # DOP853 is the cheaper here
    t = np.linspace(0, 0.15, 151)
    got = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), rtol=1e-10)
    assert got.stiff_steps == 40  # steps of 2τ and more made it try Rodas5; after its 40 it handed back
    assert np.max(np.abs(got.angle - _reference(CRAWLER, v, t, 6000.0, 20.0))) < 1e-8


def test_the_richest_model_when_stiff_under_a_kinked_table_against_radau():
    # per-layer Gent with the stiff branch, under a table with kinks: Rodas5 steps kink to kink
    a = CRAWLER.with_(active_layers=3)
    t = np.linspace(0, 0.04, 81)
    tk, vk = np.array([0.0, 0.01, 0.02, 0.04]), np.array([0.0, 5000.0, 2000.0, 4000.0])
    got = simulate(a, STIFF, t, ("table", tk, vk), "neo-hookean", rtol=1e-10, layers="per-layer")
    explicit = simulate(a, STIFF, t, ("table", tk, vk), "neo-hookean", rtol=1e-10, layers="per-layer", stiff=False)
    assert got.stiff_steps > 0.5 * got.steps
    assert np.max(np.abs(got.angle - explicit.angle)) < 1e-8
    ref = _layers_reference(a, STIFF, t[:41], 6000.0, 20.0)  # the sine: the reference takes no table
    sine = simulate(a, STIFF, t[:41], ("sine", 6000.0, 20.0), "neo-hookean", rtol=1e-10, layers="per-layer")
    assert sine.stiff_steps > 0.5 * sine.steps
    assert np.max(np.abs(sine.angle - ref)) < 1e-8
    gent = simulate(a, STIFF, t, ("table", tk, vk), "gent", rtol=1e-10, layers="per-layer")
    gent_explicit = simulate(a, STIFF, t, ("table", tk, vk), "gent", rtol=1e-10, layers="per-layer", stiff=False)
    assert gent.stiff_steps > 0.5 * gent.steps and math.isnan(gent.failure_time)
    assert np.max(np.abs(gent.angle - gent_explicit.angle)) < 1e-8


def test_a_stiff_run_stops_at_breakdown_where_dop853_alone_does():
    t = np.linspace(0, 0.2, 401)
    drive = ("table", np.array([0.0, 0.2]), np.array([0.0, 12000.0]))  # a ramp through breakdown
    got = simulate(CRAWLER, STIFF, t, drive, rtol=1e-10)
    explicit = simulate(CRAWLER, STIFF, t, drive, rtol=1e-10, stiff=False)
    assert got.stiff_steps > 0.5 * got.steps
    assert math.isfinite(got.failure_time) and abs(got.failure_time - explicit.failure_time) < 2e-3  # a step
    before = t < min(got.failure_time, explicit.failure_time)
    assert np.max(np.abs(got.angle[before] - explicit.angle[before])) < 1e-8
    assert np.all(np.isnan(got.angle[t > got.failure_time]))  # nothing after the failure is made up
