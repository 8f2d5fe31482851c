"""The state estimator: sensor measurements in, the 12-state paper-frame estimate out.

Two filters, run by :func:`estimate` once per control step inside the sensing kernel of
:mod:`quadsim.sensing.sensors` (compiled, fused into the loop's step):

**Attitude: an explicit complementary filter on SO(3)** (Mahony, Hamel & Pflimlin 2008), on a
unit quaternion q (w, x, y, z) that rotates body FRD into NED:

    q' = q (x) [0, (omega_m - b) + k_P e_t] / 2          gyro integration, tilt-corrected
    b' = -k_I e_t                                        gyro-bias estimate [rad/s], body FRD
    e_t = v_m x R(q)^T e_3,   v_m = -f_m / |f_m|         accelerometer tilt error (body FRD)

with omega_m and f_m the gyro and accelerometer samples (body FRD) and e_3 the NED down axis.
The correction is skipped while |f_m| is outside [0.5, 1.5] g. **Yaw** does not come from the
accelerometer (it cannot see it) nor from MuJoCo's framequat: it comes from a heading sensor
(the motion-capture pose's yaw, or a magnetometer-grade compass, :mod:`quadsim.sensing.sensors`). At
each heading sample taken at step j, the innovation e_psi = wrap(psi_m - psi_hat(t_j)) rotates
q about the NED down axis by alpha e_psi (alpha = 1 - exp(-k_psi T_psi) per sample) and moves
the gyro bias by -beta R^T e_3 e_psi (beta = k_psi,I T_psi). psi_hat(t_j) is the estimate at the
time the sample was taken (a ring of past yaws), so latency does not bias it.

Small-angle closed forms the tests check: with a constant gyro bias b on a static, level vehicle
the tilt error obeys e'' + k_P e' + k_I e = 0 forced by b, so with k_I > 0 the bias estimate
converges to b and the attitude error to 0; with k_I = 0 the attitude error settles at b / k_P.

**Position and velocity: one constant-gain Kalman filter per NED axis**, state
s = [p, v, b_a] (position [m], velocity [m/s], accelerometer bias along the axis [m/s^2]),
driven every control step dt by the accelerometer rotated to NED minus gravity,
a = R(q) f_m + g_NED:

    p += v dt + (a - b_a) dt^2 / 2,   v += (a - b_a) dt,   b_a constant,

corrected at each sample of its sensor (the position sensor, and its velocity if it measures
one; the barometer for the down axis when there is one) with the steady-state Kalman gain of
that sampled system (``scipy.linalg.solve_discrete_are`` at build time), from the sensor's
noise and the process noise: white acceleration (the accelerometer's density and
``acceleration_noise``, which stands for the attitude error's share) and a bias random walk.
In steady state this filter *is* a complementary filter (double-integrated accelerometer at
high frequency, position sensor at low frequency) with its crossover set by the noises, and it
stays linear and time-invariant: its error dynamics, and so its lag, have closed forms.

Latency. A sample taken at step j = k - L arrives at step k. The filter keeps a second copy of
each axis' state at the *delayed* time t_{k-L}, propagated with the stored inputs; the sample
corrects that copy by Delta = K (z - H s_del) and the current state by F^L Delta (F the
one-step transition), which is exactly what correcting at t_j and re-propagating would give
(the filter is linear): the estimate tracks a constant-velocity flight with zero lag. With
``compensate_latency = false`` the sample corrects the current state as if it were fresh, and a
flight at constant velocity v is then tracked with the steady lag p_hat - p = -v L dt exactly
(derivation in docs/sensing.md). Only the attitude's IMU delay is not compensated: the gyro and
accelerometer are the prediction's inputs, and the attitude lags by their latency.

Why this and not an EKF: the attitude filter has two gains and a proven almost-global
convergence, the position filter is linear with constant gains computed once, so each part has
a closed form to test against, and both cost a few hundred floating-point operations per step.
An EKF would couple tilt and accelerometer bias properly (they are inseparable in level flight
anyway), at the price of covariance propagation every step and no closed form.

The rates the controller gets are omega_m - b (gyro minus the bias estimate), the velocities
R(q)^T v (body FRD), the Euler angles ZYX of R(q) (:mod:`quadsim.frames`).

Buffer. Everything lives in one float64 array ``e`` (a slice of the sensing component's buffer):
a fixed header (the ``E_*`` offsets below), then the yaw ring and the input ring. The Python
side (:class:`EstimatorLayout`) sizes and fills it; the kernel only reads and writes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numba import njit

# Header of the estimator buffer e (offsets into it).
E_DT, E_KP, E_KI, E_HALPHA, E_HBETA, E_GLO, E_GHI, E_LH, E_NA, E_C, E_HAS_HEAD = range(11)
#: Per NED axis i (4 values each from E_AXES + 4 i): sample divisor n, latency L [steps] (0 when
#: not compensated), source (0 position sensor, 1 barometer), number of measurements (1 or 2).
E_AXES = 11
E_GRAV = 23  # gravity in NED (3,) [m/s^2]
E_Q = 26  # attitude quaternion (4,), body FRD -> NED, (w, x, y, z)
E_BG = 30  # gyro-bias estimate (3,) [rad/s], body FRD
E_SNOW = E_BG + 3  # per axis [p, v, b_a] at t_k (3 x 3)
E_SDEL = E_SNOW + 9  # per axis [p, v, b_a] at t_{k-L} (3 x 3)
E_K = E_SDEL + 9  # per axis Kalman gain (3 x 2), row-major
E_FL = E_K + 18  # per axis F^L (3 x 3), row-major
E_OUT = E_FL + 27  # the estimate (12,), paper frame
E_ANED = E_OUT + 12  # the last NED acceleration input (3,) [m/s^2]
E_RINGS = E_ANED + 3  # then: yaw ring (E_LH + 1), input ring (E_NA x 3)

#: The accelerometer corrects the tilt only while |f_m| / g is within these bounds.
TILT_GATE = (0.5, 1.5)


@dataclass(frozen=True)
class AxisFilter:
    """The position filter of one NED axis.

    Attributes:
        divisor: control steps per sample of the axis' sensor (1 = every step).
        latency: the sensor's latency in control steps.
        source: 0 the position sensor, 1 the barometer.
        position_noise: the sensor's std per sample [m].
        velocity_noise: std per sample of a velocity measurement [m/s], or None if it has none.
    """

    divisor: int
    latency: int
    source: int
    position_noise: float
    velocity_noise: float | None = None


@dataclass(frozen=True)
class EstimatorGains:
    """Tuning of :func:`estimate`.

    Attributes:
        attitude_gain: k_P [rad/s], tilt correction from the accelerometer.
        gyro_bias_gain: k_I [rad/s^2], gyro-bias adaptation from the tilt error.
        heading_gain: k_psi [rad/s], yaw correction from the heading sensor.
        heading_bias_gain: k_psi,I [1/s^2], yaw-rate bias adaptation from the heading error.
        acceleration_noise: white acceleration PSD of the position filter's model, on top of the
            accelerometer's own noise density [m/s^2/sqrt(Hz)] (> 0).
        accel_bias_noise: random-walk PSD of the filter's accelerometer-bias states
            [m/s^3/sqrt(Hz)] (> 0).
        compensate_latency: correct delayed samples at the time they were taken (True) or as if
            they were fresh (False).
    """

    attitude_gain: float = 0.2
    gyro_bias_gain: float = 0.01
    heading_gain: float = 1.0
    heading_bias_gain: float = 0.25
    acceleration_noise: float = 0.5
    accel_bias_noise: float = 0.05
    compensate_latency: bool = True


def transition(steps: int, dt: float) -> np.ndarray:
    """F^steps (3, 3) of the per-axis model [p, v, b_a] over ``steps`` control periods dt [s]."""
    T = steps * dt
    return np.array([[1.0, T, -0.5 * T * T], [0.0, 1.0, -T], [0.0, 0.0, 1.0]])


def process_noise(T: float, q_a: float, q_b: float) -> np.ndarray:
    """Covariance (3, 3) over T [s] of the per-axis model driven by white acceleration of PSD q_a
    [(m/s^2)^2/Hz] on v and a bias random walk of PSD q_b [(m/s^3)^2/Hz] on b_a (Van Loan)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    Qc = np.diag([0.0, q_a, q_b])
    M = np.zeros((6, 6))
    M[:3, :3], M[:3, 3:], M[3:, 3:] = -A, Qc, A.T
    E = scipy.linalg.expm(M * T)
    phi = E[3:, 3:].T
    Q = phi @ E[:3, 3:]
    return 0.5 * (Q + Q.T)


