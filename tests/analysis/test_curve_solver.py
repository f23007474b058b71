"""The many-voltage curve solver (analysis/curve_kernel.py) against the proven bracketed solver and
the 60-digit reference, on every case and both of its paths (Newton-polished and solved again)."""

from __future__ import annotations

import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.actuator import Actuator
from analysis.curve import analyse
from analysis.curve_kernel import NODE_STRIDE, analyse_curve
from analysis.kernel import first_root
from analysis.model import Design, Equilibrium
from tests.support.model_cases import CASES
from tests.support.reference_model import Reference
from tests.support.model_cases import actuators

AGREE = 1e-12  # two solvers of one equation to ~1 ulp each; near failure the root is worse
# conditioned (1e-14 apart seen in 1350 random designs); one Newton step too few is up to 7e-8 off


def bracketed(a: Actuator, volts: np.ndarray) -> np.ndarray:
    """δ at each voltage by the bracketed solver alone, from scratch at every voltage."""
    eq = Equilibrium(Design.from_actuator(a))
    _, d_fail = eq.failure()
    l1, A, c0, S1 = float(eq.lam1i[0]), float(eq.A[0]), float(eq.c0[0]), a.S1
    out = []
    for V in np.abs(volts):
        p4 = (V / a.voltage_scale) ** 2 * a.prestretch_circ ** 2
        out.append(first_root(l1, A, c0, S1, p4, 0.0, p4 * l1 ** 4, float(d_fail[0]), 0.0, False))
    return np.array(out)


def fast(a: Actuator, volts: np.ndarray) -> tuple[np.ndarray, int]:
    """(δ, number of points solved again) from the curve kernel itself."""
    volts = np.ascontiguousarray(volts, dtype=float)
    dm, pm, out = np.empty(5), np.empty(5), np.empty(volts.size)
    res = analyse_curve(a.S0, a.S1, a.alpha_k, a.alpha_B, a.prestretch_circ, a.lambda_free, a.stretch_limit,
                        a.breakdown_field_tilde, a.voltage_scale, volts, dm, pm, out)
    return out, res[-1]


def grids(v_fail: float) -> dict[str, np.ndarray]:
    return {"linear": np.linspace(1e-3 * v_fail, 0.999 * v_fail, 1000),
            "log": np.geomspace(min(1e-3, 1e-3 * v_fail), 0.999 * v_fail, 1000)}


def worst_disagreement(d: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(d - ref) / np.where(ref > 0, ref, 1.0)))


CURVED = [n for n in sorted(CASES) if analyse(CASES[n]).failure.voltage > 0]


@pytest.mark.parametrize("name", CURVED)
def test_every_point_agrees_with_the_bracketed_solver(name):
    a = CASES[name]
    for grid, volts in grids(analyse(a).failure.voltage).items():
        d, _ = fast(a, volts)
        assert worst_disagreement(d, bracketed(a, volts)) < AGREE, (name, grid)


def test_both_paths_are_exercised_over_the_cases():
    """The suite above proves something only if points are polished and points are solved again."""
    polished = redone = 0
    for name in CURVED:
        for volts in grids(analyse(CASES[name]).failure.voltage).values():
            _, n_again = fast(CASES[name], volts)
            redone += n_again
            polished += volts.size - (volts.size - 1) // NODE_STRIDE - 2 - n_again
    assert redone > 100 and polished > 20000, (polished, redone)


@pytest.mark.parametrize("name,grid", [("large_stretch", "linear"), ("consistent", "log"), ("N200", "linear")])
def test_a_1000_point_curve_against_the_60_digit_reference(name, grid):
    a = CASES[name]
    ref = Reference(a)
    volts = grids(analyse(a).failure.voltage)[grid]
    r = analyse(a, volts)
    for V, th in zip(volts[::5], r.angle[::5]):
        want = (ref.lam_at(V) - ref.lam1i) * ref.angle_scale
        assert float(abs((mp.mpf(th) - want) / want)) < 1e-13, (name, V)


def test_order_and_signs_do_not_change_a_single_digit_and_equal_voltages_get_one_answer():
    a = CASES["consistent"]
    volts = np.linspace(0.0, 1.05 * analyse(a).failure.voltage, 777)  # some at or beyond failure
    want = analyse(a, volts).angle
    rng = np.random.default_rng(1)
    perm = rng.permutation(volts.size)
    assert np.array_equal(analyse(a, volts[perm]).angle, want[perm], equal_nan=True)
    assert np.array_equal(analyse(a, volts[::-1]).angle, want[::-1], equal_nan=True)
    assert np.array_equal(analyse(a, -volts).angle, want, equal_nan=True)
    got = analyse(a, np.repeat(volts, 3)).angle.reshape(-1, 3)  # the nodes fall elsewhere
    assert np.array_equal(got[:, 0], got[:, 1], equal_nan=True)
    assert np.array_equal(got[:, 0], got[:, 2], equal_nan=True)
    assert np.array_equal(np.isnan(got[:, 0]), np.isnan(want))
    ok = ~np.isnan(want)
    assert np.max(np.abs(got[ok, 0] - want[ok]) / np.where(want[ok] > 0, want[ok], 1.0)) < AGREE


def test_non_finite_voltage_is_refused():
    with pytest.raises(ValueError, match="finite"):
        analyse(CASES["consistent"], [0.0, 1.0, float("nan")])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actuators, st.lists(st.floats(0.0, 1.0), min_size=2, max_size=400), st.booleans())
def test_random_curves_agree_with_the_bracketed_solver(a: Actuator, fractions, log_spaced):
    v_fail = analyse(a).failure.voltage
    if v_fail == 0:
        return
    f = np.array(fractions)
    volts = v_fail * (1e-9 ** (1 - f) if log_spaced else f) * (1 - 1e-9)
    d, _ = fast(a, volts)
    ok = volts < v_fail
    assert np.all(np.isfinite(d[ok]))
    assert worst_disagreement(d[ok], bracketed(a, volts[ok])) < AGREE
