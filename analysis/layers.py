"""Tier 3: each layer's own longitudinal stretch while bending (the paper's eq. 7), compiled.

The paper takes λ1(n) = λ1 for every layer "for approximation when n is less than 20". Exactly, on
a constant-curvature bend the layer n sits n·t (t = d0/(λ1p λ2p)) farther from the axis than the
innermost one, so on the active (convex) half λn = λ + κ n (c/2) δ and on the inactive (concave)
half λ'n = λ1i − κ n (c/2) δ, with δ = λ − λ1i, c = d0/(r λ1p λ2p) and κ = 1 (docs/model.md). The
generalised force and the electrical load become weighted sums over the layers,

    f(δ) = Σ_{n=0}^{N+1} (1+nc) [(1 + κnc/2) Gg(λn) − (κnc/2) Gg(λ'n)] + (αk/2)(λ + λ1i − 2λf) + αB δ
    E(δ) = Σ_{n=1}^{N} (1+nc)(1 + κnc/2) λn,        Φ̃² = f/(λ2p² E),

so that f(0) is the paper's (the rest state is its equilibrium), and κ = 0 is exactly the paper's
uniform model (tier 1, or tier 2 with a Gent film). Breakdown is met first in the outermost active
layer; loss of tension in any active layer (with its field) or inactive concave layer (without);
the stretch limit and Gent's lock-up in the outermost layer of the active half. The curve ends
where the concave half's outermost layer would be crushed (or lock in compression). The layer sum
is O(1) in N by a Gauss rule over the layers (analysis.layer_sum).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .gent import _G
from .layer_sum import SIZES, rule_index
from .roots import BISECTIONS, SCAN, converged, midpoint, scan_point

LANES = 64
"""Nodes a chunk: each sum over nodes writes its terms to a buffer of 2 × LANES first, then adds them up."""


@njit(cache=True, error_model="numpy")
def force(d, l1, N, c, kappa, ak, aB, l2, Jm):
    """(f(δ), E(δ), df/dδ, dE/dδ): f with its rest value, 0, subtracted term by term; the direct sum
    over the N + 2 layers, one term at a time (the reference the rules are held to)."""
    return _direct(d, l1, N, c, kappa, ak, aB, l2, Jm)


@njit(cache=True, error_model="numpy")
def force_fE(d, l1, N, c, kappa, ak, aB, l2, Jm):
    """(f(δ), E(δ)) without the derivatives: what the dynamics' right-hand side needs."""
    f, E, _, _ = _direct(d, l1, N, c, kappa, ak, aB, l2, Jm)
    return f, E


@njit(cache=True, error_model="numpy", inline="always")
def _direct(d, l1, N, c, kappa, ak, aB, l2, Jm):
    G1 = _G(l1, l2, Jm) if Jm < 1e299 else 1.0
    f = (0.5 * ak + aB) * d
    df = 0.5 * ak + aB
    for n in range(N + 2):
        t, dt = _term(float(n), d, l1, c, kappa, l2, Jm, G1)
        f += t
        df += dt
    P1, P2 = load_sums(N, c, kappa)
    return f, l1 * P1 + d * P2, df, P2


@njit(cache=True, error_model="numpy", inline="always")
def _term(n, d, l1, c, kappa, l2, Jm, G1):
    """Layer n's share of (f, df/dδ), for any real n (a rule's node): the summand of force()."""
    if Jm >= 1e299:
        return _nh_term(n, d, l1, c, kappa, l2)
    return _gent_term(n, d, l1, c, kappa, l2, Jm, G1)


