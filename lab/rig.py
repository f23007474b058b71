"""The instruments of one bench, opened, and the one place that makes the bench safe.

The rig translates the plan's voltages (V at the amplifier output) through the Trek virtual
instrument into source volts, so no command can exceed the configured limit, and it owns
``safe_state``: amplifier commanded to 0 V and the source output off, from any state. The source
is a function generator or a DAQ analog output (bench file ``source.kind``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from drivers.clock import Clock, RealClock, VirtualClock
from drivers.daq_source import DaqSource, NidaqmxAo, NidaqmxMonitors
from drivers.errors import InstrumentError, InstrumentLost, SafetyError
from drivers.function_generator import FunctionGenerator
from drivers.keyence_lkg import KeyenceLKG, LaserReading, ReadingState
from drivers.serial_ports import open_port
from drivers.sim.bench import SimSettings, SimulatedBench
from drivers.sim.daq_sim import SimulatedAo
from drivers.trek import TrekAmplifier
from drivers.visa import open_resource
from protocols.plan import Segment

from . import watchdog
from .config import BenchConfig

Operator = Callable[[float], None]  # move the laser spot to this distance (m) and return when done


@dataclass
class Reading:
    laser: LaserReading
    voltage_monitor: float  # V at the output (from the monitor), NaN if not measured
    current_monitor: float  # A, NaN if not measured


class Rig:
    def __init__(self, cfg: BenchConfig, operator: Operator | None = None, clock: Clock | None = None):
        self.cfg = cfg
        self.amplifier = TrekAmplifier(cfg.amplifier, cfg.limit_voltage)
        self.sim: SimulatedBench | None = None
        self._watchdog = None
        self.armed = False
        if cfg.kind == "simulated":
            self.clock = clock or (VirtualClock() if cfg.clock == "virtual" else RealClock())
            settings = SimSettings(actuator=cfg.actuator, amplifier=cfg.amplifier, faults=cfg.faults,
                                   laser_surface=cfg.laser["surface"], laser_full_scale=cfg.laser["full_scale"],
                                   laser_baud=cfg.laser.get("baud") if cfg.clock == "real" else None,
                                   **{k: v for k, v in cfg.sim.items() if k in SimSettings.__dataclass_fields__})
            self.sim = SimulatedBench(settings, self.clock)
            address, port = self.sim.generator_address, self.sim.laser_port
            self.operator = operator or self.sim.move_laser
        else:
            self.clock = clock or RealClock()
            address, port = cfg.source.get("address"), cfg.laser["port"]
            if operator is None:
                raise SafetyError("a hardware bench needs an operator to move the laser")
            self.operator = operator
        self.daq: DaqSource | None = None
        self.monitor_inputs: NidaqmxMonitors | None = None
        try:
            mon = cfg.monitors
            if mon["kind"] == "nidaqmx":  # the amplifier's monitors on NI analog inputs (any bench)
                self.monitor_inputs = NidaqmxMonitors(mon["device"], mon["voltage_channel"], mon["current_channel"],
                                                      tuple(mon["range"]))
            if cfg.source["kind"] == "daq":
                rng = tuple(cfg.source["range"])
                backend = (SimulatedAo(self.sim) if self.sim is not None
                           else NidaqmxAo(cfg.source["device"], cfg.source["channel"], rng))
                self.daq, address = DaqSource(backend, rng), None
            else:
                self.generator = FunctionGenerator(open_resource(address), channel=int(cfg.source["channel"]))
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

    # ---- arming and levels ----
    def arm(self, confirmed: bool) -> None:
        """Verify the source (high-impedance load, limits) and allow energising. Hardware needs ``confirmed``."""
        if self.cfg.kind == "hardware" and not confirmed:
            raise SafetyError("real hardware is energised only after an explicit arming step (--arm)")
        lo, hi = self.amplifier.source_range
        if self.daq is not None:
            self.daq.prepare(lo, hi)
        else:
            self.generator.prepare(lo, hi)
        if self.cfg.kind == "hardware":
            src = self.cfg.source
            self._watchdog = (watchdog.spawn_daq(src["device"], src["channel"]) if self.daq is not None
                              else watchdog.spawn(self.address, int(src["channel"])))
        self.armed = True

    def _require_armed(self) -> None:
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
        """Start a hardware-timed segment (waveform or sine burst); it ends at its start level by itself."""
        self._require_armed()  # the driver switches the output off while it reconfigures
        if self.daq is not None:
            if seg.kind == "waveform":
                self.daq.play(self.amplifier.source_volts(seg.wave), seg.wave_rate)
            elif seg.kind == "sine":
                self.daq.sine(seg.freq, self.amplifier.source_volts(seg.low), self.amplifier.source_volts(seg.high),
                              seg.cycles)
            else:
                raise ValueError(seg.kind)
            return
        if seg.kind == "waveform":
            self.generator.upload_arb("RUN", self.amplifier.source_volts(seg.wave), seg.wave_rate)
        elif seg.kind == "sine":
            lo, hi = self.amplifier.source_volts(seg.low), self.amplifier.source_volts(seg.high)
            self.generator.sine(seg.freq, lo, hi)
            self.generator.burst(seg.cycles, phase_deg=-90.0)
        else:
            raise ValueError(seg.kind)
        self.generator.output(True)  # armed: the burst rests at its start level (0 V) until triggered
        self.generator.trigger()

    def read(self) -> Reading:
        try:
            laser = self.laser.read(1)
        except InstrumentLost:
            raise
        except InstrumentError:  # timeout or garbled reply: resynced; counts as an invalid reading
            laser = LaserReading(ReadingState.INVALID, None)
        if self.monitor_inputs is not None:
            vm, im = self.monitor_inputs.read()
        elif self.sim is not None:
            vm, im = self.sim.monitors()
        else:
            return Reading(laser, math.nan, math.nan)
        return Reading(laser, float(self.amplifier.output_from_monitor(vm)), float(self.amplifier.current_from_monitor(im)))

    def move_laser(self, distance: float) -> None:
        self.operator(distance)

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
                fresh = FunctionGenerator(open_resource(self.address), channel=int(self.cfg.source["channel"]))
                retry = fresh.safe_state()
                failed = [] if not retry else failed + [f"reconnected, still: {r}" for r in retry]
                if not retry:
                    self.generator = fresh
            except Exception as exc:  # noqa: BLE001
                failed.append(f"reconnect failed: {exc}")
        if self.sim is not None and self.daq is None:
            self.sim.daq_stop()  # a simulated acquisition DAQ's waveform (the DAQ source's truth stays)
        if self._watchdog is not None and not failed:
            watchdog.release(self._watchdog)  # if we failed it stays armed and retries when we exit
            self._watchdog = None
        return failed

    def close(self) -> None:
        gen = getattr(self, "generator", None)
        for closer in (getattr(getattr(self, "laser", None), "port", None), getattr(gen, "res", None),
                       getattr(self, "daq", None), getattr(self, "monitor_inputs", None), self.sim):
            try:
                if closer is not None:
                    closer.close()
            except Exception:  # noqa: BLE001
                pass
