"""The instruments of one bench, opened, and the one place that makes the bench safe.

The rig translates the plan's voltages (V at the amplifier output) through the Trek virtual
instrument into source volts, so no command can exceed the configured limit, and it owns
``safe_state``: amplifier commanded to 0 V and the source output off, from any state. The source
is a function generator or a DAQ analog output (bench file ``source.kind``).

On a hardware bench the rig also holds the dead-man's switch: an exclusive lock on every
instrument it opens (one run per rig, :mod:`lab.locks`) and, once armed, the watchdog
(:mod:`lab.guard`). Every command first checks the watchdog's latch and tells it the run is alive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from drivers.clock import Clock, RealClock, VirtualClock
from drivers.daq_source import DaqSource, NidaqmxAo, NidaqmxMonitors
from drivers.errors import InstrumentError, InstrumentLost, SafetyError
from drivers.function_generator import FunctionGenerator
from drivers.keyence_lkg import KeyenceLKG, LaserReading, ReadingState
from drivers.scpi_meter import ScpiMonitors
from drivers.serial_ports import open_port
from drivers.trek import TrekAmplifier
from drivers.visa import open_resource
from protocols.plan import ARB_MAX_POINTS, Segment

from .config import BenchConfig
from .guard import Guard
from .locks import RigLock
from .operator import CallbackOperator, Operator

COMMAND_GRACE = 5.0  # s a source command may take (a VISA timeout is 2 s) before the heartbeat stops
READ_GRACE = 1.0  # s a reading may take (the laser's timeout is 0.2 s)
WAIT_GRACE = 0.3  # s between the engine's own ticks while it waits
ARB_MAX_RATE = 10_000.0  # S/s for a sine played as an arbitrary waveform


@dataclass
class Reading:
    laser: LaserReading
    voltage_monitor: float  # V at the output (from the monitor), NaN if not measured
    current_monitor: float  # A, NaN if not measured
    laser_link_error: bool = False  # the reading was lost on the link (timeout, garbled or dropped reply)


def sim_settings(cfg: BenchConfig, paced: bool):
    """The simulated physics a simulated bench file describes (``paced``: the laser link at its baud rate)."""
    from drivers.sim.bench import SimSettings  # simulators are imported only for a simulated bench

    return SimSettings(actuator=cfg.actuator, amplifier=cfg.amplifier, faults=cfg.faults,
                       laser_surface=cfg.laser["surface"], laser_full_scale=cfg.laser["full_scale"],
                       laser_baud=cfg.laser.get("baud") if paced else None,
                       **{k: v for k, v in cfg.sim.items() if k in SimSettings.__dataclass_fields__})


def instrument_keys(cfg: BenchConfig) -> list[str]:
    """What a hardware bench opens: each is locked for the run."""
    src, mon = cfg.source, cfg.monitors
    keys = [cfg.laser.get("port", "")]
    keys.append(f"daq:{src.get('device')}/{src.get('channel')}" if src["kind"] == "daq" else src.get("address", ""))
    if mon["kind"] == "scpi":
        keys.append(mon["address"])
    elif mon["kind"] == "nidaqmx":
        keys += [f"daq:{mon['device']}/{mon['voltage_channel']}", f"daq:{mon['device']}/{mon['current_channel']}"]
    return [k for k in keys if k]


class Rig:
    def __init__(self, cfg: BenchConfig, operator: Operator | None = None, clock: Clock | None = None):
        self.cfg = cfg
        self.amplifier = TrekAmplifier(cfg.amplifier, cfg.limit_voltage)
        self.sim = None  # drivers.sim.bench.SimulatedBench on a simulated bench
        self.guard: Guard | None = None
        self.lock: RigLock | None = None
        self.armed = False
        if cfg.kind == "simulated":
            self.clock = clock or (VirtualClock() if cfg.clock == "virtual" else RealClock())
            from drivers.sim.bench import SimulatedBench

            self.sim = SimulatedBench(sim_settings(cfg, paced=cfg.clock == "real"), self.clock)
            address, port = self.sim.generator_address, self.sim.laser_port
            self.operator: Operator = operator or CallbackOperator(self.sim.move_laser)
        else:
            self.clock = clock or RealClock()
            address, port = cfg.source.get("address"), cfg.laser["port"]
            if operator is None:
                raise SafetyError("a hardware bench needs an operator to move the laser")
            self.operator = operator
        self.daq: DaqSource | None = None
        self.monitor_inputs: NidaqmxMonitors | ScpiMonitors | None = None
        try:
            if cfg.kind == "hardware":
                self.lock = RigLock(instrument_keys(cfg))  # before anything is opened: one run per rig
            mon = cfg.monitors
            if mon["kind"] == "nidaqmx":  # the amplifier's monitors on NI analog inputs (any bench)
                self.monitor_inputs = NidaqmxMonitors(mon["device"], mon["voltage_channel"], mon["current_channel"],
                                                      tuple(mon["range"]))
            elif mon["kind"] == "scpi":  # ... or scanned by a SCPI voltmeter
                self.monitor_inputs = ScpiMonitors(open_resource(mon["address"], mon.get("visa_library", "@py")),
                                                   mon["voltage_channel"], mon["current_channel"])
            if cfg.source["kind"] == "daq":
                rng = tuple(cfg.source["range"])
                if self.sim is not None:
                    from drivers.sim.daq_sim import SimulatedAo
                backend = (SimulatedAo(self.sim) if self.sim is not None
                           else NidaqmxAo(cfg.source["device"], cfg.source["channel"], rng,
                                          hardware_watchdog=cfg.source.get("hardware_watchdog")))
                self.daq, address = DaqSource(backend, rng), None
            else:
                self.generator = FunctionGenerator(open_resource(address, self._visa_library),
                                                   channel=int(cfg.source["channel"]))
            self.laser = KeyenceLKG(open_port(port, cfg.laser["baud"], parity=cfg.laser.get("parity", "none"),
                                              stopbits=cfg.laser.get("stopbits", 1)), unit=cfg.laser["unit"],
                                    low_latency=cfg.laser["low_latency"])
        except BaseException:
            self.close()
            raise
        self.address = address

    @property
    def identities(self) -> dict[str, str]:
        source = {"daq": self.daq.idn} if self.daq is not None else {"generator": self.generator.idn}
        return {**source,
                "amplifier": f"{self.cfg.amplifier.__class__.__name__}: gain {self.cfg.amplifier.gain:g} V/V, "
                             f"limit {self.cfg.limit_voltage:g} V (virtual instrument, no digital interface)",
                "laser": "Keyence LK-G3000 series on " + ("simulator pty" if self.sim else self.cfg.laser["port"]),
                "monitors": (self.monitor_inputs.identity if self.monitor_inputs is not None
                             else "simulated" if self.sim else "none")}

    @property
    def has_monitors(self) -> bool:
        return self.monitor_inputs is not None or self.sim is not None

    # ---- the dead-man's switch ----
    def heartbeat(self, grace: float = WAIT_GRACE) -> None:
        """The run is alive for ``grace`` more seconds; raises WatchdogLost if the watchdog is gone."""
        if self.guard is not None:
            self.guard.check()
            self.guard.alive(grace)
        if self.daq is not None:
            self.daq.pet()  # the DAQ's own watchdog timer, where the bench arms one

    def _watchdog_source(self) -> dict:
        src = self.cfg.source
        if self.daq is not None:
            return {"kind": "daq", "device": src["device"], "channel": src["channel"]}
        return {"kind": "generator", "address": self.address, "channel": int(src["channel"]),
                "visa_library": self._visa_library}

    @property
    def _visa_library(self) -> str:
        return str(self.cfg.source.get("visa_library", "@py"))

    # ---- arming and levels ----
    def arm(self, confirmed: bool, log_path: str | Path | None = None) -> None:
        """Verify the source (high-impedance load, limits) and allow energising. Hardware needs
        ``confirmed``, and a watchdog that has come up (its log goes to ``log_path``)."""
        if self.cfg.kind == "hardware" and not confirmed:
            raise SafetyError("real hardware is energised only after an explicit arming step (--arm)")
        if self.cfg.kind == "hardware":
            self.guard = Guard(self._watchdog_source(), log_path, pass_fds=self.lock.fds if self.lock else ())
        self.heartbeat(COMMAND_GRACE)
        lo, hi = self.amplifier.source_range
        if self.daq is not None:
            self.daq.prepare(lo, hi)
        else:
            self.generator.prepare(lo, hi)
        self.armed = True

    def _require_armed(self, grace: float = COMMAND_GRACE) -> None:
        self.heartbeat(grace)
        if not self.armed:
            raise SafetyError("the rig is not armed")

    def set_level(self, volts: float) -> None:
        self._require_armed()
        if self.daq is not None:
            self.daq.set_dc(self.amplifier.source_volts(volts))
            return
        self.generator.set_dc(self.amplifier.source_volts(volts))
        if not self.generator.output_is_on:  # off at the start, or switched off to change function
            self.generator.output(True)
        self.generator.check_errors(f"level {volts:g} V")

    def start_segment(self, seg: Segment) -> None:
        """Start a hardware-timed segment (waveform or sine); it ends at 0 V by itself."""
        self._require_armed()  # the driver switches the output off while it reconfigures
        if seg.kind not in ("waveform", "sine"):
            raise ValueError(seg.kind)
        if self.daq is not None:
            rate = seg.wave_rate if seg.kind == "waveform" else sine_rate(seg, None)
            self.daq.play(self.amplifier.source_volts(seg.render(rate)), rate)
            return
        if seg.kind == "waveform":
            self.generator.upload_arb("RUN", self.amplifier.source_volts(seg.wave), seg.wave_rate)
        elif seg.ramp > 0:  # a raised low level: one arbitrary waveform from 0 V back to 0 V
            rate = sine_rate(seg, ARB_MAX_POINTS)
            self.generator.upload_arb("RUN", self.amplifier.source_volts(seg.render(rate)), rate)
        else:
            rest, peak = self.amplifier.source_volts(seg.low), self.amplifier.source_volts(seg.high)
            self.generator.sine(seg.freq, min(rest, peak), max(rest, peak))
            # start and rest at the output's low level: the sine's minimum, or its maximum when inverting
            self.generator.burst(seg.cycles, phase_deg=-90.0 if peak >= rest else 90.0)
        self.generator.output(True)  # armed: the burst rests at its start level (0 V) until triggered
        self.generator.trigger()

    def check_source(self) -> None:
        """During a hardware-timed segment: the generator's error queue and link (raises on either)."""
        self._require_armed(READ_GRACE)
        if self.daq is None:
            self.generator.check_errors("while playing")

    def read(self) -> Reading:
        self.heartbeat(READ_GRACE)
        link_error = False
        try:
            laser = self.laser.read(1)
        except InstrumentLost:
            raise
        except InstrumentError:  # timeout or garbled reply: resynced; counts against the link streak
            laser, link_error = LaserReading(ReadingState.INVALID, None), True
        vm, im = self.read_monitors()
        return Reading(laser, vm, im, link_error)

    def read_monitors(self) -> tuple[float, float]:
        """(output V, current A) from the amplifier's monitors; NaN where the bench has none."""
        self.heartbeat(READ_GRACE)
        if self.monitor_inputs is not None:
            vm, im = self.monitor_inputs.read()
        elif self.sim is not None:
            vm, im = self.sim.monitors()
        else:
            return math.nan, math.nan
        return float(self.amplifier.output_from_monitor(vm)), float(self.amplifier.current_from_monitor(im))

    # ---- the safety guarantee ----
    def safe_state(self) -> list[str]:
        """Amplifier commanded to 0 V and source output off, from any state; never raises.

        A DAQ source has no output relay: its safe state is 0 V on the line, every task closed.
        """
        if self.daq is not None:
            failed = self.daq.safe_state()
        else:
            failed = self.generator.safe_state() if hasattr(self, "generator") else ["no generator"]
        if failed and hasattr(self, "generator"):  # the link dropped: try once more on a fresh connection
            try:
                fresh = FunctionGenerator(open_resource(self.address, self._visa_library),
                                          channel=int(self.cfg.source["channel"]))
                retry = fresh.safe_state()
                failed = [] if not retry else failed + [f"reconnected, still: {r}" for r in retry]
                if not retry:
                    self.generator = fresh
            except Exception as exc:  # noqa: BLE001
                failed.append(f"reconnect failed: {exc}")
        if self.sim is not None and self.daq is None:
            self.sim.daq_stop()  # a simulated acquisition DAQ's waveform (the DAQ source's truth stays)
        if self.guard is not None and not failed:
            self.guard.release()  # if we failed it stays armed, and retries when we exit
            self.guard = None
        return failed

    def close(self) -> None:
        gen = getattr(self, "generator", None)
        for closer in (getattr(getattr(self, "laser", None), "port", None), getattr(gen, "res", None),
                       getattr(self, "daq", None), getattr(self, "monitor_inputs", None), self.sim, self.lock):
            try:
                if closer is not None:
                    (closer.release if closer is self.lock else closer.close)()
            except Exception:  # noqa: BLE001
                pass


def sine_rate(seg: Segment, max_points: int | None) -> float:
    """Sample rate for a sine segment rendered as one waveform: 200 points a cycle (DAQ), or as many
    as ``max_points`` allow for the whole segment (a generator's arbitrary-waveform memory)."""
    if max_points is None:
        return min(100e3, 200.0 * seg.freq)
    return min(ARB_MAX_RATE, (max_points - 2) / seg.duration)
