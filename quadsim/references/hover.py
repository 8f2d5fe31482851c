"""``hover``: a point held still. Keys ``position = [x, y, z]`` (NED [m]) and ``yaw`` [rad],
both defaulting to where the vehicle starts; a point elsewhere is a set-point step at t = 0."""

from __future__ import annotations

import numpy as np

from quadsim.references.base import Flat, Reference, number, register, vector


@register("hover")
class Hover(Reference):
    YAW_KEYS = ("yaw_rate",)  # its own ``yaw`` is the heading held

    def __init__(self, position: list | None = None, yaw: float | None = None):
        self.position = None if position is None else vector(position, "position", distance=True)
        self.yaw = None if yaw is None else number(yaw, "yaw")

    def flat(self, t: np.ndarray) -> Flat:
        p = self.start_position if self.position is None else self.position
        return Flat.hold(p, self.start_yaw if self.yaw is None else self.yaw, len(t))
