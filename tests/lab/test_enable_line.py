"""The HV enable line: a dead, frozen or unpowered host disables HV within the DAQ's hardware timeout.

In process, on the simulator's own truth: the host dies at a sample (it makes nothing safe, and
stops petting the timer) and the clock moves on; the amplifier's output must be 0 V within
``enable.hardware_watchdog`` and stay there, for a hold, a staircase, a continuous ramp and a sine.
The same death without an enable line keeps the output on (the test can fail). The NI-DAQmx driver
is checked against the recording fake of nidaqmx.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.errors import InstrumentLost
from lab.config import BENCHES, bench_from_toml
from lab.engine import run
from lab.preflight import validate
from lab.recorder import Recorder
from lab.rig import Rig
from protocols.load import protocol_from_toml
from tests.support.runs import HOLD, RAMP

TIMEOUT = 0.5  # s: enable.hardware_watchdog in these tests
STAIRCASE = RAMP
CONTINUOUS = """
[protocol]
kind = "bending_ramp"
name = "continuous"
[ramp]
mode = "continuous"
start_voltage = 0.0
stop_voltage = 5000.0
rate = 500.0
sample_rate = 20.0
[[laser_positions]]
from_voltage = 0.0
distance = 0.045
"""
SINE = """
[protocol]
kind = "sinusoid"
name = "sine"
[drive]
low_voltage = 0.0
high_voltage = 4000.0
frequencies = [10.0]
duration = 5.0
settle_time = 0.25
rest_time = 0.5
sample_rate = 200.0
[stop]
laser_invalid_streak = 1000000
min_valid_fraction = 0.0
"""


class HostDies(BaseException):
    """Stands for the host's death: raised past the engine, whose safe state is disabled."""


def bench(enable: bool):
    text = (BENCHES / "simulated.toml").read_text()
    if enable:
        text += f"\n[enable]\nhardware_watchdog = {TIMEOUT}\n"
    return bench_from_toml(text, "sim.toml")


def die_and_watch(tmp_path, text: str, at: int, enable: bool, watch: float = 6.0) -> tuple[float, np.ndarray]:
    """The output at the host's death, and the truth every 10 ms for ``watch`` s after it."""
    cfg = bench(enable)
    proto = protocol_from_toml(text)
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg)
    rig.safe_state = lambda: []  # a dead host runs no finally
    rec = Recorder(tmp_path / "run.h5", {"protocol": text}, clock_kind="virtual")

    class Dies:
        n = 0

        def on_sample(self, s):
            Dies.n += 1
            if Dies.n == at:
                raise HostDies

        def on_event(self, t, m):
            pass
    import lab.listeners

    real = lab.listeners.Listeners.__call__

    def passes_host_death(self, call):  # a display's error is dropped; the host's death is not
        for s in list(self._subs):
            call(s)
    lab.listeners.Listeners.__call__ = passes_host_death
    try:
        with pytest.raises(HostDies):
            run(proto, plan, rig, rec, armed=True, subscribers=(Dies(),))
    finally:
        lab.listeners.Listeners.__call__ = real
    sim = rig.sim
    sim.advance()
    at_death = sim.output
    out = []
    for _ in range(int(watch / 0.01)):
        rig.clock.sleep(0.01)
        sim.advance()
        out.append(sim.output)
    rig.sim.close()
    return at_death, np.array(out)


@pytest.mark.parametrize("text, at", [(HOLD, 30), (STAIRCASE, 30), (CONTINUOUS, 40), (SINE, 300)],
                         ids=["hold", "staircase", "continuous ramp", "sine"])
def test_a_dead_host_leaves_hv_on_at_most_the_hardware_timeout(tmp_path, text, at):
    at_death, after = die_and_watch(tmp_path, text, at, enable=True)
    assert abs(at_death) > 100.0 or np.max(np.abs(after[:5])) > 100.0, "the host died energised"
    k = int(round((TIMEOUT + 0.02) / 0.01))  # the timeout from the last pet (≤ 50 ms before the death)
    assert np.all(np.abs(after[k:]) < 1.0), f"{np.max(np.abs(after[k:])):.0f} V after the enable's timeout"


