"""The projection operator Proj(theta, y) over box sets, and a bounded update step.

The paper's adaptation laws (15) and (24) are ``d(theta_hat)/dt = Gamma Proj(theta_hat, y)``
with each estimate in a box ``[lo, hi]`` (Section 5: omega in [0.25, 1.25], theta in [-25, 25],
sigma in [-30, 30]). Componentwise, with the convex function

    f(theta) = ((theta - c)^2 / h^2 - (1 - eps)^2) / (1 - (1 - eps)^2),   c = (lo+hi)/2, h = (hi-lo)/2,

which is 0 on the inner box (margin eps h from the bounds) and 1 on the bounds, the
projection (Pomet & Praly; Lavretsky & Wise, Def. 11.3) is

    Proj(theta, y) = y (1 - f)   if f > 0 and y points outward,   y otherwise.

It equals the plain gradient y inside the inner box, and on the bounds it removes the
outward component, so the continuous-time estimate cannot leave the box. In discrete time a
single Euler step can still overshoot the bound; :func:`bounded_step` therefore clips after
the step, which is what keeps estimates in their sets at Gamma = 1000 (paper notes).
"""

from __future__ import annotations

import numpy as np


def proj(theta: np.ndarray, y: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float,
         eps: float = 0.1) -> np.ndarray:
    """Componentwise projection operator for the box [lo, hi] with boundary layer ``eps``.

    Args:
        theta: current estimates (any shape).
        y: the unprojected update direction, same shape.
        lo, hi: bounds, broadcastable to theta; hi > lo.
        eps: width of the boundary layer as a fraction of the half-range, in (0, 1].

    Returns:
        The projected direction, same shape as y.
    """
    theta = np.asarray(theta, dtype=float)
    y = np.asarray(y, dtype=float)
    c = 0.5 * (np.asarray(hi) + np.asarray(lo))
    h = 0.5 * (np.asarray(hi) - np.asarray(lo))
    inner = (1.0 - eps) ** 2
    f = ((theta - c) ** 2 / h**2 - inner) / (1.0 - inner)
    outward = y * (theta - c) > 0
    scale = np.where((f > 0) & outward, 1.0 - np.minimum(f, 1.0), 1.0)
    return y * scale


def bounded_step(theta: np.ndarray, rate: np.ndarray, dt: float, lo: np.ndarray | float,
                 hi: np.ndarray | float, eps: float = 0.1) -> None:
    """In place: ``theta <- clip(theta + dt * Proj(theta, rate), lo, hi)``."""
    theta += dt * proj(theta, rate, lo, hi, eps)
    np.clip(theta, lo, hi, out=theta)
