"""The amplifier's source behind one interface; a bench's ``source.kind`` is resolved here, once.

A source works in source volts (the rig converts through the Trek virtual instrument first). Its
safety meaning, which every kind keeps:

- :meth:`Source.prepare` verifies the source (a generator's high-impedance load, its limits; a DAQ
  line's range) and leaves 0 V at the amplifier's input; nothing may be set before it.
- :meth:`Source.set_level` sets a level from software: it stays if the host dies (the watchdog's job).
- :meth:`Source.play` starts a hardware-timed segment that ends at 0 V by itself.
- :meth:`Source.check` raises if the source reports an error or its link is gone (while playing).
- :meth:`Source.safe_state` leaves 0 V at the amplifier's input from any state, never raises, and
  returns what it could not confirm.
- :meth:`Source.watchdog_spec` tells the watchdog process how to do the same on its own, and
  :meth:`Source.fresh_safe` is how it does it there (fresh connections: the dead run's died with it).

Adding a kind: one class registered with :func:`source_kind`, and one member of the bench model's
``source`` union (lab/bench_model.py), which says what the bench must give for it (``problems``)
and what it locks (``lock_keys``).
"""

from __future__ import annotations

import math
from typing import Callable, ClassVar

import numpy as np

from drivers.clock import Clock, RealClock
from drivers.daq_source import DaqSource, NidaqmxAo
from drivers.function_generator import PIECE_EDGE, PIECE_POINTS, FunctionGenerator, piece_fraction
from drivers.visa import open_resource
from protocols.plan import ARB_MAX_POINTS, Segment

ARB_MAX_RATE = 10_000.0  # S/s for a sine played as an arbitrary waveform
PIECE_FLOOR = 1e-3  # source V: a level below it is set as DC (an arbitrary waveform's amplitude floor)
RETRIGGER_MARGIN = 5e-3  # s after a piece's end before it is re-armed (a trigger inside a burst is undefined)
ToSource = Callable[[np.ndarray], np.ndarray]  # output volts -> source volts (refuses beyond the limit)

KINDS: dict[str, type["Source"]] = {}


def source_kind(name: str):
    def register(cls):
        cls.kind = name
        KINDS[name] = cls
        return cls
    return register


def open_source(cfg, sim=None, clock: Clock | None = None) -> "Source":
    """The source a bench describes (``sim``: the simulated bench it belongs to, if any; ``clock``: the
    run's, for the source's own deadlines)."""
    return KINDS[cfg.source["kind"]].from_bench(cfg, sim, clock or RealClock())


def sine_rate(seg: Segment, max_points: int | None) -> float:
    """Sample rate for a sine segment rendered as one waveform: 200 points a cycle (DAQ), or as many
    as ``max_points`` allow for the whole segment (a generator's arbitrary-waveform memory)."""
    if max_points is None:
        return min(100e3, 200.0 * seg.freq)
    return min(ARB_MAX_RATE, (max_points - 2) / seg.duration)


class Source:
    kind: ClassVar[str]

    @classmethod
    def from_bench(cls, cfg, sim, clock: Clock) -> "Source":  # pragma: no cover - abstract
        raise NotImplementedError

    identity: str = ""

    def prepare(self, v_low: float, v_high: float) -> None: ...
    def set_level(self, volts: float, what: str) -> None: ...
    def play(self, seg: Segment, to_source: ToSource) -> None: ...
    def check(self) -> None: ...
    def pet(self) -> None: ...

    def next_deadline(self) -> float | None:
        """Clock time by which the run must call :meth:`pet` (None: no deadline of the source's own)."""
        return None

    def fraction(self) -> float:
        """The fraction of the level the output is commanded to now (below 1 on a piece's edges)."""
        return 1.0

    def changed_at(self) -> float:
        """Clock time the source last changed its output by itself (a piece re-armed), or -inf."""
        return -math.inf

    def safe_state(self) -> list[str]:
        """0 V at the amplifier's input from any state; never raises; returns what it could not confirm."""
        raise NotImplementedError(f"a {self.kind} source has no safe state")  # the rig reports it as a failure

    def watchdog_spec(self) -> dict:
        """What the watchdog process needs to apply the safe state on its own (:meth:`fresh_safe`)."""
        raise NotImplementedError(f"a {self.kind} source cannot be watched")

    def release(self) -> None:
        """Give the output to a clocked acquisition that plays the waveforms (lab.acquisition)."""
        raise NotImplementedError(f"a {self.kind} source cannot be played by a DAQ acquisition")

    @staticmethod
    def fresh_safe(spec: dict) -> tuple[Callable[[], None], Callable[[], list[str]]]:  # pragma: no cover
        """(test, safe) for the watchdog process: ``test`` opens and closes a fresh connection from
        ``spec`` (:meth:`watchdog_spec`); ``safe`` applies the safe state on a fresh one."""
        raise NotImplementedError
    def close(self) -> None: ...

    def cannot_play(self, plan: list[Segment]) -> list[str]:
        """What in ``plan`` this source, as opened, cannot play (checked before arming)."""
        return []