def kalman_gain(axis: AxisFilter, dt: float, q_a: float, q_b: float) -> np.ndarray:
    """The steady-state (a-posteriori) Kalman gain (3, 2) of one axis sampled every
    ``axis.divisor`` steps: column 0 for the position innovation, column 1 for the velocity
    innovation (zeros without a velocity measurement)."""
    T = axis.divisor * dt
    phi = transition(axis.divisor, dt)
    Q = process_noise(T, q_a, q_b)
    floor = 1e-12  # a noise-free sensor: the gain tends to the dead-beat one
    if axis.velocity_noise is None:
        H = np.array([[1.0, 0.0, 0.0]])
        R = np.array([[max(axis.position_noise**2, floor)]])
    else:
        H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        R = np.diag([max(axis.position_noise**2, floor), max(axis.velocity_noise**2, floor)])
    P = scipy.linalg.solve_discrete_are(phi.T, H.T, Q, R)  # prior covariance
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    out = np.zeros((3, 2))
    out[:, : K.shape[1]] = K
    return out


#: The position filters' axes, in order.
AXIS_NAMES = ("north", "east", "down")


def _solved_gain(name: str, axis: AxisFilter, dt: float, q_a: float, q_b: float) -> np.ndarray:
    """:func:`kalman_gain`, or a one-line ConfigError if it has no finite solution. Every noise is
    bounded where it is set (:data:`quadsim.sensing.settings.BOUNDS`), but the Riccati solver's
    conditioning depends on their combination with the sample period, so a combination within
    the bounds can still be too ill-conditioned to solve (measured: a 1 km position noise, a
    20 m/s^2/sqrt(Hz) acceleration noise and a 1e-6 bias noise, sampled at 5 Hz at a 250 Hz
    control rate); that is an error before the flight, not a crash."""
    from quadsim.errors import ConfigError

    try:
        k = kalman_gain(axis, dt, q_a, q_b)
        if np.all(np.isfinite(k)):
            return k
    except (np.linalg.LinAlgError, ValueError, ArithmeticError):
        pass  # scipy's messages name its matrices, not the settings: the one below names them
    sensor = "barometer" if axis.source else "position"
    velocity = "" if axis.velocity_noise is None else f", velocity noise {axis.velocity_noise:g} m/s"
    raise ConfigError(
        f"sensor settings: the {name} position filter has no steady-state Kalman gain (the Riccati solver "
        f"fails) for a {sensor} noise {axis.position_noise:g} m{velocity}, process noise {math.sqrt(q_a):g} "
        f"m/s^2/sqrt(Hz) and bias noise {math.sqrt(q_b):g} m/s^3/sqrt(Hz), one sample every "
        f"{axis.divisor * dt:g} s: bring the noises closer together")


