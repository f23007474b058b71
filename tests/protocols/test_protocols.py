"""Protocol files: shipped ones validate; malformed, out-of-range and hostile ones get clear errors
naming the key, every problem at once, and nothing is energised."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lab.config import BenchError, bench_from_toml, load_bench
from protocols.load import LIBRARY, ProtocolError, load_protocol, protocol_from_toml
from protocols.plan import compile_plan
from lab.preflight import validate

ROOT = Path(__file__).resolve().parents[2]

GOOD = """
[protocol]
kind = "bending_ramp"
name = "ok"
[ramp]
mode = "staircase"
start_voltage = 0.0
stop_voltage = 3000.0
step = 500.0
dwell = 1.0
samples_per_step = 10
[[laser_positions]]
from_voltage = 0.0
distance = 0.04
"""


@pytest.mark.parametrize("path", sorted(LIBRARY.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_protocols_validate(path):
    proto, _ = load_protocol(path)
    cfg = load_bench(ROOT / "lab/benches/crawler.toml") if proto.kind == "sinusoid" else load_bench()
    plan, warnings = validate(proto, cfg.limits)
    assert plan and all(s.duration > 0 for s in plan)


@pytest.mark.parametrize("change,words", [
    (("stop_voltage = 3000.0", 'stop_voltage = "3kV"'), "ramp.stop_voltage: expected a number"),
    (("stop_voltage = 3000.0", "stop_voltage = nan"), "ramp.stop_voltage: must be finite"),
    (("stop_voltage = 3000.0", "stop_voltage = inf"), "ramp.stop_voltage: must be finite"),
    (("dwell = 1.0", "dwell = -1.0"), "ramp.dwell: must be > 0"),
    (("dwell = 1.0", "dwell = 0"), "ramp.dwell: must be > 0"),
    (("samples_per_step = 10", "samples_per_step = 1e12"), "ramp.samples_per_step: must be <="),
    (("samples_per_step = 10", "samples_per_step = 2.5"), "whole number"),
    (("samples_per_step = 10", "samples_per_step = true"), "expected a number"),
    (("step = 500.0", "step = 1e-6"), "levels is more than"),
    (("mode = \"staircase\"", "mode = \"zigzag\""), "ramp.mode: 'zigzag' is not one of"),
    (("kind = \"bending_ramp\"", "kind = \"explode\""), "protocol.kind: 'explode' is not one of"),
    (("distance = 0.04", "distance = -0.04"), "laser_positions[0].distance: must be > 0"),
    (("start_voltage = 0.0", "start_voltage = 5000.0"), "ramp.stop_voltage: must be above start_voltage"),
    (("[ramp]", "[ramp]\nvoltage_max = 1"), "ramp.voltage_max: unknown key"),
    (("[ramp]", "[extra]\nx = 1\n[ramp]"), "[extra]: unknown table"),
])
def test_malformed_protocols_name_the_key(change, words):
    with pytest.raises(ProtocolError) as exc:
        protocol_from_toml(GOOD.replace(*change))
    assert words in str(exc.value)


def test_every_problem_is_reported_at_once():
    bad = GOOD.replace("dwell = 1.0", "dwell = -1.0").replace("distance = 0.04", "distance = nan") \
              .replace("samples_per_step = 10", "samples_per_step = 0")
    with pytest.raises(ProtocolError) as exc:
        protocol_from_toml(bad)
    assert len(exc.value.problems) >= 3


def test_not_toml_and_empty():
    with pytest.raises(ProtocolError, match="not valid TOML"):
        protocol_from_toml("[protocol\nkind=")
    with pytest.raises(ProtocolError, match=r"\[protocol\]: missing"):
        protocol_from_toml("")


def test_bench_limits_violations_are_all_named():
    cfg = load_bench()
    text = GOOD.replace("stop_voltage = 3000.0", "stop_voltage = 9000.0").replace("distance = 0.04", "distance = 0.09") \
               .replace("samples_per_step = 10", "samples_per_step = 10000")
    with pytest.raises(ProtocolError) as exc:
        validate(protocol_from_toml(text), cfg.limits)
    msg = str(exc.value)
    assert "ramp.stop_voltage: 9000 V exceeds the amplifier limit 6500 V" in msg
    assert "laser_positions[0].distance: 90 mm is beyond the actuator's length" in msg
    assert "exceeds what the laser link sustains" in msg


def test_capacitive_current_and_load_setting_are_checked():
    cfg = load_bench()
    fast = """
