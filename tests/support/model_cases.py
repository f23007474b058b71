"""Parameter sets for the model tests: Table 1, a physically consistent set, and every hard case."""

from __future__ import annotations

from hypothesis import strategies as st

from analysis.actuator import TABLE1, Actuator

CONSISTENT = TABLE1.with_(shear_modulus=15e3, spring_rate=200.0)


def _tie(base: Actuator, mode: str, split: float) -> Actuator:
    """Breakdown field chosen so that EB is met where ``mode`` is (a tie), then moved by ``split``."""
    from tests.support.reference_model import Reference

    ref = Reference(base.with_(breakdown_field=1e12))
    lam = ref.modes()[mode]
    ec = float(ref.voltage(lam) * lam * ref.l2p / base.film_thickness)
    return base.with_(breakdown_field=ec * (1 + split))


_LT2_BASE = CONSISTENT.with_(breakdown_field=1e9)
_STRETCH_BASE = CONSISTENT.with_(breakdown_field=1e9, prestretch_circ=4.0, spring_rate=50.0, stretch_limit=3.0)


CASES: dict[str, Actuator] = {
    "table1": TABLE1,
    "consistent": CONSISTENT,
    "steel_190GPa": TABLE1.with_(spring_modulus=190e9),
    "alpha_k_1e-6": TABLE1.with_(spring_rate=TABLE1.k * 1e-6 / TABLE1.alpha_k),
    "alpha_k_1e6": TABLE1.with_(spring_rate=TABLE1.k * 1e6 / TABLE1.alpha_k),
    "alpha_k_1e3": CONSISTENT.with_(spring_rate=TABLE1.k * 1e3 / TABLE1.alpha_k),
    "N1": CONSISTENT.with_(active_layers=1),
    "N200": CONSISTENT.with_(active_layers=200),
    "N50_thick": CONSISTENT.with_(active_layers=50, film_thickness=2e-3),
    "lam2p_near_1": CONSISTENT.with_(prestretch_circ=1.0 + 1e-6),
    "lam2p_1.01": CONSISTENT.with_(prestretch_circ=1.01, prestretch_long=1.2),
    "low_prestretch_LT": CONSISTENT.with_(prestretch_long=1.1, prestretch_circ=1.3),
    "lt_within_volts": TABLE1.with_(spring_rate=TABLE1.k * 1e-9),
    "nearly_slack": TABLE1.with_(prestretch_long=0.55, precompression=0.9, prestretch_circ=4.0, spring_rate=1e-3),
    "no_room": TABLE1.with_(prestretch_long=0.5, precompression=0.9, prestretch_circ=2.0),
    "stretch_limit_low": CONSISTENT.with_(stretch_limit=1.05),
    "large_stretch": CONSISTENT.with_(prestretch_long=5.0, precompression=0.5, stretch_limit=8.0,
                                      spring_rate=20.0, breakdown_field=500e6),
    "soft_spring_stretch": CONSISTENT.with_(spring_rate=0.5, breakdown_field=400e6, prestretch_circ=3.0),
    "stiff_bending": CONSISTENT.with_(spring_bending_stiffness=1.0),
    "thin_film": CONSISTENT.with_(film_thickness=0.5e-3, active_layers=30),
    "big_radius": CONSISTENT.with_(spring_outer_radius=25e-3, wire_diameter=1.5e-3),
    "stretch_film_limit": _STRETCH_BASE,
    "stretch_spring_free": CONSISTENT.with_(breakdown_field=1e9, prestretch_circ=3.5, spring_rate=1000.0,
                                            precompression=0.8),
    "lt2_late": _LT2_BASE,
    "eb_lt2_tie_above": _tie(_LT2_BASE, "LT2", 1e-9),
    "eb_lt2_tie_below": _tie(_LT2_BASE, "LT2", -1e-9),
    "eb_stretch_tie": _tie(_STRETCH_BASE, "STRETCH", 1e-10),
    "high_permittivity": CONSISTENT.with_(relative_permittivity=12.0, breakdown_field=20e6),
}


# random valid actuators, for property-based tests
actuators = st.builds(
    lambda mu, k, l1p, l2p, ls, N, er, ec, d0: TABLE1.with_(
        shear_modulus=mu, spring_rate=k, prestretch_long=l1p, prestretch_circ=l2p, precompression=ls,
        active_layers=N, relative_permittivity=er, breakdown_field=ec, film_thickness=d0),
    st.floats(5e3, 200e3), st.floats(1e-2, 1e4), st.floats(1.0, 5.0), st.floats(1.0, 5.0),
    st.floats(0.4, 1.0), st.integers(1, 60), st.floats(2.0, 10.0), st.floats(10e6, 300e6),
    st.floats(0.2e-3, 2e-3),
)
