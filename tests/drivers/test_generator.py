"""Function generator driver: byte-level, then against the SCPI simulator through pyvisa-py."""

from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.errors import DeviceError, GarbledReply, InstrumentError, InstrumentTimeout, SafetyError
from drivers.function_generator import DIALECTS, FunctionGenerator, detect_dialect
from drivers.sim.faults import Faults
from drivers.sim.generator_sim import GeneratorSimulator
from drivers.visa import open_resource
from tests.support.fakes.transports import ScriptedResource

IDN = "Agilent Technologies,33522B,MY123,4.00"


def scripted(load="+9.9E+37", errors=('+0,"No error"',)):
    errs = list(errors)
    return ScriptedResource({"*IDN?": IDN, "OUTP1:LOAD?": load, "OUTP1:POL?": "NORM", "SOUR1:SUM:STAT?": "0",
                             "SOUR1:AM:STAT?": "0", "SOUR1:FM:STAT?": "0", "SOUR1:PM:STAT?": "0",
                             "SYST:ERR?": lambda: errs.pop(0) if len(errs) > 1 else errs[0]})


def test_prepare_sequence_is_load_before_limits_before_levels():
    res = scripted()
    g = FunctionGenerator(res)
    g.prepare(0.0, 6.0)
    w = res.written
    assert w.index("OUTP1 OFF") < w.index("*RST") < w.index("OUTP1:POL?") < w.index("SOUR1:VOLT:LIM:STAT OFF") \
        < w.index("OUTP1:LOAD INF") < w.index("OUTP1:LOAD?") < w.index("SOUR1:FUNC DC") \
        < w.index("SOUR1:VOLT:OFFS 0") < w.index("SOUR1:VOLT:LIM:HIGH 6") < w.index("SOUR1:VOLT:LIM:STAT ON")
    assert "SYST:ERR?" in w and "*OPC?" not in w


def test_load_left_at_50_ohm_refuses_to_arm_and_sends_no_level():
    res = scripted(load="+5.000000E+01")
    g = FunctionGenerator(res)
    with pytest.raises(SafetyError, match="not high impedance"):
        g.prepare(0.0, 6.0)
    assert not any("APPL" in c or "VOLT:OFFS" in c or "VOLT:LIM:STAT ON" in c for c in res.written)
    with pytest.raises(SafetyError, match="prepare"):
        g.set_dc(1.0)
    with pytest.raises(SafetyError, match="prepare"):
        g.output(True)


def test_levels_beyond_the_source_range_are_refused_before_sending():
    res = scripted()
    g = FunctionGenerator(res)
    g.prepare(0.0, 6.0)
    n = len(res.written)
    for bad in (6.01, -0.5, float("nan"), float("inf")):
        with pytest.raises(SafetyError):
            g.set_dc(bad)
    with pytest.raises(SafetyError):
        g.sine(10.0, 0.0, 7.0)
    assert len(res.written) == n


def test_error_queue_is_drained_and_reported():
    res = scripted(errors=('-221,"Settings conflict"', '+0,"No error"'))
    g = FunctionGenerator(res)
    with pytest.raises(DeviceError, match="Settings conflict"):
        g.prepare(0.0, 6.0)


def test_garbled_number_and_unknown_model():
    with pytest.raises(GarbledReply):
        FunctionGenerator(scripted(load="oops")).prepare(0, 6)
    with pytest.raises(InstrumentError, match="no known SCPI dialect"):
        FunctionGenerator(ScriptedResource({"*IDN?": "ACME,FG9000,1,1"}))
    assert detect_dialect("Agilent Technologies,33220A,x,y") is DIALECTS["33210"]
    assert detect_dialect("Rigol Technologies,DG1022Z,x,y") is DIALECTS["DG1000Z"]
    for other in ("HEWLETT-PACKARD,33120A,0,7.0", "RIGOL TECHNOLOGIES,DG1022,DG1D1,00.03"):  # other command sets
        with pytest.raises(InstrumentError, match="no known SCPI dialect"):
            detect_dialect(other)


