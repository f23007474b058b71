"""The bench file's typed model (pydantic 2): every key known, typed, in range, in SI units.

Unknown keys are errors (``extra="forbid"``: ``gian = 2000`` must not run at the default gain),
values are strict (``"1500"`` is not a number, ``true`` is not 1), numbers are finite, and the
source and monitors are discriminated unions on ``kind``. :func:`problems` turns a validation error
into one line per problem, ``table.key: message``; lab.config adds the file name and the checks
that span tables.
"""

from __future__ import annotations

import os
from typing import Annotated, Any, ClassVar, Literal, Union

from pydantic import Field, ValidationError

from analysis.inputs import Finite, Name, NonNegative, Positive, Table, message
from drivers.daq_source import MAX_AO_RATE
from protocols.plan import ARB_MAX_POINTS
VoltRange = Annotated[list[Finite], Field(min_length=2, max_length=2)]  # [low, high] in V
TREK_RATING = 10e3  # V: a Trek 10/40A is a 10 kV amplifier; no bench may claim more


class BenchHead(Table):
    name: str = "bench"
    kind: Literal["simulated", "hardware"]
    clock: Literal["virtual", "real"] = "virtual"


# Amplifiers whose gain is fixed by their make: a bench naming one may not claim another gain (a wrong
# gain multiplies every level on the film). Trek 10/40A: 1000 V/V and 10 kV (instruments.md, from the
# 10/40A-HS datasheet text; the paper's "Model 10/40A, 1000x gain").
FIXED_GAIN = {"10/40A": (1000.0, 10e3)}


def fixed_gain(model: str | None) -> tuple[str, float, float] | None:
    """(model, gain V/V, rating V) for an amplifier model of fixed gain the text names, or None."""
    text = (model or "").upper().replace(" ", "")
    return next(((m, g, r) for m, (g, r) in FIXED_GAIN.items() if m in text), None)


class Amplifier(Table):
    model: str | None = None  # recorded; a known model (FIXED_GAIN) fixes the gain and the rating
    gain: Positive = 1000.0  # V/V
    polarity: Literal[1, -1] = 1
    max_output: Annotated[float, Field(gt=0, le=TREK_RATING, allow_inf_nan=False)] = TREK_RATING  # V
    limit_voltage: Positive  # V at the output; no command may exceed it
    voltage_monitor: Positive = 1000.0  # output V per monitor V
    current_monitor: Positive = 4e-3  # output A per monitor V


DEFAULT_MAX_UNATTENDED = 5.0  # s a dead host may leave a hardware generator energised, unless the bench says


class GeneratorSource(Table):
    kind: Literal["generator"] = "generator"
    address: Name | None = None  # VISA resource string (needed on hardware)
    channel: Annotated[int, Field(ge=1, le=2)] = 1
    load: str = "INF"  # must be high impedance; checked with the protocol, by name
    visa_library: Name = "@py"  # pyvisa backend: "@py" (pyvisa-py), "@ivi" (NI-VISA, Keysight IO), or a path
    # s: the longest the output may stay energised if the host dies. Every level is played as finite
    # pieces of this length that end at 0 V (re-armed by the run), and on a hardware bench no waveform
    # may last longer. A hardware bench that does not set it gets DEFAULT_MAX_UNATTENDED (an [enable]
    # line too, until a commissioning check confirms its wiring); a simulated one only if it sets it
    max_unattended: Annotated[float, Field(ge=0.5, le=600.0, allow_inf_nan=False)] | None = None
    arb_max_points: ClassVar[int | None] = ARB_MAX_POINTS  # one arbitrary waveform's memory

    def problems(self, amp: "Amplifier", hardware: bool) -> list[str]:
        """What the rest of the bench must give for this source."""
        if hardware and self.address is None:
            return ["source.address: the generator's VISA address is needed on a hardware bench"]
        return []

    def lock_keys(self) -> list[str]:
        return [self.address] if self.address else []

# s: the longest between two resets of a hardware watchdog by a healthy run: a clocked block (at most
# 0.1 s), an engine tick (0.05 s) and the reset's own rate limit (0.05 s)
HEARTBEAT_GAP = 0.2