@njit(cache=True, error_model="numpy", inline="always")
def _nh_term(n, d, l1, c, kappa, l2):
    """Layer n's share, neo-Hookean: (1+s)[g(λn) − g1] − s[g(λ'n) − g1] with g's divided difference
    (λ² + λλ1i + λ1i²)/(λ³λ1i³λ2p²) as (1/λ + λ1i/λ² + λ1i²/λ³)/(λ1i³λ2p²): no cancellation as δ → 0.
    Straight-line code, so that a loop over nodes vectorises."""
    w = 1.0 + n * c
    s = kappa * n * 0.5 * c
    a1 = 1.0 + s
    il2 = 1.0 / (l2 * l2)
    k3 = il2 / (l1 * l1 * l1)
    ia = 1.0 / (l1 + a1 * d)
    ib = 1.0 / (l1 - s * d)
    ga = 1.0 + k3 * ia * (1.0 + l1 * ia * (1.0 + l1 * ia))
    gb = 1.0 + k3 * ib * (1.0 + l1 * ib * (1.0 + l1 * ib))
    ia2 = ia * ia
    ib2 = ib * ib
    return w * d * (a1 * a1 * ga + s * s * gb), \
        w * (a1 * a1 * (1.0 + 3.0 * il2 * ia2 * ia2) + s * s * (1.0 + 3.0 * il2 * ib2 * ib2))


@njit(cache=True, error_model="numpy", inline="always")
def _gent_term(n, d, l1, c, kappa, l2, Jm, G1):
    """Layer n's share, Gent film (G1 = G(λ1i)): each difference G g(λ) − G g(λ1i) is δ times its divided
    difference G1 (H ΔJ g + Δg), H = 1/(Jm − J(λ)) = G/Jm, ΔJ and Δg the divided differences of J = I1 − 3
    and g (the identities of analysis.gent): no cancellation as δ → 0; d(G g)/dλ = Jm H (2 H g² + g′).
    Straight-line code, so that a loop over nodes vectorises."""
    w = 1.0 + n * c
    s = kappa * n * 0.5 * c
    a1 = 1.0 + s
    la = l1 + a1 * d
    lb = l1 - s * d
    il2 = 1.0 / (l2 * l2)
    il1 = 1.0 / l1
    ia = 1.0 / la
    ib = 1.0 / lb
    ia2 = ia * ia
    ib2 = ib * ib
    Ha = 1.0 / (Jm - (la * la + l2 * l2 + il2 * ia2 - 3.0))
    Hb = 1.0 / (Jm - (lb * lb + l2 * l2 + il2 * ib2 - 3.0))
    ga = la - il2 * ia2 * ia
    gb = lb - il2 * ib2 * ib
    k3 = il2 * il1 * il1 * il1
    Da = G1 * (Ha * (la + l1) * (1.0 - il2 * ia2 * il1 * il1) * ga + 1.0 + k3 * ia * (1.0 + l1 * ia * (1.0 + l1 * ia)))
    Db = G1 * (Hb * (lb + l1) * (1.0 - il2 * ib2 * il1 * il1) * gb + 1.0 + k3 * ib * (1.0 + l1 * ib * (1.0 + l1 * ib)))
    Pa = Jm * Ha * (2.0 * Ha * ga * ga + 1.0 + 3.0 * il2 * ia2 * ia2)
    Pb = Jm * Hb * (2.0 * Hb * gb * gb + 1.0 + 3.0 * il2 * ib2 * ib2)
    return w * d * (a1 * a1 * Da + s * s * Db), w * (a1 * a1 * Pa + s * s * Pb)


@njit(cache=True, error_model="numpy", inline="always")
def _fill(k, start, m, d, l1, N, c, kappa, l2, Jm, G1, X, W, buf):
    """buf[j], buf[LANES + j] = weight × (term, its derivative) at the j-th node, j < m: rule k's nodes, or
    (k < 0) the layers from ``start`` on, the ones past N + 1 weighted 0 (m a multiple of 4). One loop per
    case, each without a branch inside, so that each vectorises (4 nodes at once: 4.6× the scalar loop)."""
    if Jm >= 1e299:
        if k >= 0:
            for j in range(m):
                t, dt = _nh_term(X[k, j], d, l1, c, kappa, l2)
                buf[j] = W[k, j] * t
                buf[LANES + j] = W[k, j] * dt
        else:
            for j in range(m):
                t, dt = _nh_term(float(min(start + j, N + 1)), d, l1, c, kappa, l2)
                w = 1.0 if start + j < N + 2 else 0.0
                buf[j] = w * t
                buf[LANES + j] = w * dt
    elif k >= 0:
        for j in range(m):
            t, dt = _gent_term(X[k, j], d, l1, c, kappa, l2, Jm, G1)
            buf[j] = W[k, j] * t
            buf[LANES + j] = W[k, j] * dt
    else:
        for j in range(m):
            t, dt = _gent_term(float(min(start + j, N + 1)), d, l1, c, kappa, l2, Jm, G1)
            w = 1.0 if start + j < N + 2 else 0.0
            buf[j] = w * t
            buf[LANES + j] = w * dt