def test_33210_dialect_has_no_channel_suffix_and_no_limits():
    res = ScriptedResource({"*IDN?": "Agilent Technologies,33210A,x,1", "OUTP:LOAD?": "9.9E+37", "OUTP:POL?": "NORM",
                            "SYST:ERR?": '+0,"No error"'})
    g = FunctionGenerator(res)
    g.prepare(0, 5)
    assert "OUTP:LOAD INF" in res.written and not any("LIM" in c for c in res.written)
    with pytest.raises(InstrumentError, match="not supported"):
        g.upload_arb("X", np.zeros(16), 100)


# ---------- against the simulator ----------

@pytest.fixture
def sim_gen():
    sim = GeneratorSimulator(clock=lambda: 0.0)
    g = FunctionGenerator(open_resource(sim.address))
    yield sim, g
    sim.close()


def test_simulator_doubles_at_50_ohm_and_prepare_fixes_it(sim_gen):
    sim, g = sim_gen
    # what a naive script does: a level at the 50 Ω default, into the Trek's high-impedance input
    g.write("SOUR1:APPL:DC DEF,DEF,3")  # APPLy also switches the output on
    g.check_errors("APPLy")
    assert sim.output_voltage(0.0) == pytest.approx(6.0)  # 6 kV at the amplifier instead of 3 kV
    g.safe_state()
    g.prepare(0.0, 6.0)
    assert sim.ch[1].load >= 1e37 and sim.ch[1].lim_on and not sim.ch[1].output
    g.set_dc(3.0)
    g.output(True)
    assert sim.output_voltage(0.0) == pytest.approx(3.0)


def test_a_generator_that_ignores_the_load_command_is_caught_before_any_level(sim_gen, monkeypatch):
    sim, g = sim_gen
    real = sim._execute

    def stuck_at_50(cmd):  # a unit whose load setting does not take (wrong dialect, front-panel lock)
        return None if cmd.upper().startswith("OUTP1:LOAD ") else real(cmd)

    monkeypatch.setattr(sim, "_execute", stuck_at_50)
    with pytest.raises(SafetyError, match="not high impedance"):
        g.prepare(0.0, 6.0)
    assert sim.ch[1].load == 50.0 and not sim.ch[1].output and sim.output_voltage(0.0) == 0.0
    with pytest.raises(SafetyError):
        g.output(True)


def test_simulator_limits_clip_and_the_driver_sees_the_conflict(sim_gen):
    sim, g = sim_gen
    g.prepare(0.0, 6.0)
    g.write("SOUR1:VOLT:OFFS 8")  # bypassing the driver's own check
    with pytest.raises(DeviceError, match="Settings conflict"):
        g.check_errors("test")
    assert sim.ch[1].offset == pytest.approx(6.0)
    g.write("OUTP1:LOAD 50")  # not while limits are on
    with pytest.raises(DeviceError, match="Settings conflict"):
        g.check_errors("test")
    assert sim.ch[1].load >= 1e37


def test_arbitrary_staircase_plays_once_and_rests_at_zero():
    t = {"now": 0.0}
    sim = GeneratorSimulator(clock=lambda: t["now"])
    try:
        g = FunctionGenerator(open_resource(sim.address))
        g.prepare(0.0, 6.0)
        stairs = np.concatenate([[0.0], np.repeat([1.0, 2.0, 3.0], 10), [0.0]])
        with pytest.raises(SafetyError, match="start and end at 0 V"):
            g.upload_arb("BAD", stairs[:-1], 10.0)
        g.upload_arb("STAIRS", stairs, 10.0)
        g.output(True)
        assert sim.output_voltage(0.5) == pytest.approx(0.0)  # armed, not yet triggered
        t["now"] = 1.0
        g.trigger()
        levels = [sim.output_voltage(1.0 + k / 10 + 0.05) for k in range(32)]
        assert max(levels) == pytest.approx(3.0) and levels[5] == pytest.approx(1.0)
        # the host goes silent: the waveform still ends at 0 V and the output rests there
        assert sim.output_voltage(10.0) == pytest.approx(0.0) and sim.output_voltage(1e6) == 0.0
    finally:
        sim.close()


