"""`lab commission`: the rig's commissioning checks at low voltage; the record gates `lab run --arm`."""

from __future__ import annotations

import argparse

from analysis.errors import InputError

from .arming import confirm_typed


def add_parser(sub) -> None:
    p = sub.add_parser("commission", help="measure on the rig what no manual confirms (gates lab run --arm)",
                       description="Run the commissioning checks on a hardware bench at low voltage (amplifier "
                                   "disabled, the generator wired to the meter's voltage channel: docs/rig.md) and "
                                   "write BENCH.commission.json, which `lab run --arm` requires.")
    p.add_argument("--bench", required=True, help="hardware bench TOML file")
    p.add_argument("--arm", action="store_true", help="drive the source without the typed confirmation")
    p.add_argument("--burst-seconds", type=float, default=3.0, help="length of the test bursts (default 3 s)")
    p.add_argument("--json", action="store_true", help="print the record as JSON")
    p.set_defaults(func=main)


def _confirm(cfg, args) -> None:
    if not args.arm:
        confirm_typed(f"This drives {cfg.name}'s source up to 0.5 V (0.5 kV if the amplifier is on). Type ARM: ",
                      "drive the rig")


def main(args: argparse.Namespace) -> int:
    import json

    from ..commission import commission, record_path
    from ..config import load_bench

    if not 0.5 <= args.burst_seconds <= 30:
        raise InputError("--burst-seconds: between 0.5 and 30 s")
    cfg = load_bench(args.bench)
    if cfg.kind != "hardware":
        raise InputError(f"{cfg.path}: lab commission is for a hardware bench (bench.kind = \"hardware\")")
    _confirm(cfg, args)
    rec = commission(cfg, args.burst_seconds)
    if args.json:
        print(json.dumps(rec, indent=1, default=float))
    else:
        for c in rec["checks"]:
            print(f"{'ok  ' if c['ok'] else 'FAIL'} {c['name']:14s} {c['detail']}")
        print(f"record: {record_path(cfg.path)} ({'passed' if rec['passed'] else 'FAILED: lab run --arm refuses'})")
    return 0 if rec["passed"] else 1
