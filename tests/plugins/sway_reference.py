"""A user's reference kind: a sideways sway y = A (1 - cos(2 pi t / period)) from the start."""
import math

import numpy as np

from quadsim import references


@references.register("sway")
class Sway(references.Reference):
    def __init__(self, amplitude: float = 0.2, period: float = 2.0):
        if period <= 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.amplitude, self.period = float(amplitude), float(period)

    def flat(self, t):
        w = 2 * math.pi / self.period
        a = self.amplitude
        out = references.Flat.hold(self.start_position, self.start_yaw, len(t))
        out.position[:, 1] += a * (1 - np.cos(w * t))
        out.velocity[:, 1] = a * w * np.sin(w * t)
        out.acceleration[:, 1] = a * w**2 * np.cos(w * t)
        out.jerk[:, 1] = -a * w**3 * np.sin(w * t)
        out.snap[:, 1] = -a * w**4 * np.cos(w * t)
        return out
