"""``ftc``: a fault-tolerant controller meant to hold over the robustness grid, not at one plant.

Registered name: ``ftc``. Designed on the analytic hover linearisation (never MuJoCo) and on the
nominal X-pro motor (the realistic preset's values, the defaults of ``mm-l1-motor`` too; the
internal spin-down 1.5 x slower, see :data:`INTERNAL_TAU_DOWN`), with
fixed default options, the same in every flight. docs/controllers.md (section ``ftc``) gives the
equations, the reason for each choice and the measured pass table. Frames: x is the paper state
(12,) (body FRD velocities [m/s] and rates [rad/s], NED position [m], ZYX Euler angles [rad]);
r = [X, Y, Z, psi] (NED [m], [rad]); commands u [V^2] in rotor order 1-4.

One control step (:func:`ftc_command`):

1. **Incremental residuals** (the INDI measurement; no rotor sensor needed): for every sign
   hypothesis i (input map beta_i, the paper's model set) the one-step residual of the rows
   W, P, Q, R, e_i = x_k - Phi x_{k-1} - Gamma_d B (beta_i^-1 m_hat_{k-1} - u_eq) - yaw reaction,
   with m_hat what an internal copy of the motor law (:func:`quadsim.plant.motor.motor_step`,
   60 ms up, 180 ms down (1.5 x the nominal 120 ms), 2 ms) says the rotors delivered, in input
   units d_i = (Gamma_d B)^-1 e_i [V^2 per rotor].
2. **Switching** on J_i = int exp(-c3 (t - s)) |dbar_i|^2 ds (c3 = 100 1/s), dbar_i = d_i through a
   5 ms low-pass (``residual_filter``: a measured state's one-step residual is differenced
   sensor noise): the lowest J after the warm-up and dwell, beating the active one by the
   hysteresis factor; a degraded model, once chosen, stays (``latch``).
3. **Disturbance observer** of the active model's deficit dhat [V^2]: a second-order observer
   of W, P, Q, R with a double pole at w_d (25 rad/s), driven by the model's delivered input.
   It takes up the inverted rotor's lost effectiveness (factor < 1) and every other matched error.
3b. **The inverted rotor's gain** (``effectiveness_rate``, ``gain_margin``): once that rotor
   delivers, an estimate g_est of its gain follows g + dhat_i / w, and the gain used,
   g = min(1, g_est / gain_margin), takes its share from dhat (g w + dhat_i kept), so the
   command (divided by g) and the rotor's range in step 5b are its real ones.
4. **LQI through a lag compensator**: u_des = u_eq + K_x (x_f - x_ref) + K_z z + K_m m_c - dhat,
   the LQR of [x; z; m] with z' = C (x - x_ref) (integrals of X, Y, Z, psi) and m' = (u - m)/lag
   a first-order lag of ``compensator_lag`` (100 ms); m_c is that lag run on the applied command.
   x_f has the velocities and rates low-passed (40 rad/s); the horizontal errors and integrals are
   used in the heading frame; x_ref holds r and its finite-difference velocity.
4b. **Horizontal disturbance observer** (``wind_observer``, 13 rad/s): the U, V rows' residual
   a = (U', V')_f - (r V - q W, p W - r U) + g (sin theta, -cos theta sin phi) [m/s^2, body FRD],
   low-passed, bounded (``wind_max``) and held for ``wind_hold`` after a switch, cancelled by the
   tilt that holds it: the roll and pitch the LQI steers to are shifted by (-a_v, a_u) / g.
5. **No reversal back through zero**: in the active model's coordinates a rotor that delivers
   less than ``reverse_guard`` is not commanded below 0.
5b. **Yaw gives way** (``yaw_priority``): a command beyond a rotor's range (or the guard's floor)
   is shifted along (Gamma_d B)^-1 e_R, the input direction that changes only R, until every
   rotor fits (or the violations balance); thrust, roll and pitch keep theirs. Beyond
   ``yaw_rate_limit`` it gives no more way in the rate's sense, while a rotor is on the guard's
   floor (``yaw_rate_limit_reversal``).
6. u_cmd = clip(beta_a G^-1 u_des), G = diag(g); the compensator, the internal motor and the
   observer advance.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import njit

from quadsim.controllers import kernels
from quadsim.controllers.base import CompiledStep, Controller, register
from quadsim.controllers.design import Design, lqr
from quadsim.controllers.linear import LinearController
from quadsim.controllers.models import ModelHypothesis, paper_set
from quadsim.controllers.motor_kernels import MT_M, MT_N, MT_S, MT_S0, MT_UP, MT_DOWN, MT_HEAD, MT_UD, MT_RING
from quadsim.controllers.motor_kernels import internal_motor, motor_field_size
from quadsim.controllers.motor_l1 import DEFAULT_DELAY, DEFAULT_INERTIA_RATIO, DEFAULT_TAU_DOWN, DEFAULT_TAU_UP
from quadsim.errors import ConfigError

JIT = {"cache": False, "nogil": True, "error_model": "numpy"}

#: [s] the internal motor's spin-down time constant: 1.5 x the nominal X-pro's 120 ms
#: (docs/controllers.md: an internal motor faster than the rotor winds the observer up through
#: a slow reversal; one slower by the same factor costs less).
INTERNAL_TAU_DOWN = 1.5 * DEFAULT_TAU_DOWN
#: Rows W, P, Q, R of the paper state: the rows the rotors act on directly.
ROWS = (2, 3, 4, 5)
#: Default options (docs/controllers.md says why each): the same in every flight.
DEFAULTS = {
    "q_integral": 50.0,       # LQI weight on the integrals of the X, Y, Z, psi errors
    "observer_bandwidth": 25.0,  # w_d [rad/s] of the disturbance observer
    "switch_c3": 100.0,       # [1/s] forgetting of the switching costs
    "dwell": 1.0,             # [s] between switches
    "hysteresis": 0.5,        # switch if J_new < hysteresis J_active
    "warmup": 0.5,            # [s] no switch before (the costs' integrals fill)
    "compensator_lag": 0.1,   # [s] the lag the LQI is designed through (robust for 5-300 ms motors)
    "q_attitude": 50.0,       # LQR weight on roll and pitch [1/rad^2] (the baseline: 10)
    "q_yaw": 10.0,            # LQR weight on yaw [1/rad^2] (the baseline's)
    "r_scale": 1.0,           # factor on the baseline's input weight
    "latch": True,            # a degraded model, once chosen, stays (one fault per flight)
    "reverse_guard": 13.0,    # [V^2] below this delivered input a rotor is not braked further
    "state_filter": 40.0,     # [rad/s] low-pass of the velocities and rates the gains see
    "yaw_priority": True,     # yaw gives way when a rotor is beyond its range
    "residual_filter": 0.005,  # [s] low-pass of the switching residuals before they are squared
    "wind_observer": 13.0,    # w_w [rad/s] of the horizontal disturbance observer (0: off)
    "wind_hold": 1.0,         # [s] it holds its estimate this long after a switch
    "wind_max": 3.0,          # [m/s^2] its estimate's bound (a tilt of 0.3 rad)
    "yaw_rate_limit": 2.0,    # [rad/s] beyond this yaw rate, yaw gives no more way in its sense
    "q_position": 40.0,       # LQR weight on the horizontal position [1/m^2] (the baseline: 10)
    "effectiveness_rate": 5.0,  # [1/s] the degraded rotor's gain estimate (0: off, left to dhat)
    "gain_margin": 0.45,      # the rotor's gain is corrected by min(1, g / gain_margin), g its estimate
    "yaw_rate_limit_reversal": True,  # the yaw-rate limit holds only while a rotor is on its guard floor
}

FIELDS = ("k_x", "k_z", "k_m", "mc", "limits", "zoh", "ginv", "beta", "beta_inv", "faulty", "params", "motor",
          "z", "dhat", "yhat", "xf", "xprev", "rprev", "vm", "d", "cost", "mode", "cmd", "work", "diag",
          "dfil", "adist", "geff", "gest")
(F_KX, F_KZ, F_KM, F_MC, F_LIMITS, F_ZOH, F_GINV, F_BETA, F_BETA_INV, F_FAULTY, F_PARAMS, F_MOTOR,
 F_Z, F_DHAT, F_YHAT, F_XF, F_XPREV, F_RPREV, F_VM, F_D, F_COST, F_MODE, F_CMD, F_WORK, F_DIAG, F_DFIL,
 F_ADIST, F_GEFF, F_GEST) = range(len(FIELDS))
PARAMS = ("dt", "decay", "dwell", "hysteresis", "warmup", "z_max", "d_max", "rho", "started", "cdecay",
          "latch", "guard", "l1", "l2", "sf", "yawp", "rf", "ww", "g", "whold", "wmax", "rmax", "grate", "gmin",
          "gmax", "gw", "gmargin", "rrev")
(P_DT, P_DECAY, P_DWELL, P_HYST, P_WARMUP, P_ZMAX, P_DMAX, P_RHO, P_STARTED, P_CDECAY,
 P_LATCH, P_GUARD, P_L1, P_L2, P_SF, P_YAWP, P_RF, P_WW, P_G, P_WHOLD, P_WMAX, P_RMAX, P_GRATE, P_GMIN,
 P_GMAX, P_GW, P_GMARGIN, P_RREV) = range(len(PARAMS))
#: mode: active model, time of the last switch [s].
M_ACTIVE, M_LAST = 0, 1
#: Columns of a recorded row: active model, |d_a| [V^2], dhat (4) [V^2], then J (M).
REC_ACTIVE, REC_D, REC_DHAT, REC_J = 0, 1, slice(2, 6), 6


@njit(inline="always", **JIT)
def _clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@njit(**JIT)
def ftc_command(t, x, r, c, unused):
    """One control step of :class:`FaultTolerant` (module docstring, steps 1-6); returns u (4,) [V^2]."""
    k_x = kernels.field_mat(c, F_KX, 12)
    k_z = kernels.field_mat(c, F_KZ, 4)
    k_m = kernels.field_mat(c, F_KM, 4)
    mc = kernels.field_vec(c, F_MC)
    limits = kernels.field_mat(c, F_LIMITS, 4)
    zoh = kernels.field_mat(c, F_ZOH, 16)
    ginv = kernels.field_mat(c, F_GINV, 4)
    beta = kernels.field_cube(c, F_BETA, 4, 4)
    beta_inv = kernels.field_cube(c, F_BETA_INV, 4, 4)
    faulty = kernels.field_mat(c, F_FAULTY, 4)
    p = kernels.field_vec(c, F_PARAMS)
    mot = kernels.field_vec(c, F_MOTOR)
    z = kernels.field_vec(c, F_Z)
    dhat = kernels.field_vec(c, F_DHAT)
    yhat = kernels.field_vec(c, F_YHAT)
    xf = kernels.field_vec(c, F_XF)
    xprev = kernels.field_vec(c, F_XPREV)
    rprev = kernels.field_vec(c, F_RPREV)
    vm = kernels.field_mat(c, F_VM, 4)
    d = kernels.field_mat(c, F_D, 4)
    cost = kernels.field_vec(c, F_COST)
    mode = kernels.field_vec(c, F_MODE)
    cmd = kernels.field_vec(c, F_CMD)
    work = kernels.field_mat(c, F_WORK, 12)
    m = vm.shape[0]
    dt = p[P_DT]
    if p[P_STARTED] == 0.0:
        for j in range(12):
            xprev[j] = x[j]
        for j in range(4):
            rprev[j] = r[j]
            yhat[j] = x[2 + j]
        for j in range(6):
            xf[j] = x[j]
        p[P_STARTED] = 1.0
    e, xerr = work[0], work[1]
    floor = work[5, 4:8]
    diagonal = kernels.field_vec(c, F_DIAG)
    dfil = kernels.field_mat(c, F_DFIL, 4)
    adist = kernels.field_vec(c, F_ADIST)
    geff = kernels.field_vec(c, F_GEFF)
    gest = kernels.field_vec(c, F_GEST)

    # 1. residuals of every hypothesis, in input units; 2. switching costs.
    yaw = 0.0  # rotor-inertia yaw reaction over the last step [rad/s]: rho b_R . (s - s0)
    for k in range(4):
        yaw += zoh[3, 12 + k] / dt * (mot[MT_S + k] - mot[MT_S0 + k])
    yaw *= p[P_RHO]
    for i in range(m):
        for j in range(4):
            s = x[2 + j]
            for k in range(12):
                s -= zoh[j, k] * xprev[k]
            for k in range(4):
                s -= zoh[j, 12 + k] * vm[i, k]
            e[j] = s
        e[3] -= yaw
        d2 = 0.0
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += ginv[j, k] * e[k]
            d[i, j] = s
            dfil[i, j] += p[P_RF] * (s - dfil[i, j])
            d2 += dfil[i, j] * dfil[i, j]
        cost[i] = p[P_DECAY] * cost[i] + dt * d2
    a = int(mode[M_ACTIVE])
    if m > 1 and t >= p[P_WARMUP] and t - mode[M_LAST] >= p[P_DWELL] and (a == 0 or p[P_LATCH] == 0.0):
        best = 0
        for i in range(1, m):
            if cost[i] < cost[best]:
                best = i
        if best != a and cost[best] < p[P_HYST] * cost[a]:
            # The observer's estimate stays valid on the rotors whose sign the switch keeps.
            # The compensator's delivered input, re-expressed in the new model's coordinates.
            tot = work[3]
            for j in range(4):
                if faulty[best, j] != faulty[a, j]:
                    dhat[j] = 0.0
                s = 0.0
                for k in range(4):
                    s += beta[a, j, k] * (limits[0, k] + mc[k]) / geff[k]
                tot[j] = s
            for j in range(4):
                s = 0.0
                for k in range(4):
                    s += beta_inv[best, j, k] * tot[k]
                mc[j] = s - limits[0, j]
                geff[j] = 1.0
                gest[j] = 1.0
            a = best
            mode[M_ACTIVE] = a
            mode[M_LAST] = t

    # 3. disturbance observer on the active model's deficit: a second-order observer of the rows
    # W, P, Q, R (innovation eta in input units) instead of a low-pass of the one-step residual,
    # so that sensor noise reaches dhat as l2 (Gamma_d B)^-1 n rather than (1 - e^-w dt) (Gamma_d B)^-1 n.
    eta = work[5]
    for j in range(4):
        s = 0.0
        for k in range(4):
            s += ginv[j, k] * (x[2 + k] - yhat[k])
        eta[j] = s
    for j in range(4):
        dhat[j] = _clip(dhat[j] + p[P_L2] * eta[j], -p[P_DMAX], p[P_DMAX])
    # 3b. the degraded rotor's effectiveness: once it delivers (w > gw in the model's coordinates,
    # the reversal done), its share of the deficit moves from the additive dhat into the
    # multiplicative g (g w + dhat unchanged, so the observer's prediction is too), at the rate
    # grate. The allocation then knows the rotor's real gain and range (steps 5b, 6).
    if p[P_GRATE] > 0.0 and a != 0 and diagonal[a] > 0.0:
        for j in range(4):
            if faulty[a, j] > 0.0:
                w = beta_inv[a, j, j] * mot[MT_M + j]
                if w > p[P_GW]:
                    gest[j] = _clip(gest[j] + p[P_GRATE] * dt * (geff[j] + dhat[j] / w - gest[j]), p[P_GMIN],
                                    p[P_GMAX])
                    gnew = min(1.0, gest[j] / p[P_GMARGIN])
                    dhat[j] -= (gnew - geff[j]) * w
                    geff[j] = gnew

    # 4. LQI on the error from the reference state.
    # Velocities and rates through a first-order low-pass (w_s) before the gains: a measured
    # velocity is noisy step to step, and the gains would pass that noise to the rotors.
    du_f = p[P_SF] * (x[0] - xf[0])  # the filtered U, V's change over this step [m/s]
    dv_f = p[P_SF] * (x[1] - xf[1])
    for j in range(6):
        xf[j] += p[P_SF] * (x[j] - xf[j])
    for j in range(12):
        xerr[j] = xf[j] if j < 6 else x[j]
    # 4b. Horizontal disturbance (wind, drag): the U, V rows' one-step residual, low-passed at
    # w_w, cancelled by the tilt that holds it.
    if p[P_WW] > 0.0:
        g = p[P_G]
        # Body FRD: U' = r V - q W - g sin(theta) + a_u, V' = p W - r U + g cos(theta) sin(phi) + a_v
        # (the rigid body's own terms taken out, so a spinning, tilted vehicle is no "wind").
        au = du_f / dt - (xprev[5] * xprev[1] - xprev[4] * xprev[2]) + g * math.sin(xprev[10])
        av = (dv_f / dt - (xprev[3] * xprev[2] - xprev[5] * xprev[0])
              - g * math.cos(xprev[10]) * math.sin(xprev[9]))
        if not (a != 0 and t - mode[M_LAST] < p[P_WHOLD]):
            adist[0] = _clip(adist[0] + p[P_WW] * (au - adist[0]), -p[P_WMAX], p[P_WMAX])
            adist[1] = _clip(adist[1] + p[P_WW] * (av - adist[1]), -p[P_WMAX], p[P_WMAX])
        xerr[10] -= adist[0] / g
        xerr[9] += adist[1] / g
    vx, vy, vz = (r[0] - rprev[0]) / dt, (r[1] - rprev[1]) / dt, (r[2] - rprev[2]) / dt
    cp, sp = math.cos(x[11]), math.sin(x[11])
    xerr[0] -= cp * vx + sp * vy
    xerr[1] -= -sp * vx + cp * vy
    xerr[2] -= vz
    for j in range(3):
        xerr[6 + j] -= r[j]
    # Horizontal position error in the heading frame (the gains were designed at psi = 0, and a
    # fault can yaw the vehicle by a radian): rotate NED X, Y by -psi.
    ex, ey = xerr[6], xerr[7]
    xerr[6] = cp * ex + sp * ey
    xerr[7] = -sp * ex + cp * ey
    dpsi = x[11] - r[3]
    xerr[11] = dpsi - 2.0 * math.pi * math.floor((dpsi + math.pi) / (2.0 * math.pi))
    # Integrals in NED (ex, ey before the rotation), used in the heading frame.
    z[0] = _clip(z[0] + dt * ex, -p[P_ZMAX], p[P_ZMAX])
    z[1] = _clip(z[1] + dt * ey, -p[P_ZMAX], p[P_ZMAX])
    z[2] = _clip(z[2] + dt * xerr[8], -p[P_ZMAX], p[P_ZMAX])
    z[3] = _clip(z[3] + dt * xerr[11], -p[P_ZMAX], p[P_ZMAX])
    zh = work[4]
    zh[0] = cp * z[0] + sp * z[1]
    zh[1] = -sp * z[0] + cp * z[1]
    zh[2], zh[3] = z[2], z[3]
    udes = work[2]
    for j in range(4):
        s = limits[0, j] - dhat[j]
        for k in range(12):
            s += k_x[j, k] * xerr[k]
        for k in range(4):
            s += k_z[j, k] * zh[k] + k_m[j, k] * mc[k]
        udes[j] = s

    # 5. no rotor is driven back through zero in the active model's coordinates: a command below 0
    # is allowed only as braking, while the rotor still delivers more than the guard [V^2] (a
    # reversal costs a spin-down and a spin-up, hundreds of ms on a freewheeling motor).
    for j in range(4):
        s = 0.0
        for k in range(4):
            s += beta_inv[a, j, k] * mot[MT_M + k]
        s *= geff[j]
        floor[j] = 1.0 if s < p[P_GUARD] else 0.0
        if s < p[P_GUARD] and udes[j] < 0.0:
            udes[j] = 0.0
    # 5b. yaw gives way: when a rotor's command is beyond its range (or below the guard's floor),
    # shift the command along the input direction that changes only R (column 3 of ginv) so that
    # every rotor fits, or the violations balance; thrust, roll and pitch keep their share.
    if p[P_YAWP] > 0.0 and diagonal[a] > 0.0:
        alo, ahi = -1e300, 1e300
        for j in range(4):
            bj = beta_inv[a, j, j] * geff[j]  # the rotor's range in the model's coordinates
            lo_j = limits[1, j] * bj if bj > 0 else limits[2, j] * bj
            hi_j = limits[2, j] * bj if bj > 0 else limits[1, j] * bj
            if floor[j] > 0.0:
                lo_j = 0.0
            ej = ginv[j, 3]
            if abs(ej) > 1e-12:
                q1, q2 = (lo_j - udes[j]) / ej, (hi_j - udes[j]) / ej
                if q1 > q2:
                    q1, q2 = q2, q1
                if q1 > alo:
                    alo = q1
                if q2 < ahi:
                    ahi = q2
        if alo <= ahi:
            alpha = 0.0 if alo <= 0.0 <= ahi else (alo if alo > 0.0 else ahi)
        else:
            alpha = 0.5 * (alo + ahi)
        # The yaw-rate limit holds while a rotor is on its guard floor (a reversal in progress);
        # after it, a rotor at the end of its range may need the vehicle to turn.
        limited = p[P_RREV] == 0.0 or floor[0] + floor[1] + floor[2] + floor[3] > 0.0
        if limited and ((x[5] > p[P_RMAX] and alpha > 0.0) or (x[5] < -p[P_RMAX] and alpha < 0.0)):
            alpha = 0.0
        if alpha != 0.0:
            for j in range(4):
                udes[j] += alpha * ginv[j, 3]
                if floor[j] > 0.0 and udes[j] < 0.0:
                    udes[j] = 0.0
    # 6. the command (the model's input through the degraded rotor's gain g), the internal
    # motor, every hypothesis's delivered input.
    for j in range(4):
        s = 0.0
        for k in range(4):
            s += beta[a, j, k] * udes[k] / geff[k]
        cmd[j] = _clip(s, limits[1, j], limits[2, j])
    internal_motor(cmd, mot, dt)
    # The compensator's lag state follows the applied command in model coordinates (exact ZOH).
    for j in range(4):
        s = 0.0
        for k in range(4):
            s += beta_inv[a, j, k] * cmd[k]
        s *= geff[j]
        mc[j] = p[P_CDECAY] * mc[j] + (1.0 - p[P_CDECAY]) * (s - limits[0, j])
    for i in range(m):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += beta_inv[i, j, k] * mot[MT_M + k]
            if i == a:
                s *= geff[j]
            vm[i, j] = s - limits[0, j]
    # The observer's prediction of the next W, P, Q, R.
    yaw = 0.0
    for k in range(4):
        yaw += zoh[3, 12 + k] / dt * (mot[MT_S + k] - mot[MT_S0 + k])
    yaw *= p[P_RHO]
    for j in range(4):
        s = yhat[j] - x[2 + j]
        for k in range(12):
            s += zoh[j, k] * x[k]
        for k in range(4):
            s += zoh[j, 12 + k] * (vm[a, k] + dhat[k] + p[P_L1] * eta[k])
        work[4, j] = s
    for j in range(4):
        yhat[j] = work[4, j]
    yhat[3] += yaw
    for j in range(12):
        xprev[j] = x[j]
    for j in range(4):
        rprev[j] = r[j]
    return cmd


@njit(**JIT)
def ftc_record(row, c, unused):
    """Active model, |d_a| [V^2], dhat (4) [V^2] and the costs J (M) into ``row``, from the
    controller's buffer ``c``."""
    mode = kernels.field_vec(c, F_MODE)
    d = kernels.field_mat(c, F_D, 4)
    dhat = kernels.field_vec(c, F_DHAT)
    cost = kernels.field_vec(c, F_COST)
    a = int(mode[M_ACTIVE])
    row[REC_ACTIVE] = a
    s = 0.0
    for j in range(4):
        s += d[a, j] * d[a, j]
        row[2 + j] = dhat[j]
    row[REC_D] = math.sqrt(s)
    for i in range(cost.shape[0]):
        row[REC_J + i] = cost[i]