@njit(cache=True, error_model="numpy", inline="always")
def _layer_sum(k, d, l1, N, c, kappa, l2, Jm, X, W, buf):
    """(Σ weight × term, Σ weight × its derivative) over rule k's nodes, or (k < 0) every layer, LANES nodes
    at a time. (With _fill's four loops inside the chunks' loop, summed in four interleaved partial sums,
    LLVM left the rules' loop scalar: 3.8x slower at 4 nodes. _fill alone, or one loop inside the chunks'
    loop with those partial sums, vectorised.)"""
    G1 = _G(l1, l2, Jm) if Jm < 1e299 else 1.0
    if k >= 0:
        m = SIZES[k]
        _fill(k, 0, m, d, l1, N, c, kappa, l2, Jm, G1, X, W, buf)
        return _total(buf, m)
    f, df = 0.0, 0.0
    total = (N + 5) // 4 * 4
    for start in range(0, total, LANES):
        m = min(LANES, total - start)
        _fill(-1, start, m, d, l1, N, c, kappa, l2, Jm, G1, X, W, buf)
        a, b = _total(buf, m)
        f += a
        df += b
    return f, df


@njit(cache=True, error_model="numpy", inline="always")
def _total(buf, m):
    """The sums of buf[:m] and buf[LANES:LANES + m], in order."""
    f, df = 0.0, 0.0
    for j in range(m):
        f += buf[j]
        df += buf[LANES + j]
    return f, df


@njit(cache=True, error_model="numpy")
def load_sums(N, c, kappa):
    """(P1, P2) = Σ_{n=1}^{N} (1+nc)(1+s)^k, k = 1, 2 (s = κnc/2), from the power sums: E = λ1i P1 + δ P2."""
    s = 0.5 * kappa * c
    S1 = N * (N + 1.0) / 2.0
    S2 = S1 * (2.0 * N + 1.0) / 3.0
    P1 = N + (c + s) * S1 + c * s * S2
    P2 = N + (c + 2.0 * s) * S1 + (2.0 * c * s + s * s) * S2 + c * s * s * S1 * S1
    return P1, P2


@njit(cache=True, error_model="numpy")  # a call: inlined at its six sites it tripled the first compile (11 -> 37 s)
def force_b(d, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf):
    """force() with the film's layer sum by the fewest-node Gauss rule that meets 1e-18 (analysis.layer_sum),
    the direct sum where none does, each summed four nodes at a time. X, W = gram_rules(N + 1); geo =
    criteria_geo(): the film's singular stretches, load_sums() and the criteria's constants; buf: 2 × LANES
    doubles of scratch (the caller's, so that no evaluation allocates)."""
    k = rule_index(d, l1, N, c, kappa, geo[0], geo[1])
    f, df = _layer_sum(k, d, l1, N, c, kappa, l2, Jm, X, W, buf)
    return f + (0.5 * ak + aB) * d, l1 * geo[2] + d * geo[3], df + 0.5 * ak + aB, geo[3]


@njit(cache=True, error_model="numpy")
def force_q(d, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo):
    """force_b() with a buffer of its own: for a call from Python (a mode's state, the tests)."""
    return force_b(d, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, np.empty(2 * LANES))


