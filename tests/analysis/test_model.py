"""The model against an independent 60-digit reference, its identities, and its properties."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.actuator import TABLE1, Actuator, ActuatorError, actuator_from_mapping, actuator_from_toml
from analysis.curve import analyse, equilibrium_states
from analysis.model import Design, Equilibrium, emi_stretch
from analysis.stability import curve_peak, free_equibiaxial_voltage
from tests.support.model_cases import CASES, actuators
from tests.support.reference_model import Reference
from tests.support.tier_checks import assert_failure_and_modes

TOL = 1e-10


def rel(x: float, ref) -> float:
    ref = mp.mpf(ref)
    if ref == 0:
        return abs(float(x))
    return float(abs(mp.mpf(x) - ref) / abs(ref))


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    a = CASES[request.param]
    return request.param, a, Reference(a)


def test_initial_deformation_and_scalars(case):
    name, a, ref = case
    r = analyse(a)
    assert rel(r.lambda_1i, ref.lam1i) < TOL, name
    assert rel(r.length, ref.lam1i * ref.L1) < TOL
    assert rel(r.alpha_k, ref.ak) < TOL
    assert rel(r.alpha_B, ref.aB) < TOL


def test_failure_and_every_mode(case):
    name, a, ref = case
    assert_failure_and_modes(analyse(a), ref, name, mode_voltages=True)


def test_angle_along_the_curve(case):
    """Angles from a millivolt to just below failure, against the reference, to 1e-10 relative."""
    name, a, ref = case
    v_fail = analyse(a).failure.voltage
    if v_fail == 0:  # no curve: every voltage, 0 V included, is at or beyond failure
        assert np.all(np.isnan(analyse(a, [0.0, 1.0]).lam))
        return
    volts = np.concatenate([[0.0, 1e-3, 1e-2, 1.0], np.linspace(0, v_fail, 40)[1:-1], [v_fail * (1 - 1e-6)]])
    volts = volts[volts < v_fail]
    r = analyse(a, volts)
    for V, lam, th in zip(volts, r.lam, r.angle):
        lam_ref = ref.lam_at(V)
        assert rel(lam, lam_ref) < TOL, (name, V)
        assert rel(th, (lam_ref - ref.lam1i) * ref.angle_scale) < TOL, (name, V)
    beyond = analyse(a, [v_fail, v_fail * 1.01])
    assert np.all(np.isnan(beyond.lam)) and np.all(np.isnan(beyond.angle))


def test_identities_at_zero_voltage():
    eq = Equilibrium(Design.from_actuator(TABLE1))
    assert eq.phi_tilde_sq(np.array([0.0]))[0] == 0.0
    # eq. 21 with Q = 0 is eq. 16: f(λ1i) = 0, evaluated the naive way (cancellation allowed)
    a, l = TABLE1, float(eq.lam1i[0])
    f16 = (l - a.prestretch_circ**-2 * l**-3) * a.S0 + a.alpha_k * (l - a.lambda_free)
    assert abs(f16) < 1e-14 * a.S0
    assert analyse(a, [0.0]).angle[0] == 0.0


def test_small_voltage_angle_is_quadratic_to_full_precision():
    r = analyse(CASES["consistent"], [1e-3, 1e-2, 1.0])
    assert r.angle[0] > 0
    assert r.angle[0] / r.angle[1] == pytest.approx(1e-2, rel=1e-9)
    assert r.angle[1] / r.angle[2] == pytest.approx(1e-4, rel=1e-7)


def test_emi_criterion_is_the_peak_of_the_curve():
    """Where λ1i > 2λf the EMI stretch of eq. 26 is where Φ(λ) peaks; otherwise it does not exist."""
    a = TABLE1.with_(prestretch_long=0.3, precompression=1.0, prestretch_circ=1.1,
                     spring_rate=TABLE1.k / TABLE1.alpha_k, spring_bending_stiffness=1e-12)
    eq = Equilibrium(Design.from_actuator(a))
    assert eq.lam1i[0] > 2 * a.lambda_free
    lam_emi = float(emi_stretch(eq)[0])
    l1 = float(eq.lam1i[0])
    # the curve for λ below λ1i has f < 0; scan where Φ² > 0 is defined: here λ1i < λ_EMI
    assert lam_emi > l1
    peak_lam, _ = curve_peak(lambda x: float(eq.voltage(np.array([x - l1]))[0]), l1 * 1.0001, 5 * lam_emi)
    assert peak_lam == pytest.approx(lam_emi, rel=1e-6)


def test_generic_emi_finder_on_free_equibiaxial_film():
    lam, phi = curve_peak(free_equibiaxial_voltage, 1.0001, 4.0)
    assert lam == pytest.approx(2 ** (1 / 3), rel=1e-8)
    assert phi == pytest.approx(math.sqrt(2 ** (-2 / 3) - 2 ** (-8 / 3)), rel=1e-12)
    assert phi == pytest.approx(0.687, abs=5e-4)


# ---------- property-based tests over random valid actuators ----------

prop = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@prop
@given(actuators)
def test_emi_never_met_while_spring_holds(a: Actuator):
    r = analyse(a)
    assert r.lambda_1i < 2 * a.lambda_free
    assert r.modes["EMI"] is None


@prop
@given(actuators, st.lists(st.floats(0.0, 1.0), min_size=2, max_size=20))
def test_angle_rises_with_voltage_below_failure(a: Actuator, fractions):
    r0 = analyse(a)
    volts = np.sort(np.array(fractions)) * r0.failure.voltage * (1 - 1e-9)
    r = analyse(a, volts)
    ok = volts < r0.failure.voltage
    assert np.all(np.isfinite(r.angle[ok]))
    assert np.all(np.diff(r.angle[ok]) >= 0)
    assert np.all(np.diff(r.angle[ok])[np.diff(volts[ok]) > 1e-6 * r0.failure.voltage] > 0)


@prop
@given(actuators, st.floats(1e-6, 1.0))
def test_voltage_state_voltage_round_trip(a: Actuator, frac):
    r0 = analyse(a)
    V = frac * r0.failure.voltage * (1 - 1e-9)
    if V == 0:
        return
    r = analyse(a, [V])
    eq = Equilibrium(Design.from_actuator(a))
    back = eq.voltage(np.array([r.angle[0] / a.angle_scale]))[0]  # δ without cancellation
    assert back == pytest.approx(V, rel=1e-9)


@prop
@given(actuators)
def test_failure_consistent_with_criteria_evaluated_directly(a: Actuator):
    """At failure the mode's own criterion holds; just below it no criterion is met yet."""
    r = analyse(a)
    if r.failure.voltage == 0:
        return
    eps = 1e-7
    s_at = equilibrium_states(a, [r.failure.voltage * (1 - 1e-12)])
    s_below = equilibrium_states(a, [r.failure.voltage * (1 - eps)])
    mu = a.shear_modulus
    if r.failure_mode == "EB":
        assert s_at["field"][0] == pytest.approx(a.breakdown_field, rel=1e-8)
    elif r.failure_mode == "LT1":
        assert abs(s_at["stress_long"][0]) < 1e-6 * mu
    elif r.failure_mode == "LT2":
        assert abs(s_at["stress_circ"][0]) < 1e-6 * mu
    elif r.failure_mode == "STRETCH":
        assert r.failure.lam == pytest.approx(min(a.stretch_limit, a.lambda_free), rel=1e-12)
    # the direct formulas (λ² − λ⁻²λ2p⁻² − εE²/μ, ...) round at ~1e-15 μ: allow exactly that
    assert s_below["field"][0] < a.breakdown_field * (1 + 1e-12)
    assert s_below["stress_long"][0] > -1e-12 * mu and s_below["stress_circ"][0] > -1e-12 * mu
    assert s_below["lambda"][0] <= min(a.stretch_limit, a.lambda_free) * (1 + 1e-15)