def test_without_an_enable_line_the_same_death_leaves_the_hold_on(tmp_path):
    at_death, after = die_and_watch(tmp_path, HOLD, 30, enable=False, watch=2.0)
    assert abs(after[-1]) > 100.0  # what the enable line prevents (and why hardware benches get pieces)


def test_a_hardware_bench_with_an_enable_line_keeps_its_pieces_and_locks_the_line():
    """Its wiring to the Trek is confirmed by no document and no commissioning check yet: the line is a
    second protection, not a reason to drop the first."""
    from lab.bench_model import DEFAULT_MAX_UNATTENDED

    text = (BENCHES / "example_hardware.toml").read_text().replace("max_unattended = 5.0", "# unset")
    hw = bench_from_toml(text + '\n[enable]\ndevice = "Dev2"\nline = "port0/line3"\n', "hw.toml")
    assert hw.source["max_unattended"] == hw.limits.max_unattended == DEFAULT_MAX_UNATTENDED
    assert "daq:Dev2/port0/line3" in hw.instruments
    with pytest.raises(Exception, match=r"hw.toml: .*enable.device"):
        bench_from_toml(text + "\n[enable]\nhardware_watchdog = 1.0\n", "hw.toml")
    with pytest.raises(Exception, match=r"enable.line"):
        bench_from_toml(text + '\n[enable]\ndevice = "Dev2"\nline = "ao0"\n', "hw.toml")


@pytest.fixture
def nidaqmx_watchdog(fake_nidaqmx, monkeypatch):
    import nidaqmx

    from tests.support.fakes.nidaqmx_tasks import FakeWatchdogTask

    monkeypatch.setattr(nidaqmx.system, "WatchdogTask",
                        lambda dev, timeout=10: FakeWatchdogTask(fake_nidaqmx, dev, timeout), raising=False)
    return fake_nidaqmx


def test_the_nidaqmx_enable_is_low_until_armed_and_the_timer_takes_it_low(nidaqmx_watchdog):
    from nidaqmx.constants import Level

    from drivers.enable_line import NidaqmxEnable

    dev = nidaqmx_watchdog
    en = NidaqmxEnable("Dev1", "port0/line0", hardware_watchdog=0.3)
    wd = dev.watchdog
    assert dev.log[0][0] == "watchdog"  # the timer task before any other on the device
    assert [(s.physical_channel, s.expiration_state) for s in wd.do_states] == [("Dev1/port0/line0", Level.LOW)]
    assert dev.do["Dev1/port0/line0"] is False and not wd.started  # low until the arming step
    time.sleep(0.4)  # longer than the timeout before arming: the timer is not running yet
    en.arm()
    assert wd.started and wd.resets == 1 and dev.do["Dev1/port0/line0"] is True
    for _ in range(6):
        time.sleep(0.1)
        en.pet()
    assert dev.do["Dev1/port0/line0"] is True and not wd.expired
    time.sleep(0.45)  # the host stops petting: the device drives the line low and locks it
    with pytest.raises(InstrumentLost, match="watchdog"):
        en.pet()
    assert dev.do["Dev1/port0/line0"] is False
    assert en.disable() == []  # already low by the expiry: the safe state is met, not failed
    en.close()
    assert wd.closed


def test_the_watchdog_process_disables_hv_before_the_source(nidaqmx_watchdog):
    from lab.watchdog import _with_enable

    dev = nidaqmx_watchdog
    dev.do["Dev1/port0/line0"] = True  # left high by a run that died
    order = []
    safe = _with_enable(lambda: order.append(dict(dev.do)) or [], {"device": "Dev1", "line": "port0/line0"})
    assert safe() == []
    assert order == [{"Dev1/port0/line0": False}]  # low before the source's safe state ran


def test_a_watchdog_that_could_not_lower_the_line_refuses_to_start(monkeypatch):
    """Where NI-DAQmx is missing, the watchdog process fails at start-up (the run then refuses to arm),
    not at the trip, when nothing could be done about it."""
    import drivers.daq
    from lab.watchdog import _with_enable

    monkeypatch.setattr(drivers.daq, "nidaqmx_available", lambda: (False, "no NI-DAQmx here (test)"))
    with pytest.raises(InstrumentLost, match="no NI-DAQmx here"):
        _with_enable(lambda: [], {"device": "Dev1", "line": "port0/line0"})
