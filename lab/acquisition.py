"""Hardware-clocked acquisition: the plan played and sampled on one DAQ sample clock, in blocks.

On a bench with ``[acquisition] kind = "daq"`` every stretch of the plan between operator prompts
becomes one AO waveform at the acquisition rate (protocols.plan.render_stretch), ending at 0 V,
started with the AI task on its start trigger (NI's ai_ao_sync pattern). The AI task samples the
amplifier's voltage and current monitors and the LK-G3000's analog output on the same clock; the
engine reads it in blocks of ``acquisition.block`` seconds into preallocated arrays, appends every
block to the run file, and runs the interlocks on every sample of every block. A hold therefore
lasts exactly its samples on the device's clock (to half a sample period), whatever the host does,
and a breakdown is acted on within one block plus the safe state.

A read that fails (a buffer overflow, a lost device) raises, and the run's one ``finally``
(lab.engine) makes it safe. The serial LK-G reading is not used on this path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from drivers.daq import DaqBackend
from drivers.errors import InstrumentError
from drivers.keyence_lkg import LaserReading, ReadingState
from protocols.plan import Segment, render_stretch, stretches

from .interlocks import MONITOR_LAG
from .listeners import Listeners
from .reading import READ_GRACE, Reading
from .schema import LASER_STATE_CODES

STATES = {c: ReadingState(s) for s, c in LASER_STATE_CODES.items()}
MAX_LIVE_RATE = 500.0  # samples/s passed on to subscribers (the live window); every sample is recorded
SOURCE_CHECK_PERIOD = 1.0  # s between a generator's error-queue and link checks while it plays a waveform


@dataclass
class Block:
    """One block of converted samples (SI): output V, A, displacement m (NaN unless valid), state codes."""

    voltage: np.ndarray
    current: np.ndarray
    displacement: np.ndarray
    state: np.ndarray


class ClockedAcquisition:
    """The DAQ's AO + AI tasks as the run uses them, with the monitor and laser scales of the bench."""

    def __init__(self, backend: DaqBackend, acq: dict, ao_channel: str, ao_range: tuple[float, float],
                 to_output: Callable[[np.ndarray], np.ndarray], to_amps: Callable[[np.ndarray], np.ndarray]):
        self.backend, self.acq = backend, acq
        self.rate = float(acq["rate"])
        self.block = max(1, int(round(acq["block"] * self.rate)))
        self.ao_channel, self.ao_range = ao_channel, ao_range
        self.to_output, self.to_amps = to_output, to_amps
        self.configured = False

    @property
    def identity(self) -> str:
        return (f"{self.backend.identity}: AI {self.acq['voltage_channel']}, {self.acq['current_channel']}, "
                f"{self.acq['laser_channel']} at {self.rate:g} S/s")

    def configure(self) -> None:
        a = self.acq
        self.backend.configure(self.ao_channel, [a["voltage_channel"], a["current_channel"], a["laser_channel"]],
                               self.rate, self.ao_range, tuple(a["range"]))
        self.configured = True

    def read(self, n: int) -> Block:
        raw = self.backend.read_ai(n, timeout=max(2.0, 10.0 * n / self.rate))
        if raw.shape != (3, n) or not np.all(np.isfinite(raw)):
            raise InstrumentError(f"DAQ: a block of {raw.shape} with non-finite values; expected (3, {n})")
        lo, hi = self.acq["laser_valid"]
        lv = raw[2]
        state = np.where(lv >= hi, 2, np.where(lv <= lo, 3, 0)).astype(np.int8)
        disp = np.where(state == 0, self.acq["laser_offset"] + lv * self.acq["laser_scale"], math.nan)
        return Block(np.asarray(self.to_output(raw[0]), float), np.asarray(self.to_amps(raw[1]), float), disp, state)

    def safe_state(self) -> list[str]:
        """Both tasks stopped and closed, the AO line at 0 V (the source's own safe state follows)."""
        try:
            failed = self.backend.safe_state()
        except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
            failed = [f"DAQ acquisition safe state: {exc}"]
        return failed if self.ao_channel is not None else []  # AI alone: nothing of ours holds a voltage


class _Stretch:
    """One stretch being sampled: its segments, their commands, and the bookkeeping of a block."""

    def __init__(self, plan, stretch, rate, distance):
        self.ids, self.segs, self.rate = stretch, [plan[i] for i in stretch], rate
        self.dist = np.empty(len(self.segs))
        for j, s in enumerate(self.segs):
            distance = s.laser_distance if s.laser_distance is not None else distance
            self.dist[j] = distance
        self.distance = distance
        self.current = -1


