"""Time to 0 V on the served rig's truth when a run dies, hangs, or loses its watchdog, side by side.

    python bench/deadman_latency.py [--kills 20] [--others 5]

`lab sim serve` hosts the rig; each trial starts `lab run --arm` on a 2.5 kV hold, waits until the
amplifier is energised plus a random 0-1 s, then
- kill -9 the run (the watchdog sees its pipe close),
- SIGSTOP the run (the heartbeat stops; the watchdog's timeout is 0.4 s),
- kill -9 the watchdog (the run notices and makes the bench safe itself),
- kill -9 the run while the generator refuses connections for 1 s (the watchdog's back-off).
Latency is from the signal to the first truth record at 0 V that stays there (the truth's own
resolution is ~1 ms). Targets (issue #9): kill -9 median <= 50 ms, max <= 100 ms; SIGSTOP <=
timeout + 50 ms = 450 ms; refusing generator <= 2 s.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.support.served import ENERGISED, HOLD, Run, ServedRig, protocol  # noqa: E402


def trial(rig: ServedRig, tmp: Path, kind: str, rng: random.Random, k: str) -> float:
    start = time.monotonic()
    run = Run(rig, protocol(tmp, HOLD, f"p{k}.toml"), out=tmp / f"runs{k}")
    try:
        rig.wait_output(lambda v: v > ENERGISED, 60, since=start)
    except AssertionError:
        raise SystemExit(f"trial {k} ({kind}) never energised: {run.stderr}") from None
    time.sleep(0.2 + rng.random())
    if kind == "kill -9 run":
        t = run.kill()
    elif kind == "SIGSTOP run":
        t = run.kill(signal.SIGSTOP)
    elif kind == "kill -9 watchdog":
        pid = run.watchdog_pid()
        t = time.monotonic()
        os.kill(pid, signal.SIGKILL)
    else:
        rig.refuse_generator()
        t = run.kill()
    latency = rig.zero_since(t, hold=0.3, timeout=20)
    if kind == "SIGSTOP run":
        os.kill(run.proc.pid, signal.SIGCONT) if run.proc.poll() is None else None
    run.wait(timeout=60)
    return latency


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--others", type=int, default=5)
    args = ap.parse_args()
    rng = random.Random(1)
    kinds = [("kill -9 run", args.kills), ("SIGSTOP run", args.others), ("kill -9 watchdog", args.others),
             ("kill -9 run, generator refusing 1 s", args.others)]
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("| what | trials | median | max | min |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rig = ServedRig(tmp)
        try:
            results = {}
            for j, (kind, n) in enumerate(kinds):
                results[kind] = [trial(rig, tmp, kind, rng, f"{j}-{i}") for i in range(n)]
            for kind, lat in results.items():
                print(f"| {kind} | {len(lat)} | {statistics.median(lat) * 1e3:.0f} ms | {max(lat) * 1e3:.0f} ms "
                      f"| {min(lat) * 1e3:.0f} ms |")
        finally:
            rig.close()


if __name__ == "__main__":
    main()
