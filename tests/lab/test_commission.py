"""`lab commission` on the served rig: it passes on a rig that behaves as the manuals say, each
simulated misbehaviour fails the check that should catch it, and the record gates `lab run --arm`."""

from __future__ import annotations

import json
import os
import subprocess

import pytest

from lab.commission import record_path
from lab.runfile import open_run, summarise
from tests.support.served import HOLD, Run, ServedRig, lab_command, protocol

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the served rig's signals are POSIX")

SHORT = HOLD.replace("hold = 120.0", "hold = 1.0")


def commission(rig, *extra, arm=True, burst=1.5):
    return subprocess.run([*lab_command(), "commission", "--bench", str(rig.bench), "--burst-seconds", str(burst),
                           *(["--arm"] if arm else []), *extra], capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


def test_a_healthy_rig_is_commissioned_and_its_record_lets_runs_arm(tmp_path):
    rig = ServedRig(tmp_path)
    try:
        refused = Run(rig, protocol(tmp_path, SHORT), out=tmp_path / "refused", commissioned=True)
        code, _, err = refused.wait()
        assert code == 2 and "no commissioning record" in err and "lab commission" in err
        assert not list((tmp_path / "refused").glob("*.h5"))
        p = commission(rig, arm=False)
        assert p.returncode == 2 and "--arm" in p.stderr  # no TTY, no --arm: nothing is driven
        assert not record_path(rig.bench).exists()
        p = commission(rig, burst=6.0)  # the checks outlast the arming's grace: the watchdog is told
        assert p.returncode == 0, p.stdout + p.stderr
        rec = json.loads(record_path(rig.bench).read_text())
        assert rec["passed"] and {c["name"] for c in rec["checks"]} == {
            "scan_order", "idle_level", "trigger_sync", "off_mid_burst", "laser_rate"}
        sync = next(c for c in rec["checks"] if c["name"] == "trigger_sync")
        assert sync["measured"]["opc_seconds"] > 5.0  # the simulator's *OPC? waits for the 6 s burst
        assert "TRIP" not in record_path(rig.bench).with_name(record_path(rig.bench).name + ".watchdog.log").read_text()
        assert abs(rig.output_now()) <= 1.0
        run = Run(rig, protocol(tmp_path, SHORT, "again.toml"), out=tmp_path / "runs", commissioned=True)
        code, _, err = run.wait()
        assert code == 0, err
        with open_run(run.file()) as f:
            assert json.loads(f.attrs["acquisition"])["uncommissioned_acknowledged"] is False
    finally:
        rig.close()


@pytest.mark.parametrize("faults, failing, words", [
    ("meter_swapped = true", {"scan_order", "idle_level", "off_mid_burst"}, ["swapped", "not measured"]),
    ("generator_idle_at_offset = true\ngenerator_late_off = true", {"idle_level", "off_mid_burst"},
     ["start phase", "wait for its end"]),
], ids=["meter", "generator"])
def test_each_misbehaviour_fails_its_check_and_the_rig_may_not_arm(tmp_path, faults, failing, words):
    rig = ServedRig(tmp_path, faults=faults)
    try:
        p = commission(rig)
        assert p.returncode == 1, p.stdout + p.stderr
        rec = json.loads(record_path(rig.bench).read_text())
        assert {c["name"] for c in rec["checks"] if not c["ok"]} == failing, rec
        assert all(w in p.stdout for w in words), p.stdout
        assert abs(rig.output_now()) <= 1.0
        run = Run(rig, protocol(tmp_path, SHORT), out=tmp_path / "refused", commissioned=True)
        code, _, err = run.wait()
        assert code == 2 and f"check {sorted(failing)[0]} failed" in err
        anyway = Run(rig, protocol(tmp_path, SHORT, "anyway.toml"), out=tmp_path / "anyway")  # --uncommissioned
        code, _, err = anyway.wait()
        assert code in (0, 1) and "running uncommissioned" in err, err  # past the gate: the run itself decides
        with open_run(anyway.file()) as f:
            assert json.loads(f.attrs["acquisition"])["uncommissioned_acknowledged"] is True
        assert summarise(anyway.file()).status != "running"  # it ended, and said how
        assert abs(rig.output_now()) <= 1.0
    finally:
        rig.close()


def test_a_commissioned_laser_rate_bounds_the_plans_sample_rate(tmp_path):
    """The polled rate measured through the real adapter, not the baud rate's figure, is what preflight
    holds a plan to (before anything is opened)."""
    from lab import api
    from lab.config import BENCHES
    from protocols.load import ProtocolError

    bench = tmp_path / "rig.toml"
    bench.write_text((BENCHES / "example_hardware.toml").read_text())
    record_path(bench).write_text(json.dumps({"identities": {}, "checks": [
        {"name": "laser_rate", "ok": True, "measured": {"polls_per_second": 30.0}, "detail": ""}]}))
    with pytest.raises(ProtocolError, match="sample rate: 40 Hz exceeds what the laser link sustains \\(24 polls/s\\)"):
        api.run(protocol(tmp_path, SHORT.replace("sample_rate = 20.0", "sample_rate = 40.0")), bench, tmp_path / "o",
                arm=True, unmonitored=True)
    assert not (tmp_path / "o").exists()