@njit(cache=True, error_model="numpy", inline="always")  # one site (first_roots' brackets); its force is a call
def margin(kind, d, l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect, X, W, geo, buf):
    """< 0 before the criterion is met. 0 EMI, 1 EB, 2 LT1, 3 LT2 (u = λ1i − λ2p^-1/2)."""
    f, E, df, dE = force_b(d, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf)
    return _criterion(kind, d, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE, geo)


@njit(cache=True, error_model="numpy", inline="always")  # no call: its array arguments cost refcounts
def _criterion(kind, d, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE, geo):
    """margin() given the force at δ (the scan evaluates it once for every criterion)."""
    phi2 = f / (l2 * l2 * E)
    if kind == 0:
        return f * dE - df * E  # Φ̃² = f/(λ2p² E) stops rising
    sN = kappa * N * 0.5 * c
    if kind == 1:
        lam_out = l1 + d + sN * d
        return phi2 * lam_out * lam_out * l2 * l2 - Ect * Ect
    l0, s2 = geo[4], geo[5]
    # the concave half (no field): λ' ≤ λ0 (LT1), λ'λ2p² ≤ 1 (LT2), first in its outermost layer
    sM = kappa * (N + 1) * 0.5 * c
    worst = -(u - sM * d) if kind == 2 else -(s2 - sM * d * l2 * l2)
    # the active half: with the field each neo-Hookean margin is a λ² + b/λ² convex in λ², without it
    # one falling in λ, so its worst layer is one of n = 0, 1, N, N + 1; a Gent film's, see _gent_worst
    if Jm < 1e299:
        off = 6 if kind == 2 else 9  # the cubic's roots for this criterion
        return max(worst, _gent_worst(kind, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2, geo[off], geo[off + 1],
                                      geo[off + 2]))
    ends = N + 2 > 4
    for j in range(4 if ends else N + 2):
        n = (j if j < 2 else N + j - 2) if ends else j
        worst = max(worst, _active(kind, n, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2))
    return worst


@njit(cache=True, error_model="numpy", inline="always")
def _active(kind, n, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2):
    """Layer n's loss-of-tension margin on the active half (kind 2 LT1, 3 LT2), the field's share with it
    for 1 ≤ n ≤ N."""
    s = kappa * n * 0.5 * c
    la = l1 + d + s * d
    G = 1.0 if Jm >= 1e299 else _G(la, l2, Jm)
    field = phi2 * la * la * l2 * l2 if 1 <= n <= N else 0.0
    if kind == 2:  # μG(λ² − λ⁻²λ2p⁻²) ≤ εE²
        return field - G * (u + (1.0 + s) * d) * (la + l0) * (la * la + l0 * l0) / (la * la)
    # μG(λ2p² − λ⁻²λ2p⁻²) ≤ εE², with λ²λ2p⁴ − 1 = (λλ2p² − 1)(λλ2p² + 1)
    return field - G * (s2 + (1.0 + s) * d * l2 * l2) * (la * l2 * l2 + 1.0) / (la * la * l2 * l2)


GENT_DIRECT = 16
"""Up to this many field layers a Gent film's margins are taken layer by layer."""


