"""Tier 3's layer sum in O(1): the Gauss rule of the counting measure against the direct sum, the
curve's end where the concave half would be crushed, and the fast path of a dense curve against
each voltage solved alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis import layers as pl
from analysis.curve import _margins, analyse, gent_limit
from analysis.layer_sum import SIZES, gram_rules, rule_index
from analysis.roots import converged
from tests.support.model_cases import CONSISTENT


@pytest.mark.parametrize("M", [10, 101, 501])
def test_each_rule_sums_polynomials_of_degree_2m_minus_1_exactly(M):
    X, W = gram_rules(M)
    n = np.arange(M + 1.0)
    for k, m in enumerate(SIZES.tolist()):
        if m >= M + 1:
            assert not W[k].any()  # as many nodes as points: the direct sum, no rule
            continue
        assert np.all(W[k, :m] > 0) and np.all((X[k, :m] > 0) & (X[k, :m] < M))
        for p in (0, 1, 3, 2 * m - 1):
            t = (n / M) ** p  # scaled: exact sums of O(M) size
            assert np.dot(W[k, :m], (X[k, :m] / M) ** p) == pytest.approx(math.fsum(t), rel=1e-12), (M, m, p)


def _geo(a, material):
    N, l2 = a.active_layers, a.prestretch_circ
    Jm = gent_limit(a) if material == "gent" else 1e300
    l1 = analyse(a, (), material).lambda_1i
    u, _ = _margins(a, l1, material, Jm)
    lock, lo = math.inf, 0.0
    if material == "gent":
        B = Jm + 3 - l2 * l2
        root = math.sqrt(B * B - 4 / (l2 * l2))
        lock, lo = math.sqrt(0.5 * (B + root)), math.sqrt(2 / (l2 * l2 * (B + root)))
    P1, P2 = pl.load_sums(N, a.c, 1.0)
    return l1, Jm, np.array([lo, lock, P1, P2, l2 ** -0.5, 0.0])


@pytest.mark.parametrize("material", ["neo-hookean", "gent"])
@pytest.mark.parametrize("N,thick", [(30, 1), (200, 1), (500, 1), (100, 2)])
def test_the_rule_matches_the_direct_sum_up_to_where_the_curve_ends(material, N, thick):
    """Up to the concave half's crush (or compressive lock-up), where the nearest singularity comes
    within a layer of the sum and the rule gives way to the direct sum; 4000 points, log and linear."""
    a = CONSISTENT.with_(active_layers=N, film_thickness=CONSISTENT.film_thickness * thick, gent_limit=40.0)
    l1, Jm, geo = _geo(a, material)
    X, W = gram_rules(N + 1)
    sN1 = (N + 1) * 0.5 * a.c
    top = min((l1 - geo[0]) / sN1, (min(a.stretch_limit, geo[1]) - l1) / (1 + sN1))
    used = set()
    worst = 0.0
    for d in np.concatenate([np.geomspace(1e-12, 1, 1000), np.linspace(0, 1, 3001)[1:]]) * top:
        used.add(rule_index(d, l1, N, a.c, 1.0, geo[0], geo[1]))
        q = pl.force_q(d, l1, N, a.c, 1.0, a.alpha_k, a.alpha_B, a.prestretch_circ, Jm, X, W, geo)
        e = pl.force(d, l1, N, a.c, 1.0, a.alpha_k, a.alpha_B, a.prestretch_circ, Jm)
        worst = max(worst, max(abs(q[i] / e[i] - 1) for i in range(4)))
    assert worst < 1e-13
    assert 0 in used and len(used) >= 4  # the test saw several rules
    if top == (l1 - geo[0]) / sN1:
        assert -1 in used  # and, near the crush, the direct sum


def test_rule_index_falls_back_to_the_direct_sum():
    a = CONSISTENT.with_(active_layers=2)
    assert rule_index(0.1, 3.0, 2, a.c, 1.0, 0.0, math.inf) == -1  # four layers: no rule is cheaper
    # a singularity among the layers: the concave half's layer 50 of 100 would be crushed at this δ
    l1, c = 0.6, 0.0145
    assert rule_index(l1 / (50 * 0.5 * c), l1, 100, c, 1.0, 0.0, math.inf) == -1
    assert rule_index(1e-6, l1, 100, c, 1.0, 0.0, math.inf) == 0


def test_the_curve_ends_where_the_concave_half_would_be_crushed():
    """500 layers: the concave half's outermost layer reaches zero stretch long before the stretch
    limit; loss of tension and breakdown come first, and STRETCH is not reached."""
    a = CONSISTENT.with_(active_layers=500)
    r = analyse(a, (), layers="per-layer")
    crush = r.lambda_1i / (501 * 0.5 * a.c)
    assert r.modes["STRETCH"] is None
    assert r.failure_mode == "LT1"
    for m in ("EB", "LT2"):
        assert 0 < r.modes[m].lam - r.lambda_1i < crush
    few = analyse(CONSISTENT.with_(active_layers=10), (), layers="per-layer")
    assert few.modes["STRETCH"] is not None  # 10 layers: the stretch limit comes first


@pytest.mark.parametrize("N", [1, 10, 500])
@pytest.mark.parametrize("material", ["neo-hookean", "gent"])
def test_a_dense_curve_matches_each_voltage_solved_alone(N, material):
    """A dense ramp takes one force evaluation a voltage (a cubic predictor and a one-step stop);
    each voltage alone takes the full Newton path that the reference tests check."""
    a = CONSISTENT.with_(active_layers=N, gent_limit=40.0)
    r = analyse(a, (), material, "per-layer")
    V = np.linspace(0, 0.999 * r.failure.voltage, 1000)
    dense = analyse(a, V, material, "per-layer").angle
    rng = np.random.default_rng(N)
    pick = rng.choice(np.arange(1, 1000), 40, replace=False)
    alone = np.array([analyse(a, [V[i]], material, "per-layer").angle[0] for i in pick])
    assert np.max(np.abs(dense[pick] / alone - 1)) < 4e-15
    shuffled = rng.permutation(1000)
    again = analyse(a, V[shuffled], material, "per-layer").angle
    assert np.max(np.abs(again - dense[shuffled]) / np.maximum(dense[shuffled], 1e-300)) < 4e-15  # the sorted path


def test_converged_at_adjacent_doubles():
    """1e-16 of the upper end is below an ulp: the bracket is closed when no double lies inside."""
    for x in (0.2, 1.0, 3.7, 1e-30):
        assert converged(x, np.nextafter(x, 2 * x))
        assert not converged(x, x * (1 + 1e-12))


def test_past_failure_the_crushed_curve_goes_on_to_its_end():
    """Where the curve ends at the crush (no STRETCH), the intact film's curve past loss of tension still
    runs to it (fits compare readings past LT with it), and tier 4 per layer takes it as its bound."""
    from analysis.curve import curve_past_failure, intact_angles
    from analysis.dynamics import Viscoelastic, simulate

    a = CONSISTENT.with_(active_layers=500)
    r = analyse(a, (), layers="per-layer")
    assert r.end is not None and r.end.lam > r.modes["EB"].lam > r.failure.lam
    V, th = curve_past_failure(a, layers="per-layer", points=50)
    assert th[-1] == pytest.approx(r.end.angle) and np.all(np.diff(th) > 0) and np.all(np.diff(V) > 0)
    past = intact_angles(a, [r.modes["EB"].voltage], layers="per-layer")
    assert past[0] == pytest.approx(r.modes["EB"].angle, rel=1e-9)  # on the curve past LT1, not held at it
    tr = simulate(a, Viscoelastic(), np.linspace(0, 0.02, 5), ("sine", 3000.0, 20.0), layers="per-layer")
    assert np.all(np.isfinite(tr.angle))
    assert analyse(CONSISTENT, (), layers="per-layer").end is None  # 10 layers: the stretch limit ends it


def _every_layer(kind, d, l1, u, N, c, l2, Jm, phi2):
    """The loss-of-tension margin (kind 2 LT1, 3 LT2) written out over every layer of both halves, in numpy."""
    n = np.arange(N + 2.0)
    lam = l1 + d * (1 + n * c / 2)  # the active half
    x = lam * lam
    G = Jm / (Jm - (x + l2**2 + 1 / (x * l2**2) - 3))
    field = np.where((n >= 1) & (n <= N), phi2 * x * l2**2, 0.0)
    sM = (N + 1) * c / 2
    if kind == 2:
        mech = G * (x - l2**-2 / x)  # λ² − λ0⁴/λ², λ0 = λ2p^-1/2
        concave = -(u - sM * d)  # the concave half's outermost layer: λ' ≤ λ0
    else:
        mech = G * (l2**2 - 1 / (x * l2**2))
        concave = -((l1 * l2**2 - 1) - sM * d * l2**2)  # λ'λ2p² ≤ 1
    return max(concave, float(np.max(field - mech)))


@pytest.mark.parametrize("Jm,l2", [(10.0, 1.5), (20.0, 2.75), (40.0, 4.0), (120.0, 2.75), (1e4, 2.75)])
def test_a_gent_films_loss_of_tension_margin_in_log_n_layers_is_every_layers(Jm, l2):
    """The margin from the cubic's pieces and a bisection over the concave one (layers.criterion) against
    every layer's margin (the largest), along the curve to its end, for N from 17 (the first not taken
    layer by layer) to 600: an interior peak missed by one layer would be off by ~1/N of the range."""
    rng = np.random.default_rng(int(Jm))
    seen_peak = False
    for N in (17, 18, 40, 137, 600):
        a = CONSISTENT.with_(active_layers=N, gent_limit=Jm, prestretch_circ=l2)
        res = analyse(a, (), "gent", "per-layer")
        l1 = res.lambda_1i
        u, _ = _margins(a, l1, "gent", Jm)
        geo = pl.criteria_geo(l1, u, N, a.c, 1.0, l2, Jm)
        X, W = gram_rules(N + 1)
        sN1 = (N + 1) * 0.5 * a.c  # the scan's range: up to the stretch bound or the concave half's crush
        end = min((min(a.stretch_limit, geo[1]) - l1) / (1 + sN1), (l1 - geo[0]) / sN1)
        for d in np.concatenate([rng.uniform(0, 1, 40) * end, [end * (1 - 1e-9), 1e-9 * end]]):
            for kind in (2, 3):
                got, phi2 = pl.criterion(kind, d, l1, u, N, a.c, 1.0, a.alpha_k, a.alpha_B, l2, Jm,
                                         a.breakdown_field_tilde, X, W, geo)
                want = _every_layer(kind, d, l1, u, N, a.c, l2, Jm, phi2)
                assert got == pytest.approx(want, rel=1e-11, abs=1e-11 * abs(phi2) * l2**2 * (l1 + 2 * d) ** 2 + 1e-13)
                n = np.arange(1, N + 1.0)
                lam = l1 + d * (1 + n * a.c / 2)
                x = lam**2
                m = phi2 * x * l2**2 - Jm / (Jm - (x + l2**2 + 1 / (x * l2**2) - 3)) * (
                    x - l2**-2 / x if kind == 2 else l2**2 - 1 / (x * l2**2))
                seen_peak |= 0 < int(np.argmax(m)) < N - 1  # a field layer inside the half is the worst
    assert np.all(np.isfinite(geo[6:12]) | np.isnan(geo[6:12]))
    if Jm <= 40.0:
        assert seen_peak  # the case the ends alone would miss was met
