"""`lab inspect`: what a run file holds and how the run ended (interrupted files included)."""

from __future__ import annotations

import argparse
import json

from ..runfile import summarise


def add_parser(sub) -> None:
    p = sub.add_parser("inspect", help="status, reason, protocol and sample count of a run file")
    p.add_argument("file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    s = summarise(args.file)
    if args.json:
        print(json.dumps(s.to_json_dict()))
        return 0
    print(f"file:      {s.path}")
    print(f"status:    {s.status}")
    print(f"reason:    {s.reason}")
    print(f"protocol:  {s.protocol_name} ({s.protocol_kind})")
    print(f"samples:   {s.samples} over {s.duration:.3f} s")
    print(f"started:   {s.start_time}")
    print(f"ended:     {s.end_time or '(not closed)'}")
    print("datasets:  " + ", ".join(f"{k} [{u}]" for k, u in s.datasets.items()))
    return 0