@source_kind("generator")
class GeneratorSource(Source):
    """One channel of a SCPI function generator (drivers.function_generator)."""

    def __init__(self, address: str, channel: int, visa_library: str = "@py", *,
                 max_unattended: float | None = None, clock: Clock | None = None):
        self.address, self.channel, self.visa_library = address, int(channel), visa_library
        self.max_unattended = max_unattended
        self.clock = clock or RealClock()
        self.gen = self._connect()
        self.identity = self.gen.idn
        self._piece_end: float | None = None  # clock time the playing piece ends (None: no piece)
        self._rearmed = -math.inf  # clock time the piece was last re-armed

    @classmethod
    def from_bench(cls, cfg, sim, clock: Clock) -> "GeneratorSource":
        src = cfg.source
        address = sim.generator_address if sim is not None else src["address"]
        return cls(address, src["channel"], src.get("visa_library", "@py"), max_unattended=src.get("max_unattended"),
                   clock=clock)

    def cannot_play(self, plan: list[Segment]) -> list[str]:
        if self.gen.dialect.arb:
            return []
        why = [f"{seg.label}: {'a continuous ramp' if seg.kind == 'waveform' else 'a sine from a raised low level'} "
               "is played as an arbitrary waveform" for seg in plan
               if seg.kind == "waveform" or (seg.kind == "sine" and seg.ramp > 0)]
        if self.max_unattended is not None and any(seg.kind == "level" and seg.level != 0 for seg in plan):
            why.append("source.max_unattended: levels are played as arbitrary-waveform pieces")
        return [f"{w}, which this driver cannot load into the {self.gen.dialect.name} ({self.identity})" for w in why]

    def _connect(self) -> FunctionGenerator:
        return FunctionGenerator(open_resource(self.address, self.visa_library), channel=self.channel)

    def prepare(self, v_low: float, v_high: float) -> None:
        self.gen.prepare(v_low, v_high)

    def set_level(self, volts: float, what: str) -> None:
        """A level. With ``max_unattended`` every level off 0 V is a finite piece that the run re-arms
        (:meth:`pet`) before it ends; a level within a millivolt of 0 V is a DC level."""
        new_piece = False
        if self.max_unattended is None or abs(volts) < PIECE_FLOOR:
            self._piece_end = None
            self.gen.set_dc(volts)
        elif self._piece_end is None:
            self.gen.hold_piece(volts, self.max_unattended)
            new_piece = True
        else:
            self.gen.set_piece_level(volts)
        if not self.gen.output_is_on:  # off at the start, or switched off to change function
            self.gen.output(True)
        if new_piece:  # armed at its 0 V rest: play it
            self.gen.retrigger()
            self._rearmed = self.clock.now()
            self._piece_end = self._rearmed + self.max_unattended
        self.gen.check_errors(what)

    def next_deadline(self) -> float | None:
        """Clock time by which :meth:`pet` must be called to re-arm the playing piece (None: none plays)."""
        return None if self._piece_end is None else self._piece_end + RETRIGGER_MARGIN

    def play(self, seg: Segment, to_source: ToSource) -> None:
        self._piece_end = None  # the waveform replaces the piece
        g = self.gen  # the driver switches the output off while it reconfigures
        if seg.kind == "waveform":
            g.upload_arb("RUN", to_source(seg.wave), seg.wave_rate)
        elif seg.ramp > 0:  # a raised low level: one arbitrary waveform from 0 V back to 0 V
            rate = sine_rate(seg, ARB_MAX_POINTS)
            g.upload_arb("RUN", to_source(seg.render(rate)), rate)
        else:
            rest, peak = float(to_source(np.array(seg.low))), float(to_source(np.array(seg.high)))
            g.sine(seg.freq, min(rest, peak), max(rest, peak))
            # start and rest at the output's low level: the sine's minimum, or its maximum when inverting
            g.burst(seg.cycles, phase_deg=-90.0 if peak >= rest else 90.0)
        g.output(True)  # armed: the burst rests at its start level (0 V) until triggered
        g.trigger()

    def check(self) -> None:
        self.gen.check_errors("while playing")

    def pet(self) -> None:
        """Re-arm a piece that has played out (it rests at 0 V until then): never before its end, so the
        trigger cannot fall inside the burst, whatever the instrument does with one there."""
        if self._piece_end is not None and self.clock.now() >= self._piece_end + RETRIGGER_MARGIN - 1e-9:
            self.gen.retrigger()
            self._rearmed = self.clock.now()
            self._piece_end = self._rearmed + self.max_unattended

    def fraction(self) -> float:
        if self._piece_end is None:
            return 1.0
        return piece_fraction(self.clock.now() - self._rearmed, self.max_unattended)

    def changed_at(self) -> float:
        """The end of the piece's edge the output is in or last left: the rise after the re-arm, or
        (once the fall has begun) the next re-arm's, so no reading on an edge is judged settled."""
        if self._piece_end is None or self.max_unattended is None:
            return self._rearmed
        edge = PIECE_EDGE + 2 * self.max_unattended / PIECE_POINTS
        if self.clock.now() >= self._piece_end - edge:
            return self._piece_end + RETRIGGER_MARGIN + edge
        return self._rearmed + edge

    def safe_state(self) -> list[str]:
        self._piece_end = None
        failed = self.gen.safe_state()
        if failed:  # the link dropped: try once more on a fresh connection
            try:
                fresh = self._connect()
                retry = fresh.safe_state()
                failed = [] if not retry else failed + [f"reconnected, still: {r}" for r in retry]
                if not retry:
                    self.gen = fresh
            except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
                failed.append(f"reconnect failed: {exc}")
        return failed

    def watchdog_spec(self) -> dict:
        return {"kind": "generator", "address": self.address, "channel": self.channel,
                "visa_library": self.visa_library}

    @staticmethod
    def fresh_safe(spec: dict) -> tuple[Callable[[], None], Callable[[], list[str]]]:
        """(test, safe) for a SCPI generator: everything imported and a resource manager open now."""
        import pyvisa

        from drivers.function_generator import FunctionGenerator
        from drivers.visa import open_resource

        rm = pyvisa.ResourceManager(spec.get("visa_library", "@py"))

        def connect() -> FunctionGenerator:
            return FunctionGenerator(open_resource(spec["address"], timeout_ms=1000, rm=rm), channel=int(spec["channel"]))

        def test() -> None:
            gen = connect()
            gen.res.close()

        def safe() -> list[str]:
            gen = connect()
            try:
                failed = gen.safe_state()
                if not failed and gen.query(f"{gen.dialect.outp(gen.channel)}?") not in ("0", "OFF"):
                    failed = ["the output still reads on"]
                return failed
            finally:
                try:
                    gen.res.close()
                except Exception:  # noqa: BLE001
                    pass
        return test, safe

    def close(self) -> None:
        self.gen.res.close()


