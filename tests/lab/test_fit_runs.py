"""`lab fit` end to end in measurement space: simulated runs whose world differs from the file's prior
([sim.truth]), nuisance parameters and censoring reported, results stored with units, misfits
reported as misfits, and coverage of the stated σ over seeded runs."""

from __future__ import annotations

from tests.support.inproc import lab  # a command's output and exit code, in this process

import json
import math
import shutil
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest

from analysis.curve import analyse
from analysis.fit import FitError
from analysis.measure_fit import fit_readings
from lab.analysis_io import measurement_points
from lab.config import BENCHES, DEFAULT_BENCH, bench_from_toml
from lab.preflight import validate
from lab.recorder import metadata_digests
from protocols.load import ProtocolError, library_protocol, protocol_from_toml
from tests.support.runs import lab_run_in_process

TRUE = bench_from_toml(DEFAULT_BENCH.read_text()).actuator  # the world of [sim.truth]: the default, μ = 15 kPa
TRUE_LENGTH = analyse(TRUE).length


def bench(seed: int = 1, nominal_mu: float = 36e3, spot_error: float = 0.2e-3, noise: float | None = None) -> str:
    """The default bench with the simulated world at μ = 15 kPa under a nominal (prior) μ, a measured
    active length, and an operator who places the spot with ``spot_error`` rms."""
    t = DEFAULT_BENCH.read_text().replace("seed = 1", f"seed = {seed}")
    t = t.replace("[actuator]\npreset = \"table1\"\nshear_modulus = 15e3",
                  f"[actuator]\npreset = \"table1\"\nshear_modulus = {nominal_mu}")
    t = t.replace("[sim]\n", f"[specimen]\nactive_length = {TRUE_LENGTH:.6f}\n\n[sim]\n", 1)
    t = t.replace("[sim.faults]", f"spot_error = {spot_error}\n\n[sim.truth]\nshear_modulus = 15e3\n\n[sim.faults]")
    if noise is not None:
        t = t.replace("laser_noise = 0.5e-6", f"laser_noise = {noise}")
    return t


def make_run(d: Path, text: str, name: str = "run.h5") -> Path:
    path = d / name
    res = lab_run_in_process(path, text)
    assert res.status == "completed", res.reason
    return path


def fit_json(path: Path, *extra: str) -> tuple[int, dict]:
    r = lab("fit", str(path), "--json", "--figure", str(path.with_suffix(".png")), *extra)
    assert r.stdout, r.stderr
    return r.returncode, json.loads(r.stdout)


@pytest.fixture(scope="module")
def prior_off(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("prior"), bench())


def test_a_prior_2_4x_off_fits_back_to_the_truth(prior_off, tmp_path):
    f = tmp_path / "run.h5"
    shutil.copy(prior_off, f)
    with h5py.File(f, "r") as h:
        assert json.loads(h.attrs["bench_resolved"])["actuator"]["shear_modulus"] == 36e3  # the file's prior
        raw = h["samples/displacement"][:]
    rc, doc = fit_json(f, "--free", "shear_modulus,spring_rate")
    assert rc == 0 and doc["success"], doc["message"]
    mu, k = doc["parameters"]["shear_modulus"], doc["parameters"]["spring_rate"]
    assert abs(mu["value"] - 15e3) < 3 * mu["sigma"] and abs(k["value"] - TRUE.k) < 3 * k["sigma"]
    assert mu["lower95"] < mu["lower"] < mu["value"] < mu["upper"] < mu["upper95"]  # the 68 % and 95 % profiles
    assert mu["sigma_linear"] > 0  # the Jacobian's σ, reported beside; the stated one is the larger of it and
    wider = max(mu["upper"] - mu["value"], mu["value"] - mu["lower"])  # the 68 % profile interval's wider half
    assert mu["sigma"] == pytest.approx(max(mu["sigma_linear"], wider), rel=1e-12)
    assert doc["censoring"]["method"] == "interval"
    nz = doc["nuisance"]
    assert {"laser_zero", "spot_distance_0", "spot_distance_1", "active_length"} <= set(nz)
    assert nz["spot_distance_0"]["prior"] == {"value": 0.05, "sigma": 0.0002} and nz["laser_zero"]["units"] == "m"
    assert doc["censoring"]["intact_levels_up_to"] > 5000 and doc["space"] == "laser reading (m)"
    with h5py.File(f, "r") as h:
        g = h["analysis"][doc["written"][0]]
        assert g.attrs["shear_modulus_units"] == "Pa" and g["reading"].attrs["units"] == "m"
        assert json.loads(g.attrs["result"])["nuisance"]["laser_zero"]["sigma"] > 0
        assert np.array_equal(h["samples/displacement"][:], raw, equal_nan=True)  # the raw samples untouched


