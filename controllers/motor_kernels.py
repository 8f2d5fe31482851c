"""Compiled step of the motor-aware adaptive controllers (:mod:`quadsim.controllers.motor_l1`).

The step is :func:`quadsim.controllers.kernels.adaptive_command` with two changes. The state predictors
are driven by what the rotors *deliver*, not by what was commanded; and the switching costs may
be computed on one-step residuals. The controller carries an
internal copy of the motor law of :mod:`quadsim.plant.motor` (the same function,
:func:`quadsim.plant.motor.motor_step`, stated once there), run on its own physical command u_cmd
[V^2] with the motor time constants and transport delay it was designed for:

    u_d(t_k)  = u_cmd(t_k - N dt)                            (N whole control steps of delay)
    v_d       = sign(u_d) sqrt(|u_d|)                        [V]
    s_hat     <- exact solution of ds/dt = (v_d - s)/tau over dt (tau_up / tau_down, through zero)
    m_hat     = s_hat |s_hat|                                 [V^2], what the rotor delivers over
                                                              [t_k, t_k + dt) (the plant's
                                                              actearly convention, quadsim.plant.motor)

and every model i's predictor and adaptation see the delivered input in its coordinates, plus the
yaw reaction of the rotors' inertia as an equivalent input,

    vm_i = beta_i^-1 m_hat + y rho (b_R . ds_hat/dt) - u_eq - K_l x     (the paper: v_i = beta_i^-1 u_cmd - ...)

with ds_hat/dt the mean rate of s_hat over the step [V/s], rho = J_r k_omega / k_tau [V s], b_R the
yaw-rate row of B and y = B_4^-1 e_R the input that gives a unit yaw acceleration and nothing else
(B_4: the rows W, P, Q, R of B). Derivation, body FRD: rotor i's reaction torque is
N_i = Mix[R, i] u_i with Mix[R, i] = -spin_i k_tau, and its angular momentum spin_i J_r k_omega s_i
about z; the body receives -d/dt of it, i.e. (Mix[R, i] / k_tau) J_r k_omega ds_i/dt, a yaw
acceleration rho b_R,i ds_i/dt. A gear fault flips the rotor's thrust and drag torque, not its
spin, so this term is the same in every model's coordinates. (The gyroscopic moment of the
spinning rotors, -Omega x H, is not modelled: it is zero at trim and second order in the rates.)

Why it matters: the plant is x' = A x + B (m - u_eq) = A_m x + B (m - u_eq - K_l x) exactly, so
with m_hat = m the nominal plant has no uncertainty left for the estimator to find; the paper's
predictor, driven by u_cmd, explains the motor's lag as a fast-varying disturbance and the
L1 filter then cancels it at bandwidth K through the lag itself (the reference loop
C(s) = K/(s + K) around a lag tau is unstable for tau above 48.5 ms at K = 160,
quadsim.analysis.margins). Here the nominal loop is the baseline's through the lag (tau_max 147 ms) and
the L1 filter acts only on uncertainty the plant really has (a lost or inverted rotor).

Switching detector (``detector = "residual"``, :func:`one_step_residuals`): the costs of Eq. (27)
are computed on r_i = x_k - Phi x_{k-1} - Gamma_d B vm_i,k-1, each model's hypothesis alone
(priors omega = 1, theta = sigma = 0) from the measured previous state, instead of on the
predictors' errors xtilde_i (``"predictor"``, the paper's).

Everything else is the paper's step: the adaptation laws, the projection, the switching rule
of Eq. (27) and its dwell and hysteresis, the L1 filter and the bumpless update of the inactive filters (from v_i, the
commanded input: a filter state is a command). Cross-file calls: the kernels here are compiled
with ``cache=False`` (they call :mod:`quadsim.controllers.kernels` and :mod:`quadsim.plant.motor`, and numba's
cache would not see those files change); the simulator's fused step, which is what a flight
runs, is cached under a digest of every module it reaches (:mod:`quadsim.loop.stepgen`).
"""

from __future__ import annotations

from numba import njit

from quadsim.controllers.kernels import (
    B_DRIVE,
    B_ZOH_T,
    CP_DT,
    LANES,
    M_ACTIVE,
    active_law,
    adapt,
    advance,
    bank_views,
    controller_views,
    field_mat,
    field_models,
    field_vec,
    matched,
    prediction_error,
    switch,
)
from quadsim.plant.motor import motor_step

JIT = {"cache": False, "nogil": True, "error_model": "numpy"}

#: Index of the extra fields appended to the adaptive controller's packed buffer (after its
#: :data:`quadsim.controllers.kernels.CTRL_FIELDS`, whose indices stay valid).
C_MOTOR, C_VM, C_RESID, C_XPREV = 14, 15, 16, 17
#: Layout of the ``motor`` field: delay N in control steps, ring head, time constants tau_up (4)
#: and tau_down (4) [s], the internal motor state s_hat (4) [V], the delivered input m_hat (4)
#: [V^2], the delayed command (4) [V^2], the rotor-inertia ratio rho [V s], the state before the
#: step (4) [V], the yaw-input direction y (4) and the yaw row b_R of B (4), the switching
#: detector (0: the predictors' errors, as the paper; 1: one-step residuals), then the delay ring
#: (N rows of 4 [V^2]).
MT_N, MT_HEAD, MT_UP, MT_DOWN, MT_S, MT_M, MT_UD, MT_RHO, MT_S0, MT_Y, MT_BR, MT_DETECT, MT_RING = (
    0, 1, 2, 6, 10, 14, 18, 22, 23, 27, 31, 35, 36)


def motor_field_size(delay_steps: int) -> int:
    """Length of the ``motor`` field for a delay of ``delay_steps`` control steps."""
    return MT_RING + 4 * int(delay_steps)


