"""Sensors read from the MJCF and the estimator behind them, as one sensing component.

With ``sensors = "mocap"`` or ``"gnss"`` (scenario key, ``--sensors``, or ``preset`` in a
``[sensors]`` table) the controller no longer sees the true state: it sees the estimate of
:mod:`quadsim.sensing.estimator`, made from

* an **IMU**: MuJoCo's own ``gyro`` and ``accelerometer`` sensors of the vehicle file (looked up
  by name, ``gyro_sensor`` / ``accelerometer_sensor``), rotated from their site's frame into body
  FRD; per axis white noise (a density [unit/sqrt(Hz)], per-sample std = density sqrt(rate), or a
  per-sample std), a random-walk bias (density [unit/s/sqrt(Hz)], per-sample step
  density / sqrt(rate)) on top of a constant initial bias, a sample rate and a latency;
* a **position sensor** (motion capture or GNSS): NED position of the body origin [m], and, if
  ``velocity = true``, NED velocity [m/s] (GNSS Doppler); white noise per axis, rate, latency;
* a **heading sensor** (the motion-capture pose's yaw, or a compass): ZYX yaw [rad];
* a **barometer** (``baro = true``): NED down position [m] (minus the altitude); when present
  it is the height source of the estimator, as a barometer is PX4's by default.

Timing. Every sensor samples on control steps: a rate must divide the control rate, and is held
between samples (zero-order hold); a latency must be a whole number of control steps (a sample
taken at step j reaches the estimator at step j + L). MuJoCo computes ``sensordata`` at the start
of each physics step, so the IMU's reading at step k is of the state one physics step earlier:
the estimator integrates it over that step (explicit Euler), which is where it belongs. The
external sensors (position, heading, barometer) measure the true state x_k of the loop.

Record. Every position sample the estimator receives is logged (the step it was taken at and
its NED position, bias and noise included) in the component's buffer, sized for the flight;
nothing in the flight reads the log, so it changes no result. :func:`position_samples` reads it
after a flight (for :attr:`quadsim.loop.result.RolloutResult.position_samples` and the recording's
``world/sensors/position``).

Randomness. Every noise value is a standard normal drawn from the flight's generator
(``ctx.rng``) in blocks of :data:`NOISE_BLOCK` control steps (white and random-walk draws of each
sensor, in the order IMU, position, heading, barometer), refilled at events, so the same seed
gives the same bytes on the compiled and the generic loop.

Presets (:data:`PRESETS`; values and sources in docs/sensing.md): ``ideal`` builds nothing (the
true state, today's flights bit for bit); ``mocap`` is an indoor motion-capture setup, IMU at the
control rate; ``gnss`` is an outdoor GNSS + barometer + compass setup with a 250 Hz IMU. Every
key of :data:`KEYS` may be overridden in the ``[sensors]`` table; bad values are a one-line
:class:`~quadsim.errors.ConfigError` from the checker (values) or when the flight is built (what
needs the vehicle and the control period: sensor names, rates that must divide the control rate,
latencies that must be whole steps).

Code: this module has the sensor kernel (:func:`sense`), the component (:class:`Sensing`) and its
builder; the settings, presets and their checker are in :mod:`quadsim.sensing.settings` (their
names are importable from here as well).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

from quadsim.sensing import estimator
from quadsim.loop.components import BuildContext, builder
from quadsim.errors import ConfigError
from quadsim.sensing.estimator import AxisFilter, EstimatorLayout
from quadsim.frames import T_FLIP, mujoco_to_paper
from quadsim.loop.hooks import Component, FlightContext, Kernel
from quadsim.sensing.settings import (  # noqa: F401 - re-exported (and the checker registered)
    KEYS, PRESETS, SensorSettings, Vec3, _check, _Key, _number, _value, divisor, sensor_settings, whole_steps,
)
from quadsim.vehicle.model import is_descendant

#: Control steps of noise drawn at a time.
NOISE_BLOCK = 1024

# Group buffer (one per sensor, a slice of the component's buffer): divisor n, latency L
# [steps], dimension d, enabled flag; then white std (d), random-walk step std (d), bias state
# (d), last delivered sample (d), the latency ring ((L + 1) d), the noise block (NOISE_BLOCK 2d).
G_N, G_L, G_DIM, G_ON, G_DATA = 0, 1, 2, 3, 4

# Header of the component's buffer p.
P_GYRO, P_ACC = 0, 1  # sensordata addresses of the gyro and the accelerometer
P_RG, P_RA = 2, 11  # (3, 3) site frame -> body FRD of each, row-major
P_GROUPS = 20  # offsets of the groups imu, position, heading, baro (4), then their lengths (4)
P_EST, P_EST_LEN = 28, 29  # offset and length of the estimator buffer
P_TRUTH = 30  # scratch (6,): the true value a sensor measures
P_LOG, P_LOG_CAP, P_LOG_N = 36, 37, 38  # the position samples' log: offset, capacity [rows], rows written
P_HEADER = 39
#: Values per row of the position samples' log: the step j the sample was taken at, NED position (3,).
LOG_WIDTH = 4
IMU, POSITION, HEADING, BARO = range(4)
GROUP_NAMES = ("imu", "position", "heading", "baro")


def _group_size(dim: int, latency: int) -> int:
    return G_DATA + 4 * dim + (latency + 1) * dim + NOISE_BLOCK * 2 * dim


@njit(cache=True, nogil=True)
def sample(k, truth, g):
    """Step k of one sensor (group buffer g) measuring ``truth`` (d,): if k is a sample step,
    advance the bias random walk and store truth + bias + white noise in the latency ring; then
    deliver the sample taken at step k - L if that was a sample step. Returns whether a new
    sample was delivered (the held one is ``g``'s output slot either way)."""
    if g[G_ON] == 0.0:
        return False
    n, lat, d = int(g[G_N]), int(g[G_L]), int(g[G_DIM])
    sig, rw, bias, out = G_DATA, G_DATA + d, G_DATA + 2 * d, G_DATA + 3 * d
    ring = G_DATA + 4 * d
    noise = ring + (lat + 1) * d
    if k % n == 0:
        row = noise + (k % NOISE_BLOCK) * 2 * d
        slot = ring + (k % (lat + 1)) * d
        for i in range(d):
            g[bias + i] += g[rw + i] * g[row + d + i]
            g[slot + i] = truth[i] + g[bias + i] + g[sig + i] * g[row + i]
    j = k - lat
    if j < 0 or j % n != 0:
        return False
    slot = ring + (j % (lat + 1)) * d
    for i in range(d):
        g[out + i] = g[slot + i]
    return True


@njit(cache=True, nogil=True)
def _out(p, group):
    off = int(p[P_GROUPS + group])
    g = p[off:off + int(p[P_GROUPS + 4 + group])]
    d = int(g[G_DIM])
    return g, g[G_DATA + 3 * d:G_DATA + 4 * d]


@njit(cache=True, nogil=True)
def log_sample(j, pos, p):
    """Append the position sample taken at step j (NED position pos[0:3] [m]) to the log of p, if
    it has room (it is sized for the flight: one row per sample the flight can deliver)."""
    n = int(p[P_LOG_N])
    if n >= int(p[P_LOG_CAP]):
        return
    row = int(p[P_LOG]) + LOG_WIDTH * n
    p[row] = j
    for i in range(3):
        p[row + 1 + i] = pos[i]
    p[P_LOG_N] = n + 1


@njit(cache=True, nogil=True)
def sense(k, x, sd, p):
    """Sensing kernel: the sensors' samples at step k from the true state x (12,) (paper frame)
    and MuJoCo's sensordata sd, then the estimator's step; returns the estimate (12,), a view
    into p. Each position sample the estimator receives is also appended to p's log
    (:func:`log_sample`), which nothing in the flight reads."""
    t = p[P_TRUTH:P_TRUTH + 6]
    ga, aa = int(p[P_GYRO]), int(p[P_ACC])
    for i in range(3):
        t[i] = p[P_RG + 3 * i] * sd[ga] + p[P_RG + 3 * i + 1] * sd[ga + 1] + p[P_RG + 3 * i + 2] * sd[ga + 2]
        t[3 + i] = p[P_RA + 3 * i] * sd[aa] + p[P_RA + 3 * i + 1] * sd[aa + 1] + p[P_RA + 3 * i + 2] * sd[aa + 2]
    g, imu = _out(p, IMU)
    sample(k, t, g)
    # Position (NED) and velocity (NED, from the body velocity and the ZYX Euler angles). The
    # velocity is a truth only a sensor that measures one samples, and only at its sample steps:
    # the six sines and cosines are computed then alone (sample reads nothing else of t).
    g, pos = _out(p, POSITION)
    t[0], t[1], t[2] = x[6], x[7], x[8]
    if g[G_ON] != 0.0 and int(g[G_DIM]) > 3 and k % int(g[G_N]) == 0:
        cf, sf = math.cos(x[9]), math.sin(x[9])
        ct, st = math.cos(x[10]), math.sin(x[10])
        cp, sp = math.cos(x[11]), math.sin(x[11])
        u, v, w = x[0], x[1], x[2]
        t[3] = ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w
        t[4] = ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w
        t[5] = -st * u + sf * ct * v + cf * ct * w
    new_pos = sample(k, t, g)
    if new_pos:
        log_sample(k - int(g[G_L]), pos, p)
    g, head = _out(p, HEADING)
    new_head = sample(k, x[11:12], g)
    g, baro = _out(p, BARO)
    new_baro = sample(k, x[8:9], g)
    e0 = int(p[P_EST])
    e = p[e0:e0 + int(p[P_EST_LEN])]
    return estimator.estimate(k, imu, pos, head, baro, new_pos, new_head, new_baro, e)


# --------------------------------------------------------------------------------------------
# The component


def _sensor(model, body_id: int, name: str, key: str, kind) -> tuple[int, int]:
    """(sensor id, site id) of the MJCF sensor ``name`` of type ``kind`` on a site."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    what, article = ("gyro", "a") if kind == mujoco.mjtSensor.mjSENS_GYRO else ("accelerometer", "an")
    if i < 0:
        raise ConfigError(f"the vehicle model has no sensor named {name!r} (sensor setting {key}); "
                          f"add <{what} name=\"{name}\" site=\"...\"/> to its <sensor> block")
    if model.sensor_type[i] != kind or model.sensor_objtype[i] != mujoco.mjtObj.mjOBJ_SITE:
        raise ConfigError(f"sensor {name!r} of the vehicle model is not {article} {what} on a site "
                          f"(sensor setting {key})")
    site = int(model.sensor_objid[i])
    if not is_descendant(model, int(model.site_bodyid[site]), body_id):
        raise ConfigError(f"sensor {name!r} is on a site that does not move with the vehicle (sensor setting {key})")
    return int(i), site


class Sensing(Component):
    """IMU, position, heading and barometer models and the estimator, at the sensing hook.

    Args:
        settings: the sensors and the estimator's tuning.
        vehicle: the flown :class:`~quadsim.vehicle.model.Vehicle` (its MJCF sensors are looked up by
            name here, so a missing one is an error before the flight).
        dt: control period [s]; every rate must divide 1 / dt and every latency be a whole
            number of steps (ConfigError otherwise).
        steps: control steps of the flight, which size the log of position samples
            (:meth:`position_samples`; 0: no log).
    """

    hook = "sensing"

    def __init__(self, settings: SensorSettings, vehicle, dt: float, steps: int = 0):
        self.settings = s = settings
        self.dt = float(dt)
        model = vehicle.model
        self._gyro = _sensor(model, vehicle.body_id, s.gyro_sensor, "gyro_sensor", mujoco.mjtSensor.mjSENS_GYRO)
        self._acc = _sensor(model, vehicle.body_id, s.accelerometer_sensor, "accelerometer_sensor",
                            mujoco.mjtSensor.mjSENS_ACCELEROMETER)
        self.divisors = [divisor(f"{g}_rate", getattr(s, f"{g}_rate"), dt) for g in GROUP_NAMES]
        self.latencies = [whole_steps(f"{g}_latency", getattr(s, f"{g}_latency"), dt) for g in GROUP_NAMES]
        self.enabled = [True, True, s.heading, s.baro]
        self.dims = [6, 6 if s.velocity else 3, 1, 1]
        n_imu = self.divisors[IMU]
        rate = 1.0 / (n_imu * dt)
        white = [s.gyro_noise if s.gyro_noise is not None else tuple(d * math.sqrt(rate) for d in s.gyro_noise_density),
                 s.accel_noise if s.accel_noise is not None else tuple(d * math.sqrt(rate) for d in s.accel_noise_density)]
        #: Per-sample white-noise std of each sensor's channels (for tests and docs).
        self.sample_std = {
            "imu": np.array(white[0] + white[1]),
            "position": np.array(s.position_noise + (s.velocity_noise if s.velocity else ())),
            "heading": np.array([s.heading_noise]),
            "baro": np.array([s.baro_noise]),
        }
        step = math.sqrt(n_imu * dt)
        self._rw = {"imu": np.array(s.gyro_random_walk + s.accel_random_walk) * step}
        axes = []
        for i in range(3):
            from_baro = s.baro and i == 2
            g = BARO if from_baro else POSITION
            axes.append(AxisFilter(self.divisors[g], self.latencies[g], 1 if from_baro else 0,
                                   s.baro_noise if from_baro else s.position_noise[i],
                                   None if (from_baro or not s.velocity) else s.velocity_noise[i]))
        heading = (self.divisors[HEADING], self.latencies[HEADING]) if s.heading else None
        self.layout = EstimatorLayout(dt, tuple(axes), s.gains(), heading,
                                      accel_noise_density=float(np.mean(self.sample_std["imu"][3:]) / math.sqrt(rate)))
        sizes = [_group_size(d, lat) for d, lat in zip(self.dims, self.latencies)]
        self._offsets = [P_HEADER + sum(sizes[:i]) for i in range(4)]
        self._est = P_HEADER + sum(sizes)
        # One log row per position sample a flight of ``steps`` steps can deliver (taken at
        # j = 0, n, 2n, ... and received L steps later, before the last controlled step).
        self._log = self._est + self.layout.size
        log_rows = int(steps) // self.divisors[POSITION] + 1 if steps > 0 else 0
        self._p = np.zeros(self._log + LOG_WIDTH * log_rows)
        self._p[P_GROUPS:P_GROUPS + 4] = self._offsets
        self._p[P_GROUPS + 4:P_GROUPS + 8] = sizes
        self._p[P_EST], self._p[P_EST_LEN] = self._est, self.layout.size
        self._p[P_LOG], self._p[P_LOG_CAP] = self._log, log_rows
        self._rng: np.random.Generator | None = None
        self._next = 0

    def _group(self, i: int) -> np.ndarray:
        off = self._offsets[i]
        return self._p[off:off + int(self._p[P_GROUPS + 4 + i])]

    def _estimator(self) -> np.ndarray:
        return self._p[self._est:self._est + self.layout.size]

    def reset(self, ctx: FlightContext) -> None:
        model, data, v = ctx.model, ctx.data, ctx.vehicle
        s = self.settings
        # The loop restores the pristine model (the fault schedule) before it resets the plant, so
        # data (site frames, sensordata) is the reset state's on the model as built.
        body = data.xmat[v.body_id].reshape(3, 3)
        for (sensor, site), off in ((self._gyro, P_RG), (self._acc, P_RA)):
            r_body_site = body.T @ data.site_xmat[site].reshape(3, 3)
            self._p[off:off + 9] = (T_FLIP @ r_body_site).ravel()  # site frame -> body FRD
        self._p[P_GYRO] = model.sensor_adr[self._gyro[0]]
        self._p[P_ACC] = model.sensor_adr[self._acc[0]]
        x0 = mujoco_to_paper(data.qpos[v.qpos_adr:v.qpos_adr + 7], data.qvel[v.qvel_adr:v.qvel_adr + 6])
        # The ideal readings at t = 0 fill every latency ring (the sensors ran before the flight).
        sd = data.sensordata
        rg, ra = self._p[P_RG:P_RG + 9].reshape(3, 3), self._p[P_RA:P_RA + 9].reshape(3, 3)
        ga, aa = int(self._p[P_GYRO]), int(self._p[P_ACC])
        r_ned = estimator._rotation(estimator.euler_to_quat(*x0[9:12]))
        truths = [np.concatenate([rg @ sd[ga:ga + 3], ra @ sd[aa:aa + 3]]),
                  np.concatenate([x0[6:9], r_ned @ x0[0:3]])[: self.dims[POSITION]],
                  x0[11:12], x0[8:9]]
        biases = [np.array(s.gyro_bias + s.accel_bias), np.zeros(self.dims[POSITION]), np.zeros(1), np.zeros(1)]
        for i in range(4):
            g, d, lat = self._group(i), self.dims[i], self.latencies[i]
            g[:] = 0.0
            g[G_N], g[G_L], g[G_DIM], g[G_ON] = self.divisors[i], lat, d, 1.0 if self.enabled[i] else 0.0
            name = GROUP_NAMES[i]
            g[G_DATA:G_DATA + d] = self.sample_std[name]
            g[G_DATA + d:G_DATA + 2 * d] = self._rw.get(name, np.zeros(d))
            g[G_DATA + 2 * d:G_DATA + 3 * d] = biases[i]
            reading = truths[i] + biases[i]
            g[G_DATA + 3 * d:G_DATA + 4 * d] = reading
            g[G_DATA + 4 * d:G_DATA + 4 * d + (lat + 1) * d] = np.tile(reading, lat + 1)
        gravity_ned = T_FLIP @ model.opt.gravity
        self.layout.write(self._estimator(), x0, gravity_ned)
        self._p[P_LOG_N] = 0.0
        self._rng, self._next = ctx.rng, 0

    def next_change(self) -> float:
        return self._next * self.dt

    def update(self, t: float) -> None:
        k = round(t / self.dt)
        if k % NOISE_BLOCK == 0:
            for i in range(4):
                if self.enabled[i]:
                    d, lat = self.dims[i], self.latencies[i]
                    start = G_DATA + 4 * d + (lat + 1) * d
                    # Drawn straight into the block (``out=``): the same numbers as a new array
                    # of them, without allocating and copying 20 k floats at every refill.
                    self._rng.standard_normal(out=self._group(i)[start:start + NOISE_BLOCK * 2 * d])
        self._next = (k // NOISE_BLOCK + 1) * NOISE_BLOCK

    def kernel(self) -> Kernel:
        return Kernel("quadsim.sensing.sensors:sense", self._p)

    # Read-outs (copies), for tests and reports.
    def measurement(self, name: str) -> np.ndarray:
        """The last delivered sample of sensor ``name`` (imu, position, heading, baro): imu is
        gyro [rad/s] and accelerometer [m/s^2] in body FRD, position is NED [m] (and NED
        velocity [m/s]), heading the yaw [rad], baro the NED down position [m]."""
        i = GROUP_NAMES.index(name)
        g, d = self._group(i), self.dims[i]
        return g[G_DATA + 3 * d:G_DATA + 4 * d].copy()

    def estimate(self) -> np.ndarray:
        """The estimate (12,) of the last step sensed (paper frame): what this component gave the
        controller; between steps (a live viewer's ``on_step``) that of the step just flown."""
        e = self._estimator()
        return e[estimator.E_OUT:estimator.E_OUT + 12].copy()

    def position_samples(self, start: int = 0) -> np.ndarray:
        """(M, 4) the position sensor's samples the estimator received this flight, in order,
        from the ``start``-th on: the time each was taken t_j = j dt [s] (its arrival is L steps
        later), then its NED position [m] (bias and noise included); as many as the flight's
        ``steps`` allow."""
        n = int(self._p[P_LOG_N])
        start = min(max(int(start), 0), n)
        log = self._p[self._log:self._log + LOG_WIDTH * n].reshape(n, LOG_WIDTH)
        rows = log[start:].copy()
        rows[:, 0] *= self.dt  # a whole step j (exact as a float) times dt: bit for bit the loop's t_j
        return rows

    def records(self) -> dict:
        """``position_samples`` for the flight's result (:meth:`position_samples`)."""
        return {"position_samples": self.position_samples()}

    def sensor_bias(self, name: str) -> np.ndarray:
        """The true bias of sensor ``name`` now (the IMU's random walk included)."""
        i = GROUP_NAMES.index(name)
        g, d = self._group(i), self.dims[i]
        return g[G_DATA + 2 * d:G_DATA + 3 * d].copy()

    def gyro_bias_estimate(self) -> np.ndarray:
        """The estimator's gyro-bias estimate (3,) [rad/s], body FRD."""
        return EstimatorLayout.gyro_bias(self._estimator())

    def accel_bias_estimate(self) -> np.ndarray:
        """The estimator's accelerometer-bias estimates per NED axis (3,) [m/s^2]."""
        return EstimatorLayout.accel_bias(self._estimator())


def estimate_columns(result, state_columns) -> dict[str, np.ndarray]:
    """The per-step table's estimate columns ``est_<name>`` (N,) for each (name, paper-state index)
    of ``state_columns`` (``quadsim.report.export.STATE_COLUMNS``: x y z u v w phi theta psi p q r), from
    ``result.measured``; empty when the controller was given the true state (ideal sensing). The
    last row repeats the one before, as ``result.measured`` does."""
    measured = getattr(result, "measured", None)
    if measured is None or len(result.t) < 2 or np.array_equal(measured[:-1], result.x[:-1]):
        return {}
    return {f"est_{name}": np.asarray(measured[:, index], dtype=float) for name, index in state_columns}


@builder
def _build(ctx: BuildContext) -> list[Component]:
    settings = sensor_settings(ctx.scenario)
    if settings is None:
        return []
    settings.check_rates(1.0 / ctx.physics_dt)
    return [Sensing(settings, ctx.vehicle, ctx.dt, steps=int(round(ctx.scenario.duration / ctx.dt)))]


def position_samples(rollout) -> np.ndarray | None:
    """(M, 4) the position samples of a rollout's last flight (:meth:`Sensing.position_samples`:
    time taken [s], NED position [m]), for :attr:`quadsim.loop.result.RolloutResult.position_samples`;
    None when it flew without the sensing component (ideal sensing)."""
    for c in rollout.components:
        if isinstance(c, Sensing):
            return c.position_samples()
    return None
