"""Commissioning: measure on the rig what no manual confirms, and keep the answer beside the bench.

`lab commission --bench FILE --arm` runs these checks at low voltage and writes
``FILE.commission.json`` (the instruments' identities, the date, each check's measurement);
`lab run --arm` on that bench refuses high voltage while the record is missing, names other
instruments than the rig's, or has a failing check, unless the run is given ``--uncommissioned``
(recorded in the run file).

The wiring (docs/rig.md): the amplifier disabled or disconnected, the generator's output wired to
the meter's voltage-monitor channel, its current channel left open. Every check drives at most
:data:`LEVEL` source volts. With the amplifier connected instead, at the Trek's 1000 V/V and
1000 V/V monitor, the meter reads the same volts, so the simulated rig is commissioned as it
stands. What each check settles (``../shared/notes/manuals.md``):

- ``scan_order``: a DC level reads on the voltage channel, not the current one (the meter's scan
  order and the wiring; F6).
- ``idle_level``: a sine burst armed but not triggered rests at its start phase, 0 V (documented
  for gated bursts only; F4).
- ``trigger_sync``: whether ``*OPC?`` waits for a triggered burst (measured, for the record: the
  driver never relies on either answer; F1).
- ``off_mid_burst``: ``OUTP OFF`` sent during a burst takes the output to 0 V at once (F1).
- ``laser_rate``: polls per second through the real link (a USB-serial adapter's latency timer
  caps it far below the baud rate's figure); runs on the bench are held to it.

Not measured here yet, each a gap the issue tracker names: the DAQ's hardware-watchdog expiry, the
LK-G analog output with no target, the monitor scales on a known load.
"""

from __future__ import annotations

import datetime
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .rig import COMMAND_GRACE

RECORD_SUFFIX = ".commission.json"
LEVEL = 0.5  # source volts every check drives
LEVEL_TOLERANCE = 0.1  # of LEVEL: a reading within this is the level, below it 0 V
OFF_WITHIN = 0.5  # s: OUTP OFF mid-burst must reach 0 V within this
SETTLE = 0.3  # s for a level to reach the meter
LASER_POLLS = 100


@dataclass
class Check:
    name: str
    ok: bool
    measured: dict
    detail: str


def record_path(bench: str | Path) -> Path:
    p = Path(bench)
    return p.with_name(p.name + RECORD_SUFFIX)


def _monitor(rig) -> tuple[float, float]:
    """(voltage channel, current channel) in the meter's own volts."""
    return rig.monitor_inputs.read()


def _near(v: float, target: float) -> bool:
    return abs(v - target) <= LEVEL_TOLERANCE * LEVEL


def check_scan_order(rig, gen) -> Check:
    gen.set_dc(LEVEL)
    gen.output(True)
    time.sleep(SETTLE)
    vm, im = _monitor(rig)
    gen.output(False)
    ok = _near(vm, LEVEL) and _near(im, 0.0)
    detail = (f"{LEVEL:g} V read {vm:.4g} V on the voltage channel, {im:.4g} V on the current channel" +
              ("" if ok else ": swapped (the meter's scan order or the wiring)" if _near(im, LEVEL) else
               ": the level did not reach the voltage channel (the wiring)"))
    return Check("scan_order", ok, {"voltage_channel": vm, "current_channel": im}, detail)


def check_idle_level(rig, gen) -> Check:
    gen.sine(1.0, 0.0, LEVEL)
    gen.burst(1, phase_deg=-90.0)
    gen.output(True)
    time.sleep(SETTLE)
    vm, _ = _monitor(rig)
    gen.output(False)
    ok = _near(vm, 0.0)
    return Check("idle_level", ok, {"idle": vm}, f"an armed, untriggered 0-{LEVEL:g} V sine burst rests at "
                 f"{vm:.4g} V" + ("" if ok else ": not at its start phase; a drive would put that on the film "
                                  "before its trigger"))


def _flat_burst(gen, seconds: float) -> None:
    points = 400
    gen.upload_arb("COMM", np.concatenate([[0.0], np.full(points - 2, LEVEL), [0.0]]), points / seconds)
    gen.output(True)
    gen.trigger()


def check_trigger_sync(rig, gen, seconds: float) -> Check:
    _flat_burst(gen, seconds)
    was = gen.res.timeout
    gen.res.timeout = int((seconds + 5.0) * 1000)
    t = time.monotonic()
    try:
        gen.query("*OPC?")
    finally:
        gen.res.timeout = was
    waited = time.monotonic() - t
    gen.output(False)
    waits = waited > 0.5 * seconds
    return Check("trigger_sync", True, {"opc_seconds": waited, "burst_seconds": seconds},
                 f"*OPC? answered {waited:.3g} s after the trigger of a {seconds:g} s burst: it "
                 + ("waits for the burst (the driver synchronises on the error queue instead)" if waits
                    else "answers at once"))


