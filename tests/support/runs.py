"""Running protocols in-process on the simulated bench (virtual clock), for tests: the truth asserted
is the simulator's own state."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from drivers.sim.faults import Faults
from lab.config import load_bench
from lab.engine import RunResult, run
from lab.recorder import Recorder
from lab.rig import Rig
from protocols.load import library_protocol, load_protocol, protocol_from_toml
from lab.preflight import validate


def execute_on(tmp: Path, name: str, cfg) -> tuple[RunResult, object]:
    """Run the shipped protocol ``name`` on ``cfg``; returns the result and the simulator (its truth)."""
    proto, text = load_protocol(library_protocol(name))
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg)
    path = Path(tmp) / f"{name}.h5"
    rec = Recorder(path, {"protocol": text, "protocol_kind": proto.kind}, clock_kind="virtual")
    try:
        res = run(proto, plan, rig, rec, armed=True)
        rig.sim.clock.sleep(0.01)
        rig.sim.advance()
        return res, rig.sim
    finally:
        rig.close()


HOLD = """
[protocol]
kind = "step_hold"
name = "test hold"
[hold]
voltages = [1000.0, 2000.0]
hold = 1.0
rest = 0.5
sample_rate = 20.0
"""

RAMP = """
[protocol]
kind = "bending_ramp"
name = "test ramp"
[ramp]
mode = "staircase"
start_voltage = 1000.0
stop_voltage = 5000.0
step = 500.0
dwell = 0.5
samples_per_step = 5
[[laser_positions]]
from_voltage = 0.0
distance = 0.045
[[laser_positions]]
from_voltage = 3000.0
distance = 0.025
"""


def fail_on_call(obj, name: str, n: int = 30, exc: BaseException | None = None):
    """A ``patch`` for :func:`execute`: ``obj(rig).<name>`` raises ``exc`` (a driver bug) on its n-th call."""
    def patch(rig):
        target = obj(rig)
        real, calls = getattr(target, name), {"n": 0}

        def flaky(*args, **kw):
            calls["n"] += 1
            if calls["n"] == n:
                raise exc if exc is not None else RuntimeError("driver bug")
            return real(*args, **kw)
        setattr(target, name, flaky)
    return patch


def bench(**faults):
    return dataclasses.replace(load_bench(), faults=Faults(**faults))


def execute(tmp_path, text=HOLD, cfg=None, subscribers=(), patch=None, name="run.h5", safe=True):
    """Run ``text`` on a fresh rig; with ``safe``, assert the simulator ended safe."""
    cfg = cfg or bench()
    proto = protocol_from_toml(text)
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg)
    if patch:
        patch(rig)
    rec = Recorder(tmp_path / name, {"protocol": text, "protocol_name": proto.name, "protocol_kind": proto.kind,
                                     "bench": cfg.text, "actuator": cfg.actuator.to_toml(), "instruments": "{}"},
                   clock_kind="virtual")
    try:
        result = run(proto, plan, rig, rec, armed=True, subscribers=subscribers)
        if safe:
            assert_safe(rig)
    finally:
        rig.close()
    return result, tmp_path / name


def assert_safe(rig: Rig) -> None:
    """The truth is the simulator's state, not what the engine believes."""
    sim = rig.sim
    sim.clock.sleep(0.01)
    sim.advance()
    ch = sim.generator.ch[1]
    assert not ch.output, "source output left on"
    assert sim.generator.output_voltage(sim.clock.now()) == 0.0
    assert ch.offset == 0.0 and not ch.burst
    assert sim.source_voltage(sim.clock.now()) == 0.0, "source (generator or DAQ line) not at 0 V"
    assert sim.output == 0.0, "amplifier output not at 0 V"


class At:
    """A subscriber that does something at the n-th sample."""

    def __init__(self, n, action):
        self.n, self.action, self.k = n, action, 0

    def on_sample(self, s):
        self.k += 1
        if self.k == self.n:
            self.action()

    def on_event(self, t, m):
        pass


def lab_run_in_process(path: Path, bench_text: str, protocol: str = "bending_ramp_2_6kV"):
    """A run as `lab run` makes it (run engine, recorder, the run file's metadata), in-process; returns
    the RunResult."""
    from lab.config import bench_from_toml
    from lab.runmeta import run_metadata

    cfg = bench_from_toml(bench_text, "bench.toml")
    proto, ptext = load_protocol(library_protocol(protocol))
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg)
    try:
        rec = Recorder(path, run_metadata(proto, ptext, cfg, rig.identities), clock_kind="virtual", plan=plan)
        return run(proto, plan, rig, rec, armed=True)
    finally:
        rig.close()


class GoneDisplay:
    """A subscriber whose pipe breaks at its 10th sample (and, with ``fail_safe_note``, whose terminal
    is gone when the safe state is announced): a display that fails must lose neither run nor ending."""

    def __init__(self, fail_safe_note: bool = False):
        self.samples = 0
        self.fail_safe_note = fail_safe_note

    def on_sample(self, s):
        self.samples += 1
        if self.samples == 10:
            raise BrokenPipeError(32, "Broken pipe")

    def on_event(self, t, m):
        if self.fail_safe_note and m.startswith("safe state"):
            raise OSError(5, "Input/output error")

