"""Everything a run file says about its run besides the samples, assembled in one place.

``lab run``, the Python API and the tests all build a run's metadata here, so every file that
the recorder writes can be read back by `lab report`, `lab fit` and `lab inspect` without
re-parsing the protocol or the bench file.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from importlib import metadata

import numpy as np

from protocols.plan import Segment

from .config import BenchConfig
from .schema import SEGMENTS

PACKAGES = ("numpy", "scipy", "h5py", "numba", "pyvisa", "pyvisa-py", "pyserial", "pydantic", "nidaqmx", "mpmath")

UNITS = {
    "amplifier.gain": "V/V", "amplifier.max_output": "V", "amplifier.dc_current": "A", "amplifier.peak_current": "A",
    "amplifier.rms_current": "A", "amplifier.slew_rate": "V/s", "amplifier.input_range": "V",
    "amplifier.voltage_monitor": "V/V (output per monitor volt)", "amplifier.current_monitor": "A/V",
    "limit_voltage": "V", "source.range": "V", "source.hardware_watchdog": "s", "enable.hardware_watchdog": "s", "laser.unit": "m",
    "laser.full_scale": "m", "laser.baud": "bit/s", "monitors.range": "V", "sim.lag_time": "s",
    "acquisition.rate": "S/s", "acquisition.range": "V", "acquisition.laser_scale": "m/V",
    "acquisition.laser_offset": "m", "acquisition.laser_valid": "V", "acquisition.block": "s", "acquisition.serial_check": "s",
    "sim.leak_resistance": "ohm", "sim.laser_offset": "m", "sim.laser_noise": "m", "sim.monitor_noise": "V",
    "specimen.active_length": "m", "specimen.active_length_sigma": "m", "sim.laser_analog_scale": "m/V", "sim.spot_error": "m", "sim.monitor_bandwidth": "Hz",
}


def package_versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def resolved_bench(cfg: BenchConfig) -> dict:
    """The bench as the run used it (defaults filled in), with units; JSON-able."""
    act = {k: v for k, v in asdict(cfg.actuator).items() if v is not None}
    return {"name": cfg.name, "kind": cfg.kind, "clock": cfg.clock, "amplifier": asdict(cfg.amplifier),
            "limit_voltage": cfg.limit_voltage, "source": dict(cfg.source), "laser": dict(cfg.laser),
            "monitors": dict(cfg.monitors), "specimen": dict(cfg.specimen), "acquisition": dict(cfg.acquisition) if cfg.acquisition else None,
            "enable": dict(cfg.enable) if cfg.enable else None,
            "sim": ({k: v for k, v in cfg.sim.items() if k != "truth_actuator"}
                    if cfg.kind == "simulated" else None),
            "faults": asdict(cfg.faults) if cfg.kind == "simulated" else None, "actuator": act, "units": UNITS}


META_KEYS = ("sample", "operator", "note", "tags")


def run_meta(cfg: BenchConfig, given: dict | None = None) -> dict:
    """The run's sample, operator, note and tags: the bench's ``[meta]`` with ``given`` (the command
    line's or the API's) over it; tags are added to the bench's. An unknown key is an error."""
    from analysis.errors import InputError
    from analysis.inputs import control_characters

    given = dict(given or {})
    unknown = sorted(set(given) - set(META_KEYS))
    if unknown:
        raise InputError(f"meta: unknown key(s) {', '.join(unknown)} (known: {', '.join(META_KEYS)})")
    out = {"sample": "", "operator": "", "note": "", "tags": [], **(cfg.meta or {})}
    for k in ("sample", "operator", "note"):
        v = given.get(k)
        if v is not None:
            if not isinstance(v, str):
                raise InputError(f"meta.{k}: must be text, got {v!r}")
            out[k] = v
    tags = given.get("tags") or []
    if isinstance(tags, str) or not all(isinstance(t, str) and t for t in tags):
        raise InputError(f"meta.tags: must be a list of non-empty strings, got {tags!r}")
    for k, v in [("sample", out["sample"]), ("operator", out["operator"]), ("note", out["note"]),
                 *(("tags", t) for t in tags)]:
        if (why := control_characters(v, allowed="\n\t" if k == "note" else "")) is not None:
            raise InputError(f"meta.{k}: {v!r}: {why}")
    out["tags"] = list(dict.fromkeys([*out["tags"], *tags]))
    return out


def run_metadata(protocol, protocol_text: str, cfg: BenchConfig, identities: dict[str, str],
                 meta: dict | None = None, unmonitored: bool = False, uncommissioned: bool = False) -> dict[str, str]:
    """The root attributes of a run file (the recorder adds its own: ids, times, the writer)."""
    m = run_meta(cfg, meta)
    return {"sample": m["sample"], "operator": m["operator"], "note": m["note"], "tags": json.dumps(m["tags"]),
            "protocol": protocol_text, "protocol_name": protocol.name, "protocol_kind": protocol.kind,
            "bench": cfg.text, "actuator": cfg.actuator.to_toml(), "instruments": json.dumps(identities),
            "bench_resolved": json.dumps(resolved_bench(cfg)), "package_versions": json.dumps(package_versions()),
            "acquisition": json.dumps({**acquisition_record(protocol, cfg),
                                       "unmonitored_acknowledged": bool(unmonitored),
                                       "uncommissioned_acknowledged": bool(uncommissioned)})}


def acquisition_record(protocol, cfg: BenchConfig) -> dict:
    """How the samples were timed: on a DAQ's sample clock (the rate, the block), or polled in software."""
    proto_rate = getattr(protocol, "sample_rate", 0.0) or (
        protocol.samples_per_step / protocol.dwell if getattr(protocol, "mode", "") == "staircase" else None)
    if cfg.acquisition:
        a = cfg.acquisition
        return {"clock": "daq", "rate": a["rate"], "protocol_rate": proto_rate, "block": a["block"],
                "units": {"rate": "S/s", "protocol_rate": "S/s", "block": "s"},
                "note": "every sample on the DAQ's sample clock; the AO waveform shares it (time = time_planned)"}
    return {"clock": "software", "rate": None, "protocol_rate": proto_rate, "units": {"protocol_rate": "S/s"},
            "note": "each sample polled in software (time: when taken; time_planned: when the plan wanted it)"}


def segments_table(plan: list[Segment]) -> np.ndarray:
    """The plan as a structured array (lab/schema.py SEGMENTS)."""
    dt = np.dtype([(f.name, f.dtype) for f in SEGMENTS])
    rows = np.zeros(len(plan), dtype=dt)
    start = 0.0
    for i, s in enumerate(plan):
        rows[i] = (s.kind.encode(), s.label.encode("utf-8")[:48], start, s.duration, s.level, s.peak, s.freq, s.low,
                   s.high, s.cycles, s.ramp, np.nan if s.laser_distance is None else s.laser_distance,
                   int(s.move_laser), np.nan if s.laser_distance_sigma is None else s.laser_distance_sigma,
                   s.sample_times.size)
        start += s.duration
    return rows
