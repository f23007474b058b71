"""Post-hoc analysis: geometry against a brute-force ray cast, closed-loop fits, coverage, bad files."""

from __future__ import annotations

from tests.support import inproc

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from analysis.fit import FitError, fit_angles, level_means, model_angles
from analysis.geometry import (ARC, END_FACE, MISS, Spot, angle_from_deflection, angle_sigma, angles_from_run, beam_hit,
                               reading_on_arc, small_angle)
from tests.support.model_cases import CONSISTENT
from tests.support.ray_cast import outline_cast, ray_cast

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("surface", ["active", "inactive"])
@pytest.mark.parametrize("theta_deg", [0.5, 5.0, 30.0, 60.0, 89.0, 120.0])
def test_exact_inversion_against_ray_cast(surface, theta_deg):
    La, r = 0.054, 0.01
    theta = math.radians(theta_deg)
    for x in (0.01, 0.025, 0.04):
        d = ray_cast(theta, x, La, r, surface)
        if d is None:
            continue
        got = float(angle_from_deflection(d, x, La, r, surface))
        assert got == pytest.approx(theta, rel=2e-6, abs=1e-9), (x, surface)
        assert reading_on_arc(d, x, got, La, r, surface) == (outline_cast(theta, x, La, r, surface)[1] == "arc")


def test_small_angle_shortcut_error_is_measured_and_large_where_it_matters():
    La, r = 0.054, 0.01
    errs = {}
    for deg in (1.0, 10.0, 30.0, 60.0):
        th = math.radians(deg)
        d = ray_cast(th, 0.027, La, r, "active")
        errs[deg] = abs(float(small_angle(d, 0.027, La)) / th - 1)
    # the shortcut ignores the surface offset (4rδ) and δ²: already ~percent at 1°, tens of % by 60°
    assert errs[1.0] > 1e-3 and errs[60.0] > 0.1 and errs[60.0] > errs[10.0] > errs[1.0]


def test_spot_past_the_tip_is_flagged():
    La, r = 0.054, 0.01
    th = math.radians(150)
    assert ray_cast(th, 0.05, La, r, "active") is None  # the arc curls back before 50 mm
    d = ray_cast(th, 0.02, La, r, "active")
    assert reading_on_arc(d, 0.02, angle_from_deflection(d, 0.02, La, r, "active"), La, r, "active")
    assert beam_hit(th, 0.05, La, r, "active")[1] == MISS


@pytest.mark.parametrize("surface", ["active", "inactive"])
def test_beam_hit_against_brute_force_outline(surface):
    """Which part of the outline the beam meets first, and where, against a dense polyline of both
    surfaces and the end face, from 1° to 200° and from 1 mm to past the tip."""
    La, r = 0.054, 0.01
    seen = set()
    for deg in (1, 10, 45, 80, 89.5, 95, 120, 150, 179, 200):
        th = math.radians(deg)
        for x in np.linspace(0.001, 0.065, 23):
            ref = outline_cast(th, x, La, r, surface)
            d, part = beam_hit(th, x, La, r, surface)
            if ref is None:
                assert part == MISS, (deg, x)
                continue
            want = {"arc": ARC, "end": END_FACE}.get(ref[1], 2)
            seen.add(want)
            assert part == want, (deg, x, ref)
            assert float(d) == pytest.approx(ref[0], abs=2e-8 * (La / th + 2 * r)), (deg, x)
    assert ARC in seen and (surface == "active" or END_FACE in seen)  # the concave side does see the end face