def _process(st: _Stretch, b: Block, t: np.ndarray, cmd: np.ndarray, seg_local: np.ndarray, since: np.ndarray,
             recorder, monitor, note, tell: Listeners, every: int) -> None:
    """Record a block, then run the interlocks on each of its samples (the file holds the one that stopped it)."""
    block = dict(time=t, time_planned=t, voltage_command=cmd, voltage_monitor=b.voltage, current_monitor=b.current,
                 displacement=b.displacement, laser_distance=st.dist[seg_local], laser_state=b.state,
                 segment=np.asarray(st.ids, dtype=np.int32)[seg_local])
    recorder.append_block(**block)
    lag = max(1, round(MONITOR_LAG / (t[1] - t[0]))) if t.size > 1 else 1  # samples the monitor may trail by
    for k in range(t.size):
        s_loc = int(seg_local[k])
        if s_loc != st.current:
            st.current = s_loc
            monitor.new_segment()
            note(f"segment {st.ids[s_loc]}: {st.segs[s_loc].label}", float(t[k]))
        state = STATES[int(b.state[k])]
        reading = Reading(LaserReading(state, float(b.displacement[k]) if state is ReadingState.VALID else None),
                          float(b.voltage[k]), float(b.current[k]))
        monitor.check(st.segs[s_loc], float(cmd[k]), reading, float(since[k]), float(cmd[max(k - lag, 0)]))
    if tell.listening():
        for k in range(0, t.size, every):
            sample = {name: v[k].item() for name, v in block.items()}
            tell(lambda s, sample=sample: s.on_sample(sample))