class EstimatorLayout:
    """Sizes and fills the estimator's buffer for a flight.

    Args:
        dt: control period [s].
        axes: the three NED axes' filters (north, east, down).
        gains: the tuning.
        heading: (divisor, latency [steps]) of the heading sensor, or None if there is none
            (yaw is then integrated from the gyro alone).
        accel_noise_density: the accelerometer's white-noise density [m/s^2/sqrt(Hz)], part of
            the position filter's process noise.
    """

    def __init__(self, dt: float, axes: tuple[AxisFilter, AxisFilter, AxisFilter], gains: EstimatorGains,
                 heading: tuple[int, int] | None, accel_noise_density: float = 0.0):
        self.dt, self.axes, self.gains, self.heading = float(dt), axes, gains, heading
        comp = gains.compensate_latency
        self.axis_latency = [a.latency if comp else 0 for a in axes]
        self.heading_latency = (heading[1] if comp else 0) if heading is not None else 0
        self.input_ring = max(self.axis_latency) + 1
        self.size = E_RINGS + self.heading_latency + 1 + 3 * self.input_ring
        q_a = accel_noise_density**2 + gains.acceleration_noise**2
        q_b = gains.accel_bias_noise**2
        self.gains_k = [_solved_gain(name, a, dt, q_a, q_b) for name, a in zip(AXIS_NAMES, axes)]

    def write(self, e: np.ndarray, x0: np.ndarray, gravity_ned: np.ndarray) -> None:
        """Fill ``e`` (``self.size``,) for a flight starting at the paper-frame state x0 (12,) with
        gravity ``gravity_ned`` (3,) [m/s^2, NED]: the estimate starts at the truth, the bias
        estimates at zero."""
        g = self.gains
        e[:] = 0.0
        e[E_DT], e[E_KP], e[E_KI] = self.dt, g.attitude_gain, g.gyro_bias_gain
        if self.heading is not None:
            T = self.heading[0] * self.dt
            e[E_HALPHA] = 1.0 - math.exp(-g.heading_gain * T)
            e[E_HBETA] = g.heading_bias_gain * T
            e[E_HAS_HEAD] = 1.0
        e[E_GLO], e[E_GHI] = TILT_GATE
        e[E_LH], e[E_NA] = self.heading_latency, self.input_ring
        for i, a in enumerate(self.axes):
            e[E_AXES + 4 * i: E_AXES + 4 * i + 4] = (a.divisor, self.axis_latency[i], a.source,
                                                     1 if a.velocity_noise is None else 2)
            e[E_K + 6 * i: E_K + 6 * i + 6] = self.gains_k[i].ravel()
            e[E_FL + 9 * i: E_FL + 9 * i + 9] = transition(self.axis_latency[i], self.dt).ravel()
        e[E_GRAV:E_GRAV + 3] = gravity_ned
        phi, theta, psi = x0[9], x0[10], x0[11]
        e[E_Q:E_Q + 4] = euler_to_quat(phi, theta, psi)
        r = _rotation(e[E_Q:E_Q + 4])
        v_ned = r @ x0[0:3]
        for i in range(3):
            e[E_SNOW + 3 * i: E_SNOW + 3 * i + 2] = (x0[6 + i], v_ned[i])
        e[E_SDEL:E_SDEL + 9] = e[E_SNOW:E_SNOW + 9]
        e[E_RINGS:E_RINGS + self.heading_latency + 1] = psi
        e[E_OUT:E_OUT + 12] = x0

    # Read-outs for tests and reports (copies).
    @staticmethod
    def quaternion(e: np.ndarray) -> np.ndarray:
        """The attitude estimate (4,): (w, x, y, z), body FRD -> NED."""
        return e[E_Q:E_Q + 4].copy()

    @staticmethod
    def gyro_bias(e: np.ndarray) -> np.ndarray:
        """The gyro-bias estimate (3,) [rad/s], body FRD."""
        return e[E_BG:E_BG + 3].copy()

    @staticmethod
    def accel_bias(e: np.ndarray) -> np.ndarray:
        """The accelerometer-bias estimates per NED axis (3,) [m/s^2]."""
        return e[E_SNOW + 2:E_SNOW + 9:3].copy()


