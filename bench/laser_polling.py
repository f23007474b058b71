"""Laser polls per second against the line-rate limit, on the paced LK-G simulator.

The simulator runs in its own process (as a real controller would be its own device), paced at
the baud rate: a poll is `M1` CR (3 bytes) plus `M1,+dd.dddd` CR (12 bytes), 10 bits a byte, so the
limit is baud/150 polls/s. Also the driver's own CPU time per poll, measured unpaced.

    python bench/laser_polling.py
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.keyence_lkg import KeyenceLKG  # noqa: E402
from drivers.serial_ports import open_port  # noqa: E402


def _serve(conn, baud):
    from drivers.sim.keyence_sim import KeyenceSimulator

    sim = KeyenceSimulator(lambda: (1.2345e-3, -2e-3), baud=baud)
    conn.send(sim.port)
    conn.recv()
    sim.close()


def measure(baud: int | None, n: int) -> tuple[float, float]:
    a, b = mp.Pipe()
    p = mp.Process(target=_serve, args=(b, baud), daemon=True)
    p.start()
    try:
        d = KeyenceLKG(open_port(a.recv(), baud or 115200))
        d.poll(20)
        t, c = time.perf_counter(), time.process_time()
        d.poll(n)
        return n / (time.perf_counter() - t), (time.process_time() - c) / n
    finally:
        a.send("stop")
        p.join(5)


def main() -> None:
    print(f"{'baud':>8} {'limit polls/s':>14} {'achieved':>10} {'of limit':>9} {'driver CPU/poll':>16}")
    for baud, n in ((9600, 200), (115200, 3000)):
        rate, _ = measure(baud, n)
        limit = baud / 150
        print(f"{baud:>8} {limit:>14.1f} {rate:>10.1f} {rate / limit:>9.1%} {'':>16}")
    rate, cpu = measure(None, 5000)
    print(f"{'unpaced':>8} {'-':>14} {rate:>10.0f} {'-':>9} {cpu * 1e6:>13.1f} µs")


if __name__ == "__main__":
    main()
