"""Bench files (TOML, SI): the rig's instruments, limits and actuator, with clear errors by key."""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from analysis.errors import InputError
from analysis.inputs import parse_toml, read_input
from analysis.actuator import Actuator, ActuatorError, actuator_from_mapping, check_input, load_actuator
from drivers.function_generator import PIECE_EDGE
from drivers.sim.faults import Faults
from drivers.trek import TrekSpec
from protocols.plan import ARB_MAX_POINTS, plan_samples, stretches
from lab.preflight import BenchLimits

from .bench_model import DEFAULT_MAX_UNATTENDED, Bench, fixed_gain, problems, with_default_kinds

BENCHES = Path(__file__).parent / "benches"
DEFAULT_BENCH = BENCHES / "simulated.toml"


class BenchError(InputError):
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
    arb_max_points: int | None = ARB_MAX_POINTS  # the source's waveform memory (None: it streams)
    instruments: tuple[str, ...] = ()  # what a hardware bench opens: each is locked for the run
    acquisition: dict[str, Any] | None = None  # [acquisition]: hardware-clocked sampling (None: polled)
    specimen: dict[str, Any] = field(default_factory=dict)  # [specimen]: what was measured on the actuator
    meta: dict[str, Any] = field(default_factory=dict)  # [meta]: sample, operator, note, tags
    enable: dict[str, Any] | None = None  # [enable]: the amplifier's HV enable line (None: the bench has none)

    def samples(self, plan) -> int:
        """How many samples a run of ``plan`` records on this bench (DAQ clock, or the plan's polls)."""
        if self.acquisition is None:
            return plan_samples(plan)
        rate = self.acquisition["rate"]
        ends = len(stretches(plan)) if self.source["kind"] == "daq" else 0  # a waveform's closing 0 V sample
        return int(sum(max(1, round(s.duration * rate)) for s in plan) + ends)

    @property
    def limits(self) -> BenchLimits:
        a = self.amplifier
        lo, hi = 0.0, self.limit_voltage / a.gain
        baud = self.laser.get("baud")
        return BenchLimits(
            limit_voltage=self.limit_voltage, gain=a.gain, polarity=a.polarity, source_range=(lo, hi) if a.polarity > 0 else (-hi, lo),
            slew_rate=a.slew_rate, dc_current=a.dc_current, peak_current=a.peak_current, rms_current=a.rms_current,
            source_load=str(self.source.get("load", "INF")), arb_supported=True,
            arb_max_points=self.arb_max_points,
            laser_rate=(0.8 * baud / 150.0) if baud else None, laser_full_scale=self.laser.get("full_scale"),
            acquisition_rate=self.acquisition["rate"] if self.acquisition else None,
            measured_length=self.specimen.get("active_length"),
            max_unattended=self.source.get("max_unattended") if self.kind == "hardware" else None,
            piece_edge=PIECE_EDGE if self.source.get("max_unattended") is not None else None,
            actuator=self.actuator, amplifier=self.amplifier)