@njit(**JIT)
def internal_motor(cmd, mot, dt):
    """Advance the controller's motor model one control period dt [s] under the command cmd (4,)
    [V^2]: through the delay ring (the command of N steps ago comes out), then the motor law
    over dt (:func:`quadsim.plant.motor.motor_step`, which returns u itself for a rotor at its
    command, so tau = 0 gives m_hat = the delayed command bit for bit). Writes m_hat into mot."""
    n = int(mot[MT_N])
    head = int(mot[MT_HEAD])
    ud = mot[MT_UD:MT_UD + 4]
    for j in range(4):
        if n > 0:
            slot = MT_RING + 4 * head + j
            ud[j] = mot[slot]
            mot[slot] = cmd[j]
        else:
            ud[j] = cmd[j]
    if n > 0:
        mot[MT_HEAD] = (head + 1) % n
    for j in range(4):
        mot[MT_S0 + j] = mot[MT_S + j]
    motor_step(ud, mot[MT_S:MT_S + 4], mot[MT_UP:MT_UP + 4], mot[MT_DOWN:MT_DOWN + 4], dt, mot[MT_M:MT_M + 4])


@njit(**JIT)
def one_step_residuals(x, xprev, vm, zoh_t, lanes, resid):
    """The switching detector's errors (``detector = "residual"``): for every model i the one-step
    prediction error from the *measured* previous state with the model's hypothesis alone
    (priors omega = 1, theta = sigma = sigma_u = 0),

        r_i = x_k - (Phi x_{k-1} + Gamma_d B vm_i,k-1)           (12,) per model, into ``resid``,

    so each model is judged by how well its input map beta_i explains the last step's motion, with
    neither the memory of its own predictor (whose slow modes keep a wrong model's error for
    seconds) nor estimates it adapted while its hypothesis was false.

    Row j is x_j, minus zoh[j, k] x_{k-1, k} for k = 0..11, then minus zoh[j, 12 + k] vm_i,k for
    k = 0..3, in that order. The first part is the same for every model, so it is done once
    (in vector lanes, from the bank's padded ``zoh_t`` and its ``xnew`` scratch ``lanes``); each
    model then goes on from it: the same operations in the same order as row by row per model."""
    for j in range(12):
        lanes[j] = x[j]
    for j in range(12, LANES):
        lanes[j] = 0.0
    for j in range(LANES):
        s = lanes[j]
        for k in range(12):
            s -= zoh_t[LANES * k + j] * xprev[k]
        lanes[j] = s
    for i in range(vm.shape[0]):
        for j in range(12):
            s = lanes[j]
            for k in range(4):
                s -= zoh_t[LANES * (12 + k) + j] * vm[i, k]
            resid[i, j] = s


@njit(**JIT)
def motor_adaptive_command(t, x, r, b, c):
    """One control step of :class:`quadsim.controllers.motor_l1.MotorAwareController` (module docstring):
    :func:`quadsim.controllers.kernels.adaptive_command` with the predictors and the adaptation driven by
    the delivered input vm_i of the internal motor model. Returns the command (4,) [V^2]."""
    xhat, omega, theta, sigma, sigma_u, xtilde, zoh, gradient, bparams, g, xnew = bank_views(b)
    (u, v, cost_int, cost, cmd, mode, beta, beta_inv_t, k_l, k_g, ug, limits, params,
     work) = controller_views(c)
    mot = field_vec(c, C_MOTOR)
    vm = field_mat(c, C_VM, 4)
    resid = field_mat(c, C_RESID, 12)
    xprev = field_vec(c, C_XPREV)
    base, target = work[0], work[1]
    m = u.shape[0]

    prediction_error(x, xhat, xtilde)
    if m > 1 and mot[MT_DETECT] != 0.0:
        one_step_residuals(x, xprev, vm, field_vec(b, B_ZOH_T), xnew, resid)  # before adapt: vm is still last step's
    drive = field_models(b, B_DRIVE, m, 4)
    adapt(x, vm, b)  # vm drove the predictors; drive = theta_i x + sigma_i of the new estimates
    if m > 1:
        errors = resid if mot[MT_DETECT] != 0.0 else xtilde
        if switch(t, x, errors, cost_int, cost, mode, params, xhat, omega, theta, sigma, sigma_u):
            matched(x, theta, sigma, drive)  # a model's estimates were reset
    a = int(mode[M_ACTIVE])

    active_law(a, x, r, drive, sigma_u, omega, u, k_g, ug, k_l, beta, limits, params, base, target, cmd)
    dt = params[CP_DT]
    internal_motor(cmd, mot, dt)
    # Rotor inertia: the yaw reaction of changing rotor speeds, rho sum_i b_R,i ds_i/dt [rad/s^2],
    # as the pure-yaw input y * that (model-independent: a gear fault does not flip a rotor's spin).
    yaw = 0.0
    for k in range(4):
        yaw += mot[MT_BR + k] * (mot[MT_S + k] - mot[MT_S0 + k])
    yaw *= mot[MT_RHO] / dt
    for i in range(m):
        for j in range(4):
            s = 0.0
            sm = 0.0
            for k in range(4):
                s += cmd[k] * beta_inv_t[i, k, j]
                sm += mot[MT_M + k] * beta_inv_t[i, k, j]
            v[i, j] = s - base[j]
            vm[i, j] = sm + mot[MT_Y + j] * yaw - base[j]
            if i != a:
                u[i, j] = v[i, j]  # inactive filters follow their commanded input
    advance(vm, xhat, omega, sigma_u, field_vec(b, B_ZOH_T), drive, xnew)
    for j in range(12):
        xprev[j] = x[j]
    return cmd
