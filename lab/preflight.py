"""Pre-flight: a protocol's plan against the rig, before anything is armed; every violation at once.

Lives in lab/ (it knows the amplifier, the source and the laser; protocols/ knows only time).
Currents use the actuator's capacitance from the model (analysis.electrical) at the largest stretch
it can reach (its failure state), so the estimate is conservative. Hardware-timed segments go
through the Trek virtual instrument's ``check_waveform``, the one current policy (I = C dV/dt; the
1 ms peak rating, the DC rating beyond 1 ms, the rms rating; slew); a level step is the charge C·ΔV
against what the amplifier's peak rating delivers within that same 1 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.actuator import Actuator
from analysis.curve import analyse
from analysis.electrical import capacitance
from drivers.trek import TrekAmplifier, TrekSpec
from protocols.load import ProtocolError
from protocols.model import Protocol
from protocols.files import MAX_SAMPLES
from protocols.plan import ARB_MAX_POINTS, ARB_MIN_POINTS_PER_CYCLE, Segment, compile_plan, plan_duration


@dataclass(frozen=True)
class BenchLimits:
    """What the bench allows (SI), gathered by lab.config from the bench file."""

    limit_voltage: float  # V at the amplifier output (configured, ≤ the rating)
    gain: float  # V/V
    polarity: int  # +1 non-inverting, -1 inverting
    source_range: tuple[float, float]  # source volts
    slew_rate: float  # V/s
    dc_current: float  # A
    peak_current: float  # A, for at most 1 ms
    rms_current: float  # A
    source_load: str  # "INF" required
    arb_supported: bool
    arb_max_points: int | None  # a generator's arbitrary-waveform memory; None for a DAQ line (no limit)
    laser_rate: float | None  # polls/s the laser link sustains (None: no laser)
    laser_full_scale: float | None  # m
    actuator: Actuator | None
    amplifier: TrekSpec  # the current policy: drivers.trek.TrekAmplifier.check_waveform
    acquisition_rate: float | None = None  # S/s of a hardware-clocked acquisition (None: the laser is polled)
    measured_length: float | None = None  # m: the actuator's active length as measured ([specimen])
    max_unattended: float | None = None  # s a hardware-timed segment may outlive a dead host (None: no bound)
    piece_edge: float | None = None  # s each level's pieces take to rise from 0 V and fall back (None: no pieces)


def validate(p: Protocol, limits: BenchLimits, source: str = "protocol") -> tuple[list[Segment], list[str]]:
    """(plan, warnings) or ProtocolError listing every violation with the limit it breaks."""
    problems: list[str] = []
    warnings: list[str] = []
    segs = compile_plan(p)
    if limits.source_load.upper() not in ("INF", "INFINITY", "HIGHZ"):
        problems.append(f"bench source.load: {limits.source_load!r}: the generator must drive the amplifier at "
                        "high impedance (INF); at 50 Ω the real voltage is twice the programmed one")
    peak = max((s.peak for s in segs), default=0.0)
    if peak > limits.limit_voltage:
        key = {"bending_ramp": "ramp.stop_voltage", "sinusoid": "drive.high_voltage", "step_hold": "hold.voltages"}[p.kind]
        problems.append(f"{key}: {peak:g} V exceeds the amplifier limit {limits.limit_voltage:g} V")
    src_peak = limits.polarity * peak / limits.gain  # an inverting amplifier takes negative source volts
    if not limits.source_range[0] - 1e-12 <= src_peak <= limits.source_range[1] + 1e-12:
        problems.append(f"source: {src_peak:g} V at the source is outside its range {limits.source_range} V")
    rates = [getattr(p, "sample_rate", 0.0)]
    if p.kind == "bending_ramp" and p.mode == "staircase":
        rates = [p.samples_per_step / p.dwell]
    if limits.acquisition_rate is not None:  # every sample on the DAQ clock: the bench's rate must cover the plan's
        if max(rates) > limits.acquisition_rate:
            problems.append(f"sample rate: {max(rates):g} Hz exceeds the bench's acquisition.rate "
                            f"{limits.acquisition_rate:g} S/s")
        n_daq = plan_duration(segs) * limits.acquisition_rate
        if n_daq > MAX_SAMPLES:
            problems.append(f"{plan_duration(segs):.0f} s at the bench's acquisition.rate {limits.acquisition_rate:g} S/s "
                            f"is {n_daq:.3g} samples, more than {MAX_SAMPLES}")
    elif limits.laser_rate is not None and max(rates) > limits.laser_rate:
        problems.append(f"sample rate: {max(rates):g} Hz exceeds what the laser link sustains "
                        f"({limits.laser_rate:g} polls/s)")
    if p.kind == "sinusoid":
        for f in p.frequencies:
            if p.sample_rate < 8 * f:
                warnings.append(f"drive.sample_rate: {p.sample_rate:g} Hz is under 8 samples per cycle at {f:g} Hz")
    if any(s.kind == "waveform" for s in segs) and not limits.arb_supported:
        problems.append("ramp.mode: \"continuous\" needs arbitrary waveforms, which this bench's source does not "
                        "support (use a staircase)")
    for s in segs:
        if s.kind != "level" and limits.max_unattended is not None and s.duration > limits.max_unattended + 1e-9:
            problems.append(f"{s.label}: a {s.duration:.4g} s hardware-timed waveform would play on to its end if "
                            f"the host died, longer than the bench's source.max_unattended {limits.max_unattended:g} s "
                            "(raise it to accept that, or use shorter segments)")
        if s.kind == "waveform" and s.wave.size > ARB_MAX_POINTS:
            problems.append(f"{s.label}: {s.wave.size} points exceed {ARB_MAX_POINTS}")
        if s.kind == "sine" and s.ramp > 0 and limits.arb_max_points is not None:
            per_cycle = (limits.arb_max_points - 2) / s.duration / s.freq
            if per_cycle < ARB_MIN_POINTS_PER_CYCLE:
                problems.append(f"drive at {s.freq:g} Hz: with low_voltage > 0 the drive is played as one arbitrary "
                                f"waveform that ramps to 0 V at its end, and {s.cycles} cycles leave "
                                f"{per_cycle:.3g} of the generator's {limits.arb_max_points} points a cycle (at least "
                                f"{ARB_MIN_POINTS_PER_CYCLE} needed): use fewer cycles, low_voltage = 0, or a DAQ source")
    a = limits.actuator
    if a is not None:
        res = analyse(a)
        c = float(capacitance(a, max(res.failure.lam, res.lambda_1i)))
        _check_currents(segs, c, limits, problems)
        if p.kind == "bending_ramp":
            length = limits.measured_length or res.length  # the measured length, where there is one
            what = "measured length" if limits.measured_length else "length the model predicts"
            for i, m in enumerate(p.laser_positions):
                if m.distance > length:
                    problems.append(f"laser_positions[{i}].distance: {m.distance * 1e3:.4g} mm is beyond the "
                                    f"actuator's {what}, {length * 1e3:.4g} mm" + ("" if limits.measured_length else
                                    " (give [specimen] active_length if it was measured)"))
        if peak >= res.failure.voltage and res.failure.voltage > 0:
            warnings.append(f"the model predicts failure ({res.failure_mode}) at {res.failure.voltage / 1e3:.4g} kV, "
                            f"below the protocol's peak {peak / 1e3:.4g} kV: the run is expected to end there")
    if problems:
        raise ProtocolError(source, problems)
    return segs, warnings


def _check_currents(segs: list[Segment], c: float, limits: BenchLimits, problems: list[str]) -> None:
    amp = TrekAmplifier(limits.amplifier, limits.limit_voltage)
    prev = 0.0
    for s in segs:
        if s.move_laser and s is not segs[0]:
            prev = 0.0  # the engine brings the output to 0 V while the operator moves the spot
        if s.kind == "level":
            dq = c * abs(s.level - prev)
            if dq > limits.peak_current * 1e-3:
                problems.append(f"{s.label}: a {abs(s.level - prev):g} V step into {c * 1e9:.3g} nF needs "
                                f"{dq * 1e6:.3g} µC, more than {limits.peak_current * 1e3:g} mA can give in 1 ms")
            if limits.piece_edge and c * abs(s.level) / limits.piece_edge > limits.dc_current:
                problems.append(f"{s.label}: the level's pieces rise from 0 V in {limits.piece_edge * 1e3:g} ms, "
                                f"{c * abs(s.level) / limits.piece_edge * 1e3:.3g} mA into {c * 1e9:.3g} nF, more than "
                                f"the amplifier's {limits.dc_current * 1e3:g} mA DC rating")
            prev = s.level
            continue
        if s.kind == "waveform":
            t = np.arange(s.wave.size) / s.wave_rate
            v = s.wave
        else:  # the ramps and the first cycles (the current repeats every cycle)
            span = min(s.duration, s.ramp + 4.0 / s.freq)
            t = np.linspace(0.0, span, max(256, int(256 * span * s.freq)))
            v = s.command(t)
        for bad in amp.check_waveform(t, v, c):
            problems.append(f"{s.label}: {bad} into {c * 1e9:.3g} nF")
        prev = float(v[-1])
