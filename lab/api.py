"""The lab's Python surface: run, open, fit, model and design from a script or a notebook.

The commands are thin wrappers over these functions, so a script writes the same run files that
`lab report`, `lab fit` and `lab runs` read, with the same safety: the one engine, the same
pre-flight checks, and real hardware only with ``arm=True``.

    from lab import api
    result = api.run("bending_ramp_2_6kV", out="runs", meta={"sample": "S-17", "operator": "AL"})
    run = api.open_run(result.path)
    fit = api.fit(result.path, free=["shear_modulus", "spring_rate"])
"""

from __future__ import annotations

import dataclasses
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np


@dataclass
class RunResult:
    """How a run ended and where its file is."""

    path: Path
    status: str  # "completed", "aborted" or "failed"
    reason: str
    stop_kind: str
    summary: list[str] = field(default_factory=list)  # the lines `lab run` prints at the end
    warnings: list[str] = field(default_factory=list)  # the pre-flight notes
    abandoned: bool = False  # the file could not be written to the end (its ending is in a sidecar)


def resolve_protocol(spec: str | Path) -> Path:
    """A protocol file, or the name of a shipped protocol."""
    from protocols.load import library_protocol

    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return p
    return library_protocol(str(spec))


def _commissioning(cfg, rig, accepted: bool, warnings: list[str], warn) -> bool:
    """Refuse a rig without a passing commissioning record for these instruments, unless ``accepted``;
    True if the run goes on without one."""
    from drivers.errors import SafetyError

    from .commission import gate_problems

    problems = gate_problems(cfg, rig.identities)
    if problems and not accepted:
        raise SafetyError("refusing to energise an uncommissioned rig: " + "; ".join(problems))
    if problems:
        note = "running uncommissioned (--uncommissioned): " + "; ".join(problems)
        warnings.append(note)
        if warn is not None:
            warn(note)
    return bool(problems)


def check_space(out: Path, plan, n_samples: int) -> None:
    """Refuse before arming when the output folder cannot hold the run's file."""
    from .recorder import planned_bytes

    need = planned_bytes(n_samples, 4 * len(plan) + 16)
    out.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(out).free
    if free < need:
        raise OSError(f"{out}: {free / 1e6:.1f} MB free, the run's file needs up to {need / 1e6:.1f} MB: "
                      "free some space or choose another --out")