class DaqSource(Table):
    kind: Literal["daq"]
    device: Name | None = None  # NI-DAQmx device (needed on hardware)
    channel: Annotated[str, Field(pattern=r"^ao\d+$")] = "ao0"
    range: VoltRange = [-10.0, 10.0]
    hardware_watchdog: Annotated[float, Field(ge=2.5 * HEARTBEAT_GAP, le=100.0)] | None = None  # s
    chassis: Name | None = None  # a CompactDAQ's chassis (the watchdog's device); `device` is the AO module
    arb_max_points: ClassVar[int | None] = None  # a DAQ streams: no waveform memory to fill

    def problems(self, amp: "Amplifier", hardware: bool) -> list[str]:
        out = []
        need = amp.limit_voltage / amp.gain
        lo, hi = (0.0, need) if amp.polarity > 0 else (-need, 0.0)
        rng = [float(x) for x in self.range]
        if not rng[0] < rng[1]:
            out.append(f"source.range: [low, high] in V, low < high, got {rng}")
        elif not (rng[0] <= lo and hi <= rng[1]):
            out.append(f"source.range {rng} V does not hold the source range [{lo:g}, {hi:g}] V "
                       "(amplifier.limit_voltage / gain)")
        if hardware and self.device is None:
            out.append("source.device: the NI-DAQmx device name (e.g. \"Dev1\") is needed on a hardware bench")
        if self.chassis is not None and self.hardware_watchdog is None:
            out.append("source.chassis: names the watchdog's device; without source.hardware_watchdog it is unused")
        return out

    def lock_keys(self) -> list[str]:
        return [f"daq:{self.device}/{self.channel}"] if self.device else []


class EnableLine(Table):
    """The amplifier's HV enable input, driven by a DAQ digital output under the device's hardware
    watchdog (drivers.enable_line): high only while the run pets the timer, so a dead, frozen or
    unpowered host disables HV within ``hardware_watchdog`` s. On a simulated bench the simulated
    amplifier has the same input."""

    kind: Literal["daq"] = "daq"
    device: Name | None = None  # NI-DAQmx device of the line (needed on hardware)
    line: Annotated[str, Field(pattern=r"^port\d+/line\d+$")] = "port0/line0"
    hardware_watchdog: Annotated[float, Field(ge=2.5 * HEARTBEAT_GAP, le=100.0)] = 0.5  # s
    chassis: Name | None = None  # a CompactDAQ's chassis (the watchdog's device); `device` is the DO module

    def problems(self, hardware: bool) -> list[str]:
        if hardware and self.device is None:
            return ["enable.device: the NI-DAQmx device of the enable line (e.g. \"Dev1\") is needed on hardware"]
        return []

    def lock_keys(self) -> list[str]:
        return [f"daq:{self.device}/{self.line}"] if self.device else []


class Laser(Table):
    port: Name | None = None  # serial device or pyserial URL (needed on hardware)
    baud: Annotated[int, Field(ge=300, le=1_000_000)] = 115200
    parity: Literal["none", "even", "odd"] = "none"
    stopbits: Literal[1, 2] = 1
    unit: Positive = 1e-3  # m per displayed unit
    full_scale: Positive = 0.04  # m
    surface: Literal["active", "inactive"] = "active"
    low_latency: bool = False


class Monitors(Table):
    """Where the amplifier's voltage and current monitors are read (a union member per kind)."""

    def problems(self, hardware: bool) -> list[str]:
        rng = getattr(self, "range", None)
        if rng is not None and not rng[0] < rng[1]:
            return [f"monitors.range: [low, high] in V, low < high, got {[float(x) for x in rng]}"]
        return []

    def lock_keys(self) -> list[str]:
        return []


class NoMonitors(Monitors):
    kind: Literal["none"]


class SimulatedMonitors(Monitors):
    kind: Literal["simulated"]

    def problems(self, hardware: bool) -> list[str]:
        return ["monitors.kind = \"simulated\" on a hardware bench"] if hardware else []


class NidaqmxMonitors(Monitors):
    kind: Literal["nidaqmx"]
    device: Name
    voltage_channel: Name = "ai0"
    current_channel: Name = "ai1"
    range: VoltRange = [-10.0, 10.0]

    def lock_keys(self) -> list[str]:
        return [f"daq:{self.device}/{self.voltage_channel}", f"daq:{self.device}/{self.current_channel}"]


