"""Laser polls per second against the line-rate limit, on the paced LK-G simulator.

The simulator runs in its own process (as a real controller is its own device; it busy-waits for
commands as a UART would see them), paced at the baud rate: a poll is `M1` CR (3 bytes) plus
`M1,+dd.dddd` CR (12 bytes), 10 bits a byte, so the limit is baud/150 polls/s. For the driver in
its default mode and in low-latency mode:

- the rate over the whole run (count / elapsed);
- the median rate over windows of 100 polls, which VM stalls hit only now and then;
- the share of the run spent in polls 5 ms longer than their wire time (stalls: on this VM they occur inside the
  simulator's own pacing loop too, so they are not the driver's);
- the median and p90 poll, and the driver's CPU time per poll;
- what the machine itself takes: the share of time a lone busy loop loses in gaps over 5 ms.

    python bench/laser_polling.py [--polls 4000]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.keyence_lkg import KeyenceLKG  # noqa: E402
from drivers.serial_ports import open_port  # noqa: E402

WINDOW = 100
STALL = 5e-3  # a poll this much longer than its wire time is a stall


def _serve(conn, baud):
    from drivers.sim.keyence_sim import KeyenceSimulator

    sim = KeyenceSimulator(lambda: (1.2345e-3, -2e-3), baud=baud, spin=True)
    conn.send(sim.port)
    conn.recv()
    sim.close()


def measure(baud: int | None, n: int, low_latency: bool) -> tuple[np.ndarray, float]:
    """(duration of each poll in s, driver CPU s per poll)."""
    a, b = mp.Pipe()
    p = mp.Process(target=_serve, args=(b, baud), daemon=True)
    p.start()
    try:
        d = KeyenceLKG(open_port(a.recv(), baud or 115200), low_latency=low_latency)
        d.poll(20)
        ts = np.empty(n + 1)
        c = time.process_time()
        ts[0] = time.perf_counter()
        for i in range(n):
            d.read()
            ts[i + 1] = time.perf_counter()
        return np.diff(ts), (time.process_time() - c) / n
    finally:
        a.send("stop")
        p.join(5)


def platform_gaps(seconds: float) -> float:
    """Share of wall time a lone busy loop loses in gaps over 5 ms: what the machine takes away."""
    end = time.monotonic() + seconds
    last = now = time.monotonic()
    lost = 0.0
    while now < end:
        now = time.monotonic()
        if now - last > STALL:
            lost += now - last
        last = now
    return lost / seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--polls", type=int, default=4000)
    args = ap.parse_args()
    print(f"{'baud':>7} {'driver':>12} {'limit/s':>8} {'run':>7} {'windows':>8} {'stalls':>7} "
          f"{'median':>8} {'p90':>8} {'limit':>8} {'CPU/poll':>9}")
    for baud, n in ((9600, max(args.polls // 20, 2 * WINDOW)), (115200, args.polls)):
        limit = baud / 150
        for low_latency in (False, True):
            dt, cpu = measure(baud, n, low_latency)
            windows = dt[: n // WINDOW * WINDOW].reshape(-1, WINDOW).mean(axis=1)
            stalls = dt[dt > 1 / limit + STALL].sum() / dt.sum()
            print(f"{baud:>7} {'low-latency' if low_latency else 'default':>12} {limit:>8.1f} "
                  f"{1 / dt.mean() / limit:>7.1%} {1 / np.median(windows) / limit:>8.1%} {stalls:>7.1%} "
                  f"{np.median(dt) * 1e6:>6.0f}µs {np.percentile(dt, 90) * 1e6:>6.0f}µs {1e6 / limit:>6.0f}µs "
                  f"{cpu * 1e6:>7.0f}µs")
    dt, cpu = measure(None, 5000, False)
    print(f"unpaced: {1 / dt.mean():.0f} polls/s, driver CPU {cpu * 1e6:.1f} µs a poll")
    print(f"this machine: a lone busy loop loses {platform_gaps(5.0):.1%} of 5 s in gaps over 5 ms")


if __name__ == "__main__":
    main()