[protocol]
kind = "sinusoid"
name = "too fast"
[drive]
low_voltage = 0.0
high_voltage = 6000.0
frequencies = [5000.0]
cycles = 10
sample_rate = 50000.0
"""
    with pytest.raises(ProtocolError, match="peak current"):
        validate(protocol_from_toml(fast), cfg.limits)
    fifty = bench_from_toml(cfg.text.replace('load = "INF"', 'load = "50"'))
    with pytest.raises(ProtocolError, match="high impedance"):
        validate(protocol_from_toml(GOOD), fifty.limits)


def test_staircase_plan_shape():
    proto = protocol_from_toml(GOOD)
    plan = compile_plan(proto)
    assert [s.level for s in plan] == [0.0, 0.0, 500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0]
    assert all(s.sample_times.size == 10 for s in plan[1:])
    assert np.all(plan[2].command(plan[2].sample_times) == 500.0)


def test_sine_segment_starts_and_rests_at_the_low_level():
    proto = protocol_from_toml("""
[protocol]
kind = "sinusoid"
name = "s"
[drive]
low_voltage = 0.0
high_voltage = 6000.0
frequencies = [10.0]
cycles = 2
settle_time = 0.0
""")
    seg = compile_plan(proto)[0]
    t = np.linspace(0, seg.duration, 401)
    v = seg.command(t)
    assert v[0] == 0.0 and abs(v[-1]) < 1e-9 and v.max() == pytest.approx(6000.0)


def test_bench_file_errors():
    with pytest.raises(BenchError, match="bench.kind"):
        bench_from_toml("[bench]\nkind = 'wired'\n")
    base = load_bench().text
    with pytest.raises(BenchError, match="amplifier.limit_voltage: 20000 V is above max_output 10000 V"):
        bench_from_toml(base.replace("limit_voltage = 6500.0", "limit_voltage = 20000.0"))
    with pytest.raises(BenchError, match="sim.faults.gremlins: unknown fault"):
        bench_from_toml(base.replace("[sim.faults]", "[sim.faults]\ngremlins = 1"))
    with pytest.raises(BenchError, match="source.address"):
        bench_from_toml(base.replace('kind = "simulated"', 'kind = "hardware"', 1).replace(
            '[monitors]\nkind = "simulated"', '[monitors]\nkind = "none"').replace("[sim]", "[x]").split("[x]")[0])
    with pytest.raises(BenchError, match="a DAQ analog output line"):  # the generator's channel = 1 left in
        bench_from_toml(base.replace('kind = "generator"', 'kind = "daq"'))
    with pytest.raises(BenchError, match="monitors.device"):
        bench_from_toml(base.replace('[monitors]\nkind = "simulated"', '[monitors]\nkind = "nidaqmx"'))
    with pytest.raises(BenchError, match="laser.low_latency must be true or false"):
        bench_from_toml(base.replace("[laser]", '[laser]\nlow_latency = "yes"'))
    assert bench_from_toml(base.replace("[laser]", "[laser]\nlow_latency = true")).laser["low_latency"] is True
    assert load_bench().laser["low_latency"] is False


def lab(*args, cwd=None):
    from tests.support.inproc import lab as here

    return here(*args, cwd=cwd or ROOT)  # the command's output and exit code, in this process


def test_cli_bad_protocol_energises_nothing_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("dwell = 1.0", "dwell = -1.0"))
    p = lab("run", str(bad), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "ramp.dwell: must be > 0" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()
    p = lab("run", "no_such_protocol", "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "shipped" in p.stderr


def test_cli_run_and_inspect(tmp_path):
    p = lab("run", "gripper_holds", "--out", str(tmp_path), "--quiet")
    assert p.returncode == 0, p.stderr
    assert "status:    completed" in p.stdout
    f = next(tmp_path.glob("*.h5"))
    q = lab("inspect", str(f), "--json")
    import json
    doc = json.loads(q.stdout)
    assert doc["status"] == "completed" and doc["samples"] == 20 + 3 * (200 + 100) and doc["datasets"]["displacement"] == "m"
    r = lab("inspect", str(tmp_path / "nothing.h5"))
    assert r.returncode == 2 and "no such file" in r.stderr
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    r = lab("inspect", str(junk))
    assert r.returncode == 2 and "not an HDF5 file" in r.stderr and "Traceback" not in r.stderr


def test_the_written_schema_is_the_one_the_code_uses():
    from lab.schema import SAMPLES, markdown

    doc = (ROOT / "docs" / "hdf5_schema.md").read_text(encoding="utf-8")
    assert doc == markdown(), "docs/hdf5_schema.md is stale: python -m lab.schema > docs/hdf5_schema.md"
    for f in SAMPLES:
        assert f"| `{f.name}` | {f.units or '–'} |" in doc