def test_sine_is_set_up_with_the_output_off_and_the_burst_rests_at_zero(sim_gen):
    sim, g = sim_gen
    g.prepare(0.0, 6.0)
    g.set_dc(0.0)
    g.output(True)
    g.sine(20.0, 0.0, 6.0)
    assert not sim.ch[1].output  # reconfiguring never plays a waveform on an open output
    g.burst(3, phase_deg=-90.0)
    g.output(True)
    assert sim.output_voltage(0.0) == pytest.approx(0.0, abs=1e-9)  # armed: resting at the low level
    assert not any("APPL" in c for c in sim.log)
    sim.clock = lambda: 1.0
    g.trigger()
    v = [sim.output_voltage(1.0 + k / 400) for k in range(80)]
    assert max(v) == pytest.approx(6.0, abs=1e-3) and min(v) == pytest.approx(0.0, abs=1e-6)
    assert sim.output_voltage(1.0 + 3 / 20 + 0.01) == pytest.approx(0.0, abs=1e-9)  # rests at 0 V after


@pytest.mark.parametrize("polarity", [1, -1])
def test_a_rigol_burst_waits_for_its_trigger_at_0_v_whatever_its_idle_default(polarity):
    """27.4: a Rigol burst rests at its BURS:IDLE level (FPT, TOP, CENTER or BOTTOM; the DG1000Z's default
    is not documented); at CENTER a 0-6 kV drive put 3 kV on the film before the trigger. The driver
    sets the idle at the end the sine starts from (modelled here as a unit idling at CENTER)."""
    sim = GeneratorSimulator(clock=lambda: 0.0, idn="Rigol Technologies,DG1022Z,SIMDG,00.01",
                             faults=Faults(generator_idle_at_offset=True))
    try:
        g = FunctionGenerator(open_resource(sim.address))
        g.prepare(*sorted((0.0, 6.0 * polarity)))
        rest, peak = 0.0, 6.0 * polarity
        g.sine(20.0, min(rest, peak), max(rest, peak))
        g.burst(3, phase_deg=-90.0 if peak >= rest else 90.0)
        g.output(True)
        assert sim.output_voltage(0.0) == pytest.approx(0.0, abs=1e-9)  # armed, waiting at 0 V, not 3 V
        sim.clock = lambda: 1.0
        g.trigger()
        assert sim.output_voltage(1.0 + 3 / 20 + 0.01) == pytest.approx(0.0, abs=1e-9)  # and after it
    finally:
        sim.close()


def test_burst_idle_is_rigol_syntax_only(sim_gen):
    sim, g = sim_gen  # a 33522B: its driver never sends it, and its simulator does not take it
    sim.handle("SOUR1:BURS:IDLE BOTTOM")
    assert any("Undefined header" in e for e in sim.errors)


def test_safe_state_works_after_the_link_is_gone():
    sim = GeneratorSimulator(clock=lambda: 0.0)
    g = FunctionGenerator(open_resource(sim.address, timeout_ms=300))
    g.prepare(0.0, 6.0)
    g.set_dc(2.0)
    g.output(True)
    g.safe_state()
    assert sim.output_voltage(0.0) == 0.0 and not sim.ch[1].output
    sim.close()
    failed = g.safe_state()  # never raises: it reports what it could not do
    assert failed and all(isinstance(f, str) for f in failed)


def test_injected_visa_error_is_reported():
    t = {"now": 0.0}
    sim = GeneratorSimulator(clock=lambda: t["now"], faults=Faults(visa_error_at=1.0))
    try:
        g = FunctionGenerator(open_resource(sim.address))
        g.prepare(0.0, 6.0)
        t["now"] = 2.0
        with pytest.raises(DeviceError, match="Queue overflow"):
            g.set_dc(1.0)
    finally:
        sim.close()


# ---------- what the manuals say the instrument does ----------