def euler_to_quat(phi: float, theta: float, psi: float) -> np.ndarray:
    """(w, x, y, z) of the body FRD -> NED rotation Rz(psi) Ry(theta) Rx(phi) (ZYX Euler [rad])."""
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cp * ct * cf + sp * st * sf, cp * ct * sf - sp * st * cf,
                     cp * st * cf + sp * ct * sf, sp * ct * cf - cp * st * sf])


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@njit(cache=True, nogil=True, inline="always")
def _wrap(a):
    """a [rad] wrapped to [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, nogil=True)
def _yaw(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True, nogil=True)
def _quat_left(q, aw, ax, ay, az):
    """q <- a (x) q, then normalised."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    nw = aw * w - ax * x - ay * y - az * z
    nx = aw * x + ax * w + ay * z - az * y
    ny = aw * y - ax * z + ay * w + az * x
    nz = aw * z + ax * y - ay * x + az * w
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[0], q[1], q[2], q[3] = nw / n, nx / n, ny / n, nz / n


@njit(cache=True, nogil=True)
def _quat_right(q, bw, bx, by, bz):
    """q <- q (x) b, then normalised."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    nw = w * bw - x * bx - y * by - z * bz
    nx = w * bx + x * bw + y * bz - z * by
    ny = w * by - x * bz + y * bw + z * bx
    nz = w * bz + x * by - y * bx + z * bw
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[0], q[1], q[2], q[3] = nw / n, nx / n, ny / n, nz / n


@njit(cache=True, nogil=True)
def _axis_predict(s, a, dt):
    """One control step of the per-axis model s = [p, v, b_a] with NED acceleration a [m/s^2]."""
    acc = a - s[2]
    s[0] += s[1] * dt + 0.5 * acc * dt * dt
    s[1] += acc * dt


@njit(cache=True, nogil=True)
def estimate(k, imu, pos, head, baro, new_pos, new_head, new_baro, e):
    """One control step k of the estimator; returns the estimate (12,), a view into ``e``.

    Args:
        imu: the IMU sample in force (6,): gyro [rad/s] then accelerometer specific force
            [m/s^2], both body FRD (held between samples, already delayed by the IMU latency).
        pos: the position sensor's last delivered sample: NED position (3,) [m], then NED
            velocity (3,) [m/s] if it measures one.
        head: the heading sensor's last sample (1,) [rad] (ZYX yaw).
        baro: the barometer's last sample (1,): NED down position [m] (minus the altitude).
        new_pos, new_head, new_baro: whether a new sample of that sensor arrived at step k.
        e: the estimator buffer (see the module docstring).
    """
    dt = e[E_DT]
    q = e[E_Q:E_Q + 4]
    bg = e[E_BG:E_BG + 3]
    na = int(e[E_NA])
    lh = int(e[E_LH])
    ring_psi = e[E_RINGS:E_RINGS + lh + 1]
    ring_a = e[E_RINGS + lh + 1:E_RINGS + lh + 1 + 3 * na]
    w, x, y, z = q[0], q[1], q[2], q[3]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r01 = 2.0 * (x * y - w * z)
    r02 = 2.0 * (x * z + w * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = 1.0 - 2.0 * (x * x + z * z)
    r12 = 2.0 * (y * z - w * x)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    fx, fy, fz = imu[3], imu[4], imu[5]
    if k > 0:
        # 1. Propagate from t_{k-1} to t_k with the newest IMU sample (MuJoCo's sensordata at
        #    step k is the reading at the start of the last physics step: explicit Euler).
        a_ned = e[E_ANED:E_ANED + 3]
        a_ned[0] = r00 * fx + r01 * fy + r02 * fz + e[E_GRAV]
        a_ned[1] = r10 * fx + r11 * fy + r12 * fz + e[E_GRAV + 1]
        a_ned[2] = r20 * fx + r21 * fy + r22 * fz + e[E_GRAV + 2]
        slot = (k - 1) % na
        for i in range(3):
            ring_a[3 * slot + i] = a_ned[i]
        for i in range(3):
            _axis_predict(e[E_SNOW + 3 * i:E_SNOW + 3 * i + 3], a_ned[i], dt)
            lat = int(e[E_AXES + 4 * i + 1])
            j = k - 1 - lat
            a_then = ring_a[3 * (j % na) + i] if j >= 0 else 0.0
            _axis_predict(e[E_SDEL + 3 * i:E_SDEL + 3 * i + 3], a_then, dt)
        # Attitude: gyro minus bias, plus the accelerometer's tilt correction.
        wx, wy, wz = imu[0] - bg[0], imu[1] - bg[1], imu[2] - bg[2]
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        g = math.sqrt(e[E_GRAV] ** 2 + e[E_GRAV + 1] ** 2 + e[E_GRAV + 2] ** 2)
        if fn > e[E_GLO] * g and fn < e[E_GHI] * g:
            vx, vy, vz = -fx / fn, -fy / fn, -fz / fn  # measured down direction, body
            # estimated down direction R^T e3 = (r20, r21, r22); error e_t = v_m x v_hat
            ex = vy * r22 - vz * r21
            ey = vz * r20 - vx * r22
            ez = vx * r21 - vy * r20
            kp, ki = e[E_KP], e[E_KI]
            wx += kp * ex
            wy += kp * ey
            wz += kp * ez
            bg[0] -= ki * ex * dt
            bg[1] -= ki * ey * dt
            bg[2] -= ki * ez * dt
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wn > 0.0:
            half = 0.5 * wn * dt
            s = math.sin(half) / wn
            _quat_right(q, math.cos(half), wx * s, wy * s, wz * s)
    # 2. Corrections by the samples that arrived at step k.
    c = e[E_C]
    yaw = _yaw(q)
    ring_psi[k % (lh + 1)] = yaw - c  # the yaw at t_k without the corrections so far
    headed = new_head and e[E_HAS_HEAD] > 0.0
    if headed:
        j = k - lh
        psi_then = ring_psi[j % (lh + 1)] + c if j >= 0 else ring_psi[0] + c
        err = _wrap(head[0] - psi_then)
        delta = e[E_HALPHA] * err
        _quat_left(q, math.cos(0.5 * delta), 0.0, 0.0, math.sin(0.5 * delta))
        e[E_C] = c + delta
        beta = e[E_HBETA] * err
        w, x, y, z = q[0], q[1], q[2], q[3]
        bg[0] -= beta * 2.0 * (x * z - w * y)
        bg[1] -= beta * 2.0 * (y * z + w * x)
        bg[2] -= beta * (1.0 - 2.0 * (x * x + y * y))
    for i in range(3):
        src = int(e[E_AXES + 4 * i + 2])
        if (src == 0 and new_pos) or (src == 1 and new_baro):
            nm = int(e[E_AXES + 4 * i + 3])
            sd = e[E_SDEL + 3 * i:E_SDEL + 3 * i + 3]
            sn = e[E_SNOW + 3 * i:E_SNOW + 3 * i + 3]
            kk = e[E_K + 6 * i:E_K + 6 * i + 6]
            fl = e[E_FL + 9 * i:E_FL + 9 * i + 9]
            zp = pos[i] if src == 0 else baro[0]
            yp = zp - sd[0]
            yv = pos[3 + i] - sd[1] if nm == 2 else 0.0
            d0 = kk[0] * yp + kk[1] * yv
            d1 = kk[2] * yp + kk[3] * yv
            d2 = kk[4] * yp + kk[5] * yv
            sd[0] += d0
            sd[1] += d1
            sd[2] += d2
            sn[0] += fl[0] * d0 + fl[1] * d1 + fl[2] * d2
            sn[1] += fl[3] * d0 + fl[4] * d1 + fl[5] * d2
            sn[2] += fl[6] * d0 + fl[7] * d1 + fl[8] * d2
    # 3. The estimate in the paper's frame.
    w, x, y, z = q[0], q[1], q[2], q[3]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r01 = 2.0 * (x * y - w * z)
    r02 = 2.0 * (x * z + w * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = 1.0 - 2.0 * (x * x + z * z)
    r12 = 2.0 * (y * z - w * x)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    out = e[E_OUT:E_OUT + 12]
    vn, ve, vd = e[E_SNOW + 1], e[E_SNOW + 4], e[E_SNOW + 7]
    out[0] = r00 * vn + r10 * ve + r20 * vd
    out[1] = r01 * vn + r11 * ve + r21 * vd
    out[2] = r02 * vn + r12 * ve + r22 * vd
    out[3] = imu[0] - bg[0]
    out[4] = imu[1] - bg[1]
    out[5] = imu[2] - bg[2]
    out[6] = e[E_SNOW]
    out[7] = e[E_SNOW + 3]
    out[8] = e[E_SNOW + 6]
    out[9] = math.atan2(r21, r22)
    out[10] = math.asin(max(-1.0, min(1.0, -r20)))
    # _yaw(q) is this same atan2 of the same two expressions: without a heading correction q has
    # not changed since, so the value is the one already computed.
    out[11] = math.atan2(r10, r00) if headed else yaw
    return out
