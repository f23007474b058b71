"""Keyence LK-G3000 driver: byte-level replays, then the unchanged driver against the pty simulator."""

from __future__ import annotations

import time

import pytest

from drivers.errors import DeviceError, GarbledReply, InstrumentLost, InstrumentTimeout
from drivers.keyence_lkg import COMMANDS, KeyenceLKG, ReadingState, parse_value
from drivers.serial_ports import open_port
from drivers.sim.faults import Faults
from drivers.sim.keyence_sim import KeyenceSimulator, format_value
from tests.support.fakes.transports import ScriptedSerial


@pytest.mark.parametrize("field,metres", [
    ("+01.2345", 1.2345e-3), ("-00.0120", -0.012e-3), ("+1234.56", 1.23456), ("-00001.2", -1.2e-3),
    ("+00.0000", 0.0), ("-39.9999", -39.9999e-3),
])
def test_values_of_every_decimal_position(field, metres):
    r = parse_value(field)
    assert r.state is ReadingState.VALID and r.ok
    assert r.value == pytest.approx(metres, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("field,state", [
    ("XXXXXXXX", ReadingState.INVALID), ("+FFFFFFF", ReadingState.OVER_HIGH), ("-FFFFFFF", ReadingState.OVER_LOW)])
def test_invalid_and_over_range_are_states_not_floats(field, state):
    r = parse_value(field)
    assert r.state is state and r.value is None and not r.ok


@pytest.mark.parametrize("field", ["+01.23a5", "01.23456", "+0123456", "+01.2.34", "+1.2345", "+001.23456", "", "xxxxxxxx"])
def test_garbled_values_raise(field):
    with pytest.raises(GarbledReply):
        parse_value(field)


def test_read_replays_bytes():
    port = ScriptedSerial([(b"M1\r", b"M1,+01.2345\r"), (b"M0\r", b"M0,-00.5000,XXXXXXXX\r"),
                           (b"Q0\r", b"Q0\r"), (b"R0\r", b"R0\r"), (b"VR,1\r", b"VR\r")])
    d = KeyenceLKG(port)
    assert d.read().value == pytest.approx(1.2345e-3)
    a, b = d.read_both()
    assert a.value == pytest.approx(-0.5e-3) and b.state is ReadingState.INVALID
    d.setting_mode()
    d.measure_mode()
    d.reset_output(1)
    assert port.done()


@pytest.mark.parametrize("code,words", [("00", "command error"), ("01", "status error"), ("22", "invalid parameter"),
                                        ("88", "timeout error"), ("99", "other error")])
def test_error_replies_are_typed_with_the_manual_meaning(code, words):
    d = KeyenceLKG(ScriptedSerial([(b"M1\r", f"ER,M1,{code}\r".encode())]))
    with pytest.raises(DeviceError) as exc:
        d.read()
    assert exc.value.code == code and words in str(exc.value)


def test_timeout_and_partial_reply_then_resync():
    port = ScriptedSerial([(b"M1\r", b""), (b"M1\r", b"M1,+01.0"), (b"M1\r", b"M1,+02.0000\r")])
    d = KeyenceLKG(port, timeout=0.05)
    with pytest.raises(InstrumentTimeout, match="no complete reply"):
        d.read()
    with pytest.raises(InstrumentTimeout, match="partial"):
        d.read()
    assert d.read().value == pytest.approx(2e-3)  # the link recovered: no stale bytes
    assert d.resyncs == 2


def test_wrong_header_and_field_count_are_garbled():
    d = KeyenceLKG(ScriptedSerial([(b"M1\r", b"M2,+01.0000\r"), (b"M1\r", b"M1,+01.0000,+02.0000\r"),
                                   (b"M1\r", b"M1,\xff\xfe\r")]))
    with pytest.raises(GarbledReply, match="does not echo"):
        d.read()
    with pytest.raises(GarbledReply, match="one value"):
        d.read()
    with pytest.raises(GarbledReply, match="non-ASCII"):
        d.read()


def test_lost_port_is_instrument_lost():
    d = KeyenceLKG(ScriptedSerial([(b"M1\r", b"M1,+01.0000\r")], fail_after=1))
    d.read()
    with pytest.raises(InstrumentLost):
        d.read()


def test_unconfirmed_commands_are_marked_in_one_table():
    assert not COMMANDS["storage_start"].confirmed and COMMANDS["read_out1"].confirmed


def test_format_round_trips_through_the_parser():
    for v in (0.0, 1.2345e-3, -0.012e-3, 0.0399999, -0.0399999):
        assert parse_value(format_value(v, full_scale=0.04)).value == pytest.approx(v, abs=1e-7)
    assert format_value(0.05, full_scale=0.04) == "+FFFFFFF" and format_value(None) == "XXXXXXXX"


# ---------- the unchanged driver against the pty simulator ----------

def _pair(values=(1e-3, -2e-3), low_latency=False, **kw):
    sim = KeyenceSimulator(lambda: values, **kw)
    return sim, KeyenceLKG(open_port(sim.port, 115200), timeout=0.1, low_latency=low_latency)


@pytest.mark.parametrize("low_latency", [False, True])
def test_simulator_dialogue_and_modes(low_latency):
    sim, d = _pair(low_latency=low_latency)
    try:
        assert d.read().value == pytest.approx(1e-3)
        assert d.read(2).value == pytest.approx(-2e-3)
        d.setting_mode()
        with pytest.raises(DeviceError) as exc:
            d.read()
        assert exc.value.code == "01"
        d.measure_mode()
        assert d.read().ok
        with pytest.raises(DeviceError) as exc:
            d.query("ZZ")
        assert exc.value.code == "00"
    finally:
        sim.close()


@pytest.mark.parametrize("low_latency", [False, True])
def test_simulator_garbled_and_dropped_bytes_are_survived(low_latency):
    sim, d = _pair(faults=Faults(serial_garble_rate=0.3, serial_drop_rate=0.2), seed=3, low_latency=low_latency)
    kinds = {"ok": 0, "garbled": 0, "timeout": 0}
    try:
        for _ in range(150):
            try:
                r = d.read()
                assert r.value == pytest.approx(1e-3)  # never a wrong number
                kinds["ok"] += 1
            except GarbledReply:
                kinds["garbled"] += 1
            except InstrumentTimeout:
                kinds["timeout"] += 1
    finally:
        sim.close()
    assert all(v > 0 for v in kinds.values()), kinds


@pytest.mark.parametrize("low_latency", [False, True])
def test_simulator_timeouts_and_disconnect(low_latency):
    sim, d = _pair(faults=Faults(serial_timeout_rate=1.0), low_latency=low_latency)
    try:
        with pytest.raises(InstrumentTimeout):
            d.read()
    finally:
        sim.close()
    t = {"now": 0.0}
    sim, d = _pair(faults=Faults(laser_disconnect_at=1.0), clock=lambda: t["now"], low_latency=low_latency)
    try:
        assert d.read().ok
        t["now"] = 2.0
        time.sleep(0.1)  # the simulator notices the time within 20 ms and closes the device
        for _ in range(3):  # the device is gone: a typed error every time, never a reading
            with pytest.raises(InstrumentLost, match="serial link lost"):
                d.read()
    finally:
        sim.close()


@pytest.mark.parametrize("baud,latency", [(None, 0.0), (115200, 0.0), (115200, 5e-3), (9600, 0.0)])
def test_low_latency_reads_replies_early_on_time_and_late(baud, latency):
    """Before the spin window (unpaced), within it (paced), after it (5 ms late), and slow lines."""
    sim, d = _pair(low_latency=True, baud=baud, latency=latency)
    try:
        for _ in range(5):
            assert d.read().value == pytest.approx(1e-3)
            a, b = d.read_both()
            assert (a.value, b.value) == (pytest.approx(1e-3), pytest.approx(-2e-3))
        assert d.resyncs == 0
    finally:
        sim.close()


def test_simulator_invalid_and_over_range_streaks():
    t = {"now": 0.0}
    sim, d = _pair(faults=Faults(laser_invalid=[(1.0, 1.0)], laser_over_range=[(3.0, 1.0)]), clock=lambda: t["now"])
    try:
        states = []
        for now in (0.5, 1.5, 2.5, 3.5, 4.5):
            t["now"] = now
            states.append(d.read().state)
    finally:
        sim.close()
    assert states == [ReadingState.VALID, ReadingState.INVALID, ReadingState.VALID, ReadingState.OVER_HIGH,
                      ReadingState.VALID]
