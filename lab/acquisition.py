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

from .schema import LASER_STATE_CODES

STATES = {c: ReadingState(s) for s, c in LASER_STATE_CODES.items()}
MAX_LIVE_RATE = 500.0  # samples/s passed on to subscribers (the live window); every sample is recorded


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
            return self.backend.safe_state()
        except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
            return [f"DAQ acquisition safe state: {exc}"]


def run_clocked(plan: list[Segment], rig, recorder, monitor, note: Callable[[str, float | None], None],
                sig, subscribers, clock_t0: float, prompt: Callable[[Segment], None]) -> None:
    """Play and sample the whole plan on the DAQ's clock (see the module's docstring)."""
    from .rig import READ_GRACE, Reading

    acq: ClockedAcquisition = rig.acquisition
    clock = rig.clock
    rate = acq.rate
    every = max(1, int(rate // MAX_LIVE_RATE))
    total_read = 0
    distance = math.nan
    for stretch in stretches(plan):
        first = plan[stretch[0]]
        if first.move_laser and first.laser_distance is not None:
            prompt(first)  # at 0 V: the last stretch ended there on the device's clock
        segs = [plan[i] for i in stretch]
        cmd, idx, starts = render_stretch(segs, rate)
        dist = np.empty(len(segs))
        for j, s in enumerate(segs):
            distance = s.laser_distance if s.laser_distance is not None else distance
            dist[j] = distance
        rig.load_clocked(cmd)
        t_start = clock.now() - clock_t0
        rig.start_clocked()
        note(f"segments {stretch[0]}-{stretch[-1]}: one waveform of {cmd.size} samples at {rate:g} S/s on the DAQ "
             "clock", t_start)
        read, current = 0, -1
        while read < cmd.size:
            rig.heartbeat(READ_GRACE)
            sig.check()
            n = min(acq.block, cmd.size - read)
            b = acq.read(n)
            j = np.arange(read, read + n)
            t = t_start + j / rate
            seg_local = idx[read:read + n]
            block = dict(time=t, time_planned=t, voltage_command=cmd[read:read + n], voltage_monitor=b.voltage,
                         current_monitor=b.current, displacement=b.displacement, laser_distance=dist[seg_local],
                         laser_state=b.state, segment=(np.asarray(stretch, dtype=np.int32)[seg_local]))
            recorder.append_block(**block)
            for k in range(n):
                s_loc = int(seg_local[k])
                if s_loc != current:
                    current = s_loc
                    monitor.new_segment()
                    note(f"segment {stretch[s_loc]}: {segs[s_loc].label}", float(t_start + starts[s_loc] / rate))
                state = STATES[int(b.state[k])]
                reading = Reading(LaserReading(state, float(b.displacement[k]) if state is ReadingState.VALID
                                               else None), float(b.voltage[k]), float(b.current[k]))
                since = (read + k - starts[s_loc]) / rate if read + k < cmd.size - 1 else 0.0  # the end: a step to 0 V
                monitor.check(segs[s_loc], float(cmd[read + k]), reading, since)
            if subscribers:
                for k in range(0, n, every):
                    sample = {name: (v[k].item() if isinstance(v, np.ndarray) else v) for name, v in block.items()}
                    for s in subscribers:
                        s.on_sample(sample)
            read += n
        acquired = int(acq.backend.acquired)  # the device's own count, since this stretch's start
        rig.stop_clocked()
        total_read += read
        if acquired < read:
            raise InstrumentError(f"DAQ: the device counts {acquired} samples in this stretch, {read} were read")
    note(f"DAQ clock: {total_read} samples read and recorded at {rate:g} S/s", None)
