"""`lab rig status|release --bench FILE`: who holds a rig, and freeing one a watchdog cannot make safe.

A watchdog that tripped keeps retrying a dead run's safe state, holding the rig's locks, for as long
as the source refuses (lab.watchdog). When a person has switched the high voltage off by hand,
``release`` ends that watchdog (SIGTERM; its log and the run's ending say the safe state was not
confirmed) so the rig can be used again. It never ends a run: a run is stopped with Ctrl-C.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import time

from drivers.errors import SafetyError

from .arming import confirm_typed

RELEASE_WAIT = 10.0  # s for a released watchdog to exit and free the locks


def add_parser(sub) -> None:
    p = sub.add_parser("rig", help="who holds a rig's instruments; free a rig a watchdog holds (lab rig release)",
                       description="status: which process holds each of the bench's instruments. release: end "
                                   "a watchdog that is still retrying a dead run's safe state, once the high "
                                   "voltage has been switched off by hand.")
    p.add_argument("action", choices=("status", "release"))
    p.add_argument("--bench", required=True, help="the rig's bench TOML file")
    p.add_argument("--yes", action="store_true", help="release without the typed confirmation")
    p.set_defaults(func=main)


def _who(h: dict) -> str:
    return f"{h.get('role', 'a process')} pid {h.get('pid', '?')} on {h.get('host', '?')} since {h.get('since', '?')}"


def main(args: argparse.Namespace) -> int:
    from ..config import load_bench
    from ..locks import holders

    cfg = load_bench(args.bench)
    held = holders(list(cfg.instruments))
    if args.action == "status" or not held:
        for key, h in held:
            print(f"{key}: held by {_who(h)}")
        if not held:
            print(f"{cfg.name}: no process holds its instruments")
        return 0
    runs = [(k, h) for k, h in held if h.get("role") != "watchdog"]
    if runs:
        raise SafetyError(f"{runs[0][0]} is held by {_who(runs[0][1])}: a run is stopped with Ctrl-C (or SIGTERM "
                          "to its pid), never released; release ends only a watchdog retrying a dead run")
    here = socket.gethostname()
    pids = sorted({int(h["pid"]) for _, h in held if "pid" in h})
    if not pids or any(h.get("host") != here for _, h in held):
        raise SafetyError(f"the holder is on another host or unnamed ({_who(held[0][1])}): release it there")
    if not args.yes:
        confirm_typed(f"Watchdog pid {', '.join(map(str, pids))} has not confirmed {cfg.name}'s safe state. "
                      "Switch the amplifier's high voltage off by hand first. Type RELEASE: ",
                      "release the rig", word="RELEASE", flag="--yes", refused="not released")
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + RELEASE_WAIT
    while time.monotonic() < deadline:
        left = holders(list(cfg.instruments))
        if not left:
            print(f"{cfg.name}: released (watchdog pid {', '.join(map(str, pids))} ended; its log says the safe "
                  "state was not confirmed)")
            return 0
        time.sleep(0.05)
    raise SafetyError(f"the watchdog did not exit within {RELEASE_WAIT:g} s of SIGTERM: {_who(left[0][1])}")