def test_no_end_face_or_far_branch_reading_is_taken_for_an_angle():
    """The issue's case: on the concave side, the end face and the far branch of a curled arc give
    readings that invert to wrong angles (27 % off at 120°). Sweeping the bend up at each spot
    distance, every reading of the facing arc inverts to the truth and nothing else is accepted."""
    La, r = 0.054, 0.01
    th = np.radians(np.linspace(0.05, 200, 4000))
    for x in np.linspace(0.002, 0.06, 59):
        d, part = beam_hit(th, x, La, r, "inactive")
        cmd = 10.0 + 1e3 * th  # any increasing drive above the 0 V baseline
        s = angles_from_run(np.concatenate([[0.0], d]), np.full(th.size + 1, x), np.concatenate([[0.0], cmd]),
                            La, r, Spot("inactive"))
        got, ok = s.angle[1:], s.valid[1:]
        assert not np.any(ok & (part != ARC)), x
        assert np.allclose(got[ok], th[ok], rtol=1e-7, atol=1e-12)
        first_off = np.flatnonzero(part != ARC)
        n_arc = first_off[0] if first_off.size else th.size
        assert np.count_nonzero(ok) >= n_arc - 2, x  # the arc's readings are kept (bar the boundary)


def test_uncertainty_propagation_matches_monte_carlo():
    La, r, x, th = 0.054, 0.01, 0.03, math.radians(40)
    d = ray_cast(th, x, La, r, "active")
    sd, sx = 2e-6, 0.3e-3
    rng = np.random.default_rng(0)
    mc = angle_from_deflection(d + rng.normal(0, sd, 200_000), x + rng.normal(0, sx, 200_000), La, r, "active")
    lin = float(angle_sigma(d, x, La, r, "active", sd, sx))
    assert lin == pytest.approx(float(np.std(mc)), rel=0.03)


def test_level_means():
    cmd = np.repeat([0.0, 1000.0, 2000.0], 10)
    seg = np.repeat([0, 1, 2], 10)
    ang = np.where(cmd > 0, cmd * 1e-4, 0.0) + np.tile(np.linspace(-1e-4, 1e-4, 10), 3)
    V, m, e = level_means(cmd, ang, seg)
    assert list(V) == [0.0, 1000.0, 2000.0] and m[1] == pytest.approx(0.1 + 0.5e-4 * 10 / 9, rel=1e-2)


def test_a_level_played_as_pieces_is_settled_stretch_by_stretch():
    """A piece's dip (and the film's recovery after it) is no reading at the level; a waveform is no level."""
    from analysis.creep import hold_creep
    from analysis.held import held_value, settled

    cmd = np.full(100, 3000.0)
    cmd[40:43] = [1500.0, 0.0, 1500.0]  # a dip between two pieces
    ang = np.where(cmd == 3000.0, 0.3, 0.0)
    ang[43:50] = 0.1  # recovering
    idx = settled(np.arange(100), cmd, 3000.0, 0.5)
    assert list(idx) == list(range(20, 40)) + list(range(71, 100))
    V, m, _ = level_means(cmd, ang, np.zeros(100, int))
    assert list(V) == [3000.0] and m[0] == pytest.approx(0.3)
    assert held_value(np.linspace(0.0, 1.0, 50)) is None  # a ramp: no level
    t = np.arange(100.0)
    c, = hold_creep(t, ang + 1e-3 * t, np.zeros(100, int), {0: 3000.0}, command=cmd)
    assert c.rate == pytest.approx(1e-3) and c.n_points == 100 - 3 - 8 - 11


def _coverage(n: int, profile: bool, seed: int) -> np.ndarray:
    truth = CONSISTENT
    V = np.arange(250.0, 5500.0, 250.0)
    y0 = model_angles(truth, V)
    sig = 0.003 + 0.01 * y0  # σ of 10-20 % on k: a regime where linearisation is only approximate
    rng = np.random.default_rng(seed)
    T = np.array([truth.shear_modulus, truth.spring_rate])
    start = truth.with_(shear_modulus=25e3, spring_rate=120.0)
    hits = np.zeros(2)
    for _ in range(n):
        r = fit_angles(start, V, y0 + rng.normal(0, sig), sig, ["shear_modulus", "spring_rate"], profile=profile)
        hits += (np.abs(r.values - T) <= r.sigmas) if not profile else ((r.lower <= T) & (T <= r.upper))
    return hits / n


