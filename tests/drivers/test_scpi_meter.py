"""The monitors' SCPI meter against its simulator, which scans as the manuals say."""

from __future__ import annotations

import pytest

from drivers.errors import InstrumentLost
from drivers.scpi_meter import ScpiMonitors
from drivers.sim.meter_sim import MeterSimulator
from drivers.visa import open_resource

VOLTS = {"101": 0.5, "102": 2.5, "103": 7.0}


@pytest.fixture
def meter():
    sim = MeterSimulator(lambda: VOLTS)
    yield sim
    sim.close()


def test_readings_follow_the_scans_ascending_order_whatever_the_bench_numbers(meter):
    m = ScpiMonitors(open_resource(meter.address), voltage_channel="102", current_channel="101")
    assert m.read() == pytest.approx((2.5, 0.5))  # not swapped, though the meter answers 101 first
    m = ScpiMonitors(open_resource(meter.address), voltage_channel="101", current_channel="103")
    assert m.read() == pytest.approx((0.5, 7.0))


def test_a_previous_users_reading_format_is_reset(meter):
    res = open_resource(meter.address)
    for cmd in ("FORM:READ:UNIT ON", "FORM:READ:CHAN ON", "FORM:READ:TIME ON"):
        res.write(cmd)
    assert "VDC" in res.query("CONF:VOLT:DC (@101,102);READ?")
    assert ScpiMonitors(res).read() == pytest.approx((0.5, 2.5))


def test_one_channel_for_both_monitors_is_refused(meter):
    with pytest.raises(InstrumentLost, match="two different"):
        ScpiMonitors(open_resource(meter.address), voltage_channel="101", current_channel="101")