def test_trigger_never_waits_for_the_burst_and_the_safe_state_is_not_held_behind_it():
    """*OPC? answers at the burst's end and holds every later command (the simulator, from the 33120A
    guide and PyMeasure): a trigger synchronised by it would time out on any burst longer than the
    VISA timeout, with the safe state's OUTP OFF queued behind it until the burst ends."""
    sim = GeneratorSimulator()  # the real clock
    try:
        g = FunctionGenerator(open_resource(sim.address))
        g.prepare(0.0, 6.0)
        g.upload_arb("LONG", np.concatenate([[0.0], np.full(398, 1.0), [0.0]]), 100.0)  # 4 s at 1 V
        g.output(True)
        t = time.monotonic()
        g.trigger()
        assert time.monotonic() - t < 1.0
        time.sleep(0.05)
        assert sim.output_voltage(sim.clock()) == pytest.approx(1.0)
        assert g.safe_state() == []
        assert sim.output_voltage(sim.clock()) == 0.0 and time.monotonic() - t < 1.5
        assert not any(c.startswith("*OPC") for c in sim.log)
    finally:
        sim.close()


def test_the_simulator_holds_commands_behind_opc_until_the_burst_ends():
    sim = GeneratorSimulator()
    try:
        g = FunctionGenerator(open_resource(sim.address))
        g.prepare(0.0, 6.0)
        g.upload_arb("LONG", np.concatenate([[0.0], np.full(78, 1.0), [0.0]]), 100.0)  # 0.8 s
        g.output(True)
        g.trigger()
        t = time.monotonic()
        assert g.query("*OPC?") == "1" and time.monotonic() - t > 0.6
    finally:
        sim.close()


def test_a_previous_users_inverted_polarity_or_sum_is_reset_before_any_level(sim_gen):
    sim, g = sim_gen
    for leftover in ("OUTP1:POL INV", "SOUR1:SUM:STAT ON", "SOUR1:AM:STAT ON"):
        g.write(leftover)
        g.prepare(0.0, 6.0)
        g.upload_arb("UP", np.concatenate([[0.0], np.full(30, 3.0), [0.0]]), 10.0)
        g.output(True)
        assert sim.output_voltage(0.0) == pytest.approx(0.0)  # armed: at rest, not inverted to 3 V
        c = sim.ch[1]
        assert not c.inverted and not any(c.modulation.values())


def test_a_reset_that_does_not_take_refuses_to_arm(sim_gen, monkeypatch):
    sim, g = sim_gen
    real = sim._execute
    monkeypatch.setattr(sim, "_execute", lambda cmd: None if cmd == "*RST" else real(cmd))
    g.write("OUTP1:POL INV")
    with pytest.raises(SafetyError, match="POL"):
        g.prepare(0.0, 6.0)
    with pytest.raises(SafetyError):
        g.output(True)


def test_dc_in_burst_and_high_below_low_are_refused_by_the_simulator(sim_gen):
    sim, g = sim_gen
    g.write("SOUR1:BURS:STAT ON")
    g.write("SOUR1:FUNC DC")
    with pytest.raises(DeviceError, match="burst"):
        g.check_errors("dc in burst")
    g.write("SOUR1:BURS:STAT OFF")
    g.write("SOUR1:FUNC SIN")
    g.write("SOUR1:VOLT:LOW 1")
    g.write("SOUR1:VOLT:HIGH 0.5")
    with pytest.raises(DeviceError, match="below"):
        g.check_errors("high below low")
    assert g.query_float("SOUR1:VOLT:LOW?") == pytest.approx(0.499)


def test_a_late_reply_after_a_timeout_does_not_answer_the_next_query():
    sim = GeneratorSimulator()
    try:
        g = FunctionGenerator(open_resource(sim.address, timeout_ms=300))
        g.prepare(0.0, 6.0)
        g.upload_arb("LONG", np.concatenate([[0.0], np.full(48, 1.0), [0.0]]), 100.0)  # 0.5 s
        g.output(True)
        g.trigger()
        with pytest.raises(InstrumentTimeout):
            g.query("*OPC?")  # answers at the burst's end, after the timeout
        time.sleep(0.4)
        assert g.query("*IDN?") == sim.idn  # not the stale "1"
    finally:
        sim.close()
