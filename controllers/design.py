"""Controller design on the analytic hover linearisation (Section 2.2 of the paper).

From the analytic model's A, B (Eq. 8) this computes once, at design time:

- the baseline gain K_l (Eq. 10) by LQR (:func:`lqr`) so that A_m = A + B K_l is
  Hurwitz. Weights (the paper gives no K_l): Q = diag(1 x6 for velocities and rates,
  10 x6 for positions and angles), R = 1e-3 I (u in V^2). Poles of A_m: -2.2 +- 2.2j (twice),
  -2.6 +- 1.6j, -3.2 (twice), -3.3, -10.5, -14.3 (twice) for the X-pro. For another vehicle
  (another size, commands in other units) R is scaled so that its closed loop has the X-pro's
  time scales (:func:`input_weight`; exactly 1e-3 I for the X-pro);
- the reference prefilter K_g = -(C A_m^-1 B)^-1 with C selecting [X, Y, Z, psi];
- the Lyapunov solution P of A_m^T P + P A_m = -Q_lyap (:func:`lyap`);
- B_u, an orthonormal basis of the null space of B^T (12 x 8), for the unmatched terms;
- the zero-order-hold discretisation of A_m at the control period, for the state predictors.

Discretisation: a design is made for the control period dt it runs at (the rate policy of
:mod:`quadsim.loop.rates`). What scales with dt: Phi = exp(A_m dt) and Gamma_d (the predictors'
exact ZOH, here), the L1 filter's per-step decay exp(-K omega dt) and the switching cost's
exp(-c3 dt) (:mod:`quadsim.controllers.adaptive`), and the adaptation step dt Gamma (Euler,
:func:`quadsim.controllers.kernels.adapt`), which is held at its 1 kHz value for slower control: below
1 kHz, Gamma is scaled by (1 ms / dt) (:func:`adaptation_gain_scale`; Gamma = 100 instead of 1000
at 100 Hz, where the Euler step of the paper's Gamma makes the sampled loop unstable). K, the
bounds and the LQR gain K_l do not change with dt; :mod:`quadsim.controllers.discrete` says whether the
sampled loop is stable at that period (``quadsim design-check``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from quadsim.vehicle.analytic import AnalyticModel, output_matrix
from quadsim.errors import ConfigError

#: LQR weights of the baseline (documented above and in the README).
LQR_Q = np.diag([1.0] * 6 + [10.0] * 6)
LQR_R = 1e-3 * np.eye(4)
#: The control period the paper's adaptation gains are meant for [s] (1 kHz).
ADAPTATION_REFERENCE_PERIOD = 1e-3


def lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The LQR gain G (u = -G x) for xdot = A x + B u and cost x'Q x + u'R u: SciPy's
    continuous Riccati solution X, then G = R^-1 B'X. These are the very calls python-control's
    ``lqr`` makes without slycot (``control.mateqn.care``, method ``scipy``), with the same
    array conversions, so the gains are bit for bit those of ``control.lqr``; importing
    python-control (which imports scipy.signal and matplotlib) cost a second of every start-up."""
    a, b = (np.array(m, ndmin=2, dtype=float) for m in (a, b))
    q, r = (_symmetric(np.array(m, ndmin=2, dtype=float), name) for m, name in ((q, "Q"), (r, "R")))
    x = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ x)