# ---------- bad input ----------

def _table(**changes):
    from dataclasses import asdict
    d = {k: v for k, v in asdict(TABLE1).items() if v is not None}
    d.update(changes)
    return {k: v for k, v in d.items() if v is not None}


@pytest.mark.parametrize("key,value,words", [
    ("shear_modulus", 0.0, "must be > 0"),
    ("film_thickness", -1e-3, "must be > 0"),
    ("spring_modulus", float("nan"), "finite"),
    ("breakdown_field", float("inf"), "finite"),
    ("active_layers", 2.5, "whole number"),
    ("active_layers", 0, "must be >= 1"),
    ("active_layers", True, "expected a number"),
    ("spring_poisson", 0.7, "must be <= 0.5"),
    ("spring_poisson", -1.0, "must be > -1"),
    ("relative_permittivity", 0.5, ">= 1"),
    ("stretch_limit", 1.0, "> 1"),
    ("precompression", 1.2, "<= 1"),
    ("coils", "many", "expected a number"),
    ("wire_diameter", 12e-3, "smaller than spring_outer_radius"),
    ("coils", 200.0, "solid length"),
])
def test_bad_values_name_the_key(key, value, words):
    with pytest.raises(ActuatorError) as exc:
        actuator_from_mapping(_table(**{key: value}))
    assert key in str(exc.value) and words in str(exc.value)


def test_missing_and_unknown_keys():
    d = _table()
    del d["shear_modulus"]
    with pytest.raises(ActuatorError, match="shear_modulus: missing"):
        actuator_from_mapping(d)
    assert actuator_from_mapping({"preset": "table1"}) == TABLE1
    assert actuator_from_mapping({"preset": "table1", "shear_modulus": 15e3}).shear_modulus == 15e3
    with pytest.raises(ActuatorError, match="sheer_modulus: unknown key"):
        actuator_from_mapping({"preset": "table1", "sheer_modulus": 1.0})
    with pytest.raises(ActuatorError, match="unknown preset"):
        actuator_from_mapping({"preset": "table2"})
    with pytest.raises(ActuatorError, match="not valid TOML"):
        actuator_from_toml("[actuator\nx=1")
    with pytest.raises(ActuatorError, match="no \\[actuator\\] table"):
        actuator_from_toml("x = 1")


