"""An independent high-precision reference for tier 3 (per-layer stretch; mpmath, 60 digits).

From the kinematics of docs/model.md, written in the λ form: each layer's stretch on the active
and the concave half, the film's force and the electrical load as explicit sums, every criterion
checked layer by layer, roots bracketed by a dense scan and polished by mpmath (neo-Hookean film).
"""

from __future__ import annotations

import mpmath as mp

from analysis.actuator import Actuator
from tests.support.reference_model import Reference

mp.mp.dps = 60


class LayersReference(Reference):
    def __init__(self, a: Actuator):
        super().__init__(a)
        M = mp.mpf
        self.N = a.active_layers
        self.c = M(a.film_thickness) / (M(a.spring_outer_radius) * M(a.prestretch_long) * M(a.prestretch_circ))
        self.lam_m = M(a.stretch_limit)

    def g(self, lam):
        return lam - self.l2p**-2 * lam**-3

    def stretches(self, lam):
        d = lam - self.lam1i
        return [(n, lam + n * self.c / 2 * d, self.lam1i - n * self.c / 2 * d) for n in range(self.N + 2)]

    def f(self, lam):
        film = mp.fsum((1 + n * self.c) * ((1 + n * self.c / 2) * self.g(la) - n * self.c / 2 * self.g(li))
                       for n, la, li in self.stretches(lam))
        return film + self.ak / 2 * (lam + self.lam1i - 2 * self.lf) + self.aB * (lam - self.lam1i)

    def E(self, lam):
        return mp.fsum((1 + n * self.c) * (1 + n * self.c / 2) * la for n, la, _ in self.stretches(lam)
                       if 1 <= n <= self.N)

    def phi2(self, lam):
        return self.f(lam) / (self.l2p**2 * self.E(lam))

    def voltage(self, lam):
        return mp.sqrt(self.phi2(lam)) * self.vscale

    def modes(self) -> dict:
        l2, l1 = self.l2p, self.lam1i
        top = min(self.lf, l1 + (self.lam_m - l1) / (1 + (self.N + 1) * self.c / 2))
        # the concave half's outermost layer, l1 − (N+1)(c/2)(λ − l1), would be crushed to nothing beyond
        crush = l1 + l1 / ((self.N + 1) * self.c / 2) * (1 - mp.mpf(10) ** -12)
        stretch = top < crush
        top = min(top, crush)

        def eb(x):
            n, la, _ = self.stretches(x)[self.N]
            return self.phi2(x) * la**2 * l2**2 - self.Ect**2

        def lt(kind):
            def h(x):
                p2 = self.phi2(x)
                worst = -mp.inf
                for n, la, li in self.stretches(x):
                    field = p2 * la**2 * l2**2 if 1 <= n <= self.N else 0
                    if kind == 1:
                        worst = max(worst, field - (la**2 - la**-2 * l2**-2), (l2**-2 - li**4) if n > 0 else -mp.inf)
                    else:
                        worst = max(worst, field - (l2**2 - la**-2 * l2**-2), (li**-2 * l2**-2 - l2**2) if n > 0 else -mp.inf)
                return worst
            return h

        out = {"EMI": None}
        for m, h in (("EB", eb), ("LT1", lt(1)), ("LT2", lt(2))):
            out[m] = self._first(h, l1, top)
        out["STRETCH"] = max(top, l1) if stretch else None
        self.lam_c = top
        return out

    def _first(self, h, l1, top, n: int = 300):
        if h(l1 + mp.mpf(10) ** -40) >= 0:
            return l1
        prev = l1
        for j in range(1, n + 1):
            x = l1 + (top - l1) * (mp.mpf(j) / n) ** 2
            if j == n:
                x = top * (1 - mp.mpf(10) ** -45)
            if h(x) >= 0:
                return mp.findroot(h, (prev, x), solver="anderson", tol=mp.mpf(10) ** -50)
            prev = x
        return None

    def lam_at(self, V):
        q = (mp.mpf(V) / self.vscale) ** 2 * self.l2p**2
        if not hasattr(self, "_fail"):
            self._fail = self.failure()
        return mp.findroot(lambda x: self.f(x) - q * self.E(x), (self.lam1i, self._fail[2]), solver="anderson",
                           tol=mp.mpf(10) ** -50)
