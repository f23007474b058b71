"""Bench files (TOML, SI): the rig's instruments, limits and actuator, with clear errors by key."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.actuator import Actuator, ActuatorError, actuator_from_mapping, load_actuator
from drivers.sim.faults import Faults
from drivers.trek import TrekSpec
from protocols.plan import ARB_MAX_POINTS
from protocols.validate import BenchLimits

BENCHES = Path(__file__).parent / "benches"
DEFAULT_BENCH = BENCHES / "simulated.toml"
TREK_RATING = 10e3  # V: a Trek 10/40A is a 10 kV amplifier; no bench may claim more


class BenchError(ValueError):
    """A malformed bench file."""


@dataclass(frozen=True)
class BenchConfig:
    name: str
    kind: str  # "simulated" or "hardware"
    clock: str  # "virtual" or "real" (simulated only)
    amplifier: TrekSpec
    limit_voltage: float
    source: dict[str, Any]
    laser: dict[str, Any]
    monitors: dict[str, Any]
    actuator: Actuator
    sim: dict[str, Any] = field(default_factory=dict)
    faults: Faults = field(default_factory=Faults)
    text: str = ""
    path: str = ""

    @property
    def limits(self) -> BenchLimits:
        a = self.amplifier
        lo, hi = 0.0, self.limit_voltage / a.gain
        baud = self.laser.get("baud")
        return BenchLimits(
            limit_voltage=self.limit_voltage, gain=a.gain, source_range=(lo, hi) if a.polarity > 0 else (-hi, lo),
            slew_rate=a.slew_rate, dc_current=a.dc_current, peak_current=a.peak_current, rms_current=a.rms_current,
            source_load=str(self.source.get("load", "INF")), arb_supported=True,
            arb_max_points=None if self.source["kind"] == "daq" else ARB_MAX_POINTS,
            laser_rate=(0.8 * baud / 150.0) if baud else None, laser_full_scale=self.laser.get("full_scale"),
            actuator=self.actuator)


def _volt_range(t: dict, where: str, source: str) -> list[float]:
    """A DAQ line's [low, high] range in V (default ±10 V), finite and increasing."""
    rng = t.get("range", [-10.0, 10.0])
    if (not isinstance(rng, list) or len(rng) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float))
                                                           or not math.isfinite(x) for x in rng) or rng[0] >= rng[1]):
        raise BenchError(f"{source}: {where}.range: [low, high] in V, low < high, got {rng!r}")
    return [float(rng[0]), float(rng[1])]


def _daq_source(src: dict, kind: str, spec: TrekSpec, limit: float, source: str) -> None:
    """A DAQ analog output as the source: device and AO line, and an AO range that holds the
    source range (the limit over the gain) so no level the amplifier allows is clipped."""
    src.setdefault("channel", "ao0")
    if not isinstance(src["channel"], str) or not src["channel"].startswith("ao"):
        raise BenchError(f"{source}: source.channel: a DAQ analog output line such as \"ao0\", got {src['channel']!r}")
    if kind == "hardware" and not isinstance(src.get("device"), str):
        raise BenchError(f"{source}: source.device: the NI-DAQmx device name (e.g. \"Dev1\") is needed on a "
                         "hardware bench")
    rng = src["range"] = _volt_range(src, "source", source)
    need = limit / spec.gain
    lo, hi = (0.0, need) if spec.polarity > 0 else (-need, 0.0)
    if not (rng[0] <= lo and hi <= rng[1]):
        raise BenchError(f"{source}: source.range {rng} V does not hold the source range [{lo:g}, {hi:g}] V "
                         "(amplifier.limit_voltage / gain)")
    if "load" in src:
        raise BenchError(f"{source}: source.load: a DAQ output has no load setting (remove the key)")
    if "hardware_watchdog" in src:
        src["hardware_watchdog"] = _num(src, f"{source}: source", "hardware_watchdog", lo=0.05, hi=100.0)
    src["load"] = "INF"  # no 50 Ω setting to get wrong: the line drives the amplifier's input directly