def run_clocked(plan: list[Segment], rig, recorder, monitor, note: Callable[[str, float | None], None],
                sig, tell: Listeners, clock_t0: float, prompt: Callable[[Segment], None]) -> None:
    """Play and sample the whole plan on the DAQ's clock (see the module's docstring).

    With a DAQ source each stretch is one AO waveform on the AI clock. With any other source (a
    function generator) the AI task runs on its own clock, each segment is commanded in software
    when the samples before its planned start have been read, and the device's sample count is
    read right after the command: the command takes effect in the file from that sample on, and the
    change is then looked for on the voltage monitor; both are events in the file, so how the two
    clocks relate is measured, not assumed. Levels then last to the command latency (a few ms),
    not to the sample."""
    acq: ClockedAcquisition = rig.acquisition
    clock, rate = rig.clock, acq.rate
    every = max(1, int(rate // MAX_LIVE_RATE))
    total_read, distance, on_clock = 0, math.nan, rig.source_on_daq_clock
    check = _SerialCheck(rig, recorder, note, clock_t0, acq.acq.get("serial_check", 0.0))
    for stretch in stretches(plan):
        first = plan[stretch[0]]
        if first.move_laser and first.laser_distance is not None:
            if stretch[0] > 0 and not on_clock:
                rig.set_level(0.0)
                note("output to 0 V for the operator", None)
            rig.watch_idle(True)  # the monitors stay watched while the operator works
            prompt(first)  # at 0 V (a DAQ source's last waveform ended there on the device's clock)
            rig.watch_idle(False)  # (if the prompt raises, the safe state closes the task)
        st = _Stretch(plan, stretch, rate, distance)
        distance = st.distance
        if on_clock:
            cmd, idx, starts = render_stretch(st.segs, rate)
            rig.load_clocked(cmd)
        else:
            n_seg = [max(1, int(round(s.duration * rate))) for s in st.segs]
            starts = np.concatenate([[0], np.cumsum(n_seg)[:-1]]).astype(np.int64)
            cmd = np.zeros(int(sum(n_seg)))
            idx = np.repeat(np.arange(len(st.segs), dtype=np.int32), n_seg)
            rig.load_clocked(None)
        t_start = clock.now() - clock_t0
        rig.start_clocked()
        note(f"segments {stretch[0]}-{stretch[-1]}: {cmd.size} samples at {rate:g} S/s on the DAQ clock"
             + (", one waveform" if on_clock else "; commands in software, timed by the device's sample count"),
             t_start)
        k_cmd = starts.copy()  # where each segment's command takes effect (a DAQ source: as planned)
        pending, seen_from, playing = 0, None, False
        read, next_check = 0, SOURCE_CHECK_PERIOD * rate
        while read < cmd.size:
            rig.heartbeat(READ_GRACE)
            sig.check()
            if not on_clock and pending < len(st.segs) and read >= starts[pending]:
                seg = st.segs[pending]
                k0 = int(acq.backend.acquired)
                if seg.kind == "level":
                    rig.set_level(seg.level)
                else:
                    rig.start_segment(seg)
                k = max(read, min(int(acq.backend.acquired), cmd.size))  # the device's count: the clocks, related
                k_cmd[pending] = k
                tail = slice(k, cmd.size)
                cmd[tail] = (seg.level if seg.kind == "level"
                             else seg.command((np.arange(k, cmd.size) - k) / rate))
                note(f"segment {stretch[pending]} commanded within DAQ samples {k0}-{k} (in the file from {k}, "
                     f"{(k - starts[pending]) / rate * 1e3:+.1f} ms against the plan)", float(t_start + k / rate))
                seen_from = (pending, k, float(cmd[k - 1]) if k > 0 else 0.0, float(seg.peak if seg.kind != "level"
                                                                                      else seg.level))
                if playing:  # the waveform before this segment has ended: its errors and link, once more
                    rig.check_source()
                playing = seg.kind != "level"
                pending += 1
            nxt = starts[pending] if not on_clock and pending < len(st.segs) else cmd.size
            n = int(min(acq.block, max(1, nxt - read), cmd.size - read))
            b = acq.read(n)
            j = np.arange(read, read + n)
            seg_local = idx[read:read + n]
            since = (j - k_cmd[seg_local]) / rate
            since[since < 0] = 0.0
            if on_clock and read + n == cmd.size:
                since[-1] = 0.0  # the end: a step to 0 V
            if seen_from is not None:
                seen_from = _seen(seen_from, b.voltage, read, rate, note, t_start, stretch)
            _process(st, b, t_start + j / rate, cmd[read:read + n], seg_local, since, recorder, monitor, note,
                     tell, every)
            read += n
            check.maybe(t_start + read / rate)
            if playing and read >= next_check:  # a generator playing a waveform: its error queue and link
                rig.check_source()
                next_check = read + SOURCE_CHECK_PERIOD * rate
        if playing:
            rig.check_source()
            playing = False
        acquired = int(acq.backend.acquired)  # the device's own count, since this stretch's start
        rig.stop_clocked()
        total_read += read
        if acquired < read:
            raise InstrumentError(f"DAQ: the device counts {acquired} samples in this stretch, {read} were read")
    note(f"DAQ clock: {total_read} samples read and recorded at {rate:g} S/s", None)


class _SerialCheck:
    """The LK-G's serial reading, polled every ``period`` s of the run beside the analog one: a slow
    cross-check of the analog scale (lab inspect compares the two). It never stops a run: the
    analog reading is the measurement, and a link that fails is noted and left alone."""

    def __init__(self, rig, recorder, note, clock_t0: float, period: float):
        self.rig, self.recorder, self.note, self.t0 = rig, recorder, note, clock_t0
        self.period, self.next, self.lost = float(period), 0.0, period <= 0 or getattr(rig, "laser", None) is None

    def maybe(self, t_run: float) -> None:
        if self.lost or t_run < self.next:
            return
        self.next = t_run + self.period
        from drivers.errors import InstrumentLost

        try:
            r = self.rig.laser.read(1)
            value = r.value if r.ok else math.nan
            state = LASER_STATE_CODES[r.state.value]
        except InstrumentLost as exc:
            self.lost = True
            self.note(f"serial cross-check: the laser's link is lost ({exc}); the analog reading goes on", None)
            return
        except InstrumentError:
            value, state = math.nan, 4
        self.recorder.serial_reading(self.rig.clock.now() - self.t0, value, state)


def _seen(pending, voltage, read, rate, note, t_start, stretch):
    """Where the voltage monitor shows a commanded change (half-way from the old value to the new)."""
    seg, k_cmd, old, new = pending
    if abs(new - old) < 100.0:
        return None  # too small a step to time on the monitor
    half = np.nonzero(np.abs(voltage - old) >= 0.5 * abs(new - old))[0]
    if half.size:
        k = read + int(half[0])
        note(f"segment {stretch[seg]}: the change seen on the voltage monitor at DAQ sample {k} "
             f"({(k - k_cmd) / rate * 1e3:+.1f} ms after the command)", float(t_start + k / rate))
        return None
    return pending if (read - k_cmd) / rate < 1.0 else None  # give up after a second: the interlocks judge it