def test_lab_fit_never_reads_the_simulated_truth(prior_off, tmp_path):
    """Strip [sim.truth] from the run file: the same fit, to the last digit."""
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    shutil.copy(prior_off, a)
    shutil.copy(prior_off, b)
    with h5py.File(b, "r+") as h:
        res = json.loads(h.attrs["bench_resolved"])
        del res["sim"]["truth"]
        h.attrs["bench_resolved"] = json.dumps(res)
        h.attrs["bench"] = "\n".join(ln for ln in h.attrs["bench"].splitlines() if "truth" not in ln)
        h.attrs["metadata_sha256"] = json.dumps(metadata_digests(h))  # an edit on purpose, sealed again
    _, da = fit_json(a, "--no-write", "--no-profile")
    _, db = fit_json(b, "--no-write", "--no-profile")
    assert da["parameters"] == db["parameters"] and da["nuisance"] == db["nuisance"]


def test_a_misfit_is_reported_as_one(prior_off, tmp_path):
    """Readings scaled by 1.3 (a wrong laser unit): no parameter set fits; success false, exit 1."""
    f = tmp_path / "bad.h5"
    shutil.copy(prior_off, f)
    with h5py.File(f, "r+") as h:
        d = h["samples/displacement"]
        d[...] = 0.5e-3 + (d[:] - 0.5e-3) * np.where(h["samples/laser_distance"][:] > 0.04, 1.3, 1.0)
    rc, doc = fit_json(f, "--free", "shear_modulus", "--no-write", "--no-profile")
    assert rc == 1 and not doc["success"] and doc["message"].startswith("MISFIT")


def test_a_file_given_twice_is_refused(prior_off, tmp_path):
    r = lab("fit", str(prior_off), str(prior_off), "--no-write")
    assert r.returncode == 2 and "given twice" in r.stderr and "Traceback" not in r.stderr


def test_without_a_measured_length_the_prior_refuses_a_spot_it_thinks_is_past_the_tip():
    text = bench().replace(f"[specimen]\nactive_length = {TRUE_LENGTH:.6f}\n\n", "")
    cfg = bench_from_toml(text, "bench.toml")
    with pytest.raises(ProtocolError, match=r"give \[specimen\] active_length"):
        validate(protocol_from_toml(library_protocol("bending_ramp_2_6kV").read_text()), cfg.limits)


def test_sim_truth_and_specimen_are_strict():
    from lab.config import BenchError

    for change, words in ((("[sim.truth]\nshear_modulus = 15e3", "[sim.truth]\nsheer_modulus = 15e3"),
                           "sim.truth.sheer_modulus: unknown key"),
                          (("[sim.truth]\nshear_modulus = 15e3", "[sim.truth]\nshear_modulus = -1.0"),
                           "sim.truth.shear_modulus: must be > 0"),
                          (("[sim.truth]\nshear_modulus = 15e3", "[sim.truth]\nmodel = \"gent\""),
                           "sim.truth.model: 'gent' is not one of 'neo-hookean-equilibrium', 'gent-equilibrium', "
                           "'neo-hookean-per-layer-equilibrium', 'gent-per-layer-equilibrium'"),
                          (("[sim.truth]\nshear_modulus = 15e3", "[sim.truth]\ncrawler = \"table\""),
                           "sim.truth.crawler: 'table' is not one of 'friction-physics', 'calibrated-table'"),
                          (("[specimen]\nactive_length", "[specimen]\nactive_lenght"), "specimen.active_lenght: unknown key"),
                          (("spot_error = 0.0002", "spot_error = -1.0"), "sim.spot_error")):
        text = bench()
        assert change[0] in text, change
        with pytest.raises(BenchError, match=words):
            bench_from_toml(text.replace(*change), "bench.toml")