@njit(cache=True, error_model="numpy")  # a call, not inlined: inlined in each criterion loop it took 25 s to compile
def _gent_worst(kind, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2, r0, r1, r2):
    """The largest of the active half's margins for a Gent film, in O(log N) layers.

    With x = λ² a field layer's margin is m(x) = Φ̃²λ2p² x − h(x), h = J(x² − λ2p⁻²)/Q (LT1) or
    J(λ2p² x − λ2p⁻²)/Q (LT2), Q = −x² + (J + 3 − λ2p²) x − λ2p⁻² > 0 below lock-up: m″ = −h″ has the sign
    of minus a cubic in x that depends on the film alone, whose roots criteria_geo() finds once (r0-r2,
    NaN where none). Between them m is convex in x (its largest layer is an end of the stretch) or concave
    (one peak: found by bisecting the layers' differences); the layers' x rise with n. The two layers
    without field, n = 0 and N + 1, are taken as they are."""
    worst = max(_active(kind, 0, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2),
                _active(kind, N + 1, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2))
    s = kappa * 0.5 * c
    if N <= GENT_DIRECT or s * d <= 0.0:
        for n in range(1, N + 1 if s * d > 0.0 else min(N, 1) + 1):
            worst = max(worst, _active(kind, n, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2))
        return worst
    a = 1
    for r in range(4):  # the pieces between the cubic's roots (NaN: none), then up to N
        root = r0 if r == 0 else (r1 if r == 1 else r2)
        if r < 3 and not (root == root):
            continue
        if r < 3:
            nr = ((math.sqrt(root) - l1) / d - 1.0) / s  # the layer index where x crosses the root
            if nr < a:
                continue
            b = min(int(nr), N)
        else:
            b = N
        if b < a:
            continue
        ma = _active(kind, a, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2)
        mb = _active(kind, b, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2)
        worst = max(worst, ma, mb)
        lm = l1 + d + s * 0.5 * (a + b) * d
        if b - a > 1 and _inflection_cubic(kind, lm * lm, l2, Jm) > 0.0:  # h convex: m concave, one peak
            lo, hi = a, b
            while lo < hi:
                mid = (lo + hi) // 2
                m0 = _active(kind, mid, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2)
                m1 = _active(kind, mid + 1, d, l1, u, N, c, kappa, l2, Jm, phi2, l0, s2)
                worst = max(worst, m0, m1)
                if m1 > m0:
                    lo = mid + 1
                else:
                    hi = mid
        a = b + 1
        if a > N:
            break
    return worst


@njit(cache=True, error_model="numpy", inline="always")
def _inflection_cubic(kind, x, l2, Jm):
    """h″ Q³ / (2J) for the margin of _gent_worst (its sign is h″'s): with c1 = J + 3 − λ2p² and e = λ2p⁻²,
    LT1 c1x³ − 6e x² + 3c1 e x + 2e² − c1² e, LT2 λ2p² x³ − 3e x² + 3e(c1 − λ2p²) x + e² − c1 e (c1 − λ2p²)."""
    L = l2 * l2
    e = 1.0 / L
    c1 = Jm + 3.0 - L
    if kind == 2:
        return ((c1 * x - 6.0 * e) * x + 3.0 * c1 * e) * x + 2.0 * e * e - c1 * c1 * e
    return ((L * x - 3.0 * e) * x + 3.0 * e * (c1 - L)) * x + e * e - c1 * e * (c1 - L)


@njit(cache=True, error_model="numpy")
def inflections(kind, l2, Jm, xa, xb, out):
    """out[0:3]: the roots of _inflection_cubic in (xa, xb), ascending, NaN-padded: the cubic's turning
    points split the interval into monotone pieces, and each piece with a sign change is bisected to an ulp."""
    L = l2 * l2
    e = 1.0 / L
    c1 = Jm + 3.0 - L
    c3, c2, cl = (c1, -6.0 * e, 3.0 * c1 * e) if kind == 2 else (L, -3.0 * e, 3.0 * e * (c1 - L))
    # turning points: 3c3 x² + 2c2 x + cl = 0; the pieces' ends, ascending, in pts[:npts]
    pts = np.empty(4)
    pts[0] = xa
    npts = 1
    disc = c2 * c2 - 3.0 * c3 * cl
    if disc > 0.0 and c3 != 0.0:
        r = math.sqrt(disc)
        q = -(c2 + math.copysign(r, c2))
        t1 = q / (3.0 * c3)
        t2 = cl / q if q != 0.0 else math.nan
        for x in (min(t1, t2), max(t1, t2)):
            if xa < x < xb:
                pts[npts] = x
                npts += 1
    pts[npts] = xb
    npts += 1
    for k in range(3):
        out[k] = math.nan
    k = 0
    for i in range(npts - 1):
        lo, hi = pts[i], pts[i + 1]
        flo, fhi = _inflection_cubic(kind, lo, l2, Jm), _inflection_cubic(kind, hi, l2, Jm)
        if flo == 0.0 or (flo < 0.0) == (fhi < 0.0):
            continue
        for _ in range(BISECTIONS):
            if converged(lo, hi):
                break
            mid = 0.5 * (lo + hi)
            fm = _inflection_cubic(kind, mid, l2, Jm)
            if (fm < 0.0) == (flo < 0.0):
                lo, flo = mid, fm
            else:
                hi = mid
        if k < 3:
            out[k] = hi
            k += 1


