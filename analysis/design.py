"""Design studies like the paper's Figs. 10-12, on the vectorised sweep (analysis.sweep).

- prestretch map: failure mode, failure voltage and maximum angle over λ1p × λ2p, with the
  boundary where loss of tension gives way to breakdown (or the stretch limit);
- one-parameter sweeps over layer count, precompression, spring outer radius and wire diameter:
  failure voltage and maximum angle against the parameter, and angle-voltage curves for a few values.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .actuator import Actuator
from .curve import analyse
from .model import MODES
from .sweep import SweepResult, design_grid, sweep

LT_MODES = (MODES.index("LT1"), MODES.index("LT2"))


@dataclass
class PrestretchMap:
    lam1p: np.ndarray  # (n,)
    lam2p: np.ndarray  # (m,)
    result: SweepResult  # arrays of shape (m, n): rows λ2p, columns λ1p
    base: Actuator  # the design the map varies

    def loss_of_tension(self) -> np.ndarray:
        return np.isin(self.result.mode, LT_MODES)

    def boundary(self) -> np.ndarray:
        """For each λ1p, the smallest λ2p from which loss of tension is no longer the failure mode
        (NaN if it stays loss of tension over the whole range)."""
        lt = self.loss_of_tension()
        out = np.full(self.lam1p.size, np.nan)
        for j in range(self.lam1p.size):
            ok = np.flatnonzero(~lt[:, j])
            if ok.size and np.all(~lt[ok[0]:, j]):
                out[j] = self.lam2p[ok[0]]
        return out

    def minimum_equal_prestretch(self) -> float:
        """The smallest λ with λ1p = λ2p = λ that avoids loss of tension (the paper quotes 1.3 × 1.9
        as a non-equal pair for its parameters)."""
        lam = np.linspace(max(self.lam1p[0], self.lam2p[0]), min(self.lam1p[-1], self.lam2p[-1]), 2001)
        r = sweep(self.base, prestretch_long=lam, prestretch_circ=lam)
        ok = ~np.isin(r.mode, LT_MODES)
        return float(lam[np.argmax(ok)]) if ok.any() else float("nan")


def prestretch_map(base: Actuator, lam1p=np.linspace(1.0, 5.0, 161), lam2p=np.linspace(1.0, 5.0, 161)) -> PrestretchMap:
    L1, L2 = np.meshgrid(np.asarray(lam1p, float), np.asarray(lam2p, float))
    return PrestretchMap(np.asarray(lam1p, float), np.asarray(lam2p, float),
                         sweep(base, prestretch_long=L1, prestretch_circ=L2), base)


SWEEPS = {
    "active_layers": ("N", np.arange(1, 41)),
    "precompression": ("λs", np.linspace(0.5, 1.0, 51)),
    "spring_outer_radius": ("r (mm)", np.linspace(5e-3, 20e-3, 61)),
    "wire_diameter": ("d (mm)", np.linspace(0.5e-3, 1.5e-3, 51)),
}


SPRING_GEOMETRY = ("spring_outer_radius", "wire_diameter", "coils", "spring_modulus", "spring_poisson",
                   "spring_free_length")


def _with_spring_scaling(base: Actuator, name: str, vals: np.ndarray) -> dict:
    """Sweep arrays for ``name``; where the spring rate or B0 is given directly (a calibration), a
    spring-geometry sweep rescales it by the coil-spring formulas instead of leaving it fixed."""
    arrays = {name: vals}
    if name in SPRING_GEOMETRY:
        free = dataclasses.replace(base, spring_rate=None, spring_bending_stiffness=None)
        swept = design_grid(free, **{name: vals})
        if base.spring_rate is not None:
            arrays["spring_rate"] = base.spring_rate * np.asarray(swept.k) / free.k
        if base.spring_bending_stiffness is not None:
            arrays["spring_bending_stiffness"] = base.spring_bending_stiffness * np.asarray(swept.B0) / free.B0
    return arrays


def parameter_sweep(base: Actuator, name: str, values=None) -> SweepResult:
    vals = SWEEPS[name][1] if values is None else np.asarray(values, float)
    return sweep(base, **_with_spring_scaling(base, name, vals))


def curves(base: Actuator, name: str, values, points: int = 200) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(value, voltages, angles) up to failure for a few values of one parameter (Fig. 11)."""
    out = []
    for v in values:
        arrays = _with_spring_scaling(base, name, np.array([float(v)]))
        a = base.with_(**{k: (int(x[0]) if k == "active_layers" else float(x[0])) for k, x in arrays.items()})
        vf = analyse(a).failure.voltage
        volts = np.linspace(0, vf, points, endpoint=False)
        out.append((float(v), volts, analyse(a, volts).angle))
    return out
