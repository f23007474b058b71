"""An independent high-precision reference for the spring-roll model (mpmath, 60 digits).

Written from the paper's equations and the notes' quartics, not from the production code: sums
are explicit loops, every criterion is its own polynomial solved by mpmath.polyroots, and
voltages come from f(λ) evaluated directly in high precision, where cancellation is harmless.
"""

from __future__ import annotations

import mpmath as mp

from analysis.actuator import EPSILON_0, Actuator

mp.mp.dps = 60


def _smallest_root_above(coeffs, lower):
    """Smallest real root > lower of a polynomial (coefficients highest first), or None."""
    while coeffs and coeffs[0] == 0:
        coeffs = coeffs[1:]
    try:  # mpmath >= 1.4 wants ascending coefficients (descending is deprecated); 1.3 has no asc
        roots = mp.polyroots(coeffs[::-1], maxsteps=400, extraprec=200, asc=True)
    except TypeError:
        roots = mp.polyroots(coeffs, maxsteps=400, extraprec=200)
    real = [mp.re(z) for z in roots if abs(mp.im(z)) < mp.mpf(10) ** -40 * (1 + abs(z))]
    cands = [z for z in real if z > lower]
    return min(cands) if cands else None


class Reference:
    def __init__(self, a: Actuator):
        M = mp.mpf
        E, nu, mu = M(a.spring_modulus), M(a.spring_poisson), M(a.shear_modulus)
        l1p, l2p, ls = M(a.prestretch_long), M(a.prestretch_circ), M(a.precompression)
        d0, L0, r, d = M(a.film_thickness), M(a.spring_free_length), M(a.spring_outer_radius), M(a.wire_diameter)
        n, N = M(a.coils), a.active_layers
        eps = M(a.relative_permittivity) * M(EPSILON_0)
        k = M(a.spring_rate) if a.spring_rate is not None else E * d**4 / (16 * n * (1 + nu) * (2 * r - d) ** 3)
        B0 = (M(a.spring_bending_stiffness) if a.spring_bending_stiffness is not None
              else E * d**4 * L0 / (32 * n * (2 + nu) * (2 * r - d)))
        cc = d0 / (r * l1p * l2p)
        self.S0 = mp.fsum(1 + j * cc for j in range(0, N + 2))
        self.S1 = mp.fsum(1 + j * cc for j in range(1, N + 1))
        self.ak = k * ls * l2p * L0 / (2 * mu * mp.pi * r * d0 * l1p)
        self.aB = B0 * ls * l2p / (4 * mp.pi * mu * r**3 * d0 * l1p)
        self.l2p, self.lf = l2p, l1p / ls
        self.L1 = ls * L0 / l1p
        self.angle_scale = self.L1 / (2 * r)
        self.vscale = d0 * mp.sqrt(mu / eps)
        self.Ect = M(a.breakdown_field) * mp.sqrt(eps / mu)
        self.lam_c = min(M(a.stretch_limit), self.lf)
        S0, ak = self.S0, self.ak
        self.lam1i = _smallest_root_above([S0 + ak, -ak * self.lf, 0, 0, -S0 / l2p**2], 0)
        self.a = S0 + ak / 2 + self.aB
        self.b = ak / 2 * (self.lam1i - 2 * self.lf) - self.aB * self.lam1i
        self.c0 = S0 / l2p**2

    def f(self, lam):
        l2p = self.l2p
        return ((lam - l2p**-2 * lam**-3) * self.S0 + self.ak / 2 * (lam + self.lam1i - 2 * self.lf)
                + self.aB * (lam - self.lam1i))

    def voltage(self, lam):
        return mp.sqrt(self.f(lam) / (lam * self.l2p**2 * self.S1)) * self.vscale

    def modes(self) -> dict:
        a, b, c0, S1, l2p, l1i = self.a, self.b, self.c0, self.S1, self.l2p, self.lam1i
        polys = {
            "EB": ([a, b, -S1 * self.Ect**2, 0, -c0], False),
            "LT1": ([(a - S1) * l2p**2, b * l2p**2, 0, 0, S1 - self.S0], l1i**4 * l2p**2 - 1 <= 0),
            "LT2": ([a * l2p**2, b * l2p**2, -S1 * l2p**4, 0, S1 - self.S0], l1i**2 * l2p**4 - 1 <= 0),
        }
        out = {}
        if b > 0:
            lam_emi = mp.cbrt(4 * c0 / b)
            out["EMI"] = l1i if lam_emi <= l1i else (lam_emi if lam_emi <= self.lam_c else None)
        else:
            out["EMI"] = None
        for m, (coeffs, at_zero) in polys.items():
            if at_zero:
                out[m] = l1i
            else:
                root = _smallest_root_above(coeffs, l1i)
                out[m] = root if root is not None and root <= self.lam_c else None
        out["STRETCH"] = max(self.lam_c, l1i)
        return out

    def failure(self):
        modes = self.modes()
        order = ["EMI", "EB", "LT1", "LT2", "STRETCH"]
        best = min((modes[m], i, m) for i, m in enumerate(order) if modes[m] is not None)
        lam = best[0]
        v = mp.mpf(0) if lam == self.lam1i else self.voltage(lam)
        return best[2], v, lam, (lam - self.lam1i) * self.angle_scale

    def lam_at(self, V):
        """Stretch on the stable branch at voltage V (below failure)."""
        if V == 0:
            return self.lam1i
        e = (mp.mpf(V) / self.vscale) ** 2 * self.l2p**2 * self.S1
        return _smallest_root_above([self.a - e, self.b, 0, 0, -self.c0], self.lam1i)