def test_fit_coverage_over_many_seeds():
    """With honest σ, about 68 % of the 1σ intervals hold the truth (binomial sd 2.3 % at n = 400)."""
    frac = _coverage(400, profile=False, seed=7)
    assert np.all((frac > 0.61) & (frac < 0.75)), frac


def test_profile_interval_coverage():
    frac = _coverage(80, profile=True, seed=3)  # binomial sd 5 % at n = 80
    assert np.all((frac > 0.52) & (frac < 0.84)), frac


def test_fit_refuses_what_the_data_cannot_support():
    V = np.array([0.0, 1000.0, 2000.0])
    y = model_angles(CONSISTENT, V)
    with pytest.raises(FitError, match="too few valid points"):
        fit_angles(CONSISTENT, V, y, np.full(3, 1e-3), ["shear_modulus", "spring_rate"])
    with pytest.raises(FitError, match="cannot be fitted"):
        fit_angles(CONSISTENT, np.arange(10.0), np.zeros(10), np.ones(10), ["coils_per_inch"])
    with pytest.raises(FitError, match="same length"):
        fit_angles(CONSISTENT, V, y[:2], np.ones(3), ["shear_modulus"])


# ---------- closed loop through the simulated bench and the CLI ----------

def lab(*args, cwd=ROOT):
    return inproc.lab(*args, cwd=cwd)  # the command's output and exit code, in this process


@pytest.fixture(scope="module")
def ramp_file(tmp_path_factory):
    """A simulated ramp with known parameters: μ = 12 kPa, k = 260 N/m (not the bench defaults)."""
    d = tmp_path_factory.mktemp("closed")
    bench = (ROOT / "lab/benches/simulated.toml").read_text()
    bench = bench.replace("shear_modulus = 15e3\n", "shear_modulus = 12e3\nspring_rate = 260.0\n")
    bench = bench.replace("laser_noise = 0.5e-6", "laser_noise = 20e-6")  # a noisier sensor than the default
    (d / "bench.toml").write_text(bench)
    p = lab("run", "bending_ramp_2_6kV", "--bench", str(d / "bench.toml"), "--out", str(d), "--quiet")
    assert p.returncode == 0, p.stderr
    return next(d.glob("*.h5"))