@njit(cache=True, error_model="numpy")
def first_roots(l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect, dc, out, X, W, geo):
    """out[k]: δ at which criterion k (0 EMI, 1 EB, 2 LT1, 3 LT2) is first met in (0, dc]: 0 if met
    at 0 V, NaN if not by dc. One scan for all four (the force once a scan point, the costly part
    with many layers), then each bracket closed to an ulp by the Illinois method (regula falsi that
    halves the margin at an end kept twice: superlinear, ~10 margins instead of bisection's ~50),
    bisecting where the bracket spans decades or after 20 steps."""
    found = np.zeros(4, dtype=np.bool_)
    lo = np.zeros(4)
    hi = np.zeros(4)
    m_lo = np.zeros(4)
    m_hi = np.zeros(4)
    m_prev = np.zeros(4)
    left = 4
    buf = np.empty(2 * LANES)
    f, E, df, dE = force_b(0.0, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf)
    for k in range(4):
        out[k] = math.nan
        m_prev[k] = _criterion(k, 0.0, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE, geo)
        if k != 0 and m_prev[k] >= 0.0:
            out[k] = 0.0
            found[k] = True
            left -= 1
    if dc > 0.0:
        prev = 0.0
        for j in range(1, SCAN + 1):
            if left == 0:
                break
            x = scan_point(j, dc)
            if x > prev:
                f, E, df, dE = force_b(x, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf)
                for k in range(4):
                    if found[k]:
                        continue
                    m = _criterion(k, x, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE, geo)
                    if m >= 0.0:
                        found[k] = True
                        left -= 1
                        lo[k], hi[k], m_lo[k], m_hi[k] = prev, x, m_prev[k], m
                        out[k] = -1.0  # bracketed: closed below
                    m_prev[k] = m
            prev = max(prev, x)
    for k in range(4):
        if out[k] == -1.0:
            a, b, fa, fb = lo[k], hi[k], m_lo[k], m_hi[k]  # fa < 0 <= fb
            side = 0
            for it in range(BISECTIONS):
                if converged(a, b):
                    break
                x = b - fb * (b - a) / (fb - fa)
                if it >= 20 or not (a < x < b) or (a > 0.0 and b > 1e3 * a) or a == 0.0:
                    x = midpoint(a, b)
                fx = margin(k, x, l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect, X, W, geo, buf)
                if fx < 0.0:
                    a, fa = x, fx
                    if side == -1:
                        fb *= 0.5
                    side = -1
                else:
                    b, fb = x, fx
                    if side == 1:
                        fa *= 0.5
                    side = 1
            out[k] = b


@njit(cache=True, error_model="numpy")
def criteria_geo(l1, u, N, c, kappa, l2, Jm):
    """The constants force_q and the criteria take: (lo, hi, P1, P2, λ0, s2, then for a Gent film the
    inflections of its margins: LT1 ×3, LT2 ×3, NaN-padded). lo and hi are the film's singular stretches
    (0 and inf, or Gent's lock-ups in compression and tension), P1, P2 load_sums(), λ0 = λ2p^-1/2 and
    s2 = λ1i λ2p² − 1."""
    lock, lo = math.inf, 0.0
    if math.isfinite(Jm) and Jm < 1e299:
        B = Jm + 3.0 - l2 * l2
        root = math.sqrt(max(B * B - 4.0 / (l2 * l2), 0.0))
        lock = math.sqrt(0.5 * (B + root))
        lo = math.sqrt(2.0 / (l2 * l2 * (B + root)))  # the other root of I1 − 3 = Jm, without cancellation
    P1, P2 = load_sums(N, c, kappa)
    geo = np.full(12, math.nan)
    geo[0], geo[1], geo[2], geo[3], geo[4] = lo, lock, P1, P2, l2 ** -0.5
    geo[5] = math.expm1(1.5 * math.log1p(l2 - 1.0)) + u * l2 * l2  # λ1i λ2p² − 1, without cancellation
    if lock < math.inf:  # the active half's stretches lie in [λ1i, lock)
        inflections(2, l2, Jm, l1 * l1, lock * lock, geo[6:9])
        inflections(3, l2, Jm, l1 * l1, lock * lock, geo[9:12])
    return geo