def test_the_crawler_truth_is_chosen_in_sim_truth():
    from lab.rig import sim_settings

    text = (BENCHES / "crawler.toml").read_text()
    assert sim_settings(bench_from_toml(text), paced=False).truth_crawler == "friction-physics"  # the default
    named = bench_from_toml(text + '\n[sim.truth]\ncrawler = "calibrated-table"\n')
    assert sim_settings(named, paced=False).truth_crawler == "calibrated-table"
    assert named.sim["truth"]["crawler"] == "calibrated-table"


def test_protocol_distance_sigma_is_typed():
    base = library_protocol("bending_ramp_2_6kV").read_text()
    p = protocol_from_toml(base.replace("distance = 0.050 ", "distance = 0.050\ndistance_sigma = 0.5e-3 ", 1))
    assert p.laser_positions[0].distance_sigma == 0.5e-3 and p.laser_positions[1].distance_sigma == 0.2e-3
    with pytest.raises(ProtocolError, match=r"laser_positions\[0\].distance_sigma: must be > 0"):
        protocol_from_toml(base.replace("distance = 0.050 ", "distance = 0.050\ndistance_sigma = -1.0 ", 1))


def test_coverage_over_seeded_runs():
    """±1σ and ±2σ of μ over 40 seeded runs (prior 2.4x off, spots placed with 0.2 mm error):
    generous bounds here; bench/fit_coverage.py measures 200 seeds per case."""
    pulls = []
    with tempfile.TemporaryDirectory() as d:
        for seed in range(1, 41):
            path = make_run(Path(d), bench(seed), f"s{seed}.h5")
            r, prior = measurement_points(path)
            try:
                fit = fit_readings(prior, r, ["shear_modulus"], profile=False)
            except FitError as exc:  # pragma: no cover - a refusal is a finding
                pytest.fail(f"seed {seed}: {exc}")
            pulls.append((fit.values[0] - 15e3) / fit.sigmas[0])
    pulls = np.abs(np.array(pulls))
    assert 0.5 <= np.mean(pulls <= 1) <= 0.85 and np.mean(pulls <= 2) >= 0.85
    assert np.all(np.isfinite(pulls)) and math.isfinite(np.std(pulls))


GENT_WORLD = '[sim.truth]\nmodel = "gent-equilibrium"\ngent_limit = 40.0\n\n[sim.faults]'


@pytest.fixture(scope="module")
def gent_world(tmp_path_factory) -> Path:
    """The default bench, its simulated film strain-stiffening (Gent, Jm = 40); the file's prior says nothing
    of it, as a user's would not."""
    return make_run(tmp_path_factory.mktemp("gent"), DEFAULT_BENCH.read_text().replace("[sim.faults]", GENT_WORLD))


def test_a_neo_hookean_fit_to_a_gent_world_is_a_misfit_and_compare_prefers_gent(gent_world, tmp_path):
    f = tmp_path / "run.h5"
    shutil.copy(gent_world, f)
    rc, doc = fit_json(f, "--no-profile", "--no-write")
    assert rc == 1 and not doc["success"] and "MISFIT" in doc["message"]
    assert doc["model"] == {"material": "neo-hookean", "layers": "uniform", "dynamics": "equilibrium"}
    rc, cmp = fit_json(f, "--compare")
    assert rc == 0 and cmp["preferred"] == "gent", cmp
    assert cmp["likelihood_ratio"]["p_value"] < 1e-6 and cmp["delta_aic"] > 10
    gent = next(m for m in cmp["models"] if m["material"] == "gent")
    assert gent["success"] and "gent_limit" in gent["parameters"]


