"""The instruments of one bench, opened, and the one place that makes the bench safe.

The rig translates the plan's voltages (V at the amplifier output) through the Trek virtual
instrument into source volts, so no command can exceed the configured limit, and it owns
``safe_state``: amplifier commanded to 0 V and the source output off, from any state. The source
is a function generator or a DAQ analog output (bench file ``source.kind``).

The source is resolved once (lab.sources.open_source); nothing here asks which kind it is.
On a hardware bench the rig also holds the dead-man's switch: an exclusive lock on every
instrument it opens (one run per rig, :mod:`lab.locks`) and, once armed, the watchdog
(:mod:`lab.guard`). Every command first checks the watchdog's latch and tells it the run is alive.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drivers.clock import Clock, RealClock, VirtualClock
from drivers.daq import NidaqmxBackend
from drivers.daq_source import NidaqmxMonitors
from drivers.enable_line import EnableLine, NidaqmxEnable
from drivers.errors import InstrumentError, InstrumentLost, SafetyError
from drivers.keyence_lkg import KeyenceLKG, LaserReading, ReadingState
from drivers.scpi_meter import ScpiMonitors
from drivers.serial_ports import open_port
from drivers.trek import TrekAmplifier
from drivers.visa import open_resource
from protocols.plan import Segment

from .acquisition import ClockedAcquisition
from .config import BenchConfig
from .guard import Guard
from .locks import RigLock, identity_key
from .operator import CallbackOperator, Operator
from .reading import READ_GRACE, Reading
from .sources import Source, open_source

COMMAND_GRACE = 5.0  # s a source command may take (a VISA timeout is 2 s) before the heartbeat stops
WAIT_GRACE = 0.3  # s between the engine's own ticks while it waits
SAFE_STATE_GRACE = 15.0  # s the run's own safe state may take (commands, and a reconnect at 2 s timeouts)


def sim_settings(cfg: BenchConfig, paced: bool):
    """The simulated physics a simulated bench file describes (``paced``: the laser link at its baud rate)."""
    from drivers.sim.bench import SimSettings  # simulators are imported only for a simulated bench

    return SimSettings(actuator=cfg.sim.get("truth_actuator") or cfg.actuator, amplifier=cfg.amplifier,
                       faults=cfg.faults,
                       laser_surface=cfg.laser["surface"], laser_full_scale=cfg.laser["full_scale"],
                       laser_baud=cfg.laser.get("baud") if paced else None,
                       **{k: v for k, v in cfg.sim.items() if k in SimSettings.__dataclass_fields__})


class Rig:
    def __init__(self, cfg: BenchConfig, operator: Operator | None = None, clock: Clock | None = None):
        self.cfg = cfg
        self.amplifier = TrekAmplifier(cfg.amplifier, cfg.limit_voltage)
        self.sim = None  # drivers.sim.bench.SimulatedBench on a simulated bench
        self.guard: Guard | None = None
        self.lock: RigLock | None = None
        self.source: Source | None = None
        self.enable: EnableLine | None = None  # the amplifier's HV enable (drivers.enable_line), where wired
        self.armed = False
        if cfg.kind == "simulated":
            from drivers.sim.bench import SimulatedBench  # simulators only for a simulated bench

            self.clock = clock or (VirtualClock() if cfg.clock == "virtual" else RealClock())
            self.sim = SimulatedBench(sim_settings(cfg, paced=cfg.clock == "real"), self.clock)
            port = self.sim.laser_port
            self.operator: Operator = operator or CallbackOperator(self.sim.move_laser)
        else:
            self.clock = clock or RealClock()
            port = cfg.laser["port"]
            if operator is None:
                raise SafetyError("a hardware bench needs an operator to move the laser")
            self.operator = operator
        self.monitor_inputs: NidaqmxMonitors | ScpiMonitors | None = None
        self.acquisition: ClockedAcquisition | None = None
        self._idle_read: int | None = None  # samples read while the AI task runs alone (None: it does not)
        try:
            if cfg.kind == "hardware":
                self.lock = RigLock(list(cfg.instruments))  # before anything is opened: one run per rig
            mon = cfg.monitors
            if mon["kind"] == "nidaqmx":  # the amplifier's monitors on NI analog inputs (any bench)
                self.monitor_inputs = NidaqmxMonitors(mon["device"], mon["voltage_channel"], mon["current_channel"],
                                                      tuple(mon["range"]))
            elif mon["kind"] == "scpi":  # ... or scanned by a SCPI voltmeter
                self.monitor_inputs = ScpiMonitors(open_resource(mon["address"], mon.get("visa_library", "@py")),
                                                   mon["voltage_channel"], mon["current_channel"])
            self.source = open_source(cfg, self.sim, self.clock)
            if self.lock is not None and (unit := identity_key(self.source.identity)):
                self.lock.add(unit)  # the same unit on another address (VXI-11, HiSLIP, USB) is refused
            self.enable = self._open_enable(cfg) if cfg.enable else None  # low until armed
            self.acquisition = self._open_acquisition(cfg) if cfg.acquisition else None
            self.laser = KeyenceLKG(open_port(port, cfg.laser["baud"], parity=cfg.laser.get("parity", "none"),
                                              stopbits=cfg.laser.get("stopbits", 1)), unit=cfg.laser["unit"],
                                    low_latency=cfg.laser["low_latency"])
        except BaseException:
            self.close()
            raise

    def _open_enable(self, cfg: BenchConfig) -> EnableLine:
        e = cfg.enable
        if self.sim is not None:
            return self.sim.add_enable_line(e["hardware_watchdog"])
        return NidaqmxEnable(e["device"], e["line"], e["hardware_watchdog"], e.get("chassis"))

    def _open_acquisition(self, cfg: BenchConfig) -> ClockedAcquisition:
        """The clocked AO + AI tasks of ``[acquisition]`` (the DAQ source's device and line)."""
        a, src = cfg.acquisition, cfg.source
        if self.sim is not None:
            from drivers.sim.daq_sim import SimulatedDaq

            backend = SimulatedDaq(self.sim, {a["voltage_channel"]: "voltage_monitor",
                                              a["current_channel"]: "current_monitor",
                                              a["laser_channel"]: "laser_analog"},
                                   laser_scale=cfg.sim.get("laser_analog_scale") or a["laser_scale"],
                                   laser_offset=a["laser_offset"], ai_range=a["range"])
        else:
            backend = NidaqmxBackend(a["device"] or src["device"])
        on_clock = src["kind"] == "daq"  # the AO line shares the AI clock; any other source is commanded
        return ClockedAcquisition(backend, a, src["channel"] if on_clock else None,
                                  tuple(src["range"]) if on_clock else (0.0, 0.0),
                                  self.amplifier.output_from_monitor, self.amplifier.current_from_monitor)

    @property
    def source_on_daq_clock(self) -> bool:
        """The source's waveforms play on the acquisition's sample clock (a DAQ line of its device)."""
        return self.acquisition is not None and self.acquisition.ao_channel is not None

    @property
    def identities(self) -> dict[str, str]:
        return {self.source.kind: self.source.identity,
                "amplifier": f"{self.cfg.amplifier.__class__.__name__}: gain {self.cfg.amplifier.gain:g} V/V, "
                             f"limit {self.cfg.limit_voltage:g} V (virtual instrument, no digital interface)",
                "laser": "Keyence LK-G3000 series on " + ("simulator " + self.sim.laser.transport if self.sim
                                                          else self.cfg.laser["port"]),
                "monitors": (self.acquisition.identity if self.acquisition is not None
                             else self.monitor_inputs.identity if self.monitor_inputs is not None
                             else "simulated" if self.sim else "none")}

    @property
    def has_monitors(self) -> bool:
        """Monitors readable on demand (between samples). On a clocked bench they are in the blocks,
        and readable so only while :meth:`watch_idle` runs the AI task alone (operator prompts)."""
        if self.acquisition is not None:
            return self._idle_read is not None
        return self.monitor_inputs is not None or self.sim is not None

    def watch_idle(self, on: bool) -> None:
        """A clocked bench between stretches (an operator prompt, the line at 0 V): the AI task runs
        alone so that the monitors stay watched; its samples are read and judged, not recorded."""
        acq = self.acquisition
        if acq is None or on == (self._idle_read is not None):
            return
        if on:
            if acq.ao_channel is None:
                self.load_clocked(None)  # configures the AI task alone
            elif not acq.configured:
                self.source.release()  # the line rests at 0 V; the clocked pair takes it
                acq.configure()
            acq.backend.start()
            self._idle_read = 0
        else:
            self._idle_read = None
            acq.backend.stop()

    # ---- the dead-man's switch ----
    def heartbeat(self, grace: float = WAIT_GRACE) -> None:
        """The run is alive for ``grace`` more seconds; raises WatchdogLost if the watchdog is gone."""
        if self.guard is not None:
            self.guard.check()
            self.guard.alive(grace)
        if self.source is not None:
            self.source.pet()
        if self.enable is not None:
            self.enable.pet()

    def next_deadline(self) -> float | None:
        """Clock time by which the run must tick again for the source (a piece to re-arm), or None."""
        return self.source.next_deadline() if self.source is not None else None

    def level_fraction(self) -> float:
        """The fraction of a level the source commands now (below 1 on the edges of a level's piece)."""
        return self.source.fraction() if self.source is not None else 1.0

    def source_changed_at(self) -> float:
        """Clock time the source last changed the output by itself (a piece re-armed), or -inf."""
        return self.source.changed_at() if self.source is not None else -math.inf

    # ---- arming and levels ----
    def cannot_play(self, plan: list[Segment]) -> list[str]:
        """What in ``plan`` the opened source cannot play: its model is known only once it answers."""
        return self.source.cannot_play(plan) if self.source is not None else []

    def arm(self, confirmed: bool, log_path: str | Path | None = None, ending_path: str | Path | None = None) -> None:
        """Verify the source (high-impedance load, limits) and allow energising. Hardware needs
        ``confirmed``, and a watchdog that has come up (its log goes to ``log_path``; the ending of a
        run it has to end, to ``ending_path``)."""
        if self.cfg.kind == "hardware" and not confirmed:
            raise SafetyError("real hardware is energised only after an explicit arming step (--arm)")
        if self.cfg.kind == "hardware":
            spec = self.source.watchdog_spec()
            if self.enable is not None:  # the watchdog disables HV too, on a fresh task
                spec = {**spec, "enable": {"device": self.cfg.enable["device"], "line": self.cfg.enable["line"]}}
            self.guard = Guard(spec, log_path, pass_fds=self.lock.fds if self.lock else (), ending_path=ending_path)
        self.heartbeat(COMMAND_GRACE)
        self.source.prepare(*self.amplifier.source_range)
        if self.enable is not None:  # the source at 0 V first: enabling HV then energises nothing
            self.enable.arm()
        self.armed = True

    def _require_armed(self, grace: float = COMMAND_GRACE) -> None:
        self.heartbeat(grace)
        if not self.armed:
            raise SafetyError("the rig is not armed")

    def set_level(self, volts: float) -> None:
        self._require_armed()
        self.source.set_level(self.amplifier.source_volts(volts), f"level {volts:g} V")

    def start_segment(self, seg: Segment) -> None:
        """Start a hardware-timed segment (waveform or sine); it ends at 0 V by itself."""
        self._require_armed()
        if seg.kind not in ("waveform", "sine"):
            raise ValueError(seg.kind)
        self.source.play(seg, self.amplifier.source_volts)

    # ---- hardware-clocked stretches (lab.acquisition) ----
    def load_clocked(self, command: np.ndarray | None) -> None:
        """Load one stretch's waveform (V at the output) on the DAQ's clocked AO task; refuses any
        sample beyond the configured limit (the Trek virtual instrument converts and checks).
        ``None``: the source is commanded in software and the AI task runs alone."""
        self._require_armed()
        acq = self.acquisition
        if command is None:  # a source commanded in software: the AI task alone
            if acq.ao_channel is not None:
                raise SafetyError("a DAQ source plays its stretch as a waveform")
            if not acq.configured:
                acq.configure()
            return
        src = np.asarray(self.amplifier.source_volts(np.asarray(command, float)), float)
        if not acq.configured:
            self.source.release()  # the on-demand task gives the line to the clocked pair
            acq.configure()
        acq.backend.write_ao(src)

    def start_clocked(self) -> None:
        self._require_armed()
        self.acquisition.backend.start()

    def stop_clocked(self) -> None:
        self.heartbeat(READ_GRACE)
        self.acquisition.backend.stop()

    def check_source(self) -> None:
        """During a hardware-timed segment: the source's errors and link (raises on either)."""
        self._require_armed(COMMAND_GRACE)  # an error-queue drain: several queries
        self.source.check()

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
        if self._idle_read is not None:  # the AI task alone: every sample since the last read is looked at
            acq = self.acquisition
            n = max(1, min(int(acq.backend.acquired) - self._idle_read, acq.block * 10))
            b = acq.read(n)
            self._idle_read += n
            k = int(np.argmax(np.abs(b.current)))  # the worst current since the last look, the latest voltage
            return float(b.voltage[-1]), float(b.current[k])
        if self.monitor_inputs is not None:
            vm, im = self.monitor_inputs.read()
        elif self.sim is not None:
            vm, im = self.sim.monitors()
        else:
            return math.nan, math.nan
        return float(self.amplifier.output_from_monitor(vm)), float(self.amplifier.current_from_monitor(im))

    # ---- the safety guarantee ----
    def safe_state(self) -> list[str]:
        """Amplifier commanded to 0 V and source output off, from any state; never raises."""
        if self.guard is not None:  # a slow safe state (a reconnect) must not look like a hung run
            self.guard.alive(SAFE_STATE_GRACE)
        failed = self.acquisition.safe_state() if self.acquisition is not None else []  # its tasks first
        if self.enable is not None:  # HV off first: it needs no instrument but the DAQ to answer
            try:
                failed += self.enable.disable()
            except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
                failed.append(f"HV enable: {exc}")
        try:
            failed += self.source.safe_state() if self.source is not None else ["no source was opened"]
        except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
            failed.append(f"source safe state: {exc}")
        if self.guard is not None and not failed:
            self.guard.release()  # if we failed it stays armed, and retries when we exit
            self.guard = None
        return failed

    def close(self) -> None:
        acq = getattr(self, "acquisition", None)
        for closer in (getattr(self, "enable", None), getattr(getattr(self, "laser", None), "port", None),
                       acq.backend if acq else None, self.source, getattr(self, "monitor_inputs", None), self.sim):
            try:
                if closer is not None:
                    closer.close()
            except Exception:  # noqa: BLE001
                pass
        if self.lock is not None:
            self.lock.release()
