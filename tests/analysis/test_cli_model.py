"""`lab model` from the outside: the JSON contract, the table, and clear errors (exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from analysis.curve import analyse
from tests.support.model_cases import CASES


def lab(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lab.cli", *args], capture_output=True, text=True, timeout=120)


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
    assert [pt["voltage"] for pt in doc["points"]] == [0, 1000, 2000, 9000]
    assert doc["points"][2]["angle"] == ref.angle[2]
    assert doc["points"][3] == {"voltage": 9000, "lambda": None, "angle": None}  # beyond failure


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
