"""The Trek virtual instrument's limits, and the DAQ seam with and without NI-DAQmx."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from nidaqmx.constants import AcquisitionType

from analysis.electrical import capacitance
from drivers.daq import NidaqmxBackend, nidaqmx_available
from drivers.errors import InstrumentError, InstrumentLost, SafetyError
from drivers.trek import TrekAmplifier, TrekSpec
from tests.support.model_cases import CONSISTENT


def test_setpoints_map_to_source_volts_and_the_limit_holds():
    amp = TrekAmplifier(TrekSpec(), limit_voltage=6000.0)
    assert amp.source_volts(6000.0) == pytest.approx(6.0)
    assert amp.source_range == (0.0, 6.0)
    for bad in (6000.1, -1.0, math.nan):
        with pytest.raises(SafetyError):
            amp.source_volts(bad)
    with pytest.raises(SafetyError, match="limit_voltage"):
        TrekAmplifier(TrekSpec(), limit_voltage=12e3)
    inv = TrekAmplifier(TrekSpec(polarity=-1), limit_voltage=5000.0)
    assert inv.source_volts(5000.0) == pytest.approx(-5.0) and inv.source_range == (-5.0, 0.0)


def test_capacitive_current_limits_are_checked_before_arming():
    amp = TrekAmplifier(TrekSpec(), limit_voltage=6000.0)
    c = float(capacitance(CONSISTENT, 3.0))
    assert 1e-10 < c < 1e-7
    t = np.linspace(0, 1, 1001)
    assert amp.check_waveform(t, 6000 * t, c) == []  # a 6 kV/s ramp is gentle
    fast = np.linspace(0, 1e-4, 11)
    v = np.linspace(0, 6000, 11)
    names = [x.name for x in amp.check_waveform(fast, v, 1e-6)]
    assert "peak current" in names  # 6 kV in 0.1 ms into 1 µF
    sine_t = np.linspace(0, 1, 20001)
    sine = 3000 * (1 - np.cos(2 * np.pi * 20 * sine_t))
    assert "rms current" in [x.name for x in amp.check_waveform(sine_t, sine, 1e-6)]
    assert "output voltage" in [x.name for x in amp.check_waveform(t, 7000 * t, c)]
    assert str(amp.check_waveform(t, 7000 * t, c)[0]).startswith("output voltage: 7000 V exceeds")


def test_nidaqmx_installed_without_the_ni_driver_is_a_clear_message():
    import nidaqmx  # noqa: F401  (the optional package is in the test extras; the NI driver is not)

    ok, why = nidaqmx_available()
    assert not ok and "NI-DAQmx driver not found" in why
    with pytest.raises(InstrumentLost, match="DAQ 'Dev1': NI-DAQmx driver not found"):
        NidaqmxBackend("Dev1")


@pytest.mark.parametrize("n", [5000, 400, 1000])
def test_nidaqmx_waveform_is_played_whole_and_rests_at_0_v(fake_nidaqmx, n):
    """A finite AO task plays samps_per_chan samples (nidaqmx's default 1000): the backend sets it
    to the waveform's length, so the output rests at the waveform's last sample, 0 V."""
    dev = fake_nidaqmx
    daq = NidaqmxBackend("Dev1")
    daq.configure("ao0", ["ai0", "ai1"], 10_000.0, (-10.0, 10.0))
    wave = np.concatenate([np.linspace(0.0, 6.0, n - n // 4), np.linspace(6.0, 0.0, n // 4)])
    daq.write_ao(wave)
    daq.start()
    assert dev.level == 0.0
    assert ("timing", 10_000.0, AcquisitionType.FINITE, n) in dev.log
    assert ("write", n, False) in dev.log  # loaded, not started by the write
    assert ("start_trigger", "/Dev1/ai/StartTrigger") in dev.log
    starts = [i for i, e in enumerate(dev.log) if e == ("start",)]
    assert len(starts) == 2  # AO armed on the AI start trigger first, then AI


def test_nidaqmx_refuses_waveforms_that_do_not_end_at_0_v(fake_nidaqmx):
    daq = NidaqmxBackend("Dev1")
    daq.configure("ao0", ["ai0"], 1000.0, (-10.0, 10.0))
    for bad in (np.linspace(0, 6, 100), np.array([0.0]), np.array([0.0, np.nan, 0.0]), np.zeros((2, 3))):
        with pytest.raises(SafetyError, match="AO waveform"):
            daq.write_ao(bad)
    assert not any(e[0] == "write" for e in fake_nidaqmx.log)


def test_nidaqmx_safe_state_closes_the_tasks_and_writes_0_v_on_demand(fake_nidaqmx):
    dev = fake_nidaqmx
    daq = NidaqmxBackend("Dev1")
    daq.configure("ao0", ["ai0"], 1000.0, (-10.0, 10.0))
    dev.level = 4.2  # a level left on the line, e.g. by a run that died
    assert daq.safe_state() == []
    assert dev.level == 0.0
    assert all(t.closed for t in dev.tasks)


@pytest.mark.parametrize("code,error,words", [(-200279, InstrumentError, "buffer overflowed"),
                                               (-201003, InstrumentLost, "device gone"),
                                               (-200284, InstrumentError, "DAQ read")])
def test_nidaqmx_read_errors_say_what_happened(fake_nidaqmx, monkeypatch, code, error, words):
    """A buffer overflow (-200279: samples no longer available) and a vanished device are named; the
    AI task gets 10 s of buffer and the bench's range; reads go into a preallocated array."""
    import nidaqmx.stream_readers
    from nidaqmx.errors import DaqError

    class Reader:
        def __init__(self, stream):
            pass

        def read_many_sample(self, buf, n, timeout):
            raise DaqError("fake", code)
    monkeypatch.setattr(nidaqmx.stream_readers, "AnalogMultiChannelReader", Reader)
    daq = NidaqmxBackend("Dev1")
    daq.configure("ao0", ["ai0", "ai1", "ai2"], 2000.0, (-10.0, 10.0), (-5.0, 5.0))
    assert daq.ai.in_stream.input_buf_size == 20_000
    assert ("ai_chan", "Dev1/ai2", {"min_val": -5.0, "max_val": 5.0}) in fake_nidaqmx.log
    with pytest.raises(error, match=words):
        daq.read_ai(10, timeout=1.0)


def test_without_the_nidaqmx_package(monkeypatch):
    monkeypatch.setitem(sys.modules, "nidaqmx", None)  # import nidaqmx now raises ImportError
    ok, why = nidaqmx_available()
    assert not ok and "not installed" in why
    with pytest.raises(InstrumentLost, match="pip install"):
        NidaqmxBackend("Dev1")


def test_instrument_listing_never_searches_the_network(monkeypatch):
    import pyvisa

    from drivers.visa import LOCAL_QUERIES, list_resources

    asked = []

    class RM:
        def __init__(self, backend):
            pass

        def list_resources(self, query="?*::INSTR"):
            asked.append(query)
            return ("ASRL/dev/ttyS0::INSTR",) if query.startswith("ASRL") else ()

    monkeypatch.setattr(pyvisa, "ResourceManager", RM)
    assert list_resources() == ["ASRL/dev/ttyS0::INSTR"]
    assert asked == list(LOCAL_QUERIES) and not any(q.startswith(("TCPIP", "?")) for q in asked)


def test_total_charge_is_capacitance_times_voltage():
    """The model's charge (eqs. 21-22) and the capacitance the current checks use agree: Q = C·Φ."""
    from analysis.curve import equilibrium_states

    volts = np.array([1000.0, 3000.0, 5000.0])
    s = equilibrium_states(CONSISTENT, volts)
    assert np.allclose(s["charge"], capacitance(CONSISTENT, s["lambda"]) * volts, rtol=1e-12)
