"""Sums over the layers in O(1): a Gauss rule of the counting measure on the layers {0, …, N + 1}.

Each layer's term of tier 3's force is an analytic function of its index n (its stretches are linear
in n), so the sum over n is a discrete integral that an m-point Gauss rule of the counting measure
(the nodes and weights of the discrete Chebyshev, or Gram, polynomials, by Golub-Welsch) computes
exactly for polynomials of degree 2m − 1 and, for an analytic term, with an error of about
R^(4 − 2m): R = x + √(x² − 1), x the distance of the term's nearest singularity from the middle of
the layers in half-widths (Bernstein's ellipse), R³ for the growth of the term's cubic weight on that
ellipse and one power more for margin. The singularities are where a layer's stretch would reach 0,
or for a Gent film its lock-up in tension or in compression. `rule_index` picks the fewest nodes for
R^(4 − 2m) ≤ 1e-18, and the direct sum wherever that is not fewer evaluations than the N + 2 layers,
or a singularity sits among them.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit

SIZES = np.array([4, 8, 12, 16, 24, 32, 48])
"""The rules' node counts, smallest first: multiples of 4, the lanes the sums are vectorised over
(analysis.layers), so that no node is summed one at a time (6 nodes cost as much as 8)."""
_R = np.exp(math.log(1e18) / (2.0 * SIZES - 4.0))
REACH = 0.5 * (_R + 1.0 / _R)
"""REACH[k]: the least distance x (half-widths from the middle) of the nearest singularity for which
SIZES[k] nodes meet 1e-18, R(x)^(4 - 2m) = 1e-18 with R = x + √(x² − 1): each term carries a cubic
weight in n, (1 + nc)(1 + s)², which grows as R³ on the ellipse, and one power more for margin."""


@lru_cache(maxsize=32)
def gram_rules(M: int) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, weights), each len(SIZES) × max(SIZES): row k the SIZES[k]-point Gauss rule of the counting
    measure on {0, …, M}, padded with zeros. Rules with as many nodes as there are points are left empty."""
    X = np.zeros((SIZES.size, SIZES.max()))
    W = np.zeros_like(X)
    K = M + 1
    for i, m in enumerate(SIZES.tolist()):
        if m >= K:
            break
        k = np.arange(1, m, dtype=float)
        off = np.sqrt(k * k * (K * K - k * k) / (4.0 * (4.0 * k * k - 1.0)))  # monic Gram recurrence
        J = np.diag(np.full(m, M / 2.0)) + np.diag(off, 1) + np.diag(off, -1)
        x, v = np.linalg.eigh(J)
        X[i, :m], W[i, :m] = x, K * v[0] ** 2
    for arr in (X, W):
        arr.setflags(write=False)
    return X, W


@njit(cache=True, error_model="numpy")
def _reach(p, M):
    """The distance, in half-widths from the middle of [0, M], of a singularity at layer index p; 1 (none
    of the rules converge) when it lies among the layers."""
    if 0.0 <= p <= M:
        return 1.0
    return 2.0 * p / M - 1.0 if p > M else 1.0 - 2.0 * p / M


@njit(cache=True, error_model="numpy", inline="always")
def rule_index(d, l1, N, c, kappa, lo, hi):
    """Row of gram_rules(N + 1) for the force at δ = d, or -1 for the direct sum. The active half's
    layer n stretches to l1 + (1 + s n) d and the concave half's to l1 − s n d (s = κc/2); lo and hi
    are the film's singular stretches below and above (0 and inf for neo-Hookean, the lock-ups for Gent)."""
    if N + 2 <= SIZES[0]:
        return -1
    M = N + 1.0
    s = 0.5 * kappa * c
    if s * d == 0.0:
        return 0  # every layer alike: the term is linear in n
    x = min(_reach((l1 - lo) / (s * d), M),  # the concave half reaches lo
            _reach(((lo - l1) / d - 1.0) / s, M))  # the active half would, at negative n
    if hi < math.inf:  # the active half locks, or the concave half would at negative n
        x = min(x, _reach(((hi - l1) / d - 1.0) / s, M), _reach((l1 - hi) / (s * d), M))
    for k in range(SIZES.size):
        if SIZES[k] >= N + 2:
            return -1
        if x >= REACH[k]:
            return k
    return -1
