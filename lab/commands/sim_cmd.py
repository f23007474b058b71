"""`lab sim serve`: the simulated rig in its own process, seen by `lab run` as hardware.

Hosts the generator (TCP, 127.0.0.1 only), the LK-G3000 (pty) and the amplifier's monitors (a SCPI
voltmeter), writes a hardware bench file pointing at them (runs on it need --arm, like any
hardware), and appends the amplifier's true output to a truth file (JSON lines). Stops on SIGTERM
or Ctrl-C. SIGUSR1 makes the generator drop its connections and refuse new ones for
--refuse-seconds (a generator that reboots or a network glitch, for rehearsing the watchdog).

The operator's hand: the laser spot starts at ``--spot`` (mm from the clamp; default the tip) and
moves when a line ``spot <mm>`` is typed on this process's input, as a person moves the real laser
when `lab run` asks. A film broken in one run stays broken, as a real one does: the next run finds
the output shorted at its first level and ends failed, saying so.
"""

from __future__ import annotations

from analysis.errors import InputError

import argparse
import dataclasses
import os
import signal
import sys
import threading
from pathlib import Path

from ..config import load_bench


def add_parser(sub) -> None:
    p = sub.add_parser("sim", help="the simulated rig as a separate process (lab sim serve)",
                       description="Host the simulated rig in its own process, reachable as hardware.")
    ss = p.add_subparsers(dest="sim_command", required=True)
    s = ss.add_parser("serve", help="serve the simulated rig's instruments until SIGTERM")
    s.add_argument("--bench", help="simulated bench TOML (default: the embedded simulated bench)")
    s.add_argument("--write-bench", required=True, help="write the hardware bench file for the served rig here")
    s.add_argument("--truth", help="append the amplifier's true output here (JSON lines)")
    s.add_argument("--laser", choices=("pty", "socket"), default="pty" if os.name == "posix" else "socket",
                   help="the LK-G link: a pty (POSIX) or pyserial's socket:// (default: pty where there is one)")
    s.add_argument("--refuse-seconds", type=float, default=1.0,
                   help="on SIGUSR1 the generator refuses connections this long (default 1 s)")
    s.add_argument("--spot", type=float, help="the laser spot's first distance from the clamp, mm (default: the tip); "
                   "type 'spot <mm>' on this process's input to move it")
    s.set_defaults(func=main)


def hardware_bench_text(cfg, rig) -> str:
    a = cfg.amplifier
    from drivers.sim.served_rig import CURRENT_CHANNEL, VOLTAGE_CHANNEL

    t = cfg.source.get("max_unattended")
    unattended = f"max_unattended = {t!r}\n" if t is not None else ""

    return f"""# Written by `lab sim serve` (pid {os.getpid()}): the simulated rig seen as hardware.
[bench]
name = "served simulated rig (pid {os.getpid()})"
kind = "hardware"

[amplifier]
gain = {a.gain!r}
polarity = {a.polarity}
max_output = {a.max_output!r}
limit_voltage = {cfg.limit_voltage!r}
voltage_monitor = {a.voltage_monitor!r}
current_monitor = {a.current_monitor!r}

[source]
kind = "generator"
address = "{rig.generator_address}"
channel = 1
{unattended}
[laser]
port = "{rig.laser_port}"
baud = {cfg.laser["baud"]}
unit = {cfg.laser["unit"]!r}
full_scale = {cfg.laser["full_scale"]!r}
surface = "{cfg.laser["surface"]}"

[monitors]
kind = "scpi"
address = "{rig.meter_address}"
voltage_channel = "{VOLTAGE_CHANNEL}"
current_channel = "{CURRENT_CHANNEL}"

{cfg.actuator.to_toml()}"""


def _hand(rig) -> None:
    """``spot <mm>`` lines on stdin move the simulated laser spot (the operator's hand)."""
    for line in sys.stdin:
        words = line.split()
        try:
            if len(words) != 2 or words[0] != "spot" or not float(words[1]) >= 0:
                raise ValueError
        except ValueError:
            print(f"lab sim serve: {line.strip()!r}: type 'spot <mm>' to move the laser spot", file=sys.stderr, flush=True)
            continue
        rig.bench.move_laser(float(words[1]) * 1e-3)
        print(f"lab sim serve: laser spot at {float(words[1]):g} mm", file=sys.stderr, flush=True)


def main(args: argparse.Namespace) -> int:
    cfg = load_bench(args.bench)
    if cfg.kind != "simulated":
        raise InputError(f"{cfg.path}: lab sim serve needs a simulated bench (bench.kind = \"simulated\")")
    if not args.refuse_seconds >= 0:
        raise InputError("--refuse-seconds: must be >= 0")
    from drivers.sim.served_rig import ServedRig

    from ..rig import sim_settings

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    settings = dataclasses.replace(sim_settings(cfg, paced=True), laser_transport=args.laser)
    if args.spot is not None and not args.spot >= 0:
        raise InputError("--spot: a distance from the clamp in mm, >= 0")
    rig = ServedRig(settings, truth=args.truth)
    if args.spot is not None:
        rig.bench.move_laser(args.spot * 1e-3)
    threading.Thread(target=_hand, args=(rig,), name="operator-hand", daemon=True).start()
    try:
        if hasattr(signal, "SIGUSR1"):
            signal.signal(signal.SIGUSR1, lambda *_: rig.refuse_generator(args.refuse_seconds))
        out = Path(args.write_bench)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(hardware_bench_text(cfg, rig), encoding="utf-8")
        os.replace(tmp, out)  # appears whole: a reader never sees half a bench file
        print(f"lab sim serve: generator {rig.generator_address}, laser {rig.laser_port}, monitors "
              f"{rig.meter_address}; bench file {out}", file=sys.stderr, flush=True)
        while not stop.wait(0.1):
            pass
    finally:
        rig.close()
    return 0
