"""The simulated bench: generator (or DAQ AO) → Trek amplifier → actuator → laser, coupled.

The unchanged drivers talk to it over real byte streams: the generator simulator on a TCP socket
(pyvisa-py), the LK-G3000 simulator on a pty (pyserial); the DAQ is simulated at the API seam
(drivers.daq.DaqBackend), since NI-DAQmx has no byte protocol to speak.

Physics advances lazily to the clock's time whenever anything is observed, in substeps (≤ 0.5 ms
while the source moves; one exact step while it holds still):
- amplifier: gain, output clipped to its rating, slew-limited and current-limited (a step into the
  capacitive load charges at the peak current); current C(λ) dV/dt + V/R_leak; overcurrent beyond
  the DC rating for > 1 ms (or the injected fault) trips the output to 0 V;
  monitors with noise;
- actuator: the model's angle (drivers.sim.scene) followed with a first-order lag; breakdown at a
  voltage drawn near where the film gives way (analysis.curve.rupture: breakdown, EMI or the stretch
  bound, not loss of tension; or set in the faults), seen as a current spike
  and a collapse of the output voltage; a broken actuator stays a short;
- laser: the forward ray cast of drivers.sim.scene, plus a reference offset and noise, within the
  sensor's range.
"""

from __future__ import annotations

import math
import os
import random
import threading
from dataclasses import dataclass, field

import numpy as np

from analysis.actuator import Actuator
from analysis.electrical import capacitance
from drivers.clock import Clock, VirtualClock
from drivers.trek import TrekSpec

from .faults import Faults
from .generator_sim import GeneratorSimulator
from .keyence_sim import KeyenceSimulator
from .scene import BendingScene, CrawlerScene


@dataclass
class SimSettings:
    """Everything about the simulated rig that a real rig would have as physics."""

    actuator: Actuator
    scene: str = "bending"  # or "crawler"
    seed: int = 0
    lag_time: float = 0.02  # s, the actuator's mechanical lag
    leak_resistance: float = 1e11  # Ω
    breakdown_spread: float = 0.03  # relative σ of the breakdown voltage about where the film gives way
    laser_surface: str = "active"  # the surface the spot is on: "active" (convex) or "inactive"
    laser_offset: float = 0.5e-3  # m, the reading at rest (the analysis zeroes on the 0 V reading)
    laser_noise: float = 0.5e-6  # m rms
    laser_full_scale: float = 0.04  # m (e.g. LK-G152: ±40 mm)
    laser_baud: int | None = None  # pace the pty at this baud rate (None: as fast as possible)
    monitor_noise: float = 1e-4  # V rms on the monitor outputs
    spot_error: float = 0.0  # m rms: where the operator really puts the spot, about where asked
    monitor_bandwidth: float | None = None  # Hz, first-order, as the DAQ samples the monitors (None: unlimited)
    truth_material: str = "neo-hookean"  # the film the simulated world solves with ([sim.truth] model)
    truth_layers: str = "uniform"  # and its layers: "uniform" (the paper's) or "per-layer"
    truth_crawler: str = "friction-physics"  # the crawler scene's stride: physics, or "calibrated-table"
    truth_dynamics: str = "equilibrium"  # the film: equilibrium with lag_time, or "viscoelastic" (tier 4's
    # default branches, massless: analysis.dynamics.Stepper; the lag is then the film's own)
    laser_transport: str = "pty" if os.name == "posix" else "socket"  # the LK-G link: a pty or socket://
    amplifier: TrekSpec = field(default_factory=TrekSpec)
    faults: Faults = field(default_factory=Faults)


def _sine_of(t0: float, rate: float, wave: np.ndarray) -> tuple[float, float, float, float] | None:
    """(t0, t_end, frequency, peak-to-peak) of a DAQ waveform made of whole sine cycles, for the
    crawler scene (which knows strides per cycle, not waveforms); None for anything else."""
    mid = 0.5 * (wave.max() + wave.min())
    ups = np.count_nonzero((wave[:-1] < mid) & (wave[1:] >= mid))
    if ups < 1 or wave.max() - wave.min() <= 0:
        return None
    duration = (wave.size - 1) / rate
    return t0, t0 + duration, ups / duration, float(wave.max() - wave.min())