def bench_from_toml(text: str, source: str = "<bench>", base_dir: Path | None = None) -> BenchConfig:
    """A bench file, checked whole: every problem at once as ``file: table.key: message``."""
    try:
        doc = parse_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise BenchError(f"{source}: not valid TOML ({exc})") from None
    try:
        m = Bench.model_validate(with_default_kinds(doc))
    except ValidationError as exc:  # report the tables pydantic does not check too: every problem at once
        found = problems(exc)
        act, sim = doc.get("actuator"), doc.get("sim")
        _actuator(act if isinstance(act, dict) else {}, base_dir, found) if act is not None else None
        if isinstance(sim, dict) and isinstance(sim.get("faults", {}), dict):
            try:
                Faults.from_mapping(sim.get("faults", {}))
            except ValueError as fe:
                found.append(str(fe))
        raise BenchError(_report(source, found)) from None
    found: list[str] = []
    hw = m.bench.kind == "hardware"
    a = m.amplifier
    if a.limit_voltage > a.max_output:
        found.append(f"amplifier.limit_voltage: {a.limit_voltage:g} V is above max_output {a.max_output:g} V")
    if (known := fixed_gain(a.model)) is not None:
        name, gain, rating = known
        if a.gain != gain:
            found.append(f"amplifier.gain: {a.gain:g} V/V, but a {name} amplifies by {gain:g} V/V (amplifier.model "
                         f"= {a.model!r}); a wrong gain multiplies every level on the film")
        if a.max_output > rating:
            found.append(f"amplifier.max_output: {a.max_output:g} V is above the {name}'s {rating:g} V")
    spec = TrekSpec(gain=a.gain, polarity=a.polarity, max_output=a.max_output, voltage_monitor=a.voltage_monitor,
                    current_monitor=a.current_monitor)
    src = m.source.model_dump()
    if hw and src["kind"] == "generator" and src.get("max_unattended") is None:
        # a dead host costs at most one piece; an enable line, whose wiring no commissioning check
        # confirms yet, does not lift that
        src["max_unattended"] = DEFAULT_MAX_UNATTENDED
    enable = m.enable.model_dump() if m.enable is not None else None
    if m.enable is not None:
        found += m.enable.problems(hw)
        timer = src.get("chassis") or src.get("device")
        if src["kind"] == "daq" and src.get("hardware_watchdog") is not None and timer == (m.enable.chassis
                                                                                          or m.enable.device):
            found.append(f"enable: {timer} has one watchdog timer, and source.hardware_watchdog takes it: with an "
                         "enable line, leave source.hardware_watchdog out")
    if "range" in src:
        src["range"] = [float(x) for x in src["range"]]
    found += m.source.problems(a, hw)
    laser = m.laser.model_dump()
    if hw and laser["port"] is None:
        found.append("laser.port: the controller's serial port is needed on a hardware bench")
    monitors = m.monitors.model_dump()
    if "range" in monitors:
        monitors["range"] = [float(x) for x in monitors["range"]]
    found += m.monitors.problems(hw)
    acq = None
    if m.acquisition is not None:
        found += m.acquisition.problems(m.monitors.kind, m.source.kind, hw)
        acq = m.acquisition.model_dump()
        for key in ("range", "laser_valid"):
            acq[key] = [float(x) for x in acq[key]]
    locks = tuple(k for k in [laser.get("port") or ""] + m.source.lock_keys() + m.monitors.lock_keys()
                  + (m.acquisition.lock_keys() if m.acquisition else [])
                  + (m.enable.lock_keys() if m.enable else []) if k)
    if hw and m.sim is not None:
        found.append("[sim]: simulated physics on a hardware bench (remove the table)")
    if hw and "clock" in doc.get("bench", {}) and m.bench.clock != "real":
        found.append("bench.clock: a hardware bench runs on the real clock")
    sim = m.sim.model_dump() if m.sim is not None else {}
    faults = Faults()
    try:
        faults = Faults.from_mapping(sim.pop("faults", {}) or {})
    except ValueError as exc:
        found.append(str(exc))
    actuator = _actuator(m.actuator, base_dir, found)
    truth = sim.pop("truth", {}) or {}
    if truth and actuator is not None:  # the simulated world's own actuator; [actuator] stays the user's prior
        model = truth.pop("model", "neo-hookean-equilibrium")
        from drivers.sim.scene import CRAWLER_MODELS  # a simulated bench's own vocabulary, one place

        crawler = truth.pop("crawler", "friction-physics")
        if crawler not in CRAWLER_MODELS:
            found.append(f"sim.truth.crawler: {crawler!r} is not one of {', '.join(map(repr, CRAWLER_MODELS))}")
        sim["truth_crawler"] = crawler
        if model not in TRUTH_MODELS:
            found.append(f"sim.truth.model: {model!r} is not one of {', '.join(map(repr, TRUTH_MODELS))}")
        try:
            sim["truth_actuator"] = check_input(actuator_from_mapping({**asdict(actuator), **truth}))
            sim["truth"] = {"model": model, "crawler": crawler, **truth}
            sim["truth_material"], sim["truth_layers"], sim["truth_dynamics"] = TRUTH_MODELS.get(
                model, ("neo-hookean", "uniform", "equilibrium"))
        except ActuatorError as exc:
            found.extend(p.replace("actuator.", "sim.truth.", 1) for p in exc.problems)
    if found:
        raise BenchError(_report(source, found))
    return BenchConfig(name=m.bench.name, kind=m.bench.kind, clock=m.bench.clock if not hw else "real",
                       amplifier=spec, limit_voltage=a.limit_voltage, source=src, laser=laser,
                       monitors=monitors, actuator=actuator, sim=sim, faults=faults, text=text, path=source,
                       arb_max_points=m.source.arb_max_points, instruments=locks, acquisition=acq, enable=enable,
                       specimen=m.specimen.model_dump(), meta=m.meta.model_dump())


def _actuator(act: dict, base_dir: Path | None, found: list[str]) -> Actuator | None:
    """The [actuator] table (keys, a preset, or ``file = "..."``), its problem appended to ``found``."""
    try:
        if "file" in act:
            if set(act) != {"file"}:
                found.append("actuator.file: give the file alone, or the keys here, not both")
            path = Path(act["file"])
            return load_actuator(path if path.is_absolute() or base_dir is None else base_dir / path)
        return check_input(actuator_from_mapping(act))
    except ActuatorError as exc:
        found.extend(exc.problems)
        return None


TRUTH_MODELS = {"neo-hookean-equilibrium": ("neo-hookean", "uniform", "equilibrium"),
                "gent-equilibrium": ("gent", "uniform", "equilibrium"),
                "neo-hookean-per-layer-equilibrium": ("neo-hookean", "per-layer", "equilibrium"),
                "gent-per-layer-equilibrium": ("gent", "per-layer", "equilibrium"),
                "neo-hookean-viscoelastic": ("neo-hookean", "uniform", "viscoelastic"),
                "gent-viscoelastic": ("gent", "uniform", "viscoelastic"),
                "neo-hookean-per-layer-viscoelastic": ("neo-hookean", "per-layer", "viscoelastic"),
                "gent-per-layer-viscoelastic": ("gent", "per-layer", "viscoelastic")}
"""The simulated world's model ([sim.truth] model): the film material, the layers and the dynamics it
solves with; "gent-per-layer-viscoelastic" is the richest."""


def _report(source: str, found: list[str]) -> str:
    if len(found) == 1:
        return f"{source}: {found[0]}"
    return f"{source}: {len(found)} problems:\n  " + "\n  ".join(f"{source}: {p}" for p in found)


def load_bench(path: str | Path | None = None) -> BenchConfig:
    p = Path(path) if path is not None else DEFAULT_BENCH
    try:
        text = read_input(p)
    except OSError as exc:
        raise BenchError(f"{p}: cannot read ({exc})") from None
    return bench_from_toml(text, str(p), p.parent)
