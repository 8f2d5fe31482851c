"""Is the sampled closed loop stable at the control period the controller runs at?

The adaptive controllers are discrete-time programs: every control period dt they adapt the
estimates by one Euler step (dt Gamma times the gradient), filter, command, and advance their
predictor by the exact zero-order hold of A_m; the plant meanwhile holds the command for dt.
:func:`discrete_loop` builds that loop's linearisation at hover, on the analytic model, and
returns its spectral radius: the loop is stable iff it is below 1.

Linearisation (single model, nominal hypothesis, no saturation) at a hover equilibrium x0: the
vehicle at rest at the position and heading of the reference r0 = C x0, so the adaptive input is
v0 = K_g r0 = -K_l x0 (not zero: the state holds the position) and the estimates are at their
priors omega = 1, theta = sigma = 0. To first order the three matched estimates enter only as
eta = v0 * omega_hat + theta_hat x0 + sigma_hat (4,): the predictor's matched input and, in the
control law, target - v0 * omega_hat = -eta. Each of their adaptation laws is driven by
g = B^T P xtilde, with gains Gamma v0_j^2, Gamma_m |x0|^2 and Gamma_m per channel j (Gamma_m =
Gamma u_ref^2, u_ref the design's command unit, 1 for the X-pro), so eta_j' = eta_j - dt gamma_j g_j
with gamma_j = Gamma (u_ref^2 (1 + |x0|^2) + v0_j^2) (what remains of
omega, theta and sigma are neutral integrators, left out). The loop state is
z = [x (12), xhat (12), eta (4), sigma_u (8), u_f (4)] (deviations from the equilibrium) and one
period of :func:`quadsim.controllers.kernels.adaptive_command` is

    xtilde  = xhat - x,  g = B^T P xtilde
    eta'    = eta - dt gamma * g                sigma_u' = sigma_u - dt Gamma B_u^T P xtilde
    u_f'    = e u_f - (1 - e) (eta' [+ H sigma_u']),  e = exp(-K dt)
              (L1; certainty equivalence: u_f' = -eta' [- H sigma_u']; H the "dc" unmatched gain)
    xhat'   = Phi xhat + Gamma_d B (u_f' + eta') + Gamma_d B_u sigma_u'
    x'      = exp(A dt) x + int_0^dt exp(A s) ds B (K_l x + u_f')      (the plant, ZOH)

with Phi, Gamma_d the ZOH of A_m over dt (as in the design). The adaptation gain grows with |x0|
and |v0| (the position is a state), so the check is made at the flight's farthest hover point.
The baseline LQR loop alone is the last line with u_f' = 0.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from quadsim.controllers.design import Design, _design_key


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The zero-order-hold discretisation over ``dt`` [s] of x' = A x + B u: (A_d, B_d), from
    the matrix exponential of [[A, B], [0, 0]] dt (remembered in this process by the bytes of
    A, B and dt: every flight of a campaign checks the same sampled loops; copies returned)."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    key = (aug.shape, aug.tobytes())
    e = _ZOH.get(key)
    if e is None:
        e = scipy.linalg.expm(aug)
        if len(_ZOH) >= _ZOH_CACHE_SIZE:
            _ZOH.pop(next(iter(_ZOH)))
        _ZOH[key] = e
    return e[:n, :n].copy(), e[:n, n:].copy()


#: Matrix exponentials of :func:`zoh`, by the bytes of the augmented matrix (oldest dropped first).
_ZOH: dict[tuple, np.ndarray] = {}
_ZOH_CACHE_SIZE = 64


def adaptation_gains(design: Design, gamma: float, x0: np.ndarray | None = None) -> np.ndarray:
    """(4,) per channel: the adaptation's gain on eta = omega v + theta |x| + sigma, linearised at
    the hover point ``x0`` (12,): Gamma (u_ref^2 (1 + |x0|^2) + v0^2), v0 = -K_l x0 (theta and
    sigma adapt at Gamma u_ref^2, kernels.adapt; u_ref the design's command unit)."""
    x0 = np.zeros(12) if x0 is None else np.asarray(x0, dtype=float)
    v0 = -design.k_l @ x0
    u2 = float(getattr(design, "command_unit", 1.0)) ** 2
    return gamma * (u2 * (1.0 + float(x0 @ x0)) + v0 * v0)


def law_update(d: Design, law: str, gamma: float, k_filter: float, unmatched: str, gains: np.ndarray,
               xt: np.ndarray, pick) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One period of the adaptive law, linear in the loop's stacked state: the rows of eta (4),
    sigma_u and u_f (4) after the update, given ``xt`` the rows of the prediction error
    xhat - x (12) and ``pick(name)`` the rows that select the states "eta", "sigma_u" and "u_f"
    (Eqs. 13-17; ``law`` "l1" filters with K = ``k_filter``, "ce" does not)."""
    dt = d.dt
    eta = pick("eta") - dt * gains[:, None] * ((d.p @ d.b).T @ xt)
    sgu = pick("sigma_u") - dt * gamma * (d.p @ d.b_u).T @ xt
    target = -eta
    if unmatched == "dc":
        cam_inv = np.linalg.solve(d.a_m, np.eye(12))
        h = np.linalg.solve(d.c @ cam_inv @ d.b, d.c @ cam_inv @ d.b_u)
        target = target - h @ sgu
    if law == "l1":
        e = float(np.exp(-k_filter * dt))
        uf = e * pick("u_f") + (1.0 - e) * target
    else:
        uf = target
    return eta, sgu, uf


def discrete_loop(design: Design, law: str | None, gamma: float = 0.0, k_filter: float = 0.0,
                  unmatched: str = "none", x0: np.ndarray | None = None) -> np.ndarray:
    """The one-period transition matrix of the linearised sampled loop (module docstring).

    Args:
        design: the design, made for the control period ``design.dt`` [s].
        law: "l1", "ce" (certainty equivalence, MRAC) or None (the LQR baseline alone).
        gamma: adaptation gain; k_filter: K of the L1 filter [rad/s]; unmatched: "none" or "dc".
        x0: (12,) the hover equilibrium (paper state: only X, Y, Z [m, NED] and psi [rad] may be
            non-zero); default the origin.

    Returns:
        (n, n) transition matrix: n = 12 for the baseline, 40 for the adaptive loops.
    """
    d = design
    dt = d.dt
    ad, bd = zoh(d.a, d.b, dt)
    if law is None:
        return ad + bd @ d.k_l
    gains = adaptation_gains(d, gamma, x0)
    nx, nu, nun = 12, d.b.shape[1], d.b_u.shape[1]
    sizes = {"x": nx, "xhat": nx, "eta": nu, "sigma_u": nun, "u_f": nu}
    idx, start = {}, 0
    for name, size in sizes.items():
        idx[name] = slice(start, start + size)
        start += size
    n = start

    def pick(name: str) -> np.ndarray:
        m = np.zeros((sizes[name], n))
        m[:, idx[name]] = np.eye(sizes[name])
        return m

    eta, sgu, uf = law_update(d, law, gamma, k_filter, unmatched, gains, pick("xhat") - pick("x"), pick)
    xh = d.phi @ pick("xhat") + d.gam @ d.b @ (uf + eta) + d.gam @ d.b_u @ sgu
    x = (ad + bd @ d.k_l) @ pick("x") + bd @ uf
    return np.vstack([x, xh, eta, sgu, uf])


def spectral_radius(design: Design, law: str | None, gamma: float = 0.0, k_filter: float = 0.0,
                    unmatched: str = "none", x0: np.ndarray | None = None) -> float:
    """Largest |eigenvalue| of :func:`discrete_loop`: the sampled loop is stable iff < 1.

    Remembered in the process by the bytes of everything it is computed from (every field of the
    design, the law and its gains, x0): a campaign worker builds a controller for every row, and
    its design warnings would solve the same 40 x 40 eigenproblems each time (about 1.2 ms a row)."""
    fields = [v for v in vars(design).values() if isinstance(v, np.ndarray)]
    key = _design_key(np.array([design.dt, design.command_unit, gamma, k_filter]), np.zeros(12) if x0 is None else x0,
                      *fields) + repr((law, unmatched, [f for f, v in vars(design).items()])).encode()
    radius = _RADII.get(key)
    if radius is None:
        radius = float(np.max(np.abs(np.linalg.eigvals(discrete_loop(design, law, gamma, k_filter, unmatched, x0)))))
        if len(_RADII) >= 256:
            _RADII.pop(next(iter(_RADII)))
        _RADII[key] = radius
    return radius


#: Spectral radii computed in this process (:func:`spectral_radius`), by the bytes of their inputs.
_RADII: dict[bytes, float] = {}
