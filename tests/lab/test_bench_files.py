"""Bench files are strict: every problem at once, by file and key; nothing energised, no file made."""

from __future__ import annotations

from tests.support import inproc

import dataclasses
import subprocess
import sys

import pytest

from lab.config import BENCHES, BenchError, bench_from_toml
from tests.support.served import lab_command

BASE = (BENCHES / "simulated.toml").read_text()


@pytest.mark.parametrize("old, new, words", [
    ("gain = 1000.0", "gian = 2000.0", "amplifier.gian: unknown key"),
    ("current_monitor = 4e-3", "curent_monitor = 1e-3", "amplifier.curent_monitor: unknown key"),
    ('clock = "virtual"', 'clok = "real"', "bench.clok: unknown key"),
    ("baud = 115200", "buad = 9600", "laser.buad: unknown key"),
    ("lag_time = 0.02", "lagtime = 0.02", "sim.lagtime: unknown key"),
    ("seed = 1", 'seed = 1\nscene = "bogus"', "sim.scene"),
    ("seed = 1", 'seed = "abc"', "sim.seed"),
    ("laser_noise = 0.5e-6", "laser_noise = -1e-6", "sim.laser_noise"),
    ("lag_time = 0.02", "lag_time = -0.02", "sim.lag_time"),
    ("polarity = 1", "polarity = 1.5", "amplifier.polarity"),
    ("limit_voltage = 6500.0", "limit_voltage = 6500.0\nmax_output = 20e3", "amplifier.max_output"),
    ("gain = 1000.0", 'gain = "1000"', "amplifier.gain"),
    ('kind = "generator"', 'kind = "generator"\nadress = "x"', "source.adress: unknown key"),
    ('kind = "simulated"\n\n[actuator]', 'kind = "nidaqmx"\n\n[actuator]', "monitors.device: missing"),
    ("shear_modulus = 15e3\n", "shear_modulus = 15e3\nprestretch_long = 0.9\n", "actuator.prestretch_long"),
    ("[sim.faults]", "[sim.faults]\nbreakdown_at = 1.0", "sim.faults.breakdown_at: unknown fault"),
    ('kind = "simulated"\n\n[actuator]', 'kind = "scpi"\naddress = "TCPIP::1.2.3.4::5025::SOCKET"\n'
     'voltage_channel = "ai0"\n\n[actuator]', "monitors.voltage_channel"),
    ('kind = "simulated"\n\n[actuator]', 'kind = "scpi"\naddress = "TCPIP::1.2.3.4::5025::SOCKET"\n'
     'current_channel = "101"\n\n[actuator]', "monitors.current_channel: 101 is also the voltage channel"),
])
def test_each_mistake_is_an_error_naming_the_file_and_key(old, new, words):
    assert old in BASE, old
    bench_from_toml(BASE, "b.toml")  # the unchanged file is fine
    with pytest.raises(BenchError) as e:
        bench_from_toml(BASE.replace(old, new), "my_bench.toml")
    assert f"my_bench.toml: {words}" in str(e.value)


def test_every_problem_is_reported_at_once():
    text = BASE.replace("gain = 1000.0", "gian = 2000.0").replace("seed = 1", 'seed = "abc"').replace(
        "shear_modulus = 15e3\n", "shear_modulus = 15e3\nspring_rate = -1.0\n")
    with pytest.raises(BenchError) as e:
        bench_from_toml(text, "b.toml")
    msg = str(e.value)
    assert "3 problems" in msg and "amplifier.gian" in msg and "sim.seed" in msg and "actuator.spring_rate" in msg


def test_a_typo_in_a_bench_file_is_exit_2_with_no_file_and_no_traceback(tmp_path):
    bench = tmp_path / "typo.toml"
    bench.write_text(BASE.replace("gain = 1000.0", "gian = 2000.0"))
    p = inproc.lab("run", "bending_ramp_2_6kV", "--bench", str(bench), "--out", str(tmp_path / "runs"), "--quiet")
    assert p.returncode == 2 and "typo.toml: amplifier.gian: unknown key" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "runs").exists()


def test_an_inverting_amplifier_runs_every_protocol_kind(tmp_path):
    """polarity = -1 benches could not run any protocol (the validator ignored polarity)."""
    from tests.support.runs import execute_on

    inv = bench_from_toml(BASE.replace("polarity = 1", "polarity = -1"), "inv.toml")
    inv = dataclasses.replace(inv, faults=dataclasses.replace(inv.faults, breakdown_voltage=1e9))
    for name in ("bending_ramp_2_6kV", "gripper_holds", "crawler_0_6kV", "bending_ramp_continuous"):
        res, sim = execute_on(tmp_path, name, inv)
        assert res.status == "completed", (name, res.reason)
        assert sim.peak_output > 3000.0 and sim.output == 0.0
        levels = [float(c.split()[-1]) for c in sim.generator.log if c.split()[0].endswith(("VOLT:OFFS", "VOLT:LOW"))]
        assert min(levels) < -2.0 and max(levels) <= 1e-12, name  # negative source volts only