@source_kind("daq")
class DaqLineSource(Source):
    """One analog-output line of a DAQ (drivers.daq_source): no relay, its safe state is 0 V on the line."""

    def __init__(self, line: DaqSource, device: str | None, channel: str):
        self.line, self.device, self.channel = line, device, channel
        self.identity = line.idn

    @classmethod
    def from_bench(cls, cfg, sim, clock: Clock) -> "DaqLineSource":
        src = cfg.source
        rng = tuple(src["range"])
        if sim is not None:
            from drivers.sim.daq_sim import SimulatedAo

            backend = SimulatedAo(sim)
        else:
            backend = NidaqmxAo(src["device"], src["channel"], rng, hardware_watchdog=src.get("hardware_watchdog"),
                                chassis=src.get("chassis"))
        return cls(DaqSource(backend, rng), src.get("device"), src["channel"])

    def prepare(self, v_low: float, v_high: float) -> None:
        self.line.prepare(v_low, v_high)

    def set_level(self, volts: float, what: str) -> None:
        self.line.set_dc(volts)

    def play(self, seg: Segment, to_source: ToSource) -> None:
        rate = seg.wave_rate if seg.kind == "waveform" else sine_rate(seg, None)
        self.line.play(to_source(seg.render(rate)), rate)

    def check(self) -> None:
        pass  # no error queue: a lost device raises on the next write

    def pet(self) -> None:
        self.line.pet()

    def release(self) -> None:
        self.line.backend.release()  # the DAQ's own watchdog timer, where the bench arms one

    def safe_state(self) -> list[str]:
        return self.line.safe_state()

    def watchdog_spec(self) -> dict:
        return {"kind": "daq", "device": self.device, "channel": self.channel, "range": list(self.line.ao_range)}

    @staticmethod
    def fresh_safe(spec: dict) -> tuple[Callable[[], None], Callable[[], list[str]]]:
        """(test, safe) for a DAQ AO line: the driver's own safe state on a fresh task (the dead run's
        tasks died with it)."""
        from drivers.daq import import_nidaqmx
        from drivers.daq_source import NidaqmxAo

        rng = tuple(spec.get("range", (-10.0, 10.0)))

        def test() -> None:
            import_nidaqmx(spec["device"])

        def safe() -> list[str]:
            ao = NidaqmxAo(spec["device"], spec["channel"], rng)
            try:
                return ao.safe_state()
            finally:
                ao.close()
        return test, safe

    def close(self) -> None:
        self.line.close()