def test_every_actuator_problem_is_reported_at_once():
    with pytest.raises(ActuatorError) as exc:
        actuator_from_mapping({"preset": "table1", "shear_modulus": -1.0, "coils": "many", "layers": 3,
                               "active_layers": 2.5})
    lines = exc.value.problems
    assert len(lines) == 4 and str(exc.value).count("\n") == 3
    for key in ("shear_modulus", "coils", "layers", "active_layers"):
        assert any(ln.startswith(f"actuator.{key}: ") for ln in lines), (key, lines)


def test_table1_warnings_say_what_is_wrong():
    w = " ".join(analyse(TABLE1).warnings)
    assert "solid length" in w and "half its free length" in w
    assert analyse(CASES["consistent"]).warnings == []
    # λ1i lies between λ2p^-1/2 and λf, so a slack film and no room to bend come together
    w_no_room = analyse(CASES["no_room"]).warnings
    assert any("film slack" in x for x in w_no_room) and any("no room to bend" in x for x in w_no_room)
    assert not any("film slack" in x for x in analyse(CASES["nearly_slack"]).warnings)


def test_toml_round_trip():
    a = CASES["consistent"]
    assert actuator_from_toml(a.to_toml()) == a


def test_the_intact_films_curve_goes_on_past_breakdown_and_loss_of_tension_to_its_end():
    """A film that held past the model's failure voltage: on the curve (the same points as a film
    that cannot break down, up to loss of tension; the exact root beyond), held where it ends."""
    from analysis.curve import curve_past_failure, intact_angles

    from lab.config import DEFAULT_BENCH, bench_from_toml

    a = bench_from_toml(DEFAULT_BENCH.read_text()).actuator  # EB, then LT2, then the stretch bound
    for material, layers in (("neo-hookean", "uniform"), ("gent", "uniform"), ("neo-hookean", "per-layer")):
        r = analyse(a, (), material, layers)
        assert r.failure_mode == "EB" and r.modes["LT2"].voltage < r.modes["STRETCH"].voltage
        lt2, end = r.modes["LT2"], r.modes["STRETCH"]
        V = np.linspace(0.5 * r.failure.voltage, 0.999 * lt2.voltage, 7)
        unbreakable = analyse(a.with_(breakdown_field=1e150), V, material, layers)
        assert unbreakable.failure_mode == "LT2"
        got = intact_angles(a, V, material, layers)
        assert np.max(np.abs(got - unbreakable.angle)) < 1e-12 * np.max(got)
        Vp, thp = curve_past_failure(a, material, layers, 50)  # exact (V, θ) pairs, δ evenly spaced
        mid = slice(1, -1)
        assert np.allclose(intact_angles(a, Vp[mid], material, layers), thp[mid], rtol=1e-12, atol=0)
        assert Vp[-1] == pytest.approx(end.voltage, rel=1e-12)
        beyond = intact_angles(a, [1.01 * end.voltage, 2 * end.voltage], material, layers)
        assert np.all(beyond == end.angle)
        assert np.all(np.diff(intact_angles(a, np.linspace(0, end.voltage, 400), material, layers)) > 0)


def test_the_film_gives_way_at_breakdown_not_at_loss_of_tension_and_smoothly_where_they_trade():
    """analysis.curve.rupture: past loss of tension the film still holds; it gives way at the first
    of breakdown, EMI and the stretch bound. Where loss of tension overtakes breakdown as μ falls,
    the paper's failure voltage has a kink (a minimum of two curves) and the rupture voltage has none:
    its second differences stay those of a smooth curve across the crossing."""
    from analysis.curve import rupture

    from lab.config import DEFAULT_BENCH, bench_from_toml

    a = bench_from_toml(DEFAULT_BENCH.read_text()).actuator
    lt_first = a.with_(shear_modulus=12e3, spring_rate=260.0)  # loses tension at 5.41 kV, breaks at 5.66
    r = analyse(lt_first)
    assert r.failure_mode == "LT2"
    mode, state = rupture(r)
    assert mode == "EB" and state.voltage == r.modes["EB"].voltage > r.failure.voltage
    assert rupture(analyse(a)) == ("EB", analyse(a).failure)  # breakdown first: the same as the failure
    mus = a.shear_modulus * np.linspace(0.85, 0.95, 41)  # the default's modes cross near 0.92 μ
    k, B0 = a.k, a.B0
    runs = [analyse(a.with_(shear_modulus=m, spring_rate=k * (m / a.shear_modulus) ** 0.8,
                            spring_bending_stiffness=B0 * (a.shear_modulus / m) ** 1.6)) for m in mus]
    modes = {x.failure_mode for x in runs}
    assert modes == {"EB", "LT2"}  # the crossing is inside the sweep
    paper = np.array([x.failure.voltage for x in runs])
    gives = np.array([rupture(x)[1].voltage for x in runs])
    kink = np.max(np.abs(np.diff(paper, 2)))
    smooth = np.max(np.abs(np.diff(gives, 2)))
    assert smooth < 0.05 * kink  # measured: 2.9 V against 0.010 V