# ---------- exit codes mean what the README says ----------

def _lab(*args, env=None, cwd=None):
    return subprocess.run([*lab_command(), *args], capture_output=True, text=True, timeout=300, env=env, cwd=cwd)


def test_live_without_the_gui_extra_is_exit_2_and_leaves_no_file(tmp_path):
    blocker = tmp_path / "block"
    blocker.mkdir()
    (blocker / "sitecustomize.py").write_text(
        "import sys\nclass B:\n    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('pyqtgraph', 'PySide6'):\n            raise ImportError(f'blocked: {name}')\n"
        "sys.meta_path.insert(0, B())\n")
    import os
    env = {**os.environ, "PYTHONPATH": str(blocker)}
    p = _lab("run", "gripper_holds", "--live", "--out", str(tmp_path / "runs"), "--quiet", env=env)
    assert p.returncode == 2 and "--live needs the gui extra" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "runs").exists()


def test_a_bug_is_exit_3_with_its_traceback_and_a_line_saying_so(monkeypatch, capsys):
    from lab import cli

    def boom(args):
        raise KeyError("oops")  # a bug: not bad input
    monkeypatch.setattr(cli, "_command_modules", lambda command=None: [type("M", (), {"add_parser": staticmethod(
        lambda sub: sub.add_parser("inspect").set_defaults(func=boom))})])
    assert cli.main(["inspect"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "KeyError" in err and "this is a bug in lab" in err


def test_bad_input_is_exit_2_and_a_failed_run_exit_1(tmp_path):
    assert _lab("model", "--preset", "table1", "--voltages", "1MV").returncode == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("[protocol]\nkind = 'step_hold'\n[hold]\nvoltages = [1e6]\nhold = 1.0\n")
    p = _lab("run", str(bad), "--out", str(tmp_path / "runs"), "--quiet")
    assert p.returncode == 2 and "exceeds the amplifier limit" in p.stderr and not (tmp_path / "runs").exists()
    faults = tmp_path / "faults.toml"
    faults.write_text(BASE.replace("[sim.faults]", "[sim.faults]\nserial_timeout_rate = 1.0"))
    p = _lab("run", "gripper_holds", "--bench", str(faults), "--out", str(tmp_path / "runs"), "--quiet")
    assert p.returncode == 1 and "laser link failing" in p.stderr


def test_a_sine_drive_is_bounded_by_its_whole_cycles(tmp_path):
    """frequencies = [1e-6] passed validation: 800 M samples over 23 days (rounding up to whole
    cycles was ignored); memory grew 250 MB/s while it compiled."""
    p = tmp_path / "slow.toml"
    p.write_text("[protocol]\nkind = 'sinusoid'\nname = 's'\n[drive]\nlow_voltage = 0.0\nhigh_voltage = 1000.0\n"
                 "frequencies = [1e-6]\nduration = 1.0\n")
    r = _lab("run", str(p), "--out", str(tmp_path / "runs"), "--quiet")
    assert r.returncode == 2 and "too long" in r.stderr and "whole cycles" in r.stderr
    assert not (tmp_path / "runs").exists()


PTY_DRIVER = """
import os, pty, select, sys, time
key, argv = bytes([int(sys.argv[1])]), sys.argv[2:]
pid, fd = pty.fork()
if pid == 0:
    try:
        os.execv(argv[0], argv)
    finally:
        os._exit(99)
out, end, sent = b"", time.monotonic() + 100, False
while time.monotonic() < end:
    if not sent and b"Type ARM" in out:
        os.write(fd, key)
        sent = True
    if select.select([fd], [], [], 0.1)[0]:
        try:
            chunk = os.read(fd, 4096)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
_, status = os.waitpid(pid, 0)
sys.stdout.write(out.decode("utf-8", "replace"))
sys.exit(os.WEXITSTATUS(status))
"""


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs a pty")
@pytest.mark.parametrize("key", [4, 3], ids=["ctrl-d", "ctrl-c"])
def test_ctrl_d_or_ctrl_c_at_the_arm_prompt_is_a_clean_refusal(tmp_path, key):
    """The typed ARM confirmation, read from a terminal: Ctrl-D (end of input) and Ctrl-C were tracebacks."""
    bench = tmp_path / "hw.toml"
    bench.write_text('[bench]\nkind = "hardware"\n[amplifier]\nlimit_voltage = 6500.0\n[source]\n'
                     'address = "TCPIP0::127.0.0.1::9::SOCKET"\n[laser]\nport = "/dev/null"\n'
                     '[actuator]\npreset = "table1"\nshear_modulus = 15e3\nspring_rate = 200.0\n')
    r = subprocess.run([sys.executable, "-c", PTY_DRIVER, str(key), *lab_command(), "run", "gripper_holds", "--bench",
                        str(bench), "--out", str(tmp_path / "runs"), "--quiet", "--unmonitored"],
                       capture_output=True, text=True, timeout=150)
    assert r.returncode == 2 and "not armed" in r.stdout and "Traceback" not in r.stdout, r.stdout
    assert not (tmp_path / "runs").exists()


def test_inputs_nested_too_deeply_or_too_large_are_clear_errors(tmp_path):
    """26.8: a 50 000-deep table was a RecursionError traceback; /dev/zero as a protocol read forever."""
    from protocols.load import ProtocolError, load_protocol

    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 50_000 + "]" * 50_000 + "\n")
    with pytest.raises(ProtocolError, match="(?s)deep.toml.*nested too deeply"):
        load_protocol(deep)
    with pytest.raises(BenchError, match="nested too deeply"):
        bench_from_toml(deep.read_text(), "deep.toml")
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * 1_100_000 + b"\n")
    with pytest.raises(ProtocolError, match="(?s)big.toml.*not an input file"):
        load_protocol(big)
    if __import__("os").path.exists("/dev/zero"):
        with pytest.raises(ProtocolError, match="not an input file"):
            load_protocol("/dev/zero")