def test_the_gent_tier_fits_the_gent_world(gent_world, tmp_path):
    f = tmp_path / "run.h5"
    shutil.copy(gent_world, f)
    rc, doc = fit_json(f, "--material", "gent", "--free", "shear_modulus,spring_rate,gent_limit", "--no-write")
    assert rc == 0 and doc["success"], doc["message"]
    assert doc["model"]["material"] == "gent" and doc["n_fitted"] >= 3
    truth = {"shear_modulus": 15e3, "spring_rate": TRUE.k, "gent_limit": 40.0}
    for n, t in truth.items():  # one run: a generous 5σ (bench/fit_coverage.py is the coverage measurement)
        v = doc["parameters"][n]
        assert abs(v["value"] - t) < 5 * v["sigma"], (n, v, t)


def test_compare_on_a_neo_hookean_world_does_not_invent_stiffening(prior_off, tmp_path):
    f = tmp_path / "run.h5"
    shutil.copy(prior_off, f)
    rc, cmp = fit_json(f, "--compare")
    assert rc == 0 and cmp["preferred"] == "neo-hookean", cmp
    assert cmp.get("likelihood_ratio", {"p_value": 1.0})["p_value"] > 0.01


def test_a_per_layer_world_shows_the_uniform_approximation_as_a_misfit(tmp_path):
    """The simulated film stretches layer by layer (eq. 7 exactly): the paper's uniform model does not
    fit what the laser read at N = 10; the per-layer tier does, and recovers the world."""
    text = DEFAULT_BENCH.read_text().replace("[sim.faults]",
                                             '[sim.truth]\nmodel = "neo-hookean-per-layer-equilibrium"\n\n[sim.faults]')
    f = make_run(tmp_path, text)
    rc, doc = fit_json(f, "--no-profile", "--no-write")
    assert rc == 1 and not doc["success"]
    rc, doc = fit_json(f, "--no-profile", "--no-write", "--layers", "per-layer")
    assert rc == 0 and doc["success"] and doc["model"]["layers"] == "per-layer"
    for n, t in (("shear_modulus", 15e3), ("spring_rate", TRUE.k)):
        v = doc["parameters"][n]
        assert abs(v["value"] - t) < 5 * v["sigma"], (n, v, t)
    rc, cmp = fit_json(f, "--compare")
    assert cmp["preferred"] is None  # neither film, uniform: a misfit is never "preferred"


def test_a_level_that_held_past_the_models_breakdown_is_on_the_curve_not_at_a_kink(tmp_path):
    """Seed 199 of bench/fit_coverage.py's (μ, k) case: the film held at 5.5 kV. When a level above the
    model's failure voltage was compared with the failure angle, the fit sat where that voltage
    (then loss of tension, next) fell just below the level: μ 16σ off with χ² = 9.9 for 14 dof.
    Compared with the curve continued, the truth is within its σ."""
    t = DEFAULT_BENCH.read_text().replace("seed = 1", "seed = 199").replace(
        "[sim.faults]", "spot_error = 0.2e-3\n\n[sim.truth]\nshear_modulus = 15e3\n\n[sim.faults]")
    r, prior = measurement_points(make_run(tmp_path, t))
    fit = fit_readings(prior, r, ["shear_modulus", "spring_rate"], profile=False)
    assert fit.censored["levels_above_model_failure"] == 1 and fit.censored["intact_levels_up_to"] == 5500.0
    assert abs(fit.values[0] - 15e3) < 2 * fit.sigmas[0], (fit.values, fit.sigmas)
    assert fit.sigmas[0] > 0.03 * 15e3  # not the kink's one-sided 0.5 %