@njit(cache=True, error_model="numpy")
def criterion(kind, d, l1, u, N, c, kappa, ak, aB, l2, Jm, Ect, X, W, geo):
    """margin(), callable on its own (the tests hold the O(log N) Gent margin to every layer's)."""
    f, E, df, dE = force_b(d, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, np.empty(2 * LANES))
    return _criterion(kind, d, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE, geo), f / (l2 * l2 * E)


@njit(cache=True, error_model="numpy")
def solve(l1, u, v, N, c, kappa, S1, ak, aB, l2, lf, lm, Jm, Ect, vscale, volts, out_modes, out_delta, X, W, geo):
    """Failure analysis (EMI, EB, LT1, LT2, STRETCH) and δ at each |voltage|; returns δc. X, W:
    analysis.layer_sum.gram_rules(N + 1); geo: criteria_geo().

    The curve ends where the outermost layer of the active half reaches the stretch limit (or Gent's
    lock-up), or where the concave half's outermost one would be crushed to nothing (or, Gent, lock in
    compression): past that no stretch is physical, and the concave half has long lost its tension
    and the film broken down (f → ∞ there). STRETCH is the first of these only."""
    sN1 = kappa * (N + 1) * 0.5 * c  # the outermost layer of the active half: λ_{N+1} = λ1i + (1 + s)δ
    lo, lock = geo[0], geo[1]
    dc = min(v, (min(lm, lock) - l1) / (1.0 + sN1))
    crush = (l1 - lo) / sN1 * (1.0 - 1e-12) if sN1 > 0.0 else math.inf
    first_roots(l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect, min(dc, crush), out_modes, X, W, geo)
    out_modes[4] = math.nan if crush < dc else (dc if dc > 0.0 else 0.0)
    dc = min(dc, crush)
    d_fail = math.inf
    for k in range(5):
        if out_modes[k] == out_modes[k] and out_modes[k] < d_fail:
            d_fail = out_modes[k]
    buf = np.empty(2 * LANES)
    f, E, _, _ = force_b(d_fail, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf)  # as a mode's state
    phi2_fail = f / (l2 * l2 * E) if d_fail > 0.0 else 0.0
    order = np.arange(volts.size)  # a ramp comes sorted: no sort to pay for
    for i in range(1, volts.size):
        if abs(volts[i]) < abs(volts[i - 1]):
            order = np.argsort(np.abs(volts), kind="mergesort")
            break
    _, E0, df0, _ = force_b(0.0, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf)  # the slope at rest
    d, slope, q_prev = 0.0, 0.0, 0.0
    d2, slope2, q2 = math.nan, 0.0, 0.0  # the root before the last, for the cubic predictor
    xe, dfe, dEe = math.nan, 0.0, 0.0  # the last force evaluation: where, and its derivatives (r″ from them)
    for idx in order:
        phi = abs(volts[idx]) / vscale
        q = phi * phi * l2 * l2
        if not phi * phi < phi2_fail:
            out_delta[idx] = math.nan
            continue
        if q == 0.0:
            out_delta[idx] = 0.0
            continue
        lo, hi = d, d_fail
        x = d + slope * (q - q_prev)  # first-order predictor from the previous root (0 V: the slope at rest)
        if d2 == d2 and q_prev > q2:  # cubic Hermite through the last two roots and their slopes dδ/dq
            h = q_prev - q2
            t = (q - q2) / h
            x = ((2.0 * t - 3.0) * t * t + 1.0) * d2 + ((t - 2.0) * t + 1.0) * t * h * slope2 \
                + (3.0 - 2.0 * t) * t * t * d + (t - 1.0) * t * t * h * slope
        if d == 0.0:
            x = q * E0 / df0
        if not (lo <= x < hi):
            x = 0.5 * (lo + hi)
        dr = 1.0
        E = 1.0
        s_prev = math.inf  # the last Newton step (inf: none yet, or a bisection)
        first = True
        for _ in range(200):
            f, E, df, dE = force_b(x, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo, buf)
            x_old, df_old, dE_old = xe, dfe, dEe
            xe, dfe, dEe = x, df, dE
            r = f - q * E
            dr = df - q * dE  # before the exit on r = 0: the next voltage's predictor takes its slope
            if r == 0.0:
                break
            if r < 0.0:
                lo = x
            else:
                hi = x
            newton = dr > 0
            xn = x - r / dr if newton else 0.5 * (lo + hi)
            if not (lo <= xn <= hi):
                newton = False
                xn = math.sqrt(lo * hi) if (lo > 0.0 and hi > 1e3 * lo) else 0.5 * (lo + hi)
            step = abs(xn - x)
            if step <= 4.5e-16 * abs(xn) or hi - lo <= 4.5e-16 * hi:
                x = xn
                break
            # one Newton step from a close prediction leaves an error of about |r″/(2r′)| step², r″ the
            # secant of r′ = f′ − qE′ back to the last point evaluated: below an ulp, it is the root
            if newton and first and x_old == x_old and x_old != x:
                r2 = (dr - (df_old - q * dE_old)) / (x - x_old)
                if abs(r2) * step * step <= 1e-17 * abs(xn) * dr:
                    x = xn
                    break
            # two Newton steps in a row show the quadratic rate, e_k+1 ~ s_k^3 / s_k-1^2: when that is
            # below an ulp, this step lands on the root and the evaluation that would confirm it is saved
            if newton and s_prev < math.inf and step * step * step <= 1e-17 * abs(xn) * s_prev * s_prev:
                x = xn
                break
            s_prev = step if newton else math.inf
            first = False
            x = xn
        out_delta[idx] = x
        d2, slope2, q2 = d, slope, q_prev
        slope = E / dr if dr > 0 else 0.0  # dδ/dq = E / r′
        d, q_prev = x, q
    return dc


