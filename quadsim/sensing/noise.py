"""White sensor noise: the scenario key ``sensor_noise`` (std in paper units) is
:class:`SensorNoise`, a sensing component adding white Gaussian noise to all 12 measured states."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadsim.loop.components import BuildContext, builder
from quadsim.loop.hooks import Component, FlightContext, Kernel

#: Noise rows drawn at a time (one draw per block keeps Python out of the other steps).
NOISE_BLOCK = 1024


@njit(cache=True, nogil=True)
def add_noise(k, x, sd, p):
    """Sensing kernel: x (12,) plus row k mod NOISE_BLOCK of the noise block p (flattened
    (NOISE_BLOCK, 12)); the sum is written into that row, which is used once, and returned."""
    rows = p.shape[0] // 12
    i = (k % rows) * 12
    row = p[i : i + 12]
    for j in range(12):
        row[j] += x[j]
    return row


class SensorNoise(Component):
    """White Gaussian noise of standard deviation ``std`` (paper units: m/s, rad/s, m, rad) on
    every state the controller measures, drawn from the flight's generator in blocks of
    :data:`NOISE_BLOCK` steps (the same stream as one draw per step)."""

    hook = "sensing"

    def __init__(self, std: float):
        if not (math.isfinite(std) and std > 0):
            raise ValueError(f"sensor noise std must be a finite number > 0, got {std}")
        self.std = float(std)
        self._p = np.zeros(NOISE_BLOCK * 12)
        self._rng: np.random.Generator | None = None
        self._next = 0
        self._dt = 0.0

    def reset(self, ctx: FlightContext) -> None:
        self._rng, self._dt, self._next = ctx.rng, ctx.dt, 0

    def next_change(self) -> float:
        return self._next * self._dt

    def update(self, t: float) -> None:
        k = int(round(t / self._dt))
        if k % NOISE_BLOCK == 0:
            self._p.reshape(NOISE_BLOCK, 12)[:] = self._rng.normal(0.0, self.std, (NOISE_BLOCK, 12))
        self._next = (k // NOISE_BLOCK + 1) * NOISE_BLOCK

    def kernel(self) -> Kernel:
        return Kernel("quadsim.sensing.noise:add_noise", self._p)



@builder
def _sensor_noise(ctx: BuildContext) -> list[Component]:
    return [SensorNoise(ctx.scenario.sensor_noise)] if ctx.scenario.sensor_noise > 0 else []