CAUSAL = 1e-9  # s: a step's target is the source this long before its end


def _sample_index(t: float, t0: float, rate: float) -> int:
    """The AO sample playing at t: sample k from t0 + k/rate on, a clock edge's rounding forgiven."""
    return math.floor((t - t0) * rate + 1e-9)


class SimulatedBench:
    """A running simulated rig. Use as a context manager; ``close()`` stops the simulators."""

    MAX_STEP = 5e-4

    def __init__(self, settings: SimSettings, clock: Clock | None = None):
        self.s = settings
        self.clock = clock or VirtualClock()
        self.rng = random.Random(settings.seed)
        self.np_rng = np.random.default_rng(settings.seed)
        self._lock = threading.RLock()
        a = settings.actuator
        self.bending = BendingScene(a, material=self.s.truth_material, layers=self.s.truth_layers)
        self.crawler = CrawlerScene(a, settings.truth_crawler) if settings.scene == "crawler" else None
        self.visco = None
        if settings.truth_dynamics == "viscoelastic":
            from analysis.dynamics import Stepper, Viscoelastic

            self.visco = Stepper(a, Viscoelastic(), self.s.truth_material, self.s.truth_layers)
        f = settings.faults
        self.breakdown_voltage = (f.breakdown_voltage if f.breakdown_voltage is not None else
                                  self.bending.rupture.voltage * (1 + settings.breakdown_spread * self.rng.gauss(0, 1)))
        # state (the truth tests assert on)
        self.t = self.clock.now()
        self.output = 0.0  # V at the amplifier output
        self.current = 0.0  # A
        self.theta = 0.0  # rad
        self.position = 0.0  # m, crawler
        self.tripped = False
        self.broken = False
        self.peak_output = 0.0
        self.peak_current = 0.0
        self.laser_distance = self.bending.length  # m from the clamp: the tip
        self._over_dc_for = 0.0
        self._daq_ao: tuple[float, float, np.ndarray] | None = None  # (t0, rate, volts)
        self._daq_changes = np.empty(0, int)  # the AO waveform's indices where its value changes
        self._daq_sine: tuple[float, float, float, float] | None = None  # (t0, t_end, Hz, source Vpp)
        self.generator = GeneratorSimulator(clock=self.clock.now, faults=f)
        self.generator.before_change = self.advance
        self.sampler = None  # a clocked DAQ (drivers.sim.daq_sim.SimulatedDaq): sampled at its clock edges
        self.enable = None  # the amplifier's HV enable line (drivers.sim.enable_sim), where the bench has one
        self.laser = KeyenceSimulator(self._laser_values, baud=settings.laser_baud, clock=self.clock.now,
                                      faults=f, full_scale=settings.laser_full_scale, seed=settings.seed,
                                      transport=settings.laser_transport)

    # ---- lifecycle ----
    def close(self) -> None:
        self.laser.close()
        self.generator.close()

    def __enter__(self) -> "SimulatedBench":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def generator_address(self) -> str:
        return self.generator.address

    @property
    def laser_port(self) -> str:
        return self.laser.port

    def move_laser(self, distance: float) -> None:
        """The operator moves the spot to ``distance`` (m) from the clamp."""
        with self._lock:
            self.advance()
            err = self.s.spot_error
            self.laser_distance = float(distance) + (self.rng.gauss(0.0, err) if err > 0 else 0.0)  # the hand's error

    # ---- the source the amplifier sees ----
    def source_voltage(self, t: float) -> float:
        if self._daq_ao is not None:
            t0, rate, wave = self._daq_ao
            k = _sample_index(t, t0, rate)
            return 0.0 if k < 0 else float(wave[min(k, wave.size - 1)])
        return self.generator.output_voltage(t)

    def daq_play(self, t0: float, rate: float, volts: np.ndarray) -> None:
        with self._lock:
            self.advance()
            self._daq_ao = (t0, rate, np.asarray(volts, float))
            self._daq_changes = np.flatnonzero(np.diff(self._daq_ao[2]) != 0) + 1
            self._daq_sine = _sine_of(t0, rate, self._daq_ao[2]) if self.crawler is not None else None

    def daq_level(self, volts: float) -> None:
        """A level written on demand to the DAQ's AO line: it holds until the next write."""
        with self._lock:
            self.advance()
            self._daq_ao = (self.clock.now(), 1.0, np.array([float(volts)]))
            self._daq_changes = np.empty(0, int)
            self._daq_sine = None

    def daq_stop(self) -> None:
        with self._lock:
            self.advance()
            self._daq_ao = None

    # ---- physics ----
    def advance(self, t: float | None = None) -> None:
        """Integrate the rig up to time t (default: the clock's now)."""
        with self._lock:
            t = self.clock.now() if t is None else t
            while True:
                edge = self.sampler.next_edge() if self.sampler is not None else None
                if edge is not None and edge <= min(t, self.t) + 1e-9:
                    self.sampler.take(self)  # a DAQ clock edge reached: the state then, not later
                    continue
                if not self.t < t - 1e-9:  # sub-nanosecond remainders of clock arithmetic are not steps
                    break
                end = t if edge is None else min(t, edge)
                static = self._source_static()
                until = (self.generator.constant_until(self.t) if self._daq_ao is None else
                         self._daq_constant_until(self.t)) if static else math.inf
                if self.enable is not None and self.enable.expires_at() > self.t:
                    until = min(until, self.enable.expires_at())  # the device disables HV by itself then
                if static and edge is not None and self._held_edges(min(t, until)):
                    continue
                self._step((min(end, until) - self.t) if static else min(self.MAX_STEP, end - self.t))

    def _held_edges(self, stop: float) -> bool:
        """A held, settled output up to ``stop``: every DAQ clock edge in it taken at once, the film's
        lag in closed form (the same exponential as :meth:`_step`). False where that does not hold
        (a viscoelastic film, a fault still to come, fewer than two edges): step edge by edge."""
        f = self.s.faults
        if self.visco is not None or (f.overcurrent_at is not None and self.t < f.overcurrent_at):
            return False
        times = self.sampler.edges_until(stop)
        if times.size < 2:
            return False
        self._step(times[0] - self.t)  # the exact step to the first edge: output, current, θ there
        t0, theta0 = self.t, self.theta
        if self.broken:
            theta = np.full(times.size, theta0)
        else:
            th_eq = self.bending.equilibrium_angle(self.output)
            theta = th_eq + (theta0 - th_eq) * np.exp(-(times - t0) / self.s.lag_time)
        self.sampler.take_held(self, times, theta)
        self.t, self.theta = float(times[-1]), float(theta[-1])
        return True

    def _daq_constant_until(self, t: float) -> float:
        """The time up to which the DAQ's AO keeps its value at ``t`` (its waveform is a staircase of
        samples on the clock, holding its last one)."""
        t0, rate, wave = self._daq_ao
        k = _sample_index(t, t0, rate)
        i = int(np.searchsorted(self._daq_changes, k, side="right"))
        return t0 + int(self._daq_changes[i]) / rate if i < self._daq_changes.size else math.inf

    def _source_static(self) -> bool:
        if self._daq_ao is not None:
            moving = self._daq_constant_until(self.t) <= self.t
        else:
            c = self.generator.ch[1]
            moving = c.output and (c.func == "SIN" or (c.func == "ARB" and self.generator.constant_until(self.t) <= self.t))
        # the output at its target: one exact step (the film's lag relaxes exponentially towards the
        # held output's angle, exact for any step; the viscoelastic film integrates its own)
        settled = abs(self._target(self.t) - self.output) < 1e-9
        return not moving and settled

    def add_enable_line(self, timeout: float):
        """The amplifier's HV enable, a DAQ line under a hardware watchdog of ``timeout`` s (low: 0 V)."""
        from .enable_sim import SimulatedEnableLine

        self.enable = SimulatedEnableLine(self.clock.now, timeout, before_change=self.advance)
        return self.enable

    def _target(self, t: float) -> float:
        disabled = self.enable is not None and not self.enable.high_at(t)
        return 0.0 if (self.tripped or self.broken or disabled) else self._unbroken_target(t)

    def _unbroken_target(self, t: float) -> float:
        spec = self.s.amplifier
        v = spec.gain * spec.polarity * self.source_voltage(t)
        return max(-spec.max_output, min(spec.max_output, v))

    def _theta_eq(self) -> float:
        return self.bending.equilibrium_angle(self.output) if not self.broken else self.theta

    def _step(self, dt: float) -> None:
        """Integrate dt towards what the source drives during it: a change at its very end is felt
        after it (an AI conversion on the clock edge that updates the AO sees the old output)."""
        spec, s = self.s.amplifier, self.s
        t_new = self.t + dt
        target = self._target(t_new - CAUSAL)
        lam = self.bending.lambda_1i + self.theta / self.bending.actuator.angle_scale
        c = float(capacitance(self.bending.actuator, lam))
        # slew-limited, and current-limited into the capacitive load (a step charges at the peak current)
        dv_max = min(spec.slew_rate, spec.peak_current / c) * dt
        dv = max(-dv_max, min(dv_max, target - self.output))
        v_new = self.output + dv
        i = c * dv / dt + v_new / s.leak_resistance
        if s.faults.overcurrent_at is not None and t_new >= s.faults.overcurrent_at and not self.tripped:
            i = max(i, 2 * spec.peak_current)
        if self.broken:
            # a shorted film: the amplifier (short-circuit protected) sits at its current limit
            # while it is commanded, and the output voltage stays collapsed
            v_new = 0.0
            i = spec.dc_current if abs(self._unbroken_target(t_new)) > 1.0 else 0.0
        elif abs(v_new) >= self.breakdown_voltage:
            self.broken = True  # breakdown: a current spike and a collapse of the output voltage
            i, v_new = 2.5 * spec.peak_current, 0.0
        else:
            self._over_dc_for = self._over_dc_for + dt if abs(i) > spec.dc_current else 0.0
            if abs(i) > spec.peak_current * (1 + 1e-6) or self._over_dc_for > 1e-3:  # at the limit is not over it
                self.tripped = True  # the amplifier's overcurrent protection: output to 0 V
                v_new = 0.0
        self.peak_current = max(self.peak_current, abs(i))
        if self.crawler is not None and not (self.tripped or self.broken):
            g = self.generator.ch[1]
            if self._daq_ao is None and g.output and g.func == "SIN":
                f, vpp = g.freq, g.ampl * g.factor * spec.gain
                self.position += self.crawler.stride(f, vpp) * f * dt
            elif self._daq_sine is not None and self._daq_sine[0] <= self.t < self._daq_sine[1]:
                f, vpp = self._daq_sine[2], self._daq_sine[3] * spec.gain
                self.position += self.crawler.stride(f, vpp) * f * dt
        v_old = self.output
        self.output, self.current, self.t = v_new, i, t_new
        self.peak_output = max(self.peak_output, abs(v_new))
        if self.visco is not None:
            if not self.broken:
                self.theta = self.visco.advance(dt, v_old, v_new)
        elif not self.broken:
            th_eq = self.bending.equilibrium_angle(v_new)
            self.theta = th_eq + (self.theta - th_eq) * math.exp(-dt / s.lag_time)

    # ---- what the instruments see ----
    def monitors(self) -> tuple[float, float]:
        """(voltage monitor V, current monitor V) now, with noise."""
        with self._lock:
            self.advance()
            spec, n = self.s.amplifier, self.s.monitor_noise
            return (self.output / spec.voltage_monitor + self.rng.gauss(0, n),
                    self.current / spec.current_monitor + self.rng.gauss(0, n))

    def displacement_now(self) -> float | None:
        """The true laser displacement at the bench's own time (no advance), m; None when the beam misses."""
        if self.crawler is not None:
            return self.position
        return self.bending.surface_height(self.theta, self.laser_distance, self.s.laser_surface)

    def displacement(self, t: float | None = None) -> float | None:
        """The true laser displacement at t (default now), in m; None when the beam misses."""
        with self._lock:
            self.advance(t)
            if self.crawler is not None:
                return self.position
            return self.bending.surface_height(self.theta, self.laser_distance, self.s.laser_surface)

    def _laser_values(self) -> tuple[float | None, float | None]:
        d = self.displacement()
        if d is None:
            return None, None
        v = self.s.laser_offset + d + self.rng.gauss(0, self.s.laser_noise)
        return v, v