MeterChannel = Annotated[str, Field(pattern=r"^[0-9]{3,4}$")]  # slot and channel, e.g. "101"


class ScpiMonitors(Monitors):
    kind: Literal["scpi"]
    address: Name
    voltage_channel: MeterChannel = "101"
    current_channel: MeterChannel = "102"
    visa_library: Name = "@py"

    def problems(self, hardware: bool) -> list[str]:
        same = self.voltage_channel == self.current_channel
        return [f"monitors.current_channel: {self.current_channel} is also the voltage channel"] if same else []

    def lock_keys(self) -> list[str]:
        return [self.address]


class DaqAcquisition(Table):
    """``[acquisition] kind = "daq"``: the amplifier's monitors and the LK-G3000's analog output on
    one hardware-clocked NI-DAQmx AI task (replaces ``[monitors]``). With a DAQ source the AO
    waveform shares the AI sample clock and starts on the AI start trigger; with a generator the
    AI task runs alone and each command is timed by the device's sample count."""

    kind: Literal["daq"]
    device: Name | None = None  # NI-DAQmx device (needed on hardware; the source's device)
    rate: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)]  # S/s per channel
    voltage_channel: Name = "ai0"
    current_channel: Name = "ai1"
    laser_channel: Name = "ai2"
    range: VoltRange = [-10.0, 10.0]  # V, the AI range
    laser_scale: Positive  # m per V of the controller's analog output (its analog-output setting)
    laser_offset: Finite = 0.0  # m at 0 V
    laser_valid: VoltRange = [-9.99, 9.99]  # V: at or beyond, the output is at a rail (over range or alarm)
    block: Annotated[float, Field(ge=0.001, le=0.1, allow_inf_nan=False)] = 0.02  # s read at a time
    serial_check: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)] = 0.5  # s between serial cross-check
    # readings of the LK-G (0: none); they never stop a run: the analog reading is the measurement

    def problems(self, monitors: str, source: str, hardware: bool) -> list[str]:
        out = []
        if monitors != "none":
            out.append("[monitors]: give [acquisition] or [monitors], not both (the DAQ reads the monitors)")
        if hardware and self.device is None:
            out.append("acquisition.device: the NI-DAQmx device name is needed on a hardware bench")
        if source == "daq" and self.rate > MAX_AO_RATE:
            out.append(f"acquisition.rate: {self.rate:g} S/s is above what one AO line plays ({MAX_AO_RATE:g} S/s), "
                       "and with a DAQ source the AO shares the sample clock")
        for key in ("range", "laser_valid"):
            r = getattr(self, key)
            if not r[0] < r[1]:
                out.append(f"acquisition.{key}: [low, high] in V, low < high, got {[float(x) for x in r]}")
        return out

    def lock_keys(self) -> list[str]:
        return [f"daq:{self.device}/{ch}" for ch in (self.voltage_channel, self.current_channel, self.laser_channel)
                if self.device]


class Specimen(Table):
    """``[specimen]``: what was measured on this actuator, beside the model's inputs."""

    active_length: Positive | None = None  # m, measured (e.g. with calipers) at 0 V
    active_length_sigma: Annotated[float, Field(gt=0, le=0.01, allow_inf_nan=False)] = 0.5e-3  # m, its 1σ


class Meta(Table):
    """``[meta]``: who and what a run is about, stored with every run of this bench (the command line's
    --sample, --operator, --note and --tag override or add to it)."""

    sample: Annotated[str, Field(max_length=200)] = ""  # the specimen's id, e.g. "S-17"
    operator: Annotated[str, Field(max_length=200)] = ""
    note: Annotated[str, Field(max_length=10_000)] = ""
    tags: list[Annotated[str, Field(min_length=1, max_length=100)]] = Field(default_factory=list)