def test_closed_loop_fit_recovers_known_parameters(ramp_file, tmp_path):
    f = tmp_path / "run.h5"
    shutil.copy(ramp_file, f)
    # start the fit from Table 1's printed values, far from the truth
    p = lab("fit", str(f), "--free", "shear_modulus,spring_rate", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    mu, k = doc["parameters"]["shear_modulus"], doc["parameters"]["spring_rate"]
    # this world loses tension (5.41 kV) before it breaks down (5.66 kV): the breakdown it draws tells
    # of μ/ε mostly, no longer of loss of tension (which breaks nothing), so σ is ~7 %, not ~3 %
    assert abs(mu["value"] - 12e3) < 4 * mu["sigma"] and mu["sigma"] < 0.1 * 12e3
    assert abs(k["value"] - 260.0) < 4 * k["sigma"] and k["sigma"] < 0.2 * 260
    assert 0.3 < doc["reduced_chi2"] < 3.0
    assert Path(doc["figure"]).exists()
    with h5py.File(f, "r") as h:
        g = h["analysis"][doc["written"][0]]
        assert g.attrs["shear_modulus"] == pytest.approx(mu["value"])
        assert g["fitted_reading"].attrs["units"] == "m" and g.attrs["shear_modulus_units"] == "Pa"
        assert g.attrs["shear_modulus_lower"] < mu["value"] < g.attrs["shear_modulus_upper"]
        assert h["samples"]["displacement"].shape[0] > 0  # raw samples untouched
    with h5py.File(ramp_file, "r") as a, h5py.File(f, "r") as b:
        assert np.array_equal(a["samples"]["displacement"][:], b["samples"]["displacement"][:], equal_nan=True)


def test_concave_side_end_face_readings_are_left_out_end_to_end(tmp_path):
    """The laser on the concave side at 93 % of La all the way up: the simulated sensor reads the end
    face once the inner arc's tip passes the spot (sin θ/θ = 0.93, θ ≈ 37°). lab report says so, and
    every angle it keeps agrees with the model the simulator ran."""
    from analysis.curve import analyse
    from lab.config import bench_from_toml
    from lab.report import run_angles
    from scipy.optimize import brentq

    bench = (ROOT / "lab/benches/simulated.toml").read_text().replace('surface = "active"', 'surface = "inactive"')
    (tmp_path / "bench.toml").write_text(bench)
    La = analyse(bench_from_toml(bench).actuator).length
    x = round(0.93 * La, 5)
    theta_cross = brentq(lambda t: La * math.sin(t) / t - x, 0.1, 1.5)
    proto = (ROOT / "protocols/library/bending_ramp_2_6kV.toml").read_text()
    head, tail = proto.split("[[laser_positions]]", 1)
    stop = tail[tail.index("[stop]"):]
    (tmp_path / "p.toml").write_text(head + f"[[laser_positions]]\nfrom_voltage = 0.0\ndistance = {x}\n\n" + stop)
    p = lab("run", str(tmp_path / "p.toml"), "--bench", str(tmp_path / "bench.toml"), "--out", str(tmp_path), "--quiet")
    assert p.returncode == 0, p.stderr
    f = next(tmp_path.glob("*.h5"))
    rep = lab("report", str(f))
    assert rep.returncode == 0 and "not of the facing arc" in rep.stdout, rep.stdout
    s, series, a = run_angles(f)
    V = s["voltage_command"]
    model = analyse(a, V).angle
    ok = series.valid & (V > 1.0)
    settled = np.concatenate([[False], s["segment"][1:] == s["segment"][:-1]])  # not a level's first sample (lag)
    err = np.abs(series.angle - model)[ok & settled]
    assert err.size > 100 and np.median(err) < 1e-4 and np.max(err) < math.radians(0.5)
    assert np.any(series.off_actuator) and not np.any(series.off_actuator & (model < 0.97 * theta_cross))
    # 28.6: lab fit kept them, and every such run was a MISFIT (chi2/dof ~4e8); it leaves them out too
    fit = lab("fit", str(f), "--json", "--no-profile", "--no-write")
    doc = json.loads(fit.stdout)
    assert doc["not_of_the_arc_samples"] == int(np.count_nonzero(series.off_actuator)) > 0
    assert fit.returncode == 0 and doc["success"], doc["message"]


def test_report_and_design_commands(ramp_file, tmp_path):
    f = tmp_path / "run.h5"
    shutil.copy(ramp_file, f)
    p = lab("report", str(f))
    assert p.returncode == 0 and "max angle" in p.stdout and (tmp_path / "run.report.png").exists()
    p = lab("design", "--out", str(tmp_path / "design"), "--resolution", "41")
    assert p.returncode == 0, p.stderr
    assert "loss of tension stops being the failure mode" in p.stdout
    data = np.load(tmp_path / "design" / "design_studies.npz")
    assert data["map_mode"].shape == (41, 41) and (tmp_path / "design" / "fig10_prestretch.png").exists()


def test_bad_files_get_clear_errors(ramp_file, tmp_path):
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(ramp_file.read_bytes()[: ramp_file.stat().st_size // 3])
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as h:
        h["x"] = np.arange(3)
    text = tmp_path / "text.h5"
    text.write_text("hello")
    for path, words in ((trunc, "corrupt or truncated"), (foreign, "not a run file of this lab"),
                        (text, "not an HDF5 file"), (tmp_path / "missing.h5", "no such file")):
        for cmd in ("fit", "report", "inspect"):
            p = lab(cmd, str(path))
            assert p.returncode == 2, (cmd, path, p.stderr)
            assert words in p.stderr and "Traceback" not in p.stderr, (cmd, p.stderr)


def test_interrupted_file_is_read_but_not_written(tmp_path):
    path = tmp_path / "crash.h5"
    code = (f"import os\nfrom lab.recorder import Recorder\nr = Recorder({str(path)!r}, {{'protocol_kind': 'bending_ramp'}}, 'virtual')\n"
            "for k in range(100):\n    r.append(time=k*0.1, time_planned=k*0.1, voltage_command=0.0, voltage_monitor=0.0, current_monitor=0.0,"
            " displacement=1e-3, laser_distance=0.03, laser_state=0, segment=0)\nr.flush()\nos._exit(1)\n")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=False, timeout=60)
    p = lab("inspect", str(path), "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["status"] == "interrupted" and doc["samples"] == 100


def test_too_few_points_and_wrong_kind(tmp_path):
    p = lab("run", "gripper_holds", "--out", str(tmp_path), "--quiet")
    assert p.returncode == 0
    f = next(tmp_path.glob("*.h5"))
    p = lab("fit", str(f))
    assert p.returncode == 2 and "fits need a bending ramp" in p.stderr


def test_degenerate_parameters_are_refused_with_the_physics():
    V = np.linspace(200, 5000, 25)
    y = model_angles(CONSISTENT, V)
    with pytest.raises(FitError, match="μ/ε, k/μ and B0/μ"):
        fit_angles(CONSISTENT.with_(spring_bending_stiffness=CONSISTENT.B0), V, y, 1e-3 + 0.01 * y,
                   ["shear_modulus", "spring_rate", "relative_permittivity", "spring_bending_stiffness"])


def _readings_of(a, V, x, noise, seed):
    """Laser readings of a film that held at each level (its intact angle), through the geometry."""
    from analysis.curve import analyse, intact_angles
    from analysis.geometry import deflection
    from analysis.measure_fit import Readings

    rng = np.random.default_rng(seed)
    V = np.asarray(V, float)
    La = analyse(a).length
    d, _ = deflection(intact_angles(a, V), np.full(V.size, x), La, a.spring_outer_radius, "active", True)
    reading = 2e-3 + d + rng.normal(0.0, noise, V.size)
    return Readings(V, reading, np.full(V.size, noise), np.zeros(V.size, int), np.array([x]),
                    np.array([0.2e-3]))


def test_a_fit_whose_curve_ends_at_a_measured_level_says_so():
    """28.1: past the curve's end the angle is held, so where the fitted end meets a level the
    likelihood has a kink and fits stated σ 40-88 times too small, unflagged. Such a fit now says so."""
    from analysis.actuator import TABLE1
    from analysis.curve import curve_end_voltage
    from analysis.measure_fit import fit_readings

    truth = TABLE1.with_(shear_modulus=8e3, spring_rate=600.0)
    v_end = curve_end_voltage(truth)

    def fit(top: float):
        V = np.concatenate([[0.0], np.linspace(500.0, top, 12)])
        return fit_readings(truth.with_(shear_modulus=10e3), _readings_of(truth, V, 0.04, 1e-6, 1),
                            ["shear_modulus"], profile=False)
    res = fit(v_end - 0.5)  # the top level half a volt below the truth's end: the cusp
    assert res.curve_end is not None and "NEAR THE CURVE'S END" in res.message, res.message
    lo, hi = sorted((res.curve_end[0], res.curve_end[2]))
    assert hi - lo <= max(3 * res.curve_end[1], 1.0)
    res = fit(0.6 * v_end)  # levels well below the end: nothing to say
    assert res.curve_end is None and "NEAR THE CURVE'S END" not in res.message