def lqi_gains(design: Design, q_integral: float, lag: float, q_attitude: float = 10.0, q_yaw: float = 10.0,
              r_scale: float = 1.0,
              q_position: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K_x (4, 12), K_z (4, 4), K_m (4, 4): the LQR of the rigid body's hover linearisation
    augmented with the integrals z' = C x (C selects X, Y, Z, psi) and a first-order lag
    m' = (u - m) / lag [s] between the command and the delivered input (u, m: deviations from
    u_eq [V^2]); weights: the baseline's Q on x (design.LQR_Q), ``q_integral`` on z, none on m,
    and the baseline's input weight (design.input_weight, scaled to the vehicle the same way)."""
    from quadsim.controllers.design import LQR_Q, LQR_R, LQR_R_B_MAX

    n = 20
    a = np.zeros((n, n))
    a[:12, :12] = design.a
    a[12:16, :12] = design.c
    a[:12, 16:] = design.b
    a[16:, 16:] = -np.eye(4) / lag
    b = np.zeros((n, 4))
    b[16:] = np.eye(4) / lag
    qx = LQR_Q.copy()
    qx[9, 9] = qx[10, 10] = q_attitude
    qx[11, 11] = q_yaw
    if q_position is not None:
        qx[6, 6] = qx[7, 7] = q_position
    q = scipy.linalg.block_diag(qx, q_integral * np.eye(4), np.zeros((4, 4)))
    scale = (float(np.max(np.abs(design.b))) / LQR_R_B_MAX) ** 2
    r = (LQR_R if abs(scale - 1.0) < 1e-9 else LQR_R * scale) * r_scale
    k = -lqr(a, b, q, r)
    return k[:, :12], k[:, 12:16], k[:, 16:]


