"""`lab run`: a protocol on a bench (the simulated one by default), with a progress bar and a summary."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from tqdm import tqdm

from analysis.errors import InputError
from drivers.errors import SafetyError
from protocols.load import library_protocol, load_protocol
from protocols.plan import plan_duration
from lab.preflight import validate

from ..config import load_bench
from ..operator import ConsoleOperator
from ..recorder import Recorder, new_run_path, planned_bytes
from ..runmeta import run_metadata


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run a protocol on a bench (default: the simulated bench)",
                       description="Run a protocol. PROTOCOL is a file or the name of a shipped protocol "
                                   "(bending_ramp_2_6kV, bending_ramp_continuous, crawler_0_6kV, gripper_holds).")
    p.add_argument("protocol", help="protocol TOML file, or a shipped protocol's name")
    p.add_argument("--bench", help="bench TOML file (default: the embedded simulated bench)")
    p.add_argument("--out", default="runs", help="directory for the run file (default: ./runs)")
    p.add_argument("--arm", action="store_true", help="energise real hardware without the typed confirmation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--live", action="store_true", help="show the live window (pyqtgraph) during the run")
    p.set_defaults(func=main)


def _resolve(spec: str) -> Path:
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return p
    return library_protocol(spec)


class Progress:
    """The run's progress in seconds of the plan (either acquisition path), with the command."""

    def __init__(self, total: float, enabled: bool):
        self.bar = tqdm(total=round(total, 1), unit="s", disable=not enabled, file=sys.stderr, dynamic_ncols=True,
                        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}{postfix}]")

    def on_sample(self, s: dict) -> None:
        self.bar.n = min(self.bar.total, round(s["time"], 1))
        self.bar.set_postfix_str(f"{s['voltage_command'] / 1e3:.3f} kV", refresh=False)

    def on_event(self, t: float, message: str) -> None:
        if message.startswith(("operator", "safe state")):
            self.bar.write(f"[{t:8.2f} s] {message}")

    def close(self) -> None:
        self.bar.close()


def _confirm_arm(cfg, args) -> bool:
    if cfg.kind != "hardware" or args.arm:
        return True
    if not sys.stdin.isatty():
        raise SafetyError("refusing to energise real hardware: give --arm, or run interactively to confirm")
    try:
        answer = input(f"This will energise {cfg.name} up to {cfg.limit_voltage / 1e3:.4g} kV. Type ARM to go on: ")
    except (EOFError, KeyboardInterrupt):
        raise SafetyError("not armed: the confirmation was not typed") from None
    if answer.strip() != "ARM":
        raise SafetyError("not armed: the confirmation was not typed")
    return True


def _check_space(out: Path, plan, n_samples: int) -> None:
    """Refuse before arming when the output folder cannot hold the run's file."""
    need = planned_bytes(n_samples, 4 * len(plan) + 16)
    out.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(out).free
    if free < need:
        raise OSError(f"{out}: {free / 1e6:.1f} MB free, the run's file needs up to {need / 1e6:.1f} MB: "
                      "free some space or choose another --out")


def _live_window():
    """The live window's class, or a clear refusal before anything is opened or created."""
    try:
        import pyqtgraph  # noqa: F401 - imported here so that a missing extra is refused before the run
        from PySide6 import QtWidgets  # noqa: F401

        from ..live import LiveWindow
    except ImportError as exc:
        raise InputError(f"--live needs the gui extra (pip install '.[gui]'): {exc}") from None
    return LiveWindow


def main(args: argparse.Namespace) -> int:
    from ..engine import run  # the rig and its drivers, imported when a run is asked for
    from ..rig import Rig

    live_cls = _live_window() if args.live else None
    ppath = _resolve(args.protocol)
    protocol, ptext = load_protocol(ppath)
    cfg = load_bench(args.bench)
    plan, warnings = validate(protocol, cfg.limits, str(ppath))
    if cfg.kind == "hardware" and cfg.acquisition is None and cfg.monitors.get("kind", "none") == "none":
        warnings.append("this bench has no amplifier monitors: breakdown and current trips cannot be detected, "
                        "so the run goes on to the protocol's end (the amplifier's own protection still acts)")
    for w in warnings:
        print(f"note: {w}", file=sys.stderr)
    armed = _confirm_arm(cfg, args)
    _check_space(Path(args.out), plan, cfg.samples(plan))
    path = new_run_path(args.out, protocol.name)
    rig = Rig(cfg, operator=None if cfg.kind == "simulated" else ConsoleOperator())
    try:
        recorder = Recorder(path, run_metadata(protocol, ptext, cfg, rig.identities), clock_kind=cfg.clock, plan=plan)
        prog = Progress(plan_duration(plan), enabled=not args.quiet)
        subs: tuple = (prog,)
        live = None
        if live_cls is not None:
            live = live_cls(f"lab run: {protocol.name}")
            subs = (prog, live)
        try:
            result = run(protocol, plan, rig, recorder, armed=armed, subscribers=subs)
        finally:
            prog.close()
            if live is not None:
                live.close()
    finally:
        rig.close()
    code = 0 if result.status == "completed" else 1
    if recorder.abandoned:  # a write error: the file is left open on purpose and must not be read here
        print(f"run file:  {path} (write error; its ending is in {path.name}.status.json)")
        print(f"lab run: {result.status}: {result.reason}", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # HDF5's shutdown would flush the broken file again, and has crashed the interpreter
    _summary(result, path)
    return code


def _summary(result, path: Path) -> None:
    from ..report import run_summary_lines

    for line in run_summary_lines(path):
        print(line)
    if result.status != "completed":
        print(f"lab run: {result.status}: {result.reason}", file=sys.stderr)
