"""``climb``: the paper's altitude change (Section 5), the default reference. X, Y and psi are
held at their initial values; Z (NED, up is negative) moves by ``-climb`` along the quintic
minimum-jerk path from ``climb_start`` over ``climb_time`` (the scenario's keys of those names).
Its jerk steps at the ends of the climb (the quintic's third derivative is 60 there)."""

from __future__ import annotations

import numpy as np

from quadsim.references.base import Flat, Reference, number, register


@register("climb")
class Climb(Reference):
    def __init__(self, climb: float = 1.0, climb_start: float = 2.0, climb_time: float = 3.0):
        self.climb = number(climb, "climb")
        self.climb_start = number(climb_start, "climb_start", nonnegative=True)
        self.climb_time = number(climb_time, "climb_time", positive=True)

    def flat(self, t: np.ndarray) -> Flat:
        r0 = self.start_position
        dz, tc = -self.climb, self.climb_time
        # The same arithmetic, in the same order, as before references were a kind: bit for bit.
        s = np.minimum(np.maximum((t - self.climb_start) / tc, 0.0), 1.0)
        out = Flat.hold(r0, self.start_yaw, len(t))
        out.position[:, 2] = r0[2] + dz * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        moving = (s > 0.0) & (s < 1.0)
        sm = s[moving]
        for field, poly, order in ((out.velocity, [0, 0, 30, -60, 30], 1), (out.acceleration, [0, 60, -180, 120], 2),
                                   (out.jerk, [60, -360, 360], 3), (out.snap, [-360, 720], 4)):
            field[moving, 2] = dz / tc ** order * np.polynomial.polynomial.polyval(sm, poly)
        return out
