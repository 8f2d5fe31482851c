"""Numerical checks of a design: A_m poles, the Lyapunov solution P, and the L1-norm condition.

The L1-norm condition of Eq. (18) is ``||G_bar||_L1 L < 1`` with

    G_bar(s) = H_xm(s) (I - C(s)),   H_xm(s) = (sI - A_m)^-1 B,
    C(s) = omega K D(s) (I + omega K D(s))^-1 = omega K / (s + omega K)   for D(s) = 1/s,

and ``L = max_i sum_j |theta_ij|`` over the box theta in [-theta_max, theta_max]^(4x12), i.e.
``L = 12 theta_max``. (The extracted Eq. (17) reads (sI + omega K D)^-1, which would make C a
second-order filter; the controller implements the first-order filter above, the standard L1
design, and the check uses the same one.) The system L1 norm of a MIMO G is
``max_i sum_j int_0^inf |g_ij(t)| dt``, computed here from the impulse response, for omega at
both ends of its box (diagonal omega, the same on every channel: the extremes of the filter
bandwidth).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from quadsim.controllers.design import Design


def lyapunov_residual(design: Design, q: np.ndarray | None = None) -> float:
    """max |A_m^T P + P A_m + Q|, Q = I unless given."""
    q = np.eye(12) if q is None else q
    return float(np.max(np.abs(design.a_m.T @ design.p + design.p @ design.a_m + q)))


def l1_norm_gbar(design: Design, omega: float, k_filter: float, horizon: float | None = None,
                 dt: float = 1e-3) -> float:
    """||G_bar||_L1 for scalar omega on every channel (impulse response, trapezoidal rule)."""
    m = design.b.shape[1]
    wk = omega * k_filter
    # States [x (12), x_c (m)]: x_c' = -wk x_c + w_in, v = -wk x_c + w_in, x' = A_m x + B v.
    n = 12 + m
    a = np.zeros((n, n))
    a[:12, :12] = design.a_m
    a[:12, 12:] = -wk * design.b
    a[12:, 12:] = -wk * np.eye(m)
    b = np.zeros((n, m))
    b[:12] = design.b
    b[12:] = np.eye(m)
    slowest = -np.max(np.linalg.eigvals(a).real)
    horizon = horizon or 30.0 / slowest
    steps = int(np.ceil(horizon / dt))
    phi = scipy.linalg.expm(a * dt)
    state = b.copy()  # impulse response at t = 0+ : x(0+) = b (D of G_bar is zero)
    total = np.zeros((12, m))
    prev = np.abs(state[:12])
    for _ in range(steps):
        state = phi @ state
        cur = np.abs(state[:12])
        total += 0.5 * (prev + cur) * dt
        prev = cur
    return float(np.max(total.sum(axis=1)))


def design_report(design: Design, theta_max: float = 25.0, omega_box: tuple[float, float] = (0.25, 1.25),
                  k_filter: float = 160.0) -> dict:
    """Poles, P and condition (18) of one design, as a JSON-ready dict."""
    poles = np.linalg.eigvals(design.a_m)
    p_eigs = np.linalg.eigvalsh(design.p)
    lipschitz = 12 * theta_max
    norms = {f"{w:g}": l1_norm_gbar(design, w, k_filter) for w in omega_box}
    worst = max(norms.values())
    return {
        "a_m_poles": [[float(z.real), float(z.imag)] for z in sorted(poles, key=lambda z: (z.real, z.imag))],
        "a_m_hurwitz": bool(np.max(poles.real) < 0),
        "p_eigenvalues": [float(p_eigs[0]), float(p_eigs[-1])],
        "p_positive_definite": bool(p_eigs[0] > 0),
        "lyapunov_residual": lyapunov_residual(design),
        "gbar_l1_norm": norms,
        "L": lipschitz,
        "condition_18": worst * lipschitz,
        "condition_18_pass": bool(worst * lipschitz < 1.0),
        # For comparison: the same check with L = theta_max (one entry of theta, not a row sum),
        # a reading under which the paper's "straightforward to verify" holds.
        "condition_18_entrywise": worst * theta_max,
    }
