"""``waypoints``: a minimum-snap path through points (NED [m]), rest to rest.

Keys: ``points = [[x, y, z], ...]`` (at least two) and either ``times = [...]`` [s] (one per
point, strictly increasing, from 0) or ``speed`` [m/s] (each segment's duration is its length
over the speed, so the *mean* speed of each segment is ``speed``; its peak is higher, up to
35/16 times for a rest-to-rest segment) with the first point reached at ``start`` [s]
(default 0). Before the first time the reference holds the first point, after the last the
last; yaw is held at its initial value. The first point need not be where the vehicle starts
(the controller then sees a step at t = 0).

Scheme: each axis, each segment i of duration T_i, is a 7th-order polynomial. The minimiser of
the integral of the squared snap with the positions fixed at the points and the velocity,
acceleration and jerk zero at both ends satisfies x^(8) = 0 on each segment, with the
derivatives 1..6 continuous at every interior point; these 8N linear conditions (N segments:
2N positions, 6(N-1) continuities, 6 end conditions) determine the 8N coefficients, solved as
one sparse system (scipy.sparse.linalg.spsolve) in each segment's normalised time s / T_i. So
velocity, acceleration, jerk and snap are continuous through every waypoint.
"""

from __future__ import annotations

from math import factorial

import numpy as np

from quadsim.limits import MAX_DURATION
from quadsim.references.base import Flat, Reference, number, register, vector

#: Most points one reference takes (the system is 8 (points - 1) unknowns).
MAX_POINTS = 10_000
_ORDER = 8  # coefficients per segment
#: Latest time [s] of the last point: a day, the longest flight.
MAX_TIME = MAX_DURATION
#: Times per segment at which the reachability check reads the acceleration.
CHECK_SAMPLES = 17


def _fall(k: int, m: int) -> float:
    """k! / (k - m)!: the factor d^m/ds^m brings to s^k (0 if m > k)."""
    return factorial(k) / factorial(k - m) if m <= k else 0.0


def min_snap(points: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """(N, 8, D) the coefficients c[i, k] of segment i's polynomial sum_k c_k s^k in its
    normalised time s in [0, 1], through ``points`` (N + 1, D) with ``durations`` (N,) [s]."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    n, dim = len(durations), points.shape[1]
    rows, cols, vals = [], [], []
    rhs = np.zeros((_ORDER * n, dim))
    row = 0

    def put(seg: int, m: int, at_end: bool, scale: float = 1.0) -> None:
        for k in range(m, _ORDER):
            value = _fall(k, m) * (1.0 if at_end else (1.0 if k == m else 0.0))
            if value:
                rows.append(row)
                cols.append(seg * _ORDER + k)
                vals.append(scale * value)

    for i in range(n):
        put(i, 0, False)
        rhs[row] = points[i]
        row += 1
        put(i, 0, True)
        rhs[row] = points[i + 1]
        row += 1
    for m in range(1, 4):  # rest at both ends
        put(0, m, False)
        row += 1
        put(n - 1, m, True)
        row += 1
    for i in range(n - 1):  # d^m/dt^m continuous, m = 1..6 (rows scaled by T_i^m)
        ratio = durations[i] / durations[i + 1]
        for m in range(1, 7):
            put(i, m, True)
            put(i + 1, m, False, -ratio ** m)
            row += 1
    a = coo_matrix((vals, (rows, cols)), shape=(row, _ORDER * n)).tocsc()
    c = spsolve(a, rhs)
    return np.asarray(c, dtype=float).reshape(n, _ORDER, dim)


@register("waypoints")
class Waypoints(Reference):
    YAW_KEYS = ("yaw", "yaw_rate")

    def __init__(self, points: list, times: list | None = None, speed: float | None = None, start: float = 0.0):
        if not isinstance(points, (list, tuple)) or len(points) < 2:
            count = len(points) if isinstance(points, (list, tuple)) else "no list"
            raise ValueError(f"points must be a list of at least two [x, y, z] points, got {count}"
                             f"{' point' if count == 1 else ''}")
        if len(points) > MAX_POINTS:
            raise ValueError(f"at most {MAX_POINTS} points, got {len(points)}")
        self.points = np.array([vector(p, f"points[{i}]", distance=True) for i, p in enumerate(points)])
        if (times is None) == (speed is None):
            raise ValueError("give times = [...] (one per point) or speed = V, not both or neither")
        if times is not None:
            if not isinstance(times, (list, tuple)) or len(times) != len(points):
                raise ValueError(f"times must be a list of one time per point ({len(points)}), got {times!r}")
            t = np.array([number(v, f"times[{i}]") for i, v in enumerate(times)])
            if t[0] < 0:
                raise ValueError(f"times must start at >= 0 s, got {t[0]:g}")
            step = np.diff(t)
            if np.any(step <= 0):
                i = int(np.flatnonzero(step <= 0)[0])
                raise ValueError(f"times must be strictly increasing, got {t[i]:g} then {t[i + 1]:g} s")
            self.times = t
        else:
            v = number(speed, "speed", positive=True)
            length = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
            if np.any(length == 0):
                i = int(np.flatnonzero(length == 0)[0])
                raise ValueError(f"points[{i}] and points[{i + 1}] are the same: with a speed, each segment "
                                 "needs a length (give times to hold a point)")
            self.times = number(start, "start", nonnegative=True) + np.concatenate([[0.0], np.cumsum(length / v)])
        self.durations = np.diff(self.times)
        if self.times[-1] > MAX_TIME:
            raise ValueError(f"the last point is reached at {self.times[-1]:.3g} s, more than a day (a flight's "
                             "longest); give a higher speed or earlier times")
        self.coefficients = min_snap(self.points, self.durations)

    def check_times(self, start: float, end: float) -> np.ndarray:
        """:data:`CHECK_SAMPLES` times in each segment that overlaps [start, end]: a segment's
        peak acceleration is read even when the segment is shorter than a control step."""
        lo, hi = self.times[:-1], self.times[1:]
        keep = (hi >= start) & (lo <= end)
        s = np.linspace(0.0, 1.0, CHECK_SAMPLES)
        t = (lo[keep, None] + (hi - lo)[keep, None] * s).ravel()
        return t[(t >= start) & (t <= end)]

    def flat(self, t: np.ndarray) -> Flat:
        n = len(t)
        knots, dur, c = self.times, self.durations, self.coefficients
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(dur) - 1)
        s = np.clip((t - knots[seg]) / dur[seg], 0.0, 1.0)
        moving = (t > knots[0]) & (t < knots[-1])
        powers = s[:, None] ** np.arange(_ORDER)          # (n, 8)
        cs = c[seg]                                       # (n, 8, 3)
        out = []
        for m in range(5):
            fac = np.array([_fall(k + m, m) for k in range(_ORDER - m)])
            value = np.einsum("nk,nkd->nd", powers[:, : _ORDER - m] * fac, cs[:, m:, :]) / dur[seg][:, None] ** m
            if m:
                value[~moving] = 0.0
            out.append(value)
        out[0][t <= knots[0]] = self.points[0]
        out[0][t >= knots[-1]] = self.points[-1]
        return Flat(*out, np.full(n, self.start_yaw), np.zeros(n), np.zeros(n))