def run(protocol: str | Path, bench: str | Path | None = None, out: str | Path = "runs", meta: dict | None = None,
        arm: bool = False, operator: Callable[[float], None] | Any | None = None,
        subscribers: Sequence | Callable[[Any, list], Sequence] = (), confirm: Callable[[Any], bool] | None = None,
        warn: Callable[[str], None] | None = None, unmonitored: bool = False,
        uncommissioned: bool = False) -> RunResult:
    """Run ``protocol`` (a file or a shipped protocol's name) on ``bench`` (default: the embedded
    simulated bench); the run file goes to ``out``.

    ``meta``: ``sample``, ``operator``, ``note``, ``tags`` (over the bench's ``[meta]``). ``arm``:
    real hardware is refused unless it is True (``confirm``, the command line's typed ARM, may stand
    in for it). ``operator``: a function called with the spot distance (m) at each laser prompt, or
    an :class:`lab.operator.Operator`; on hardware without one, a prompt stops the run safely.
    ``subscribers``: objects with ``on_sample(dict)`` / ``on_event(t, message)`` (progress, the live
    window), or a function of (protocol, plan) returning them, called once pre-flight has passed.
    ``warn``: called with each pre-flight note (they are also in the result). ``unmonitored``: a
    hardware bench without amplifier monitors is refused unless it is True (the command line:
    ``--unmonitored``); it is recorded in the run file. ``uncommissioned``: a hardware rig without a
    passing commissioning record for its instruments (lab.commission) is refused unless it is True
    (``--uncommissioned``); it is recorded in the run file.
    """
    from drivers.errors import SafetyError
    from lab.preflight import validate
    from protocols.load import load_protocol

    from .commission import laser_rate as commissioned_laser_rate
    from .config import load_bench
    from .engine import run as run_engine
    from .operator import CallbackOperator, NoOperator
    from .recorder import Recorder, new_run_path
    from .report import run_summary_lines
    from .rig import Rig
    from .runfile import ending, open_run as _open
    from .runmeta import run_metadata, run_meta

    ppath = resolve_protocol(protocol)
    proto, ptext = load_protocol(ppath)
    cfg = load_bench(None if bench is None else str(bench))
    run_meta(cfg, meta)  # a bad meta is refused before anything is opened
    limits = cfg.limits
    if cfg.kind == "hardware" and (measured := commissioned_laser_rate(cfg)) is not None:  # what the link sustains
        limits = dataclasses.replace(limits, laser_rate=min(limits.laser_rate or measured, 0.8 * measured))
    plan, warnings = validate(proto, limits, str(ppath))
    blind = cfg.kind == "hardware" and cfg.acquisition is None and cfg.monitors.get("kind", "none") == "none"
    if blind and not unmonitored:
        raise SafetyError(f"{cfg.path}: [monitors] kind = \"none\": without the amplifier's monitors a breakdown, an "
                          "amplifier trip, a current trip and a wrong gain cannot be detected, and the run goes on to "
                          "the protocol's end (only the amplifier's own protection acts); give --unmonitored "
                          "(unmonitored=True) to accept that")
    if blind:
        warnings.append("running without amplifier monitors (--unmonitored): breakdown, trips and a wrong gain go "
                        "undetected")
    for w in warnings:
        if warn is not None:
            warn(w)
    if cfg.kind == "hardware" and not arm and not (confirm is not None and confirm(cfg)):
        raise SafetyError("refusing to energise real hardware: pass arm=True (the command line: --arm)")
    out = Path(out)
    check_space(out, plan, cfg.samples(plan))
    path = new_run_path(out, proto.name)
    if isinstance(operator, type):  # a class (the command line's ConsoleOperator): made for hardware only
        operator = operator() if cfg.kind == "hardware" else None
    if cfg.kind == "hardware":
        op = operator if hasattr(operator, "answered") else (CallbackOperator(operator) if operator else NoOperator())
        rig = Rig(cfg, operator=op)
    else:
        rig = Rig(cfg)  # the simulator's hand moves the simulated spot; a given callback is told first
        if operator is not None and not hasattr(operator, "answered"):
            hand = rig.operator.fn
            rig.operator = CallbackOperator(lambda d: (operator(d), hand(d)))
    try:
        if refused := rig.cannot_play(plan):
            raise SafetyError(f"{ppath}: the source cannot play this plan, refused before arming: " + "; ".join(refused))
        uncommissioned = cfg.kind == "hardware" and _commissioning(cfg, rig, uncommissioned, warnings, warn)
        recorder = Recorder(path, run_metadata(proto, ptext, cfg, rig.identities, meta, unmonitored=blind,
                                               uncommissioned=uncommissioned),
                            clock_kind=cfg.clock,
                            plan=plan)
        subs = subscribers(proto, plan) if callable(subscribers) else subscribers
        result = run_engine(proto, plan, rig, recorder, armed=True, subscribers=tuple(subs))
    finally:
        rig.close()
    if recorder.abandoned:
        return RunResult(path, result.status, result.reason, "write_error", [], warnings, abandoned=True)
    with _open(path) as f:
        stop_kind = ending(f, path).stop_kind
    return RunResult(path, result.status, result.reason, stop_kind, run_summary_lines(path), warnings)


@dataclass
class Run:
    """A run file, read: its samples (name → array, SI), root attributes, events, fits and units."""

    path: Path
    samples: dict[str, np.ndarray]
    attrs: dict[str, Any]
    events: list[tuple[float, str]]
    fits: dict[str, dict]
    units: dict[str, str]
    status: str
    reason: str

    @property
    def meta(self) -> dict:
        """sample, operator, note and tags."""
        import json

        tags = self.attrs.get("tags", "[]")
        return {"sample": self.attrs.get("sample", ""), "operator": self.attrs.get("operator", ""),
                "note": self.attrs.get("note", ""), "tags": json.loads(tags) if tags else []}


