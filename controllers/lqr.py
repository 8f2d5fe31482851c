"""Baseline LQR: u = u_eq + K_l x + K_g r (Eq. 10 with the adaptive part u = K_g r).

With A_m = A + B K_l Hurwitz and K_g = -(C A_m^-1 B)^-1 the linear closed loop has unit DC
gain from r to y = [X, Y, Z, psi]. No adaptation and no integral action: a fault that changes
the plant leaves a steady-state offset that the linear model predicts.
"""

from __future__ import annotations

import numpy as np

from controllers.base import Controller, register
from controllers.design import Design


@register("lqr")
class LQR(Controller):
    name = "lqr"

    def __init__(self, design: Design):
        super().__init__(design)
        self._u = np.zeros(4)

    def reset(self, x0: np.ndarray) -> None:
        self._u[:] = 0.0

    def compute(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        d = self.design
        u = d.u_eq + d.k_l @ x + d.k_g @ r
        np.clip(u, d.u_min, d.u_max, out=self._u)
        return self._u
