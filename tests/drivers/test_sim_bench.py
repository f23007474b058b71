"""The simulated bench: the actuator follows the model, faults show as a rig would show them."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.curve import analyse
from drivers.clock import VirtualClock
from drivers.errors import SafetyError
from drivers.function_generator import FunctionGenerator
from drivers.keyence_lkg import KeyenceLKG, ReadingState
from drivers.serial_ports import open_port
from drivers.sim.bench import SimSettings, SimulatedBench
from drivers.sim.daq_sim import SimulatedDaq
from drivers.sim.faults import Faults
from drivers.visa import open_resource
from lab.config import BENCHES, load_bench
from tests.support.model_cases import CONSISTENT

CRAWLER_BENCH = load_bench(BENCHES / "crawler.toml")


@pytest.fixture
def rig(request):
    kw = getattr(request, "param", {})
    clock = VirtualClock()
    bench = SimulatedBench(SimSettings(actuator=CONSISTENT, **kw), clock)
    gen = FunctionGenerator(open_resource(bench.generator_address))
    gen.prepare(0.0, 6.0)
    laser = KeyenceLKG(open_port(bench.laser_port, 115200))
    yield bench, gen, laser, clock
    bench.close()


def test_actuator_follows_the_model(rig):
    bench, gen, laser, clock = rig
    gen.output(True)
    for kv in (1.0, 2.5, 4.0, 5.0):
        gen.set_dc(kv)
        clock.sleep(0.5)  # 25 lag times
        bench.advance()
        model = analyse(CONSISTENT, [kv * 1e3]).angle[0]
        assert bench.theta == pytest.approx(model, rel=1e-6)
        assert bench.output == pytest.approx(kv * 1e3)
        vm, _ = bench.monitors()
        assert vm * 1e3 == pytest.approx(kv * 1e3, abs=1.0)


def test_lag_is_first_order(rig):
    bench, gen, laser, clock = rig
    gen.output(True)
    gen.set_dc(4.0)
    clock.sleep(bench.s.lag_time)
    bench.advance()
    final = analyse(CONSISTENT, [4e3]).angle[0]
    assert bench.theta / final == pytest.approx(1 - np.exp(-1), rel=2e-2)


@pytest.mark.parametrize("rig", [{"faults": Faults(breakdown_voltage=3000.0)}], indirect=True)
def test_breakdown_is_a_current_spike_and_a_voltage_collapse(rig):
    bench, gen, laser, clock = rig
    gen.output(True)
    gen.set_dc(2.9)
    clock.sleep(0.1)
    assert bench.monitors()[0] * 1e3 == pytest.approx(2900, abs=2)
    gen.set_dc(3.1)
    clock.sleep(0.01)
    bench.advance()
    assert bench.broken and bench.peak_current > bench.s.amplifier.peak_current  # the spike
    vm, im = bench.monitors()  # then a short: voltage collapsed, current at the amplifier's limit
    assert vm == pytest.approx(0.0, abs=1e-3) and bench.output == 0.0
    assert im * bench.s.amplifier.current_monitor == pytest.approx(bench.s.amplifier.dc_current, abs=1e-6)
    gen.set_dc(0.0)
    clock.sleep(0.01)
    assert bench.monitors()[1] == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("rig", [{"faults": Faults(overcurrent_at=1.0)}], indirect=True)
def test_overcurrent_trips_the_output(rig):
    bench, gen, laser, clock = rig
    gen.output(True)
    gen.set_dc(2.0)
    clock.sleep(0.5)
    bench.advance()
    assert not bench.tripped and bench.output == pytest.approx(2000)
    clock.sleep(1.0)
    bench.advance()
    assert bench.tripped and bench.output == 0.0 and not bench.broken


def test_laser_sees_the_bending_and_loses_the_tip(rig):
    bench, gen, laser, clock = rig
    rest = laser.read().value
    assert rest == pytest.approx(bench.s.laser_offset, abs=5e-6)
    gen.output(True)
    gen.set_dc(3.0)
    clock.sleep(0.5)
    d = laser.read().value - rest
    assert d == pytest.approx(bench.bending.surface_height(bench.theta, bench.laser_distance, "active"), abs=5e-6)
    assert d > 1e-3
    bench.move_laser(bench.bending.length * 1.2)  # past the tip
    assert laser.read().state is ReadingState.INVALID


@pytest.mark.parametrize("model", ["friction-physics", "calibrated-table"])
def test_crawler_speed_matches_the_paper(model):
    """The table is the paper's speeds to the digit; the physics tier fits them within its stated
    misfit (3 %; the fit's rms is about 1 %)."""
    clock = VirtualClock()
    crawler = CRAWLER_BENCH.actuator
    settings = SimSettings(actuator=crawler, scene="crawler", breakdown_spread=0.0, truth_crawler=model)
    with SimulatedBench(settings, clock) as bench:
        gen = FunctionGenerator(open_resource(bench.generator_address))
        gen.prepare(0.0, 6.0)
        for f, speed in ((10.0, 15e-3), (15.0, 22.5e-3), (20.0, 26.3e-3)):
            gen.sine(f, 0.0, 6.0)
            gen.output(True)
            bench.advance()
            x0, t0 = bench.position, clock.now()
            clock.sleep(2.0)
            bench.advance()
            assert (bench.position - x0) / (clock.now() - t0) == pytest.approx(
                speed, rel=1e-3 if model == "calibrated-table" else 0.03)
            gen.output(False)


def test_simulated_daq_plays_ao_and_samples_monitors():
    clock = VirtualClock()
    with SimulatedBench(SimSettings(actuator=CONSISTENT), clock) as bench:
        daq = SimulatedDaq(bench)
        daq.configure("ao0", ["voltage_monitor", "current_monitor"], 1000.0, (0.0, 6.0))
        with pytest.raises(SafetyError, match="end at 0 V"):
            daq.write_ao(np.ones(10))
        with pytest.raises(SafetyError, match="outside"):
            daq.write_ao(np.array([0.0, 7.0, 0.0]))
        wave = np.concatenate([np.linspace(0, 3, 1000), np.full(500, 3.0), [0.0]])
        daq.write_ao(wave)
        daq.start()
        data = daq.read_ai(1501, timeout=10.0)
        assert data.shape == (2, 1501)
        assert data[0, 1400] * 1e3 == pytest.approx(3000, abs=2)
        assert data[0, -1] * 1e3 == pytest.approx(3000, abs=2)  # converted at the edge that sets the last value
        after = daq.read_ai(10, timeout=1.0)
        assert after[0, -1] == pytest.approx(0.0, abs=1e-3)  # the waveform ended at 0 V, and rests there
        daq.safe_state()
        clock.sleep(0.1)
        bench.advance()
        assert bench.output == 0.0


def test_the_simulated_film_breaks_down_where_it_gives_way_not_where_it_loses_tension():
    """A world that loses tension (5.41 kV) before it breaks down (5.66 kV): the bench draws its
    breakdown about the breakdown, as a real film's current spike would come (loss of tension breaks
    nothing); with no spread, exactly there."""
    from analysis.curve import analyse, rupture
    from lab.config import DEFAULT_BENCH, bench_from_toml

    a = bench_from_toml(DEFAULT_BENCH.read_text()).actuator.with_(shear_modulus=12e3, spring_rate=260.0)
    r = analyse(a)
    assert r.failure_mode == "LT2"
    bench = SimulatedBench(SimSettings(actuator=a, breakdown_spread=0.0))
    assert bench.breakdown_voltage == pytest.approx(rupture(r)[1].voltage, rel=1e-12)
    assert bench.breakdown_voltage > 1.04 * r.failure.voltage
