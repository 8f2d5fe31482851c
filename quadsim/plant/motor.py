"""Rotor motors: the speed lag between a command and the thrust MuJoCo applies.

The motor law (per rotor i; the same law everywhere in quadsim, stated once here)::

    v_i   = sign(u_i) sqrt(|u_i|)                   command voltage [V] from the command u_i [V^2]
    ds_i/dt = (v_i - s_i) / tau                     s_i [V]: the voltage whose steady state gives
                                                    the present rotor speed, omega_i = k_omega s_i
    tau   = tau_up    while |s_i| grows toward |v_i| on the same side of zero (s_i v_i >= 0, |s_i| < |v_i|)
            tau_down  otherwise: spinning down toward a smaller |v_i|, and, when the command has the
                      other sign, spinning down *through zero* (then tau_up from zero on, toward v_i)
    ctrl_i = s_i |s_i|                              [V^2], written to the MuJoCo actuator

The actuator's gear (and every gear fault) scales ``ctrl``: thrust k_f s|s| along the rotor axis,
reaction torque +-k_tau s|s| about it. With tau_up = tau_down = 0 the rotor is at its command at
once and ``ctrl = u`` bit for bit (the paper's ideal actuator); more generally a rotor that sits
exactly at its command (s_i == v_i, e.g. a constant hover command from the hover reset) outputs
u_i itself, so a lagged motor at trim is the ideal plant at trim, bit for bit.

**Timing relative to ``mj_step``.** The command u_k is zero-order held over the physics step
[t_k, t_k + h). :func:`motor_step` advances the state exactly over the step, s(t_k) -> s(t_k + h),
and writes ``ctrl_k = s(t_k + h)|s(t_k + h)|``; ``mj_step`` then applies ctrl_k over the same step.
This is MuJoCo's own ``actearly="true"`` convention for actuator activations: it makes the limit
tau -> 0 continuous with tau = 0 (no extra step of delay), and the thrust error against the
continuous law is O(h / tau) either way. So the compiled loop does, for every *physics* step::

    delay_step(delay_buf, delay_head, u, u_delayed)      # optional transport delay, whole steps
    motor_step(u_delayed, s, tau_up, tau_down, h, ctrl)   # s is the motor state, updated in place
    [rotor_inertia_torque(s_before, s, h, omega, ...)]    # optional, into qfrc_applied
    mj_step(model, data)                                 # applies ctrl over [t_k, t_k + h)

**Exactness.** Over one step with a held command the law has the closed form
s(t) = v + (s0 - v) e^(-t/tau); the regime changes at most once per step, when a reversal crosses
zero, at t0 = tau_down ln(1 - s0/v), where the step is split exactly. One big step therefore
equals many small ones to rounding (tests/test_motor.py), independent of the physics step.

**Rotor inertia (optional).** Each rotor spins at omega_i = k_omega s_i [rad/s] about its axis a_i
with the sense spin_i (the opposite of the sign of its reaction-torque gear). Its angular momentum
relative to the body, summed, is H = sum_i spin_i J_r omega_i a_i; Euler's equation of the body then
gains the torque (body FLU)::

    tau_r = -dH/dt - Omega x H
          = -sum_i spin_i J_r k_omega (ds_i/dt) a_i    (reaction of accelerating rotor i about its axis)
            -Omega x sum_i spin_i J_r k_omega s_i a_i (gyroscopic moment of the spinning rotors)

See :func:`rotor_inertia_torque` for what each term does during a reversal.

Everything on the per-step path is numba-compiled (``@njit(cache=True, nogil=True)``) on plain
float64 arrays, callable from a compiled loop; :class:`MotorLaw` is the small Python object that
holds the parameters and the state and resets to hover.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from quadsim.errors import ConfigError

if TYPE_CHECKING:
    import mujoco
    from quadsim.plant.settings import PlantSettings

# --------------------------------------------------------------------------------------------
# The law, one rotor (scalars).
# --------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def command_voltage(u: float) -> float:
    """v = sign(u) sqrt(|u|) [V] of a command u [V^2] (u = v|v|); -0.0 stays -0.0."""
    return math.copysign(math.sqrt(abs(u)), u)


@njit(cache=True, nogil=True)
def rotor_tau(s: float, v: float, tau_up: float, tau_down: float) -> float:
    """The time constant [s] in force at state s [V] under command voltage v [V]: tau_up while
    |s| grows toward |v| on the same side of zero (s v >= 0 and |s| < |v|), else tau_down."""
    if s * v >= 0.0 and abs(s) < abs(v):
        return tau_up
    return tau_down


@njit(cache=True, nogil=True)
def rotor_rate(s: float, v: float, tau_up: float, tau_down: float) -> float:
    """ds/dt = (v - s)/tau [V/s] of the motor law at state s [V] under command voltage v [V].

    For a continuous-time model (e.g. the analytic model with the motor as extra states); an
    instant regime (tau = 0) has no finite rate and returns +-inf toward v (0 if s == v)."""
    tau = rotor_tau(s, v, tau_up, tau_down)
    if tau > 0.0:
        return (v - s) / tau
    if s == v:
        return 0.0
    return math.copysign(math.inf, v - s)


@njit(cache=True, nogil=True)
def advance_rotor(s: float, v: float, tau_up: float, tau_down: float, h: float) -> float:
    """Exact state s(h) [V] after h [s] from s [V] under the held command voltage v [V].

    s(t) = v + (s - v) e^(-t/tau) in each regime. A reversal (s v < 0) spins down with tau_down
    until s = 0 at t0 = tau_down ln(1 - s/v), then up with tau_up for the rest of the step:
    s(h) = v (1 - e^(-(h - t0)/tau_up)). tau = 0 completes its regime instantly (t0 = 0, or s = v).
    """
    if s * v < 0.0:
        if tau_down > 0.0:
            t0 = tau_down * math.log1p(-s / v)  # -s/v > 0: the time to reach zero
            if t0 >= h:
                return v + (s - v) * math.exp(-h / tau_down)
            h = h - t0
        if tau_up > 0.0:
            return -v * math.expm1(-h / tau_up)  # from s = 0 exactly
        return v
    tau = tau_up if abs(s) < abs(v) else tau_down
    if tau > 0.0:
        return v + (s - v) * math.exp(-h / tau)
    return v


# --------------------------------------------------------------------------------------------
# All rotors, one physics step (arrays; what the compiled loop calls).
# --------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def motor_output(u: np.ndarray, s: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
    """ctrl_i = s_i |s_i| [V^2] into ``ctrl`` (n,); u_i itself where s_i == v_i (a rotor at its
    command: exactly the ideal plant's ctrl). Returns ctrl."""
    for i in range(s.shape[0]):
        si = s[i]
        if si == command_voltage(u[i]):
            ctrl[i] = u[i]
        else:
            ctrl[i] = si * abs(si)
    return ctrl


@njit(cache=True, nogil=True)
def motor_step(u: np.ndarray, s: np.ndarray, tau_up: np.ndarray, tau_down: np.ndarray, h: float,
               ctrl: np.ndarray) -> np.ndarray:
    """Advance the motor state over one physics step and write the actuator controls.

    Args:
        u: (n,) commands [V^2], held over [t_k, t_k + h) (after the transport delay, if any).
        s: (n,) motor state s(t_k) [V]; updated in place to s(t_k + h).
        tau_up, tau_down: (n,) time constants [s] per rotor (0 = instant).
        h: the physics step [s].
        ctrl: (n,) output: s(t_k + h)|s(t_k + h)| [V^2] (u_i where the rotor is at its command),
            for MuJoCo's ``data.ctrl`` of the rotor actuators during the step; may be a live view.

    Returns:
        ctrl.
    """
    for i in range(s.shape[0]):
        v = command_voltage(u[i])
        si = advance_rotor(s[i], v, tau_up[i], tau_down[i], h)
        s[i] = si
        if si == v:
            ctrl[i] = u[i]
        else:
            ctrl[i] = si * abs(si)
    return ctrl


@njit(cache=True, nogil=True)
def delay_step(buf: np.ndarray, head: np.ndarray, u: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Transport delay of N whole physics steps, a ring buffer: ``out`` = the u given N calls ago.

    Args:
        buf: (N, n) the last N commands [V^2] (N = 0: no delay, out = u); fill it with the command
            in force before t = 0 (the hover trim) at reset.
        head: (1,) int64, index of the oldest row; updated in place.
        u: (n,) this step's command [V^2].
        out: (n,) output, the command delayed by N steps (may alias neither buf nor u).

    Returns:
        out.
    """
    n_steps = buf.shape[0]
    if n_steps == 0:
        for j in range(u.shape[0]):
            out[j] = u[j]
        return out
    k = head[0]
    for j in range(u.shape[0]):
        out[j] = buf[k, j]
        buf[k, j] = u[j]
    head[0] = (k + 1) % n_steps
    return out


@njit(cache=True, nogil=True)
def rotor_inertia_torque(s_before: np.ndarray, s_after: np.ndarray, h: float, omega: np.ndarray,
                         spin: np.ndarray, axes: np.ndarray, j_r: float, k_omega: float,
                         out: np.ndarray) -> np.ndarray:
    """Torque of the rotors' inertia on the body over one physics step, body FLU [N m].

    tau_r = -dH/dt - Omega x H with H = sum_i spin_i J_r k_omega s_i a_i, the rotors' angular
    momentum relative to the body [N m s]. Over the step dH/dt is the mean (H(t_k + h) - H(t_k))/h,
    so the angular momentum exchanged with the body is exact, and H in the gyroscopic term is taken
    at the step's midpoint state (s_before + s_after)/2 (second order in h). Write ``out`` into the
    free joint's rotational generalized forces, ``data.qfrc_applied[qvel_adr + 3 : qvel_adr + 6]``,
    which MuJoCo takes in the body frame.

    During a reversal (the paper's case (b): rotor 1's thrust inverted, the controller drives it
    to about -105 V^2, so s_1 goes from about +7.2 V through 0 to about -10 V):
      - the *reaction* term -spin_1 J_r k_omega ds_1/dt a_1 is a yaw torque of one sign for the whole
        reversal (ds_1/dt keeps its sign through zero): the body receives the rotor's whole change
        of angular momentum, J_r k_omega |Delta s_1| [N m s], as a yaw impulse the yaw loop must
        absorb, on top of the k_tau s|s| drag torque that itself passes through zero;
      - the *gyroscopic* term -Omega x H: at trim the rotors' momenta cancel in pairs (H = 0); while
        rotor 1 slows, reverses and settles at a different speed, H = J_r k_omega (sum spin_i s_i) a
        becomes nonzero and stays so, coupling roll rate into pitch moment and pitch rate into roll
        moment (|tau| = |H| |Omega_xy|) for as long as the vehicle rotates.

    Args:
        s_before, s_after: (n,) motor states at t_k and t_k + h [V].
        h: the step [s] (> 0).
        omega: (3,) body angular velocity, body FLU [rad/s] (MuJoCo's free-joint qvel[3:6]).
        spin: (n,) sense of each rotor's rotation about its axis for s > 0: +1 or -1 (0 for none);
            see :func:`rotor_spin_axes`.
        axes: (n, 3) unit rotor axes in body FLU.
        j_r: rotor (+ motor rotor) inertia about its axis [kg m^2].
        k_omega: rotor speed per unit s [rad/s per V].
        out: (3,) output torque [N m], body FLU.

    Returns:
        out.
    """
    c = j_r * k_omega
    hx = hy = hz = 0.0
    dx = dy = dz = 0.0
    for i in range(s_before.shape[0]):
        w = spin[i] * c
        mid = 0.5 * (s_before[i] + s_after[i])
        rate = (s_after[i] - s_before[i]) / h
        hx += w * mid * axes[i, 0]
        hy += w * mid * axes[i, 1]
        hz += w * mid * axes[i, 2]
        dx += w * rate * axes[i, 0]
        dy += w * rate * axes[i, 1]
        dz += w * rate * axes[i, 2]
    ox, oy, oz = omega[0], omega[1], omega[2]
    out[0] = -dx - (oy * hz - oz * hy)
    out[1] = -dy - (oz * hx - ox * hz)
    out[2] = -dz - (ox * hy - oy * hx)
    return out


@njit(cache=True, nogil=True)
def simulate_commands(u: np.ndarray, s0: np.ndarray, tau_up: np.ndarray, tau_down: np.ndarray,
                      h: float, delay_buf: np.ndarray, ctrl: np.ndarray, s: np.ndarray) -> None:
    """Compiled body of :func:`simulate`: rows of u (N, n) through delay and motor into ctrl (N, n)
    and the states s (N + 1, n); ``delay_buf`` (N_delay, n) is consumed (pre-filled by the caller)."""
    head = np.zeros(1, dtype=np.int64)
    cur = s0.copy()
    s[0] = cur
    ud = np.empty(u.shape[1])
    for k in range(u.shape[0]):
        delay_step(delay_buf, head, u[k], ud)
        motor_step(ud, cur, tau_up, tau_down, h, ctrl[k])
        s[k + 1] = cur


# --------------------------------------------------------------------------------------------
# Python side: parameters, state, the analytic model's motor.
# --------------------------------------------------------------------------------------------


def _per_rotor(value: float | np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.array(np.broadcast_to(np.asarray(value, dtype=float), (n,)))
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ConfigError(f"{name} must be finite and >= 0 s, got {value!r}")
    return arr


class MotorLaw:
    """The motor law (and transport delay) stepped from Python: parameters and state of a
    vehicle's rotor motors, for the analytic model and for checks. (In flight the law runs in
    the loop's :class:`quadsim.plant.actuators.Motor` component, through the same kernels.)

    The arrays are what the compiled loop passes to :func:`delay_step` and :func:`motor_step`
    (``s``, ``tau_up``, ``tau_down``, ``delay_buf``, ``delay_head``); :meth:`step` does the same from
    Python.

    Args:
        tau_up, tau_down: time constants [s], a scalar or one per rotor; 0 = instant.
        n: number of rotors.
        delay_steps: transport delay in whole physics steps (>= 0).
    """

    def __init__(self, tau_up: float | np.ndarray = 0.0, tau_down: float | np.ndarray = 0.0, n: int = 4,
                 delay_steps: int = 0):
        if isinstance(delay_steps, bool) or int(delay_steps) != delay_steps or delay_steps < 0:
            raise ConfigError(f"delay_steps must be a whole number >= 0, got {delay_steps!r}")
        self.tau_up = _per_rotor(tau_up, n, "motor_tau_up")
        self.tau_down = _per_rotor(tau_down, n, "motor_tau_down")
        #: (n,) motor state s [V].
        self.s = np.zeros(n)
        #: (delay_steps, n) ring buffer of delayed commands [V^2] and its head index (1,).
        self.delay_buf = np.zeros((int(delay_steps), n))
        self.delay_head = np.zeros(1, dtype=np.int64)
        self.ctrl = np.zeros(n)
        self._delayed = np.zeros(n)

    @classmethod
    def from_settings(cls, settings: PlantSettings, timestep: float, n: int = 4) -> MotorLaw:
        """From :class:`quadsim.plant.settings.PlantSettings` and the physics step [s]."""
        return cls(settings.tau_up, settings.tau_down, n=n, delay_steps=settings.delay_steps(timestep))

    @property
    def instant(self) -> bool:
        """True if every rotor follows its command at once (tau_up = tau_down = 0)."""
        return not (np.any(self.tau_up) or np.any(self.tau_down))

    @property
    def delay_steps(self) -> int:
        return self.delay_buf.shape[0]

    def reset(self, u0: np.ndarray) -> np.ndarray:
        """State at rest on the command u0 (n,) [V^2] (the hover trim): s = sign(u0) sqrt(|u0|), the
        delay line full of u0. Returns ctrl = u0 (a copy)."""
        u0 = np.asarray(u0, dtype=float)
        for i in range(self.s.shape[0]):
            self.s[i] = command_voltage(float(u0[i]))
        self.delay_buf[:] = u0
        self.delay_head[0] = 0
        return motor_output(u0, self.s, self.ctrl).copy()

    def step(self, u: np.ndarray, h: float) -> np.ndarray:
        """One physics step h [s] with the held command u (n,) [V^2]: delay, then the motor law.
        Returns ctrl (n,) [V^2] for MuJoCo over the step (a view, overwritten by the next call)."""
        delay_step(self.delay_buf, self.delay_head, np.asarray(u, dtype=float), self._delayed)
        return motor_step(self._delayed, self.s, self.tau_up, self.tau_down, h, self.ctrl)


def simulate(u: np.ndarray, h: float, tau_up: float | np.ndarray = 0.0, tau_down: float | np.ndarray = 0.0,
             u0: np.ndarray | None = None, delay_steps: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The motor law (and delay) on a command sequence, for the analytic model.

    The same zero-order hold and the same per-step closed form as the plant, so an analytic model
    fed ``ctrl[k]`` over [k h, (k + 1) h) sees exactly the controls MuJoCo applies.

    Args:
        u: (N, n) commands [V^2], row k held over [k h, (k + 1) h).
        h: hold interval [s] (the physics step).
        tau_up, tau_down: time constants [s], scalar or (n,).
        u0: (n,) the command in force before t = 0, the motors at rest on it (default u[0]).
        delay_steps: transport delay in whole steps of h.

    Returns:
        ``(ctrl, s)``: ctrl (N, n) the actuator controls [V^2] over each interval (thrust of
        rotor i is k_f,i ctrl[k, i] [N]), and s (N + 1, n) the motor states [V] at k h.
    """
    u = np.ascontiguousarray(u, dtype=float)
    if u.ndim != 2:
        raise ConfigError(f"commands must be an (N, n) array, got shape {u.shape}")
    n = u.shape[1]
    motors = MotorLaw(tau_up, tau_down, n=n, delay_steps=delay_steps)
    motors.reset(u[0] if u0 is None else u0)
    ctrl = np.empty_like(u)
    s = np.empty((u.shape[0] + 1, n))
    simulate_commands(u, motors.s, motors.tau_up, motors.tau_down, float(h), motors.delay_buf, ctrl, s)
    return ctrl, s


def rotor_spin_axes(model: mujoco.MjModel, body_id: int, actuator_ids: np.ndarray,
                    site_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each rotor's spin sense and axis in body FLU, read from the model's current gears.

    The rotor axis a_i is its site's z axis (the thrust direction of ``gear = [0 0 k_f 0 0 +-k_tau]``).
    The rotor's reaction torque on the body opposes its spin, so spin_i = -sign(gear_i[5]); an
    inversion fault (which flips the whole gear) thus reverses the spin, a loss of effectiveness
    leaves it. Kinematics is evaluated with the free body at the origin, unrotated (world = body
    axes), as :func:`quadsim.vehicle.model.read_params` does.

    Returns:
        ``(spin (n,), axes (n, 3))``.
    """
    import mujoco  # here, not at the top: a controller's motor model uses this module's law, never MuJoCo

    data = mujoco.MjData(model)
    jnt = int(model.body_jntadr[body_id])
    adr = int(model.jnt_qposadr[jnt])
    data.qpos[adr : adr + 7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(model, data)
    body_rot = data.xmat[body_id].reshape(3, 3)
    axes = np.empty((len(site_ids), 3))
    for i, sid in enumerate(site_ids):
        axes[i] = body_rot.T @ data.site_xmat[sid].reshape(3, 3)[:, 2]
    spin = -np.sign(model.actuator_gear[np.asarray(actuator_ids), 5])
    return spin, axes