def check_off_mid_burst(rig, gen, seconds: float) -> Check:
    _flat_burst(gen, seconds)
    time.sleep(seconds / 3)
    before, _ = _monitor(rig)
    t = time.monotonic()
    gen.output(False)
    latency = None
    while time.monotonic() - t < seconds:
        vm, _ = _monitor(rig)
        if _near(vm, 0.0):
            latency = time.monotonic() - t
            break
        time.sleep(0.01)
    ok = _near(before, LEVEL) and latency is not None and latency <= OFF_WITHIN
    detail = (f"the burst read {before:.4g} V; OUTP OFF mid-burst reached 0 V " +
              (f"in {latency:.3g} s" if latency is not None else f"not within {seconds:g} s") +
              ("" if ok else f" (must within {OFF_WITHIN:g} s: a safe state sent during a burst would wait for its end)"))
    return Check("off_mid_burst", ok, {"before": before, "latency": latency}, detail)


def check_laser_rate(rig) -> Check:
    t = time.monotonic()
    for _ in range(LASER_POLLS):
        rig.laser.read(1)
    rate = LASER_POLLS / (time.monotonic() - t)
    return Check("laser_rate", True, {"polls_per_second": rate}, f"{rate:.4g} polls/s through the link")


def run_checks(rig, burst_seconds: float) -> list[Check]:
    """Every check the bench allows, each ending with the output off (the caller makes the rig safe).
    Before each, the rig's watchdog is told how long it may take (a burst, a query waiting for it)."""
    checks: list[Check] = []
    gen = getattr(rig.source, "gen", None)

    def run(check, *args) -> Check:
        rig.heartbeat(COMMAND_GRACE + 2 * burst_seconds)
        return check(rig, *args)
    if gen is None or rig.monitor_inputs is None:
        checks.append(Check("generator", True, {}, "not applicable: the generator checks need a generator source "
                            "and SCPI monitors (a DAQ rig's checks are not built yet)"))
    else:
        scan = run(check_scan_order, gen)
        checks += [scan, run(check_trigger_sync, gen, burst_seconds)]
        if scan.ok:  # the other two read the voltage channel
            checks += [run(check_idle_level, gen), run(check_off_mid_burst, gen, burst_seconds)]
        else:
            blind = "not measured: the voltage channel does not read the source (scan_order)"
            checks += [Check("idle_level", False, {}, blind), Check("off_mid_burst", False, {}, blind)]
    if rig.laser is not None:
        checks.append(run(check_laser_rate))
    return checks


def commission(cfg, burst_seconds: float = 3.0) -> dict:
    """Open and arm the rig (its watchdog too), run the checks, make it safe; the record, written."""
    from .operator import NoOperator
    from .rig import Rig

    path = record_path(cfg.path)
    rig = Rig(cfg, operator=NoOperator())  # nothing here asks for the laser to move
    try:
        rig.arm(confirmed=True, log_path=path.with_name(path.name + ".watchdog.log"))
        checks = run_checks(rig, burst_seconds)
    finally:
        failed = rig.safe_state()
        rig.close()
    record = {"bench": str(cfg.path), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "identities": rig.identities, "checks": [asdict(c) for c in checks],
              "passed": all(c.ok for c in checks) and not failed, "safe_state_failed": failed}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=float) + "\n", encoding="utf-8")
    tmp.replace(path)
    return record


def read_record(cfg) -> dict | None:
    p = record_path(cfg.path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        return {"unreadable": f"{p}: {exc}"}


def gate_problems(cfg, identities: dict[str, str]) -> list[str]:
    """Why this rig may not be energised on its commissioning record (empty: it may)."""
    rec = read_record(cfg)
    p = record_path(cfg.path)
    again = f"run `lab commission --bench {cfg.path} --arm`, or give --uncommissioned"
    if rec is None:
        return [f"{p}: no commissioning record: {again}"]
    if "unreadable" in rec:
        return [f"{rec['unreadable']}: {again}"]
    out = [f"{p}: {kind} is {identities.get(kind)!r}, commissioned as {was!r}: {again}"
           for kind, was in rec.get("identities", {}).items() if identities.get(kind) != was]
    out += [f"{p}: check {c['name']} failed on {rec.get('date', '?')}: {c['detail']}: fix it and {again}"
            for c in rec.get("checks", []) if not c.get("ok")]
    return out


def laser_rate(cfg) -> float | None:
    """The polled laser rate the bench's commissioning measured (None: not measured)."""
    rec = read_record(cfg) or {}
    for c in rec.get("checks", []):
        if c.get("name") == "laser_rate" and c.get("ok"):
            return float(c["measured"]["polls_per_second"])
    return None