def _num(t: dict, where: str, key: str, default=None, lo=None, hi=None, lo_open=False):
    if key not in t:
        if default is None:
            raise BenchError(f"{where}.{key}: missing")
        return default
    v = t[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise BenchError(f"{where}.{key}: expected a finite number, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise BenchError(f"{where}.{key}: must be {'>' if lo_open else '>='} {lo:g}, got {v!r}")
    if hi is not None and v > hi:
        raise BenchError(f"{where}.{key}: must be <= {hi:g}, got {v!r}")
    return float(v)


def bench_from_toml(text: str, source: str = "<bench>", base_dir: Path | None = None) -> BenchConfig:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BenchError(f"{source}: not valid TOML ({exc})") from None
    for k in doc:
        if k not in ("bench", "amplifier", "source", "laser", "monitors", "actuator", "sim"):
            raise BenchError(f"{source}: [{k}]: unknown table")
    b = doc.get("bench", {})
    kind = b.get("kind")
    if kind not in ("simulated", "hardware"):
        raise BenchError(f"{source}: bench.kind must be \"simulated\" or \"hardware\", got {kind!r}")
    clock = b.get("clock", "virtual")
    if clock not in ("virtual", "real"):
        raise BenchError(f"{source}: bench.clock must be \"virtual\" or \"real\", got {clock!r}")
    if kind == "hardware" and clock != "virtual" and "clock" in b and clock != "real":
        raise BenchError(f"{source}: a hardware bench runs on the real clock")
    amp = doc.get("amplifier", {})
    spec = TrekSpec(gain=_num(amp, "amplifier", "gain", 1000.0, lo=0, lo_open=True),
                    polarity=int(_num(amp, "amplifier", "polarity", 1.0)),
                    max_output=_num(amp, "amplifier", "max_output", 10e3, lo=0, lo_open=True, hi=TREK_RATING),
                    voltage_monitor=_num(amp, "amplifier", "voltage_monitor", 1000.0, lo=0, lo_open=True),
                    current_monitor=_num(amp, "amplifier", "current_monitor", 4e-3, lo=0, lo_open=True))
    if spec.polarity not in (1, -1):
        raise BenchError(f"{source}: amplifier.polarity must be 1 or -1")
    limit = _num(amp, "amplifier", "limit_voltage", lo=0, lo_open=True, hi=spec.max_output)
    src = dict(doc.get("source", {}))
    if src.get("kind", "generator") not in ("generator", "daq"):
        raise BenchError(f"{source}: source.kind must be \"generator\" or \"daq\"")
    src.setdefault("kind", "generator")
    if src["kind"] == "daq":
        _daq_source(src, kind, spec, limit, source)
    else:
        src.setdefault("channel", 1)
        src.setdefault("load", "INF")
    if kind == "hardware" and src["kind"] == "generator" and not isinstance(src.get("address"), str):
        raise BenchError(f"{source}: source.address: the generator's VISA address is needed on a hardware bench")
    laser = dict(doc.get("laser", {}))
    if "baud" in laser:
        laser["baud"] = int(_num(laser, "laser", "baud", lo=300, hi=1_000_000))
    laser.setdefault("baud", 115200)
    laser["unit"] = _num(laser, "laser", "unit", 1e-3, lo=0, lo_open=True)
    laser["full_scale"] = _num(laser, "laser", "full_scale", 0.04, lo=0, lo_open=True)
    if not isinstance(laser.setdefault("low_latency", False), bool):
        raise BenchError(f"{source}: laser.low_latency must be true or false")
    if laser.setdefault("surface", "active") not in ("active", "inactive"):
        raise BenchError(f"{source}: laser.surface must be \"active\" or \"inactive\"")
    if kind == "hardware" and not isinstance(laser.get("port"), str):
        raise BenchError(f"{source}: laser.port: the controller's serial port is needed on a hardware bench")
    act = doc.get("actuator")
    try:
        if isinstance(act, dict) and "file" in act:
            path = Path(act["file"])
            actuator = load_actuator(path if path.is_absolute() or base_dir is None else base_dir / path)
        elif isinstance(act, dict):
            actuator = actuator_from_mapping(act)
        else:
            raise BenchError(f"{source}: [actuator]: missing (preset = \"table1\", keys, or file = \"...\")")
    except ActuatorError as exc:
        raise BenchError(f"{source}: {exc}") from None
    sim = dict(doc.get("sim", {}))
    try:
        faults = Faults.from_mapping(sim.pop("faults", {}) or {})
    except ValueError as exc:
        raise BenchError(f"{source}: {exc}") from None
    monitors = dict(doc.get("monitors", {"kind": "none"}))
    monitors.setdefault("kind", "none")
    if monitors["kind"] not in ("none", "simulated", "nidaqmx", "scpi"):
        raise BenchError(f"{source}: monitors.kind = {monitors.get('kind')!r}: \"none\", \"nidaqmx\", \"scpi\" or "
                         "(on a simulated bench) \"simulated\"")
    if monitors["kind"] == "scpi":
        for key, default in (("address", None), ("voltage_channel", "101"), ("current_channel", "102")):
            monitors.setdefault(key, default)
            if not isinstance(monitors[key], str) or not monitors[key]:
                raise BenchError(f"{source}: monitors.{key}: a string is needed for SCPI monitors (the meter's VISA "
                                 "address, and its channels such as \"101\")")
        for key in monitors:
            if key not in ("kind", "address", "voltage_channel", "current_channel"):
                raise BenchError(f"{source}: monitors.{key}: unknown key for SCPI monitors")
    if monitors["kind"] == "nidaqmx":
        for key, default in (("device", None), ("voltage_channel", "ai0"), ("current_channel", "ai1")):
            monitors.setdefault(key, default)
            if not isinstance(monitors[key], str):
                raise BenchError(f"{source}: monitors.{key}: a string (e.g. \"Dev1\", \"ai0\") is needed for "
                                 "NI-DAQmx monitors")
        monitors["range"] = _volt_range(monitors, "monitors", source)
    if monitors.get("kind") == "simulated" and kind == "hardware":
        raise BenchError(f"{source}: monitors.kind = \"simulated\" on a hardware bench")
    return BenchConfig(name=str(b.get("name", "bench")), kind=kind, clock=clock if kind == "simulated" else "real",
                       amplifier=spec, limit_voltage=limit, source=src, laser=laser,
                       monitors=monitors, actuator=actuator, sim=sim,
                       faults=faults, text=text, path=source)


def load_bench(path: str | Path | None = None) -> BenchConfig:
    p = Path(path) if path is not None else DEFAULT_BENCH
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BenchError(f"{p}: cannot read ({exc})") from None
    return bench_from_toml(text, str(p), p.parent)
