"""`lab model` from the outside: the JSON contract, the table, and clear errors (exit 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.actuator import TABLE1
from analysis.curve import analyse
from tests.support.model_cases import CASES


from tests.support.inproc import lab  # noqa: E402 - a command's output and exit code, in this process


def test_json_contract(tmp_path):
    a = CASES["consistent"]
    f = tmp_path / "act.toml"
    f.write_text(a.to_toml())
    p = lab("model", str(f), "--voltages", "0,1000,2kV,9000", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert set(doc) >= {"lambda_1i", "length", "alpha_k", "alpha_B", "failure", "modes", "points", "warnings"}
    ref = analyse(a, [0, 1000, 2000, 9000])
    assert doc["lambda_1i"] == ref.lambda_1i
    assert doc["failure"] == {"mode": "EB", "voltage": ref.failure.voltage, "lambda": ref.failure.lam,
                              "angle": ref.failure.angle}
    assert set(doc["modes"]) == {"EMI", "EB", "LT1", "LT2", "STRETCH"}
    assert doc["modes"]["EMI"] is None
    assert doc["breakdown"] == doc["failure"]  # breakdown comes first here: the film gives way at failure
    t = tmp_path / "table1.toml"
    t.write_text(TABLE1.to_toml())
    d1 = json.loads(lab("model", str(t), "--json").stdout)  # loses tension at 1.7 kV, breaks down at 11.6
    assert d1["failure"]["mode"] == "LT1" and d1["breakdown"]["mode"] == "EB"
    assert d1["breakdown"]["voltage"] == d1["modes"]["EB"]["voltage"] > 6 * d1["failure"]["voltage"]
    assert [pt["voltage"] for pt in doc["points"]] == [0, 1000, 2000, 9000]
    assert doc["points"][2]["angle"] == ref.angle[2]
    assert doc["points"][3] == {"voltage": 9000, "lambda": None, "angle": None}  # beyond failure


def test_material_tier_is_chosen_and_reported(tmp_path):
    """--material gent runs the Gent tier with the file's Jm; every answer says which model ran and
    how far it is from the richest tier built."""
    import math

    a = CASES["consistent"].with_(gent_limit=40.0)
    f = tmp_path / "act.toml"
    f.write_text(a.to_toml())
    docs = {}
    for m in ("neo-hookean", "gent"):
        p = lab("model", str(f), "--voltages", "1kV,3kV,5kV", "--material", m, "--json",
                *(["--layers", "per-layer"] if m == "gent" else []))
        assert p.returncode == 0, p.stderr
        docs[m] = json.loads(p.stdout)
        assert docs[m]["model"]["material"] == m and docs[m]["model"]["dynamics"] == "equilibrium"
        assert docs[m]["model"]["layers"] == ("per-layer" if m == "gent" else "uniform")
    g = analyse(a, [1000, 3000, 5000], material="gent", layers="per-layer")
    assert docs["gent"]["failure"]["voltage"] == g.failure.voltage and docs["gent"]["model"]["gent_limit"] == 40.0
    assert docs["gent"]["model"]["gent_limit_source"] == "actuator file"
    assert docs["gent"]["error_vs_richest"]["angle_max_abs"] == 0.0
    nh = analyse(a, [1000, 3000, 5000])
    want = max(abs(x - y) for x, y in zip(nh.angle, g.angle) if math.isfinite(x) and math.isfinite(y))
    err = docs["neo-hookean"]["error_vs_richest"]
    assert err["angle_max_abs"] == pytest.approx(want) and err["richest"]["material"] == "gent" and want > 1e-3
    p = lab("model", str(f), "--material", "mooney")
    assert p.returncode == 2 and "invalid choice" in p.stderr


def test_preset_table_for_people():
    p = lab("model", "--preset", "table1")
    assert p.returncode == 0, p.stderr
    assert "LT1" in p.stdout and "kV" in p.stdout and "warning: spring at or below its solid length" in p.stdout


@pytest.mark.parametrize("toml,words", [
    ("[actuator]\npreset = 'table1'\nshear_modulus = -5.0\n", "actuator.shear_modulus: must be > 0"),
    ("[actuator]\nshear_modulus = 36e3\n", "missing"),
    ("[actuator]\npreset = 'table1'\nlayers = 3\n", "actuator.layers: unknown key"),
    ("[actuator\n", "not valid TOML"),
    ("[actuator]\npreset = 'table1'\nspring_modulus = nan\n", "must be finite"),
])
def test_bad_files_exit_2_without_traceback(tmp_path, toml, words):
    f = tmp_path / "bad.toml"
    f.write_text(toml)
    p = lab("model", str(f), "--json")
    assert p.returncode == 2
    assert words in p.stderr and "Traceback" not in p.stderr
    assert p.stdout == ""


def test_bad_arguments_exit_2(tmp_path):
    for args in (["model"], ["model", str(tmp_path / "missing.toml")],
                 ["model", "--preset", "table1", "--voltages", "1,x"],
                 ["model", "--preset", "table1", "--voltages", "inf"]):
        p = lab(*args)
        assert p.returncode == 2, args
        assert "Traceback" not in p.stderr and "error" in p.stderr


def test_viscoelastic_dynamics_from_the_command_line(tmp_path):
    from lab.config import BENCHES, bench_from_toml

    f = tmp_path / "act.toml"
    f.write_text(bench_from_toml((BENCHES / "crawler.toml").read_text()).actuator.to_toml())
    p = lab("model", str(f), "--dynamics", "viscoelastic", "--drive", "sine:20Hz:6kV", "--frequencies", "5,25",
            "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["model"]["dynamics"] == "viscoelastic" and doc["failure_time"] is None
    assert [r["frequency"] for r in doc["frequency_response"]] == [5.0, 25.0]
    assert 0 < doc["peak_angle"] < 2.0 and doc["units"]["angle"] == "rad"
    rich = lab("model", str(f), "--material", "gent", "--layers", "per-layer", "--dynamics", "viscoelastic",
               "--drive", "sine:20Hz:6kV", "--json")  # the richest: every choice together
    assert rich.returncode == 0, rich.stderr
    rd = json.loads(rich.stdout)
    assert (rd["model"]["material"], rd["model"]["layers"], rd["model"]["dynamics"]) == ("gent", "per-layer",
                                                                                         "viscoelastic")
    from analysis.dynamics import Viscoelastic, simulate

    a = bench_from_toml((BENCHES / "crawler.toml").read_text()).actuator
    tr = simulate(a, Viscoelastic(), np.linspace(0.0, 0.5, 2001), ("sine", 6000.0, 20.0), "gent", layers="per-layer")
    assert rd["peak_angle"] == pytest.approx(float(np.nanmax(tr.angle)), rel=1e-12)  # the library's answer
    assert rd["stiff_steps"] == 0 and doc["stiff_steps"] == 0  # the default branches: DOP853 throughout
    stiff = lab("model", str(f), "--dynamics", "viscoelastic", "--drive", "sine:20Hz:6kV", "--relaxation-times",
                "1e-5,20")  # a branch far faster than the drive: Rodas5 takes over, and the text says so
    assert stiff.returncode == 0, stiff.stderr
    assert "stiff:" in stiff.stdout and "by Rodas5" in stiff.stdout
    for drive in ("square:1Hz", "sine:xHz:6kV", "sine:0Hz:6kV", "hold:4kV:-1", "hold:4kV:abc"):
        bad = lab("model", str(f), "--dynamics", "viscoelastic", "--drive", drive)
        assert bad.returncode == 2 and "--drive" in bad.stderr and "Traceback" not in bad.stderr, drive
    bad = lab("model", str(f), "--dynamics", "viscoelastic", "--drive", "sine:5Hz:1kV", "--frequencies", "5,0")
    assert bad.returncode == 2 and "frequencies" in bad.stderr
    none = lab("model", str(f), "--dynamics", "viscoelastic")
    assert none.returncode == 2 and "needs --drive" in none.stderr


def test_a_hold_that_fails_at_once_reports_the_angle_it_reached():
    """28.7: the output times all fell after a breakdown in the first millisecond: "peak angle 0°"."""
    p = lab("model", "--preset", "table1", "--dynamics", "viscoelastic", "--drive", "hold:30kV:60", "--json")
    doc = json.loads(p.stdout)
    assert doc["failure_time"] is not None and doc["failure_time"] < 2e-3
    assert doc["peak_angle"] > np.radians(1.0)


def test_the_crawler_from_physics_from_the_command_line():
    """A bench file is accepted (its [actuator]); --crawl gives speeds from the physics tier with the
    shipped friction fit, the same numbers as the Python call; bad coefficients are exit 2."""
    from analysis.crawler_model import DEFAULT_FEET, crawl
    from analysis.dynamics import Viscoelastic
    from lab.config import BENCHES, load_bench

    bench = str(BENCHES / "crawler.toml")
    p = lab("model", bench, "--crawl", "5,20", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["model"]["crawler"] == "friction-physics" and doc["feet"]["mu_forward"] == DEFAULT_FEET.mu_forward
    want = crawl(load_bench(bench).actuator, Viscoelastic(), DEFAULT_FEET, 20.0)
    assert doc["crawl"][1]["speed"] == pytest.approx(want.speed, rel=1e-12)
    assert doc["units"]["speed"] == "m/s"
    bad = lab("model", bench, "--crawl", "10", "--feet", "0.5,0.2")
    assert bad.returncode == 2 and "mu_forward < mu_backward" in bad.stderr and "Traceback" not in bad.stderr
    bad = lab("model", bench, "--crawl", "10,-1")
    assert bad.returncode == 2 and "--crawl" in bad.stderr


def test_bad_branch_and_scene_options_are_exit_2_before_anything_runs():
    from lab.config import BENCHES

    bench = str(BENCHES / "simulated.toml")
    for args, words in (((bench, "--crawl", "10", "--relaxation-times", "0.01"), "one τ > 0 per ratio"),
                        ((bench, "--protocol", "bending_ramp_2_6kV", "--spot", "-3"), "--spot"),
                        ((bench, "--protocol", "bending_ramp_2_6kV", "--laser-noise", "0"), "laser noise"),
                        ((bench, "--protocol", "bending_ramp_2_6kV", "--modulus-ratios", "1,-1"), "ratio >= 0")):
        p = lab("model", *args)
        assert p.returncode == 2 and words in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)


def test_a_per_layer_curve_that_ends_where_the_concave_half_is_crushed(tmp_path):
    """500 layers: the curve ends before the stretch limit; the table says so, the JSON has STRETCH null."""
    f = tmp_path / "act.toml"
    f.write_text(CASES["consistent"].with_(active_layers=500).to_toml())
    p = lab("model", str(f), "--layers", "per-layer")
    assert p.returncode == 0, p.stderr
    assert "STRETCH stretch limit" in p.stdout and "not reached before the curve's end (the concave half crushed)" in p.stdout
    doc = json.loads(lab("model", str(f), "--layers", "per-layer", "--json").stdout)
    assert doc["modes"]["STRETCH"] is None and doc["failure"]["mode"] == "LT1" and doc["breakdown"]["mode"] == "EB"
    uniform = lab("model", str(f), "--json")  # the paper's uniform layers reach the stretch limit
    assert json.loads(uniform.stdout)["modes"]["STRETCH"] is not None