def open_run(path: str | Path) -> Run:
    """Read a run file (also one still being written, or left by a crash) into memory."""
    import json

    from .runfile import ending, open_run as _open, read_samples
    from .runfile import _text

    p = Path(path)
    with _open(p) as f:
        samples = read_samples(f)
        units = {k: _text(f["samples"][k].attrs.get("units", "")) for k in samples}
        attrs = {k: (_text(v) if isinstance(v, (bytes, str)) else v.tolist() if hasattr(v, "tolist") else v)
                 for k, v in f.attrs.items()}
        ev = f["events"]
        n = min(ev["time"].shape[0], ev["message"].shape[0])
        events = [(float(t), _text(m)) for t, m in zip(ev["time"][:n], ev["message"][:n])]
        fits = {}
        if "analysis" in f:
            for name, g in f["analysis"].items():
                doc = json.loads(_text(g.attrs["result"])) if "result" in g.attrs else {}
                fits[name] = doc
        e = ending(f, p)
    return Run(p, samples, attrs, events, fits, units, e.status, e.reason)


def readings(paths: str | Path | Sequence[str | Path], progress: bool = False):
    """(the runs' actuator, their laser readings as one fit's data): one run, or several with one laser
    zero each. Refuses a file given twice and runs of different actuators."""
    from tqdm import tqdm

    from .analysis_io import combine_readings, measurement_points
    from .runfile import RunFileError

    files = [paths] if isinstance(paths, (str, Path)) else list(paths)
    resolved = [str(Path(f).resolve()) for f in files]
    if len(set(resolved)) != len(resolved):
        raise RunFileError("a run file is given twice: each run counts once")
    parts = [measurement_points(f) for f in tqdm(files, desc="reading runs", unit="run", leave=False,
                                                 disable=None if progress and len(files) > 3 else True)]
    if len({p[1] for p in parts}) > 1:
        raise RunFileError("the runs were made with different actuators in their bench files; fit them one at a "
                           "time (a joint fit needs one actuator)")
    return parts[0][1], (combine_readings([p[0] for p in parts]) if len(parts) > 1 else parts[0][0])


def fit(paths: str | Path | Sequence[str | Path], free: Sequence[str] = ("shear_modulus", "spring_rate"),
        material: str = "neo-hookean", layers: str = "uniform", profile: bool = True, write: bool = False,
        viscoelastic=None):
    """Fit ``free`` to one run or several (one laser zero per run), as `lab fit` does; returns the
    :class:`analysis.measure_fit.MeasurementFit`. ``write``: add it to each file's ``analysis/``.
    ``viscoelastic``: an analysis.dynamics.Viscoelastic to fit tier 4 (one run), as --dynamics."""
    from analysis.measure_fit import fit_readings

    from .analysis_io import write_measurement_fit

    files = [paths] if isinstance(paths, (str, Path)) else list(paths)
    prior, data = readings(files)
    res = fit_readings(prior, data, list(free), profile=profile, material=material, layers=layers,
                       viscoelastic=viscoelastic)
    if write:
        for f in files:
            write_measurement_fit(f, res, data, [str(x) for x in files])
    return res


def model(actuator, voltages=(), material: str = "neo-hookean"):
    """The model's answer for an actuator (an Actuator, a TOML path, or "table1"), as `lab model`."""
    from analysis.actuator import TABLE1, Actuator, load_actuator
    from analysis.curve import analyse

    a = actuator if isinstance(actuator, Actuator) else TABLE1 if actuator == "table1" else load_actuator(actuator)
    return analyse(a, np.asarray(voltages, float), material)


def design(actuator=None, resolution: int = 161, progress: bool = False) -> dict:
    """The paper's design studies (Figs. 10-12) for an actuator (default: the simulated bench's), as
    `lab design` computes them: the prestretch map and each parameter sweep."""
    from analysis.actuator import TABLE1, Actuator, load_actuator
    from analysis.design import SWEEPS, parameter_sweep, prestretch_map
    from analysis.errors import InputError

    from .config import load_bench

    if not 11 <= resolution <= 2001:
        raise InputError("resolution: between 11 and 2001")
    if actuator is None:
        a = load_bench(None).actuator
    else:
        a = actuator if isinstance(actuator, Actuator) else TABLE1 if actuator == "table1" else load_actuator(actuator)
    from tqdm import tqdm

    grid = np.linspace(1.0, 5.0, resolution)
    steps = ["prestretch map", *SWEEPS]
    bar = tqdm(steps, desc="design studies", unit="study", leave=False, disable=None if progress else True)
    out = {"actuator": a, "sweeps": {}}
    for step in bar:
        bar.set_postfix_str(step, refresh=False)
        if step == "prestretch map":
            out["prestretch_map"] = prestretch_map(a, grid, grid)
        else:
            values = SWEEPS[step][1]
            out["sweeps"][step] = (values, parameter_sweep(a, step, values))
    return out
