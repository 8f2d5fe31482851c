"""Periodic paths: ``circle`` and ``lissajous`` (a figure-eight is one Lissajous case).

Both start smoothly: from ``start`` [s] the path's own time tau runs at a rate that rises from 0
to 1 over ``ramp`` [s] (the 9th-order smoothstep of :mod:`quadsim.references.smooth`), so the
velocity starts at zero and every derivative up to snap is continuous. By default the path is
placed so that it starts where the vehicle is. With ``centre = [x, y, z]`` (NED [m]; ``[x, y]``
keeps the start's altitude) or ``altitude`` [m, up] it is placed there instead, and the gap from
the vehicle's start to the path's first point fades out over the same ramp (a step at
``start`` when ``ramp = 0``). Yaw is held at its initial value.
"""

from __future__ import annotations

import math

import numpy as np

from quadsim.references.base import Flat, Reference, number, register, vector
from quadsim.references.smooth import chain, fade, warp


#: Times over the ramp and over the shortest period at which the reachability check reads the
#: acceleration (:meth:`Warped.check_times`).
CHECK_SAMPLES = 64


class Warped(Reference):
    """A shape f(tau) (its derivatives in tau, :meth:`shape`) flown in the warped time."""

    YAW_KEYS = ("yaw", "yaw_rate")

    def _place(self, centre, altitude, ramp, start) -> None:
        self.centre = None if centre is None else vector(centre, "centre", (2, 3), distance=True)
        self.altitude = None if altitude is None else number(altitude, "altitude", distance=True)
        if self.centre is not None and len(self.centre) == 3 and self.altitude is not None:
            raise ValueError("give centre = [x, y, z] or altitude, not both")
        self.ramp = number(ramp, "ramp", nonnegative=True)
        self.start = number(start, "start", nonnegative=True)

    def shape(self, tau: np.ndarray) -> np.ndarray:
        """(5, N, 3) the path relative to its centre and its derivatives in tau."""
        raise NotImplementedError

    def period(self) -> float:
        """The shortest period [s] in the shape (inf for a still one)."""
        raise NotImplementedError

    def check_times(self, start: float, end: float) -> np.ndarray:
        """64 times over the ramp and 64 over the shape's shortest period after it: a peak the
        control times miss (a frequency near a multiple of the control rate) is read there."""
        ramp_end = self.start + self.ramp
        t = [np.linspace(self.start, ramp_end, CHECK_SAMPLES)]
        if math.isfinite(self.period()):
            t.append(ramp_end + np.linspace(0.0, self.period(), CHECK_SAMPLES))
        t = np.concatenate(t)
        return t[(t >= start) & (t <= end)]

    def flat(self, t: np.ndarray) -> Flat:
        p0 = self.start_position
        first = self.shape(np.zeros(1))[0, 0]
        if self.centre is None:
            centre = p0 - first
        else:
            centre = np.append(self.centre, p0[2]) if len(self.centre) == 2 else self.centre.copy()
        if self.altitude is not None:
            centre[2] = -self.altitude
        tau = warp(t, self.start, self.ramp)
        d = chain(self.shape(tau[0]), tau)
        d[0] += centre
        gap = p0 - (centre + first)
        if np.any(gap != 0.0):
            d += fade(t, self.start, self.ramp)[:, :, None] * gap
        n = len(t)
        return Flat(d[0], d[1], d[2], d[3], d[4], np.full(n, self.start_yaw), np.zeros(n), np.zeros(n))


@register("circle")
class Circle(Warped):
    """A horizontal circle of ``radius`` [m] flown at ``speed`` [m/s] (cruise, after the ramp),
    clockwise seen from above (north towards east) for speed > 0; the default centre is
    ``radius`` south of the start, so the vehicle starts on it heading east."""

    def __init__(self, radius: float = 1.0, speed: float = 1.0, centre: list | None = None,
                 altitude: float | None = None, ramp: float = 2.0, start: float = 0.0):
        self.radius = number(radius, "radius", positive=True, distance=True)
        self.speed = number(speed, "speed")
        _derivatives_finite(self.radius, abs(self.speed) / self.radius,
                            f"speed {self.speed:g} m/s on a radius of {self.radius:g} m")
        self._place(centre, altitude, ramp, start)

    def period(self):
        return 2 * math.pi * self.radius / abs(self.speed) if self.speed else math.inf

    def shape(self, tau):
        w = self.speed / self.radius
        c, s = np.cos(w * tau), np.sin(w * tau)
        z = np.zeros_like(tau)
        r = self.radius
        return np.stack([np.stack(v, axis=-1) for v in (
            (r * c, r * s, z), (-r * w * s, r * w * c, z), (-r * w**2 * c, -r * w**2 * s, z),
            (r * w**3 * s, -r * w**3 * c, z), (r * w**4 * c, r * w**4 * s, z))])


@register("lissajous")
class Lissajous(Warped):
    """x_i(tau) = A_i sin(2 pi f_i tau + phi_i) per NED axis: ``amplitudes`` [m], ``frequencies``
    [Hz], ``phases`` [rad] (two values: z is still; default phases 0). A figure-eight:
    ``amplitudes = [2, 1]``, ``frequencies = [0.1, 0.2]``."""

    def __init__(self, amplitudes: list, frequencies: list, phases: list | None = None, centre: list | None = None,
                 altitude: float | None = None, ramp: float = 2.0, start: float = 0.0):
        self.amplitudes = _three(vector(amplitudes, "amplitudes", (2, 3), distance=True))
        self.frequencies = _three(vector(frequencies, "frequencies", (2, 3)))
        self.phases = np.zeros(3) if phases is None else _three(vector(phases, "phases", (2, 3)))
        if np.any(self.frequencies < 0):
            raise ValueError(f"frequencies must be >= 0 Hz, got {frequencies!r}")
        for i in range(3):
            _derivatives_finite(abs(self.amplitudes[i]), 2 * math.pi * self.frequencies[i],
                                f"amplitude {self.amplitudes[i]:g} m at {self.frequencies[i]:g} Hz")
        self._place(centre, altitude, ramp, start)

    def period(self):
        f = float(np.max(self.frequencies))
        return 1.0 / f if f > 0 else math.inf

    def shape(self, tau):
        w = 2 * math.pi * self.frequencies
        arg = tau[:, None] * w + self.phases
        a = self.amplitudes
        s, c = np.sin(arg), np.cos(arg)
        return np.stack([a * s, a * w * c, -a * w**2 * s, -a * w**3 * c, a * w**4 * s])


def _derivatives_finite(size: float, rate: float, what: str) -> None:
    """ValueError unless a path of ``size`` [m] at the angular rate ``rate`` [rad/s] has finite
    derivatives up to snap (size rate^4): a number that overflows is named, not a traceback."""
    try:
        snap = float(size) * float(rate) ** 4
    except OverflowError:
        snap = math.inf
    if not math.isfinite(snap):
        raise ValueError(f"{what} turns at {rate:.3g} rad/s: its snap overflows (no vehicle follows that)")


def _three(v: np.ndarray) -> np.ndarray:
    return np.append(v, 0.0) if len(v) == 2 else v