def test_the_fits_jacobian_matches_finite_differences_and_the_fit_sits_off_the_old_kink(tmp_path):
    """The nuisances' Jacobian columns (closed form for the zero, on the geometry alone for the spot
    distances) agree with finite differences through the whole model. Seed 3 of the (μ, k) coverage
    case: its minimum lay where loss of tension overtook breakdown, a kink in the first of all modes
    that the polish stalled on (χ² 14.75 to 14.83 from one start to the next); censored about where the
    film gives way, its profile in μ is smooth with the fit at its floor, the model's breakdown is EB
    although the paper's failure is LT2, and the fit reports what it censored about."""
    from scipy.optimize._numdiff import approx_derivative

    from analysis.measure_fit import _Model

    t = DEFAULT_BENCH.read_text().replace("seed = 1", "seed = 3").replace(
        "[sim.faults]", "spot_error = 0.2e-3\n\n[sim.truth]\nshear_modulus = 15e3\n\n[sim.faults]")
    r, prior = measurement_points(make_run(tmp_path, t))
    free = ["shear_modulus", "spring_rate"]
    fit = fit_readings(prior, r, free, profile=False)
    model = _Model(prior, free, r)
    x = np.concatenate([np.log(fit.values), [fit.nuisance["laser_zero"]["value"]],
                        [fit.nuisance[f"spot_distance_{j}"]["value"] for j in range(r.distances.size)]])
    J = model.jacobian(x, 1e-8)
    Jfd = approx_derivative(model.residuals, x, method="3-point", rel_step=1e-6)
    scale = np.max(np.abs(Jfd), axis=0)
    assert np.max(np.abs(J - Jfd) / scale) < 1e-5
    assert np.count_nonzero(J[:, 2:]) > 0 and np.all(np.isfinite(J))
    assert fit.predicted_failure_mode == "LT2" and fit.censored["model_breakdown_mode"] == "EB"
    assert fit.censored["model_breakdown"] > fit.predicted_failure_voltage
    chi = []
    for dlog in (-4e-3, -2e-3, 0.0, 2e-3, 4e-3):  # the profile in μ about the fit: a smooth parabola
        from scipy import optimize

        lm = x[0] + dlog
        s = optimize.least_squares(lambda q: model.residuals(np.concatenate([[lm], q])), x[1:],
                                   jac=lambda q: model.jacobian(np.concatenate([[lm], q]), 1e-8)[:, 1:],
                                   x_scale=np.concatenate([[1.0, 1e-4], np.full(r.distances.size, 1e-3)]),
                                   xtol=1e-14, ftol=1e-14, gtol=1e-14)
        chi.append(2 * s.cost)
    d2 = np.diff(chi, 2)
    assert np.all(d2 > 0) and np.max(d2) < 1.5 * np.min(d2), chi  # no kink: equal second differences
    assert min(chi) >= fit.chi2 - 1e-6


def test_lab_fit_points_a_spring_fitted_apart_to_one_spring(prior_off):
    """Freeing k and B0 apart prints the measured advice; the one-spring fit (spring_modulus) runs
    and gives its unit."""
    base = ["fit", str(prior_off), "--no-write", "--no-profile", "--figure", str(prior_off.with_name("advice.png"))]
    r = lab(*base, "--free", "shear_modulus,spring_rate,spring_bending_stiffness")
    assert "one spring" in r.stdout and "spring_modulus" in r.stdout, r.stdout + r.stderr
    r = lab(*base, "--free", "shear_modulus,spring_modulus")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "GPa" in r.stdout and "note:" not in r.stdout


def test_through_lab_run_a_film_holds_past_its_loss_of_tension_and_breaks_down_where_it_gives_way(tmp_path):
    """End to end on the simulated bench, without scatter: a world that loses tension at 5.41 kV and
    breaks down at 5.66 kV held the 5.5 kV level and broke at 5.75 kV, the first level past its
    breakdown; the run file says so, and the fit's censoring centre is that breakdown."""
    t = DEFAULT_BENCH.read_text().replace("breakdown_spread = 0.03", "breakdown_spread = 0.0").replace(
        "[sim.faults]", "[sim.truth]\nshear_modulus = 12e3\nspring_rate = 260.0\n\n[sim.faults]")
    world = bench_from_toml(t).sim["truth_actuator"]
    res = analyse(world)
    assert res.failure_mode == "LT2" and 5250 < res.failure.voltage < 5500 < res.modes["EB"].voltage < 5750
    path = tmp_path / "run.h5"
    out = lab_run_in_process(path, t)
    assert out.status == "completed" and "breakdown" in out.reason, out.reason
    r, prior = measurement_points(path)
    assert r.observed_failure == 5750.0 and r.volts.max() == 5500.0
    fit = fit_readings(prior, r, ["shear_modulus"], profile=False)
    assert fit.censored["model_breakdown_mode"] == "EB" and fit.censored["observed_breakdown"] == 5750.0