@register("ftc")
class FaultTolerant(Controller):
    """The ``ftc`` controller (module docstring)."""

    name = "ftc"

    def __init__(self, design: Design, models: list[ModelHypothesis] | None = None,
                 q_integral: float = DEFAULTS["q_integral"],
                 observer_bandwidth: float = DEFAULTS["observer_bandwidth"],
                 switch_c3: float = DEFAULTS["switch_c3"], dwell: float = DEFAULTS["dwell"],
                 hysteresis: float = DEFAULTS["hysteresis"], warmup: float = DEFAULTS["warmup"],
                 compensator_lag: float = DEFAULTS["compensator_lag"],
                 q_attitude: float = DEFAULTS["q_attitude"], q_yaw: float = DEFAULTS["q_yaw"],
                 r_scale: float = DEFAULTS["r_scale"], latch: bool = DEFAULTS["latch"],
                 reverse_guard: float = DEFAULTS["reverse_guard"],
                 state_filter: float = DEFAULTS["state_filter"],
                 yaw_priority: bool = DEFAULTS["yaw_priority"],
                 q_position: float = DEFAULTS["q_position"],
                 yaw_rate_limit: float = DEFAULTS["yaw_rate_limit"],
                 wind_hold: float = DEFAULTS["wind_hold"], wind_max: float = DEFAULTS["wind_max"],
                 residual_filter: float = DEFAULTS["residual_filter"],
                 wind_observer: float = DEFAULTS["wind_observer"],
                 effectiveness_rate: float = DEFAULTS["effectiveness_rate"],
                 gain_margin: float = DEFAULTS["gain_margin"],
                 yaw_rate_limit_reversal: bool = DEFAULTS["yaw_rate_limit_reversal"],
                 motor_tau_up: float = DEFAULT_TAU_UP, motor_tau_down: float = INTERNAL_TAU_DOWN,
                 motor_delay: float = DEFAULT_DELAY, rotor_inertia_ratio: float = DEFAULT_INERTIA_RATIO):
        super().__init__(design)
        opts = {"q_integral": q_integral, "observer_bandwidth": observer_bandwidth, "switch_c3": switch_c3,
                "dwell": dwell, "warmup": warmup, "compensator_lag": compensator_lag,
                "q_attitude": q_attitude, "q_yaw": q_yaw, "r_scale": r_scale, "reverse_guard": reverse_guard,
                "state_filter": state_filter, "residual_filter": residual_filter,
                "wind_observer": wind_observer,
                "q_position": q_position, "wind_hold": wind_hold, "wind_max": wind_max,
                "yaw_rate_limit": yaw_rate_limit, "effectiveness_rate": effectiveness_rate,
                "gain_margin": gain_margin,
                "motor_tau_up": motor_tau_up,
                "motor_tau_down": motor_tau_down, "motor_delay": motor_delay,
                "rotor_inertia_ratio": rotor_inertia_ratio}
        for key, value in opts.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(f"ftc option {key} must be a finite number >= 0, got {value!r}")
        if compensator_lag <= 0:
            raise ConfigError(f"ftc option compensator_lag must be > 0 [s], got {compensator_lag!r}")
        if not 0 < gain_margin <= 1:
            raise ConfigError(f"ftc option gain_margin must be in (0, 1], got {gain_margin!r}")
        for key, flag in (("latch", latch), ("yaw_priority", yaw_priority),
                          ("yaw_rate_limit_reversal", yaw_rate_limit_reversal)):
            if not isinstance(flag, bool):
                raise ConfigError(f"ftc option {key} must be true or false, got {flag!r}")
        if not isinstance(hysteresis, (int, float)) or not 0 < hysteresis <= 1:
            raise ConfigError(f"ftc option hysteresis must be in (0, 1], got {hysteresis!r}")
        self.models = list(models) if models else paper_set()
        self.options = {**opts, "hysteresis": float(hysteresis), "latch": bool(latch),
                        "yaw_priority": bool(yaw_priority),
                        "yaw_rate_limit_reversal": bool(yaw_rate_limit_reversal)}
        m = len(self.models)
        dt = design.dt
        steps = int(round(motor_delay / dt))
        self.delay_steps = steps
        shapes = {"k_x": (4, 12), "k_z": (4, 4), "k_m": (4, 4), "mc": (4,), "limits": (3, 4), "zoh": (4, 16),
                  "ginv": (4, 4), "beta": (m, 4, 4), "beta_inv": (m, 4, 4), "faulty": (m, 4),
                  "params": (len(PARAMS),), "motor": (motor_field_size(steps),), "z": (4,), "dhat": (4,),
                  "yhat": (4,), "xf": (6,), "xprev": (12,), "rprev": (4,), "vm": (m, 4), "d": (m, 4), "cost": (m,),
                  "mode": (2,), "cmd": (4,), "work": (6, 12), "diag": (m,), "dfil": (m, 4), "adist": (2,),
                  "geff": (4,), "gest": (4,)}
        assert tuple(shapes) == FIELDS
        self.packed = kernels.PackedArrays(shapes)
        f = self.packed.views
        f["k_x"][:], f["k_z"][:], f["k_m"][:] = lqi_gains(
            design, float(q_integral), float(compensator_lag), float(q_attitude), float(q_yaw), float(r_scale),
            None if q_position is None else float(q_position))
        f["limits"][:] = [design.u_eq, design.u_min, design.u_max]
        # Open-loop zero-order hold of the rigid body over dt, rows W, P, Q, R.
        aug = np.zeros((16, 16))
        aug[:12, :12] = design.a * dt
        aug[:12, 12:] = design.b * dt
        ex = scipy.linalg.expm(aug)
        rows = list(ROWS)
        f["zoh"][:, :12] = ex[rows, :12]
        f["zoh"][:, 12:] = ex[rows, 12:]
        f["ginv"][:] = np.linalg.inv(ex[rows, 12:])
        for i, h in enumerate(self.models):
            f["beta"][i] = h.beta
            f["beta_inv"][i] = np.linalg.inv(h.beta)
            diag = np.diag(h.beta)
            f["diag"][i] = float(np.allclose(h.beta, np.diag(diag)))
            f["faulty"][i] = (diag < 0) if np.allclose(h.beta, np.diag(diag)) else 1.0  # not diagonal: reset all
        prm = f["params"]
        prm[P_DT] = dt
        wo = float(observer_bandwidth) * dt  # the observer's double pole at exp(-w_d dt)
        prm[P_L1], prm[P_L2] = 2.0 * wo, wo * wo
        prm[P_DECAY] = math.exp(-float(switch_c3) * dt)
        prm[P_DWELL], prm[P_HYST], prm[P_WARMUP] = float(dwell), float(hysteresis), float(warmup)
        prm[P_ZMAX] = 2.0   # [m s], [rad s]: anti-windup of the integrals
        prm[P_DMAX] = float(np.max(design.u_max))  # the observer never asks beyond the range
        prm[P_RHO] = float(rotor_inertia_ratio)
        prm[P_CDECAY] = math.exp(-dt / float(compensator_lag))
        prm[P_LATCH] = float(latch)
        prm[P_GUARD] = float(reverse_guard)
        prm[P_SF] = 1.0 - math.exp(-float(state_filter) * dt)
        prm[P_YAWP] = float(bool(yaw_priority))
        prm[P_WW] = 1.0 - math.exp(-float(wind_observer) * dt)
        prm[P_G] = float(-design.a[0, 10])
        prm[P_WHOLD], prm[P_WMAX] = float(wind_hold), float(wind_max)
        prm[P_RMAX] = float(yaw_rate_limit)
        prm[P_GRATE] = float(effectiveness_rate)
        prm[P_GMARGIN] = float(gain_margin)
        prm[P_RREV] = float(bool(yaw_rate_limit_reversal))
        prm[P_GMIN], prm[P_GMAX] = 0.1, 2.0  # the effectiveness estimate's bounds
        prm[P_GW] = 0.5 * float(np.min(np.abs(design.u_eq)))  # [V^2] delivered before it is estimated
        prm[P_RF] = 1.0 - math.exp(-dt / float(residual_filter)) if residual_filter > 0 else 1.0
        mot = f["motor"]
        mot[MT_N] = steps
        mot[MT_UP:MT_UP + 4] = float(motor_tau_up)
        mot[MT_DOWN:MT_DOWN + 4] = float(motor_tau_down)

    # ------------------------------------------------------------------ Controller interface

    def reset(self, x0: np.ndarray) -> None:
        """Integrals, observer and costs at zero, model 0 active, the internal motor at rest on
        the trim (as the plant's motors start)."""
        f = self.packed.views
        u_eq = self.design.u_eq
        for key in ("z", "dhat", "cost", "d", "cmd", "mc", "dfil", "adist"):
            f[key][...] = 0.0
        f["geff"][:] = 1.0
        f["gest"][:] = 1.0
        f["mode"][M_ACTIVE] = 0.0
        f["mode"][M_LAST] = -math.inf
        f["params"][P_STARTED] = 0.0
        f["xprev"][:] = np.asarray(x0, dtype=float)
        f["yhat"][:] = f["xprev"][2:6]
        f["xf"][:] = f["xprev"][:6]
        mot = f["motor"]
        mot[MT_HEAD] = 0.0
        mot[MT_S:MT_S + 4] = np.sign(u_eq) * np.sqrt(np.abs(u_eq))
        mot[MT_S0:MT_S0 + 4] = mot[MT_S:MT_S + 4]
        mot[MT_M:MT_M + 4] = u_eq
        mot[MT_UD:MT_UD + 4] = u_eq
        mot[MT_RING:] = np.tile(u_eq, self.delay_steps)
        f["vm"][:] = u_eq @ np.transpose(f["beta_inv"], (0, 2, 1)) - u_eq

    def compute(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        return ftc_command(float(t), np.asarray(x, dtype=float), np.asarray(r, dtype=float), self.packed.buf,
                           np.empty(0))

    def compiled(self) -> CompiledStep | None:
        cls = type(self)
        if any(getattr(cls, n) is not getattr(FaultTolerant, n) for n in ("compute", "signals", "reset")):
            return None
        return CompiledStep("quadsim.controllers.ftc:ftc_command", "quadsim.controllers.ftc:ftc_record",
                            self.packed.buf, np.empty(0), REC_J + len(self.models))

    def signals(self) -> dict[str, np.ndarray]:
        row = np.zeros(REC_J + len(self.models))
        ftc_record(row, self.packed.buf, np.empty(0))
        out = {"deficit": row[REC_D:REC_D + 1], "dhat": row[REC_DHAT]}
        if len(self.models) > 1:
            out["J"] = row[REC_J:]
        return out

    def decode_record(self, record: np.ndarray):
        m = self.n_models
        active = record[:, REC_ACTIVE].astype(int) if m else None
        costs = np.ascontiguousarray(record[:, REC_J:]) if m else None
        return active, costs, {"deficit": np.ascontiguousarray(record[:, REC_D:REC_D + 1]),
                               "dhat": np.ascontiguousarray(record[:, REC_DHAT])}

    @property
    def n_models(self) -> int:
        return len(self.models) if len(self.models) > 1 else 0

    @property
    def active_model(self) -> int | None:
        return int(self.packed.views["mode"][M_ACTIVE]) if len(self.models) > 1 else None

    def design_checks(self) -> dict:
        return {"ftc": {k: float(v) for k, v in self.options.items()}}

    def linear_loop(self) -> LinearController | None:
        """The LQI with its lag compensator about hover, nominal model, observer out of the loop
        (it sees no deficit on the linear plant with the nominal motor): x_c = [z, m_c],
        z' = C x, m_c' = (u_cmd - m_c) / lag, u_cmd = K_x x + K_z z + K_m m_c."""
        f = self.packed.views
        kx, kz, km = f["k_x"].copy(), f["k_z"].copy(), f["k_m"].copy()
        lag = self.options["compensator_lag"]
        a = np.zeros((8, 8))
        a[4:, :4] = kz / lag
        a[4:, 4:] = (km - np.eye(4)) / lag
        b_x = np.vstack([self.design.c, kx / lag])
        return LinearController(a, b_x, np.zeros((8, 4)), np.hstack([kz, km]), kx, np.zeros((4, 4)),
                                f"LQI through a {1000 * lag:g} ms lag compensator, u = K_x x + K_z z + K_m m_c")
