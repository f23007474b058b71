"""`lab inspect`: what a run file holds and how the run ended (interrupted files included)."""

from __future__ import annotations

import argparse
import json

from ..runfile import summarise, verify


def add_parser(sub) -> None:
    p = sub.add_parser("inspect", help="status, reason, protocol and sample count of a run file")
    p.add_argument("file")
    p.add_argument("--json", action="store_true")
    p.add_argument("--verify", action="store_true",
                   help="read every dataset and check its checksum; exit 1 if the file is not intact")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    s = summarise(args.file)
    problems = verify(args.file) if args.verify else None
    if args.json:
        doc = s.to_json_dict()
        if problems is not None:
            doc["intact"], doc["problems"] = not problems, problems
        print(json.dumps(doc))
        return 1 if problems else 0
    print(f"file:      {s.path}")
    print(f"status:    {s.status}")
    print(f"reason:    {s.reason}")
    print(f"protocol:  {s.protocol_name} ({s.protocol_kind})")
    print(f"samples:   {s.samples} over {s.duration:.3f} s, timed by {s.acquisition}")
    c = s.serial_check
    if c is not None and "slope" in c:
        print(f"serial:    {c['compared']} of {c['readings']} serial laser readings against the analog ones: analog = "
              f"{c['offset'] * 1e6:+.2f} µm + {c['slope']:.5f} × serial, rms difference {c['rms_difference'] * 1e6:.2f} µm")
    elif c is not None:
        print(f"serial:    {c['readings']} serial laser readings, {c['compared']} comparable (too few for a scale)")
    if s.invalid_readings:
        print(f"warning:   {s.invalid_readings} of {s.samples} laser readings invalid or over range")
    print(f"started:   {s.start_time}")
    print(f"ended:     {s.end_time or '(not closed)'}")
    print("datasets:  " + ", ".join(f"{k} [{u}]" for k, u in s.datasets.items()))
    for line in s.watchdog:
        print(f"watchdog:  {line}")
    if problems is not None:
        print("verify:    intact (every dataset read, checksums match)" if not problems else
              "verify:    NOT INTACT:\n" + "\n".join(f"           {p}" for p in problems))
    return 1 if problems else 0