def test_an_interval_that_runs_to_the_fits_bound_is_said_to_be_one_sided(prior_off):
    """With k's lower bound put half a σ below its estimate, k's 68 % profile interval runs to that bound:
    the fit says so (message, JSON), names μ's interval as the one cut there, and keeps the bound as the
    interval's end; without the bound nothing is flagged."""
    r, prior = measurement_points(prior_off)
    free = ["shear_modulus", "spring_rate"]
    plain = fit_readings(prior, r, free)
    assert plain.at_bound == {} and "ONE-SIDED" not in plain.message
    assert "interval_reaches_bound" not in plain.to_json_dict()["parameters"]["spring_rate"]
    k, sk = plain.values[1], plain.sigmas[1]
    cut = fit_readings(prior, r, free, bounds={"spring_rate": (k - 0.5 * sk, 1e6)})
    assert cut.at_bound == {"spring_rate": "lower"}
    assert cut.lower[1] == pytest.approx(k - 0.5 * sk, rel=1e-12)  # the interval ends at the bound
    assert "ONE-SIDED" in cut.message and "spring_rate runs to the fit's lower bound" in cut.message
    assert "intervals of shear_modulus end where it reaches that bound" in cut.message
    doc = cut.to_json_dict()["parameters"]
    assert doc["spring_rate"]["interval_reaches_bound"] == "lower" and "interval_reaches_bound" not in doc["shear_modulus"]


def test_a_spring_that_barely_resists_bending_fits_to_b0s_floor_and_is_not_refused(tmp_path):
    """A world whose spring has B0 = 1e-7 N·m² (1/36,000 of the prior's): B0's estimate runs to zero, where
    its column in log space vanishes. The fit was refused as degenerate there (31 of 600 seeded (μ, k, B0)
    runs, the tail where the truth is missed); now it reports B0 at its floor with a one-sided interval that
    holds the truth, and μ and k from the same fit."""
    text = bench(seed=5, nominal_mu=15e3).replace("[sim.truth]\n", "[sim.truth]\nspring_bending_stiffness = 1e-7\n")
    r, prior = measurement_points(make_run(tmp_path, text))
    free = ["shear_modulus", "spring_rate", "spring_bending_stiffness"]
    fit = fit_readings(prior, r, free)
    assert fit.at_bound == {"spring_bending_stiffness": "lower"} and "ONE-SIDED" in fit.message
    assert fit.lower[2] == pytest.approx(1e-9) and 1e-7 < fit.upper[2] < 0.5 * prior.B0  # bounded above (σ ~2e-3), not by 10
    assert fit.values[2] < fit.upper[2] < fit.upper95[2] < 10.0
    for i, truth in ((0, 15e3), (1, TRUE.k)):
        assert fit.lower95[i] <= truth <= fit.upper95[i]
    quick = fit_readings(prior, r, free, profile=False)  # the linearised σ: finite in linear units
    assert quick.at_bound == {"spring_bending_stiffness": "lower"} and 0 < quick.sigmas[2] < prior.B0


def test_a_breakdown_bracket_reaches_the_linearised_covariance(prior_off):
    """The breakdown's residual is signed (the model's failure voltage less the bracket's likeliest), so its
    finite differences at the fit do not straddle a kink: Ec fitted beside μ and ε has a σ of a few %, as the
    profile says, where the unsigned residual gave a column of ~0 and a σ of 3e4 times Ec."""
    r, prior = measurement_points(prior_off)
    fit = fit_readings(prior, r, ["shear_modulus", "relative_permittivity", "breakdown_field"], profile=False)
    ec, s = fit.values[2], fit.sigmas[2]
    assert 0.01 * ec < s < 0.2 * ec
    prof = fit_readings(prior, r, ["breakdown_field"], profile=True)
    assert prof.sigma_linear[0] == pytest.approx(prof.sigmas[0], rel=0.3)  # the Jacobian's σ and the profile's
