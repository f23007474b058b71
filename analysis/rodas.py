"""Rodas5, a stiffly accurate Rosenbrock method of order 5(4) (Di Marzo, 1993; Hairer & Wanner's
formulation), for tier 4 when it is stiff: a Maxwell branch relaxing much faster than the drive
changes. An explicit method's step is then bounded by its stability (h ≲ 6τ), not its accuracy;
Rosenbrock's is not. One Jacobian a step (analysis.visco_rhs: an arrowhead, solved in O(n)).

    (I/(hγ) − J) k_i = f(t + c_i h, y + Σ_j a_ij k_j) + d_i h ∂f/∂t + Σ_j (C_ij / h) k_j,

stages 6–8 each adding its k to the last (stiffly accurate), k_8 the error estimate. The tableau is
the published one (as in OrdinaryDiffEq.jl's Rodas5Tableau). Between steps the solution is the quintic
Hermite interpolant of y, y′ and y″ = J f + ∂f/∂t at both ends (error ~ (ωh)⁶/46080), not the method's
own 4th-order dense output, which would not hold 1e-10.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .visco_rhs import _rhs, _volts, arrow_solve, clip_step, jacobian, second_derivative

GAMMA = 0.19
A = np.zeros((8, 8))
A[1, :1] = [2.0]
A[2, :2] = [3.040894194418781, 1.041747909077569]
A[3, :3] = [2.576417536461461, 1.622083060776640, -0.9089668560264532]
A[4, :4] = [2.760842080225597, 1.446624659844071, -0.3036980084553738, 0.2877498600325443]
A[5, :5] = [-14.09640773051259, 6.925207756232704, -41.47510893210728, 2.343771018586405, 24.13215229196062]
CC = np.zeros((8, 8))
CC[1, :1] = [-10.31323885133993]
CC[2, :2] = [-21.04823117650003, -7.234992135176716]
CC[3, :3] = [32.22751541853323, -4.943732386540191, 19.44922031041879]
CC[4, :4] = [-20.69865579590063, -8.816374604402768, 1.260436877740897, -0.7495647613787146]
CC[5, :5] = [-46.22004352711257, -17.49534862857472, -289.6389582892057, 93.60855400400906, 318.3822534212147]
CC[6, :6] = [34.20013733472935, -14.15535402717690, 57.82335640988400, 25.83362985412365, 1.408950972071624,
             -6.551835421242162]
CC[7, :7] = [42.57076742291101, -13.80770672017997, 93.98938432427124, 18.77919633714503, -31.58359187223370,
             -6.685968952921985, -5.810979938412932]
CS = np.array([0.0, 0.38, 0.3878509998321533, 0.4839718937873840, 0.4570477008819580, 1.0, 1.0, 1.0])
DS = np.array([GAMMA, -0.1823079225333714636, -0.319231832186874912, 0.3449828624725343,
               -0.377417564392089818, 0.0, 0.0, 0.0])
for _arr in (A, CC, CS, DS):
    _arr.setflags(write=False)


@njit(cache=True, error_model="numpy", inline="always")
def hermite5(y0, y1, f0, f1, s0, s1, h, x, out, n):
    """The quintic Hermite interpolant at x = (t − t0)/h ∈ [0, 1] from y, y′ (f) and y″ (s) at both ends."""
    x2 = x * x
    x3 = x2 * x
    x4 = x3 * x
    x5 = x4 * x
    H0 = 1.0 - 10.0 * x3 + 15.0 * x4 - 6.0 * x5
    H1 = x - 6.0 * x3 + 8.0 * x4 - 3.0 * x5
    H2 = 0.5 * (x2 - 3.0 * x3 + 3.0 * x4 - x5)
    H3 = 0.5 * (x3 - 2.0 * x4 + x5)
    H4 = -4.0 * x3 + 7.0 * x4 - 3.0 * x5
    H5 = 10.0 * x3 - 15.0 * x4 + 6.0 * x5
    hh = h * h
    for i in range(n):
        out[i] = H0 * y0[i] + H5 * y1[i] + h * (H1 * f0[i] + H4 * f1[i]) + hh * (H2 * s0[i] + H3 * s1[i])


@njit(cache=True, error_model="numpy")
def rosenbrock(p, betas, taus, y, t, j, t_out, kind, tk, vk, vpp, freq, rtol, atol, ect, out_y, h, rival=0.0):
    """Carry the inertial tier-4 system on from (t, y) by Rodas5, filling out_y at t_out[j:] (sorted);
    the same kink, end and breakdown handling as analysis.dynamics.integrate. ``rival``: the simulated
    time the caller's method advanced per right-hand side; if after 40 steps this one (a step counted as
    10: 8 stages, the Jacobian and the solves) advances less, it stops and hands back.

    Returns (time of failure or NaN, steps accepted, steps rejected, t, j, h, handed back): y holds the
    state at t, outputs are filled up to t_out[j - 1], h is the next step to try."""
    t_probe = t  # the probe's window: accepted steps 10 to 40 (the first grow from the caller's step)
    tried_probe = 0
    n = y.size
    m = n - 2
    t_end = t_out[t_out.size - 1]
    Jx = np.empty((3, max(m, 1)))
    Jx1 = np.empty((3, max(m, 1)))
    k = np.empty((8, n))
    u = np.empty(n)
    r = np.empty(n)
    fu = np.empty(n)
    f0 = np.empty(n)
    f1 = np.empty(n)
    s0 = np.empty(n)
    s1 = np.empty(n)
    yn = np.empty(n)
    acc = rej = 0
    _rhs(t, y, f0, p, betas, taus, kind, tk, vk, vpp, freq)
    Jdd, Jdt, _ = jacobian(t, y, p, betas, taus, kind, tk, vk, vpp, freq, Jx)
    second_derivative(f0, Jdd, Jdt, Jx, s0, n)
    rejected = False
    kn = 0
    while t < t_end:
        h, snap, kn = clip_step(t, h, t_end, kind, tk, vk, kn)
        alpha = 1.0 / (h * GAMMA)
        for s in range(8):
            if s == 0:
                for i in range(n):
                    fu[i] = f0[i]
            else:
                if s <= 5:
                    for i in range(n):
                        acc_i = y[i]
                        for q in range(s):
                            acc_i += A[s, q] * k[q, i]
                        u[i] = acc_i
                else:
                    for i in range(n):
                        u[i] += k[s - 1, i]
                _rhs(t + CS[s] * h, u, fu, p, betas, taus, kind, tk, vk, vpp, freq)
            for i in range(n):
                acc_i = fu[i]
                for q in range(s):
                    acc_i += CC[s, q] / h * k[q, i]
                r[i] = acc_i
            r[1] += DS[s] * h * Jdt
            arrow_solve(alpha, Jdd, Jx, r, k[s], n)
        err = 0.0
        for i in range(n):
            yn[i] = u[i] + k[7, i]
            sc = atol[i] + rtol * max(abs(y[i]), abs(yn[i]))
            err += (k[7, i] / sc) ** 2
        err = math.sqrt(err / n)
        if err <= 1.0 and err == err:
            t_new = snap if snap == snap else t + h
            _rhs(t_new, yn, f1, p, betas, taus, kind, tk, vk, vpp, freq)
            Jdd1, Jdt1, Jdt_left = jacobian(t_new, yn, p, betas, taus, kind, tk, vk, vpp, freq, Jx1)
            second_derivative(f1, Jdd1, Jdt_left, Jx1, s1, n)  # y″ from the left: the step's own end
            while j < t_out.size and t_out[j] <= t_new:
                hermite5(y, yn, f0, f1, s0, s1, h, (t_out[j] - t) / h, out_y[j], n)
                j += 1
            t = t_new
            acc += 1
            for i in range(n):
                y[i] = yn[i]
                f0[i] = f1[i]
            Jx, Jx1 = Jx1, Jx
            Jdd, Jdt = Jdd1, Jdt1  # past a kink the drive's slope is the next segment's
            second_derivative(f0, Jdd, Jdt, Jx, s0, n)
            d = y[0]
            V = _volts(t, kind, tk, vk, vpp, freq)
            if abs(V) / p[7] * (p[0] + p[6] * d) * p[4] >= ect or p[0] + d >= p[0] + p[9]:
                for jj in range(j, t_out.size):
                    for i in range(n):
                        out_y[jj, i] = math.nan
                return t, acc, rej, t, j, h, False
            fac = 6.0 if err == 0.0 else min(6.0, 0.9 * err ** -0.2)
            h *= min(1.0, fac) if rejected else fac
            rejected = False
            if rival > 0.0 and acc == 10:
                t_probe, tried_probe = t, acc + rej
            if rival > 0.0 and acc == 40 and (t - t_probe) / (10.0 * (acc + rej - tried_probe)) < rival:
                return math.nan, acc, rej, t, j, h, True
        else:
            rej += 1
            h *= max(0.2, 0.9 * err ** -0.2) if err == err else 0.2
            rejected = True
        if h < 1e-14:
            for jj in range(j, t_out.size):
                for i in range(n):
                    out_y[jj, i] = math.nan
            break
    return math.nan, acc, rej, t, j, h, False
