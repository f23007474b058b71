"""Design studies: failure mode, failure voltage and maximum angle over many designs at once.

One vectorised pass of the same solver that serves a single actuator (analysis.model), so a sweep
of a million designs costs about a second and agrees with `lab model` to the last digits.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .actuator import Actuator, ActuatorError
from .model import MODES, Design, Equilibrium

SWEEPABLE = tuple(f.name for f in dataclasses.fields(Actuator))


@dataclass(frozen=True)
class SweepResult:
    """Per design: failure mode (index into MODES), failure voltage (V), maximum angle (rad), λ1i,
    actuator length (m)."""

    params: dict[str, np.ndarray]
    mode: np.ndarray
    voltage: np.ndarray
    angle: np.ndarray
    lambda_1i: np.ndarray
    length: np.ndarray

    def mode_names(self) -> np.ndarray:
        return np.asarray(MODES)[self.mode]


def design_grid(base: Actuator, **arrays) -> Actuator:
    """An Actuator whose named fields are broadcast numpy arrays (validated elementwise)."""
    for name, values in arrays.items():
        if name not in SWEEPABLE:
            raise ActuatorError(f"sweep: unknown parameter {name!r} (one of {', '.join(SWEEPABLE)})")
        v = np.asarray(values, dtype=float)
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ActuatorError(f"sweep.{name}: every value must be finite and > 0")
    shaped = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in arrays.values()))
    return dataclasses.replace(base, **dict(zip(arrays, shaped)))


def sweep(base: Actuator, **arrays) -> SweepResult:
    """Evaluate the failure state of every design in the broadcast grid of ``arrays``."""
    grid = design_grid(base, **arrays)
    shape = np.broadcast_shapes(*(np.shape(v) for v in arrays.values())) if arrays else ()
    design = Design.from_actuator(grid)
    eq = Equilibrium(design)
    mode, delta = eq.failure()
    volts = np.where(delta == 0, 0.0, eq.voltage(delta))
    r = np.broadcast_to(np.asarray(grid.spring_outer_radius, float), shape).reshape(-1)
    return SweepResult(
        params={k: np.broadcast_to(np.asarray(v, float), shape) for k, v in arrays.items()},
        mode=mode.astype(np.int8).reshape(shape),
        voltage=volts.reshape(shape),
        angle=(delta * design.angle_scale).reshape(shape),
        lambda_1i=eq.lam1i.reshape(shape),
        length=(eq.lam1i * design.angle_scale * 2 * r).reshape(shape),
    )