# ---- tier 3 with tier 4: one Maxwell branch state per layer and half (analysis.dynamics) ----
@njit(cache=True, error_model="numpy")
def slot(j, d, l1, N, c, kappa):
    """(λ, weight 1 + nc, dλ/dδ) of branch slot j: j = 0..N+1 the active half's layer n = j, j = N+2..2N+2
    the concave half's layer n = j − N − 1 (its layer 0 never moves: no slot). 2N + 3 slots."""
    if j < N + 2:
        s = kappa * j * 0.5 * c
        return l1 + (1.0 + s) * d, 1.0 + j * c, 1.0 + s
    n = j - N - 1
    s = kappa * n * 0.5 * c
    return l1 - s * d, 1.0 + n * c, -s


@njit(cache=True, error_model="numpy")
def branch_force(d, xis, betas, l1, N, c, kappa):
    """Σ over branches k and slots j of w_j λ'_j β_k (λe − λe⁻³)/ξ (λe = λ_j/ξ), and its δ-derivative:
    the uniform model's S0 β (λe − λe⁻³)/ξ when κ = 0 (every active slot at λ, the concave ones still)."""
    L = 2 * N + 3
    F = 0.0
    dF = 0.0
    for k in range(betas.size):
        for j in range(L):
            lam, w, dl = slot(j, d, l1, N, c, kappa)
            if dl == 0.0:
                continue
            xi = xis[k * L + j]
            le = lam / xi
            F += w * dl * betas[k] * (le - 1.0 / (le * le * le)) / xi
            dF += w * dl * dl * betas[k] * (1.0 + 3.0 / (le * le * le * le)) / (xi * xi)
    return F, dF