def lyap(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """X with A X + X A' + Q = 0: ``control.lyap(A, Q)`` without slycot, bit for bit (SciPy's
    ``solve_continuous_lyapunov(A, -Q)`` on the same array copies)."""
    a = np.array(a, ndmin=2)
    q = _symmetric(np.array(q, ndmin=2), "Q_lyap")
    return scipy.linalg.solve_continuous_lyapunov(a, -q)


def _symmetric(m: np.ndarray, name: str) -> np.ndarray:
    """``m`` if square and symmetric to within one ulp of 1 (python-control's test), else ConfigError."""
    if m.ndim != 2 or m.shape[0] != m.shape[1] or not (np.abs(m - m.T) < np.finfo(float).eps).all():
        raise ConfigError(f"the design weight {name} must be a symmetric square matrix, got shape {m.shape}")
    return m


def adaptation_gain_scale(dt: float) -> float:
    """Factor on the adaptation gain Gamma for control period dt [s]: min(1, 1 ms / dt), so the
    Euler adaptation step dt Gamma never exceeds its value at 1 kHz (1.0 at 1 kHz and faster)."""
    return min(1.0, ADAPTATION_REFERENCE_PERIOD / dt)


#: Largest entry of the X-pro's input matrix B [rad/s^2 per V^2]: the roll acceleration of one
#: rotor, l k_f / I_x (Section 5 values), the vehicle :data:`LQR_R` was chosen for.
LQR_R_B_MAX = 0.5 * 0.11 / 0.1676


def input_weight(model: AnalyticModel) -> np.ndarray:
    """LQR input weight (4, 4) in the vehicle's ctrl units.

    :data:`LQR_R` was chosen for the X-pro (u in V^2). For another vehicle the weight is scaled
    by (b / b_xpro)^2, b the largest entry of its B (the angular acceleration of its most
    effective rotor channel per ctrl unit): for a double integrator theta'' = b u with cost
    q theta^2 + r u^2 the closed-loop poles depend on q b^2 / r only, so the scaled weight gives a
    vehicle of any size, and commands in any unit, about the X-pro's closed-loop time scales
    (fastest pole 14 rad/s on the X-pro, 21 rad/s on the Crazyflie 2.x asset, where a weight per
    unit thrust instead put it near 14 000 rad/s, unstable sampled at 1 kHz). Exactly
    :data:`LQR_R` for the X-pro.
    """
    _, b = model.linearise()
    scale = (float(np.max(np.abs(b))) / LQR_R_B_MAX) ** 2
    return LQR_R if abs(scale - 1.0) < 1e-9 else LQR_R * scale


def command_unit(model: AnalyticModel) -> float:
    """u_ref: how many of the vehicle's ctrl units make one *design unit*, the command unit the
    adaptive designs' gains and bounds are stated in (Gamma, the projection boxes, the motor-aware
    rho; :mod:`quadsim.controllers.adaptive`).

    The adaptation laws are not invariant to the unit of the command: with commands rescaled
    (gear x s, ctrlrange / s: the same vehicle) B becomes s B, and theta, sigma (command per state
    unit, command) would need Gamma / s^2 and bounds / s to give the same closed loop (omega and
    sigma_u are unit-free). Stating them per design unit makes every scale fly alike:

    - the file's ``<custom><numeric name="design_unit_thrust">`` [N] (the thrust per rotor of one
      design unit), divided by the mean thrust per ctrl unit k_f; else
    - derived from the vehicle's size, as :func:`input_weight` scales the LQR weight: the unit
      whose roll/pitch acceleration on the vehicle's most effective channel is the X-pro's per
      V^2, :data:`LQR_R_B_MAX` / max|B|.

    Exactly 1.0 for the X-pro (commands in V^2, no key) and for the Crazyflie 2.x asset (its file
    states 3.16e-4 N: one krpm^2, so its gains are the ones it always flew with).
    """
    p = model.params
    declared = getattr(p, "design_unit_thrust", None)
    if declared is not None:
        ref = float(declared) / float(np.mean(np.abs(p.thrust_coefficients)))
    else:
        _, b = model.linearise()
        ref = LQR_R_B_MAX / float(np.max(np.abs(b)))
    return 1.0 if abs(ref - 1.0) < 1e-9 else ref


@dataclass(frozen=True)
class Design:
    """Everything a controller needs, computed from the analytic model.

    Attributes (shapes; units: state as the paper's x, inputs in V^2):
        a, b: (12, 12), (12, 4) hover linearisation, Eq. (8).
        c: (4, 12) output matrix selecting [X, Y, Z, psi].
        u_eq: (4,) hover trim [V^2].
        u_min, u_max: (4,) command limits [V^2] as the controller knows them.
        k_l: (4, 12) baseline gain, u_p = u + K_l x (Eq. 10).
        a_m: (12, 12) desired dynamics A + B K_l (Hurwitz).
        k_g: (4, 4) prefilter -(C A_m^-1 B)^-1.
        p: (12, 12) Lyapunov solution for A_m and q_lyap.
        b_u: (12, 8) orthonormal basis of null(B^T).
        phi, gam: (12, 12) ZOH discretisation of A_m over dt: x+ = phi x + gam v.
        dt: control period [s].
        command_unit: u_ref, ctrl units per design unit (:func:`command_unit`; 1 for the X-pro).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    u_eq: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    k_l: np.ndarray
    a_m: np.ndarray
    k_g: np.ndarray
    p: np.ndarray
    b_u: np.ndarray
    phi: np.ndarray
    gam: np.ndarray
    dt: float
    command_unit: float = 1.0


def make_design(
    model: AnalyticModel,
    dt: float = 1e-3,
    lqr_q: np.ndarray | None = None,
    lqr_r: np.ndarray | None = None,
    q_lyap: np.ndarray | None = None,
) -> Design:
    """Design the baseline and reference model on the analytic linearisation.

    Args:
        model: analytic model of the nominal vehicle.
        dt: control period [s].
        lqr_q, lqr_r: LQR weights; default :data:`LQR_Q` and :func:`input_weight`.
        q_lyap: Q of the Lyapunov equation for P; default identity.
    """
    if not np.isfinite(dt) or dt <= 0:
        raise ConfigError(f"control period must be positive, got {dt}")
    a, b = model.linearise()
    weights = (LQR_Q if lqr_q is None else lqr_q, input_weight(model) if lqr_r is None else lqr_r,
               np.eye(12) if q_lyap is None else q_lyap)
    key = _design_key(a, b, model.trim(), model.params.ctrl_range, command_unit(model), float(dt), *weights)
    made = _DESIGNS.get(key)
    if made is None:
        made = _make_design(model, a, b, float(dt), *weights)
        if len(_DESIGNS) >= _DESIGN_CACHE_SIZE:
            _DESIGNS.pop(next(iter(_DESIGNS)))
        _DESIGNS[key] = made
    # A copy of every array: a caller may edit its design without touching the next one's.
    return Design(**{f: (v.copy() if isinstance(v, np.ndarray) else v) for f, v in vars(made).items()})


#: Designs made in this process, by everything they are computed from (:func:`_design_key`): a
#: campaign worker flies hundreds of rows of one vehicle, and the CARE, Lyapunov equation and
#: matrix exponential of each (tens of ms) would be the same bytes every time.
_DESIGNS: dict[bytes, Design] = {}
_DESIGN_CACHE_SIZE = 32


def _design_key(*parts) -> bytes:
    """The bytes of every input of a design (arrays with their shape and dtype)."""
    import hashlib

    h = hashlib.sha256()
    for part in parts:
        arr = np.ascontiguousarray(part, dtype=float)
        h.update(repr(arr.shape).encode())
        h.update(arr.tobytes())
    return h.digest()


def _make_design(model: AnalyticModel, a: np.ndarray, b: np.ndarray, dt: float, lqr_q: np.ndarray,
                 lqr_r: np.ndarray, q: np.ndarray) -> Design:
    """:func:`make_design`'s computation, given the linearisation (a, b) and the weights."""
    c = output_matrix()
    gain = lqr(a, b, lqr_q, lqr_r)
    k_l = -np.asarray(gain)
    a_m = a + b @ k_l
    if np.max(np.linalg.eigvals(a_m).real) >= 0:
        raise ConfigError("A_m = A + B K_l is not Hurwitz; check the LQR weights")
    k_g = -np.linalg.inv(c @ np.linalg.solve(a_m, b))
    p = np.asarray(lyap(a_m.T, q))
    p = 0.5 * (p + p.T)
    b_u = scipy.linalg.null_space(b.T)
    # ZOH discretisation of xdot = A_m x + v via the augmented matrix exponential.
    aug = np.zeros((24, 24))
    aug[:12, :12] = a_m * dt
    aug[:12, 12:] = np.eye(12) * dt
    e = scipy.linalg.expm(aug)
    lo, hi = model.params.ctrl_range[:, 0].copy(), model.params.ctrl_range[:, 1].copy()
    return Design(
        a=a, b=b, c=c, u_eq=model.trim(), u_min=lo, u_max=hi, k_l=k_l, a_m=a_m, k_g=k_g,
        p=p, b_u=b_u, phi=e[:12, :12], gam=e[:12, 12:], dt=float(dt), command_unit=command_unit(model),
    )
