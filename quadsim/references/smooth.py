"""Smooth starts shared by the moving references: a time warp whose rate ramps from 0 to 1,
and a blend from 1 to 0, both from the 9th-order smoothstep (value 0 -> 1 with its first four
derivatives zero at both ends), so velocity starts at zero and every derivative up to snap is
continuous through the ramp."""

from __future__ import annotations

import numpy as np
from numpy.polynomial import polynomial as P

#: sigma(s) = 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9 on [0, 1].
SIGMA = np.array([0.0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_SIGMA_INT = P.polyint(SIGMA)          # its integral from 0: 1/2 at s = 1 (sigma is odd about 1/2)
_SIGMA_D = [P.polyder(SIGMA, m) for m in range(1, 4)]


def warp(t: np.ndarray, start: float, ramp: float) -> np.ndarray:
    """(5, N) a warped time tau(t) and its derivatives d^k tau / dt^k, k = 0..4: tau = 0 before
    ``start``; over ``ramp`` seconds the rate d tau/dt rises from 0 to 1 along sigma; after
    it, tau = t - start - ramp/2 at rate 1. ``ramp`` = 0: tau = max(t - start, 0)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros((5, len(t)))
    u = t - start
    if ramp <= 0:
        moving = u > 0
        out[0] = np.where(moving, u, 0.0)
        out[1] = moving
        return out
    s = u / ramp
    inside = (s > 0) & (s < 1)
    after = s >= 1
    si = s[inside]
    out[0, inside] = ramp * P.polyval(si, _SIGMA_INT)
    out[1, inside] = P.polyval(si, SIGMA)
    for m in range(1, 4):
        out[m + 1, inside] = P.polyval(si, _SIGMA_D[m - 1]) / ramp ** m
    out[0, after] = u[after] - 0.5 * ramp
    out[1, after] = 1.0
    return out


def fade(t: np.ndarray, start: float, ramp: float) -> np.ndarray:
    """(5, N) b(t) = 1 - sigma((t - start) / ramp) and its derivatives k = 0..4: 1 before
    ``start``, 0 after the ramp (``ramp`` = 0: a step at ``start``)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros((5, len(t)))
    u = t - start
    if ramp <= 0:
        out[0] = u < 0
        return out
    s = u / ramp
    inside = (s > 0) & (s < 1)
    out[0] = s <= 0
    si = s[inside]
    out[0, inside] = 1.0 - P.polyval(si, SIGMA)
    for m in range(1, 5):
        out[m, inside] = -P.polyval(si, P.polyder(SIGMA, m)) / ramp ** m
    return out


def chain(f: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(5, N, 3) the derivatives in t of f(tau(t)), from f's in tau (5, N, 3) and tau's (5, N)
    (Faa di Bruno up to the fourth)."""
    t1, t2, t3, t4 = (tau[k][:, None] for k in range(1, 5))
    return np.stack([
        f[0],
        f[1] * t1,
        f[2] * t1 ** 2 + f[1] * t2,
        f[3] * t1 ** 3 + 3 * f[2] * t1 * t2 + f[1] * t3,
        f[4] * t1 ** 4 + 6 * f[3] * t1 ** 2 * t2 + f[2] * (3 * t2 ** 2 + 4 * t1 * t3) + f[1] * t4,
    ])
