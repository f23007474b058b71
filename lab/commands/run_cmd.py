"""`lab run`: a protocol on a bench (the simulated one by default), with a progress bar and a summary."""

from __future__ import annotations

import argparse
import os
import sys

from tqdm import tqdm

from analysis.errors import InputError
from protocols.plan import plan_duration

from ..operator import ConsoleOperator
from .arming import confirm_typed


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run a protocol on a bench (default: the simulated bench)",
                       description="Run a protocol. PROTOCOL is a file or the name of a shipped protocol "
                                   "(bending_ramp_2_6kV, bending_ramp_continuous, crawler_0_6kV, gripper_holds).")
    p.add_argument("protocol", help="protocol TOML file, or a shipped protocol's name")
    p.add_argument("--bench", help="bench TOML file (default: the embedded simulated bench)")
    p.add_argument("--out", default="runs", help="directory for the run file (default: ./runs)")
    p.add_argument("--arm", action="store_true", help="energise real hardware without the typed confirmation")
    p.add_argument("--unmonitored", action="store_true",
                   help="accept a hardware bench without amplifier monitors (breakdown, trips, a wrong gain undetected)")
    p.add_argument("--uncommissioned", action="store_true",
                   help="accept a hardware rig without a passing commissioning record (lab commission)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--live", action="store_true", help="show the live window (pyqtgraph) during the run")
    p.add_argument("--sample", help="the specimen's id, stored with the run (over the bench's [meta] sample)")
    p.add_argument("--operator", help="who runs it, stored with the run")
    p.add_argument("--note", help="free text stored with the run")
    p.add_argument("--tag", action="append", default=[], help="a tag stored with the run (repeatable)")
    p.add_argument("--json", action="store_true", help="print how the run ended as JSON instead of the summary")
    p.set_defaults(func=main)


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
            self.bar.write(f"[{t:8.2f} s] {message}", file=sys.stderr)  # stdout keeps the results

    def close(self) -> None:
        self.bar.close()


def _confirm_arm(cfg, args) -> bool:
    if cfg.kind != "hardware" or args.arm:
        return True
    confirm_typed(f"This will energise {cfg.name} up to {cfg.limit_voltage / 1e3:.4g} kV. Type ARM to go on: ",
                  "energise real hardware")
    return True


def _live_window():
    """The live window's class, or a clear refusal before anything is opened or created."""
    try:
        import pyqtgraph  # noqa: F401 - imported here so that a missing extra is refused before the run
        from PySide6 import QtWidgets  # noqa: F401

        from ..live_proc import LiveProcess
    except ImportError as exc:
        raise InputError(f"--live needs the gui extra (pip install '.[gui]'): {exc}") from None
    return LiveProcess


def _geometry(bench) -> dict:
    """What the live window needs to draw the angle: La, r, the laser's surface, the model's curve."""
    import numpy as np

    from analysis.curve import analyse

    from ..config import load_bench

    cfg = load_bench(bench)
    res = analyse(cfg.actuator)
    V = np.linspace(0.0, res.failure.voltage, 200, endpoint=False)
    length = cfg.specimen.get("active_length") or res.length
    return {"length": length, "radius": cfg.actuator.spring_outer_radius, "surface": cfg.laser["surface"],
            "model_voltage": V.tolist(), "model_angle": analyse(cfg.actuator, V).angle.tolist()}


def main(args: argparse.Namespace) -> int:
    from ..api import run

    live_cls = _live_window() if args.live else None
    opened: list = []

    def start(protocol, plan) -> list:
        """Called once pre-flight has passed, just before the engine starts."""
        opened.append(Progress(plan_duration(plan), enabled=not args.quiet))
        if live_cls is not None:
            opened.append(live_cls(f"lab run: {protocol.name}", geometry=_geometry(args.bench),
                                   stats=os.environ.get("LAB_LIVE_STATS"),
                                   exit_on_end=bool(os.environ.get("LAB_LIVE_EXIT_ON_END"))))
        return opened

    meta = {"sample": args.sample, "operator": args.operator, "note": args.note, "tags": args.tag}
    try:
        res = run(args.protocol, args.bench, args.out, meta=meta, arm=args.arm, subscribers=start,
                  operator=ConsoleOperator, confirm=lambda cfg: _confirm_arm(cfg, args),
                  warn=lambda w: print(f"note: {w}", file=sys.stderr), unmonitored=args.unmonitored,
                  uncommissioned=args.uncommissioned)
    finally:
        for sub in opened:
            if hasattr(sub, "proc"):  # the live window: it stays open, saying how the run ended
                sub.close(f"{res.status}: {res.reason}" if "res" in locals() else "the run stopped")
            else:
                sub.close()
    code = 0 if res.status == "completed" else 1
    if res.abandoned:  # a write error: the file is left open on purpose and must not be read here
        print(f"run file:  {res.path} (write error; its ending is in {res.path.name}.status.json)")
        print(f"lab run: {res.status}: {res.reason}", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # HDF5's shutdown would flush the broken file again, and has crashed the interpreter
    if args.json:
        import json

        print(json.dumps({"path": str(res.path), "status": res.status, "reason": res.reason,
                          "stop_kind": res.stop_kind, "warnings": res.warnings, "summary": res.summary}))
        return code
    for line in res.summary:
        print(line)
    if res.status != "completed":
        print(f"lab run: {res.status}: {res.reason}", file=sys.stderr)
    return code