def test_a_named_trek_10_40a_fixes_the_gain_and_the_stop_caps_cannot_hide_it(tmp_path):
    """26.3: gain = 500 for the 1000 V/V amplifier put 8 kV on the film for a 4 kV hold; with a 60 s
    settle time or a 100 % tolerance the monitor check never saw it."""
    hw = (BENCHES / "example_hardware.toml").read_text()
    assert 'model = "Trek 10/40A"' in hw
    bench_from_toml(hw, "hw.toml")
    with pytest.raises(BenchError, match="hw.toml: amplifier.gain: 500 V/V, but a 10/40A amplifies by 1000"):
        bench_from_toml(hw.replace("gain = 1000.0", "gain = 500.0"), "hw.toml")
    from protocols.load import ProtocolError, protocol_from_toml

    for key in ("settle_time = 60.0", "monitor_tolerance = 1.0"):
        with pytest.raises(ProtocolError, match=f"stop.{key.split()[0]}"):
            protocol_from_toml('[protocol]\nkind = "step_hold"\nname = "x"\n[hold]\nvoltages = [4000.0]\nhold = 1.0\n'
                               f'rest = 0.0\nsample_rate = 10.0\n[stop]\n{key}\n', "p.toml")


def test_a_nul_in_a_name_is_refused_before_any_file_is_made(tmp_path):
    """26.8: a NUL in the protocol's name was a traceback (HDF5 strings hold no NUL) and left a stub .h5."""
    from lab import api
    from protocols.load import ProtocolError, protocol_from_toml

    with pytest.raises(ProtocolError, match="protocol.name: control character"):
        protocol_from_toml('[protocol]\nkind = "step_hold"\nname = "a\\u0000b"\n[hold]\nvoltages = [1000.0]\n'
                           "hold = 1.0\nrest = 0.0\nsample_rate = 10.0\n", "p.toml")
    with pytest.raises(ValueError, match="meta.sample: .*control character"):
        api.run("gripper_holds", out=tmp_path / "runs", meta={"sample": "S\x0017"})
    assert not (tmp_path / "runs").exists()


def test_a_hardware_bench_without_monitors_needs_an_explicit_acknowledgement(tmp_path):
    """26.3: without monitors a wrong gain, a breakdown or a trip goes unseen; that is now a choice."""
    from drivers.errors import SafetyError
    from lab import api

    with pytest.raises(SafetyError, match="(?s)monitors.*wrong gain.*--unmonitored"):
        api.run("gripper_holds", bench=BENCHES / "example_hardware.toml", out=tmp_path, arm=True)
    assert not list(tmp_path.glob("*.h5"))


def test_a_hardware_generator_plays_finite_pieces_unless_the_bench_bounds_them_otherwise():
    """26.1: without an enable line, a hardware bench that says nothing gets the default bound, so a
    dead host (run and watchdog killed together) costs at most one piece; a simulated bench opts in."""
    from lab.bench_model import DEFAULT_MAX_UNATTENDED

    text = (BENCHES / "example_hardware.toml").read_text()
    said = bench_from_toml(text, "hw.toml")
    assert said.source["max_unattended"] == said.limits.max_unattended == 5.0
    silent = bench_from_toml(text.replace("max_unattended = 5.0", "# unset"), "hw.toml")
    assert silent.source["max_unattended"] == silent.limits.max_unattended == DEFAULT_MAX_UNATTENDED
    longer = bench_from_toml(text.replace("max_unattended = 5.0", "max_unattended = 60.0"), "hw.toml")
    assert longer.limits.max_unattended == 60.0
    simulated = bench_from_toml((BENCHES / "simulated.toml").read_text(), "sim.toml")
    assert simulated.source.get("max_unattended") is None
