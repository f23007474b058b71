"""What the simulated actuator does and what the laser sees: the bending scene and the crawler scene.

Bending scene: the model's equilibrium angle (analysis.curve) tabulated against V² (θ ∝ V² at low
voltage, so the table is nearly linear there), followed with a first-order lag; a film that outlives
the model's failure voltage follows the curve on to where the equilibrium ends, and is held there
(analysis.curve.intact_angles), until it breaks down: the bench draws its breakdown about where the
film gives way (analysis.curve.rupture: breakdown, EMI or the stretch bound; loss of tension wrinkles
the film but breaks nothing); a constant-curvature
arc whose inactive side keeps its length; the laser reading computed by intersecting the beam with
the actuator's outline in closed form (both surfaces and the flat end face, analysis.geometry.beam_hit),
forward, independently of the analysis' inversion: a beam that meets the end face reads the end
face, as a real sensor would; one that misses reads "no target". Left out: gravity, viscoelastic
creep beyond the single lag, end caps wider than the roll, non-uniform curvature.

Crawler scene: a stride per drive cycle from physics (analysis.crawler_model: tier 4 on its feet
and the fibres' anisotropic friction, its two coefficients fitted to the paper's speeds), computed
once per drive frequency and amplitude; or, as the named option "calibrated-table", interpolated
through the paper's speeds (15, 22.5, 26.3 mm/s at 10, 15, 20 Hz for 0-6 kV), scaled by the square
of the amplitude and clamped outside 10-20 Hz.
"""

from __future__ import annotations

import numpy as np

from analysis.geometry import MISS, beam_hit
from analysis.actuator import Actuator
from analysis.curve import analyse, curve_past_failure, rupture

CRAWLER_CALIBRATION = ((10.0, 15e-3), (15.0, 22.5e-3), (20.0, 26.3e-3))  # (Hz, m/s) at 0-6 kV
CRAWLER_REFERENCE_VPP = 6e3


class BendingScene:
    """Equilibrium angle against voltage, and the laser's view of the bent actuator."""

    def __init__(self, a: Actuator, points: int = 4001, material: str = "neo-hookean", layers: str = "uniform"):
        self.actuator = a
        res = analyse(a, (), material, layers)
        self.failure = res.failure
        self.failure_mode = res.failure_mode
        self.rupture_mode, self.rupture = rupture(res)  # where the film gives way: the breakdown's centre
        self.length = res.length  # La: the inactive side's length, kept while bending
        self.lambda_1i = res.lambda_1i
        v_top = max(res.failure.voltage, 1.0)
        u = np.linspace(0.0, v_top**2, points)
        table = analyse(a, np.sqrt(u[:-1]), material, layers)
        Vp, thp = curve_past_failure(a, material, layers, points)  # exact points on, to the curve's end
        keep = np.flatnonzero(np.diff(Vp, prepend=-1.0) > 0)[1:] if Vp.size else np.empty(0, int)
        self._u = np.concatenate([u, Vp[keep] ** 2])
        self._theta = np.concatenate([table.angle, [res.failure.angle], thp[keep]])

    def equilibrium_angle(self, volts: float) -> float:
        """The angle (rad) at |V| of the film while it holds: past the model's failure voltage the curve
        goes on to where the equilibrium ends (EMI, the stretch bound) and is held there."""
        return float(np.interp(volts * volts, self._u, self._theta))

    def surface_height(self, theta: float, x: float, surface: str) -> float | None:
        """Where the beam at distance x from the clamp meets the surface, as the displacement of
        that surface point from its rest position (m, positive in the bending direction); None if
        the beam misses the actuator (past the tip)."""
        if x < 0:
            return None
        d, part = beam_hit(theta, x, self.length, self.actuator.spring_outer_radius, surface)
        return None if int(part) == MISS else float(d)

    def surface_heights(self, theta: np.ndarray, x: np.ndarray, surface: str) -> np.ndarray:
        """:meth:`surface_height` for many (θ, x) at once, NaN where the beam misses: one call for a
        DAQ block instead of one per clock edge."""
        x = np.asarray(x, float)
        d, part = beam_hit(theta, np.maximum(x, 0.0), self.length, self.actuator.spring_outer_radius, surface)
        return np.where((part == MISS) | (x < 0), np.nan, d)


CRAWLER_MODELS = ("friction-physics", "calibrated-table")
"""The crawler scene's stride ([sim.truth] crawler): from the physics tier, or the paper's table."""


class CrawlerScene:
    """Position of the inchworm crawler under a sinusoidal drive."""

    def __init__(self, a: Actuator | None = None, model: str = "friction-physics") -> None:
        if model not in CRAWLER_MODELS or (model == "friction-physics" and a is None):
            raise ValueError(f"crawler model: one of {CRAWLER_MODELS} (physics needs the actuator), got {model!r}")
        self.actuator, self.model = a, model
        f, v = zip(*CRAWLER_CALIBRATION)
        self._f = np.array(f)
        self._stride = np.array(v) / self._f
        self._known: dict[tuple[float, float], float] = {}
        if model == "friction-physics":  # load the compiled kernels now, not inside the first drive's step
            from analysis.crawler_model import DEFAULT_FEET, bending, stride
            from analysis.dynamics import Viscoelastic

            stride(bending(a, Viscoelastic(), 10.0, CRAWLER_REFERENCE_VPP, cycles=2, measured=1, per_cycle=16),
                   DEFAULT_FEET)

    def stride(self, freq: float, vpp: float) -> float:
        """Forward travel per drive cycle (m)."""
        if self.model == "calibrated-table":
            s = float(np.interp(freq, self._f, self._stride))
            return s * (vpp / CRAWLER_REFERENCE_VPP) ** 2
        key = (round(float(freq), 6), round(float(vpp), 1))  # a drive is set once and held: solve it once
        if key not in self._known:
            from analysis.crawler_model import DEFAULT_FEET, crawl
            from analysis.dynamics import Viscoelastic

            self._known[key] = crawl(self.actuator, Viscoelastic(), DEFAULT_FEET, key[0], key[1]).stride \
                if key[0] > 0 and key[1] > 0 else 0.0
        return self._known[key]

    def speed(self, freq: float, vpp: float) -> float:
        return self.stride(freq, vpp) * freq
