"""A controller as a linear system about hover: what :meth:`quadsim.controllers.base.Controller.linear_loop`
returns, and the loops of the built-in controllers.

The plant is the design's hover linearisation of Eq. (8), x' = A x + B u_p (``Design.a``,
``Design.b``): x the paper state (12,) (body FRD velocities [m/s] and rates [rad/s], NED position
[m], ZYX Euler angles [rad]; deviations from hover), u_p (4,) the rotor commands [V^2] as the
rotors apply them, deviations from the trim u_eq, in rotor order 1-4. A linear controller reads x
and, if it needs to (the L1 reference system does), u_p, and commands

    x_c' = a x_c + b_x x + b_u u_p,      u_cmd = c x_c + d_x x + d_u u_p,

continuous time, x_c its n states (n may be 0), u_cmd [V^2] (deviations from u_eq). The loop
closes as u_p = u_cmd. The reference r is an input from outside the loop and is left out.
:mod:`quadsim.analysis.margins` breaks this loop at each rotor; :func:`sampled_transition` samples it
at the control period for the rate policy's stability check (:mod:`quadsim.loop.rates`).

Only numpy and scipy here, so the controllers can build their description without the analysis
modules (python-control).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg


@dataclass(frozen=True)
class LinearController:
    """x_c' = a x_c + b_x x + b_u u_p,  u_cmd = c x_c + d_x x + d_u u_p (shapes (n, n), (n, 12),
    (n, 4), (4, n), (4, 12), (4, 4); n may be 0). ``description`` says which loop it is."""

    a: np.ndarray
    b_x: np.ndarray
    b_u: np.ndarray
    c: np.ndarray
    d_x: np.ndarray
    d_u: np.ndarray
    description: str

    @property
    def n_states(self) -> int:
        return self.a.shape[0]

    def shape_error(self, n_x: int, n_u: int) -> str | None:
        """What is wrong with the shapes for a plant of n_x states and n_u inputs, or None."""
        n = np.shape(self.a)[0] if np.ndim(self.a) == 2 else -1
        want = {"a": (n, n), "b_x": (n, n_x), "b_u": (n, n_u), "c": (n_u, n), "d_x": (n_u, n_x), "d_u": (n_u, n_u)}
        for key, shape in want.items():
            got = np.shape(getattr(self, key))
            if n < 0 or got != shape:
                return f"{key} has shape {got}, expected {shape} (a is (n, n), n the controller's states)"
            if not np.all(np.isfinite(np.asarray(getattr(self, key), dtype=float))):
                return f"{key} has a value that is not a finite number"
        return None


def state_feedback(k: np.ndarray, description: str) -> LinearController:
    """u_cmd = k x, no controller states."""
    m, n = k.shape
    return LinearController(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((0, m)), np.zeros((m, 0)),
                            np.asarray(k, dtype=float), np.zeros((m, m)), description)


def lqr_loop(k_l: np.ndarray) -> LinearController:
    """The baseline u_cmd = K_l x (m, n)."""
    return state_feedback(k_l, "baseline u_p = K_l x")


def l1_reference_loop(k_l: np.ndarray, k_filter: float) -> LinearController:
    """The L1 reference system (:mod:`quadsim.analysis.margins`) for the baseline K_l (m, n) and filter
    gain K [rad/s]: u' = K (K_l x - u_p), u_cmd = u + K_l x (m filter states)."""
    k = float(k_filter)
    k_l = np.asarray(k_l, dtype=float)
    m = k_l.shape[0]
    return LinearController(np.zeros((m, m)), k * k_l, -k * np.eye(m), np.eye(m), k_l.copy(),
                            np.zeros((m, m)),
                            f"L1 reference system, C(s) = {k:g}/(s + {k:g}) on the adaptive channel")


def sampled_transition(plant_a: np.ndarray, plant_b: np.ndarray, ctrl: LinearController, dt: float) -> np.ndarray:
    """One control period dt [s] of the loop sampled as a digital controller runs it: at each
    sample the command u_k = (I - d_u)^-1 (c x_c + d_x x) is computed and held (zero-order hold)
    over the period, during which the plant and the controller's states evolve exactly with
    that held input. Returns the transition matrix of [x, x_c] ((12 + n) square); the sampled
    loop is stable iff its spectral radius is below 1. For state feedback (n = 0, d_u = 0) it is
    exp(A dt) + int_0^dt exp(A s) ds B d_x, the sampled baseline of :mod:`quadsim.controllers.discrete`."""
    n_x, m = plant_b.shape
    nc = ctrl.n_states
    a = np.block([[plant_a, np.zeros((n_x, nc))], [ctrl.b_x, ctrl.a]])
    b = np.vstack([plant_b, ctrl.b_u])
    n = n_x + nc
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    e = scipy.linalg.expm(aug)
    gain = np.linalg.solve(np.eye(m) - ctrl.d_u, np.hstack([ctrl.d_x, ctrl.c]))
    return e[:n, :n] + e[:n, n:] @ gain