class Sim(Table):
    """The simulated physics ([sim]); its faults ([sim.faults]) are drivers.sim.faults.Faults."""

    seed: Annotated[int, Field(ge=0)] = 0
    scene: Literal["bending", "crawler"] = "bending"
    lag_time: Positive = 0.02  # s
    leak_resistance: Positive = 1e11  # Ω
    breakdown_spread: NonNegative = 0.03
    laser_offset: Finite = 0.5e-3  # m
    laser_noise: NonNegative = 0.5e-6  # m rms
    monitor_noise: NonNegative = 1e-4  # V rms
    spot_error: Annotated[float, Field(ge=0, le=0.01, allow_inf_nan=False)] = 0.0  # m rms: the operator's placement
    truth: dict[str, Any] = Field(default_factory=dict)  # [sim.truth]: the simulated world's actuator (see config)
    monitor_bandwidth: Positive | None = None  # Hz: the monitors' bandwidth as the simulated DAQ samples them
    laser_transport: Literal["pty", "socket"] = "pty" if os.name == "posix" else "socket"  # the LK-G link
    laser_analog_scale: Positive | None = None  # m/V the simulated controller's analog output really has
    # (None: what [acquisition] laser_scale says), so a mis-set scale can be rehearsed
    faults: dict[str, Any] = Field(default_factory=dict)


class Bench(Table):
    bench: BenchHead
    amplifier: Amplifier
    source: Annotated[Union[GeneratorSource, DaqSource], Field(discriminator="kind")] = GeneratorSource()
    laser: Laser = Laser()
    monitors: Annotated[Union[NoMonitors, SimulatedMonitors, NidaqmxMonitors, ScpiMonitors],
                        Field(discriminator="kind")] = NoMonitors(kind="none")
    acquisition: DaqAcquisition | None = None
    enable: EnableLine | None = None
    specimen: Specimen = Specimen()
    meta: Meta = Meta()
    actuator: dict[str, Any]  # analysis.actuator validates it (its own keys, ranges, consistency)
    sim: Sim | None = None


def with_default_kinds(doc: dict) -> dict:
    """``kind`` may be left out of [source] (a generator) and [monitors] (none)."""
    doc = dict(doc)
    for table, default in (("source", "generator"), ("monitors", "none")):
        if isinstance(doc.get(table), dict) and "kind" not in doc[table]:
            doc[table] = {"kind": default, **doc[table]}
    return doc


HINTS = {  # (table, kind or None, key): what the key must be, in the lab's words
    ("source", "daq", "channel"): 'a DAQ analog output line such as "ao0"',
    ("source", "daq", "load"): "a DAQ output has no load setting (remove the key)",
    ("source", "generator", "channel"): "the generator's output channel, 1 or 2",
    ("laser", None, "low_latency"): "laser.low_latency must be true or false",
    ("amplifier", None, "polarity"): "1 (non-inverting) or -1 (inverting)",
}


def problems(exc: ValidationError) -> list[str]:
    """One line per problem: ``table.key: message`` (the union's tag left out of the path)."""
    out = []
    for e in exc.errors():
        loc = [str(p) for p in e["loc"]]
        tag = None
        if len(loc) >= 2 and loc[0] in ("source", "monitors"):
            tag = loc.pop(1)  # the discriminator's tag: "source.generator.adress" -> "source.adress"
        where = ".".join(loc) or "(file)"
        hint = HINTS.get((loc[0], tag, loc[-1])) if len(loc) == 2 else None
        if hint:
            msg = f"{hint} (got {e.get('input')!r})" if e["type"] != "extra_forbidden" else hint
        elif e["type"] == "extra_forbidden":
            msg = "unknown key" + _known(loc)
        elif e["type"] == "union_tag_invalid":
            where += ".kind"
            msg = f"{e.get('input', {}).get('kind')!r} is not one of {e['ctx']['expected_tags']}"
        else:
            msg = message(e)
        out.append(f"{where}: {msg}")
    return out


def _known(loc: list[str]) -> str:
    models = {"bench": BenchHead, "amplifier": Amplifier, "laser": Laser, "sim": Sim, "acquisition": DaqAcquisition}
    if len(loc) == 1:
        return f" (known tables: {', '.join(Bench.model_fields)})"
    m = models.get(loc[0])
    return f" (known: {', '.join(m.model_fields)})" if m is not None and len(loc) == 2 else ""
