"""The settings of the sensing component (:mod:`quadsim.sensing.sensors`): the keys of a scenario's
``[sensors]`` table (:data:`KEYS`), :class:`SensorSettings` and its checks, the named presets
(:data:`PRESETS`; values and sources in docs/sensing.md), the scenario's settings
(:func:`sensor_settings`) and the scenario checker; :func:`whole_steps` and :func:`divisor` turn
latencies and rates into control steps (checked when the flight is built).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from quadsim.loop.components import checker, sensor_keys
from quadsim.errors import ConfigError, as_float
from quadsim.sensing.estimator import EstimatorGains


@dataclass(frozen=True)
class _Key:
    kind: str  # rate | latency | std | std3 | vec3 | flag | name | gain | positive
    unit: str
    help: str


#: Every key of the ``[sensors]`` table: kind, unit, meaning. Vectors (std3, vec3) take one
#: number for all three axes or a list of three (body FRD for the IMU, NED for position).
KEYS: dict[str, _Key] = {
    "imu_rate": _Key("rate", "Hz", "IMU sample rate (default: every control step)"),
    "imu_latency": _Key("latency", "s", "IMU latency"),
    "gyro_noise_density": _Key("std3", "rad/s/sqrt(Hz)", "gyro white-noise density"),
    "gyro_noise": _Key("std3", "rad/s", "gyro white noise, std per sample (instead of the density)"),
    "gyro_random_walk": _Key("std3", "rad/s^2/sqrt(Hz)", "gyro bias random walk"),
    "gyro_bias": _Key("vec3", "rad/s", "gyro bias at t = 0, body FRD"),
    "accel_noise_density": _Key("std3", "m/s^2/sqrt(Hz)", "accelerometer white-noise density"),
    "accel_noise": _Key("std3", "m/s^2", "accelerometer white noise, std per sample (instead of the density)"),
    "accel_random_walk": _Key("std3", "m/s^3/sqrt(Hz)", "accelerometer bias random walk"),
    "accel_bias": _Key("vec3", "m/s^2", "accelerometer bias at t = 0, body FRD"),
    "position_rate": _Key("rate", "Hz", "position sensor sample rate"),
    "position_latency": _Key("latency", "s", "position sensor latency"),
    "position_noise": _Key("std3", "m", "position noise, std per sample, NED"),
    "velocity": _Key("flag", "", "the position sensor also measures NED velocity"),
    "velocity_noise": _Key("std3", "m/s", "velocity noise, std per sample, NED"),
    "heading": _Key("flag", "", "a heading sensor corrects the yaw"),
    "heading_rate": _Key("rate", "Hz", "heading sensor sample rate"),
    "heading_latency": _Key("latency", "s", "heading sensor latency"),
    "heading_noise": _Key("std", "rad", "heading noise, std per sample"),
    "baro": _Key("flag", "", "a barometer is the height source"),
    "baro_rate": _Key("rate", "Hz", "barometer sample rate"),
    "baro_latency": _Key("latency", "s", "barometer latency"),
    "baro_noise": _Key("std", "m", "barometer height noise, std per sample"),
    "gyro_sensor": _Key("name", "", "name of the MJCF gyro sensor"),
    "accelerometer_sensor": _Key("name", "", "name of the MJCF accelerometer sensor"),
    "attitude_gain": _Key("gain", "rad/s", "estimator: accelerometer tilt correction k_P"),
    "gyro_bias_gain": _Key("gain", "rad/s^2", "estimator: gyro-bias adaptation k_I"),
    "heading_gain": _Key("gain", "rad/s", "estimator: heading correction"),
    "heading_bias_gain": _Key("gain", "1/s^2", "estimator: yaw-rate bias adaptation"),
    "acceleration_noise": _Key("positive", "m/s^2/sqrt(Hz)", "estimator: position filter's acceleration noise"),
    "accel_bias_noise": _Key("positive", "m/s^3/sqrt(Hz)", "estimator: position filter's bias random walk"),
    "compensate_latency": _Key("flag", "", "estimator: fuse delayed samples at the time they were taken"),
}

Vec3 = tuple[float, float, float]

#: [Hz] the slowest sample rate: a sensor sampled less than once in 100 s gives a flight of a few
#: minutes one sample or none, which is no sensor of this loop (and a rate of 1e-300 Hz made a
#: filter period of 1e300 s, whose matrix exponential overflows).
MIN_RATE = 0.01
#: [s] the longest latency: a sample 10 s old is not feedback (GNSS: ~0.1 s, the gnss preset
#: 0.12 s); each sensor's latency ring holds one row per control step of it.
MAX_LATENCY = 10.0


@dataclass(frozen=True)
class _Bound:
    """A key's physical range [lo, hi] (None: no bound that side) and why, for the message."""

    lo: float | None
    hi: float | None
    why: str


#: Ranges beyond the kind's sign check, each with its physical reason. Noises that enter the
#: position filter's Riccati equation (quadsim.sensing.estimator.kalman_gain) are bounded so that the
#: steady-state gain exists: its solver fails once the measurement and process noises are some
#: fifteen orders of magnitude apart (position_noise 1e10 m), and their squares overflow beyond
#: 1e154. Keys without a bound here (gyro noises and biases, gains, heading noise) cannot break
#: the build: an absurd one makes the flight diverge, which is a result.
BOUNDS: dict[str, _Bound] = {
    **{k: _Bound(MIN_RATE, None, "a sensor sampled less than once in 100 s is no sensor of a flight")
       for k in ("imu_rate", "position_rate", "heading_rate", "baro_rate")},
    **{k: _Bound(None, MAX_LATENCY, "a sample that old is not feedback; GNSS's is ~0.1 s")
       for k in ("imu_latency", "position_latency", "heading_latency", "baro_latency")},
    "position_noise": _Bound(None, 1e3, "a position noise above 1 km is not a position sensor; an "
                                        "uncorrected GNSS fix is ~1-5 m"),
    "baro_noise": _Bound(None, 1e3, "a height noise above 1 km (~100 hPa) is not a barometer; one is ~0.1 m"),
    "velocity_noise": _Bound(None, 1e2, "a velocity noise above 100 m/s is beyond any speed the vehicle "
                                        "flies; GNSS Doppler is ~0.1 m/s"),
    "accel_noise_density": _Bound(None, 10.0, "~1 g/sqrt(Hz), 2500 times an ADIS16448's 4e-3, is no "
                                              "accelerometer"),
    "accel_noise": _Bound(None, 1e3, "~100 g per sample, six times a MEMS accelerometer's +-16 g range, "
                                     "is no accelerometer"),
    "acceleration_noise": _Bound(1e-4, 1e2, "the filter's unmodelled acceleration lies between a navigation-"
                                            "grade accelerometer's noise (~2e-4) and 10 g/sqrt(Hz)"),
    "accel_bias_noise": _Bound(1e-6, 1e2, "the filter's bias random walk lies between a navigation-grade "
                                          "accelerometer's and 10 g/s/sqrt(Hz)"),
}


def _number(key: str, value: Any) -> float:
    unit = KEYS[key].unit
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"sensor setting {key} must be a number{f' [{unit}]' if unit else ''}, got {value!r}")
    value = as_float(value, f"sensor setting {key}")
    if not math.isfinite(value):
        raise ConfigError(f"sensor setting {key} must be a finite number [{unit}], got {value!r}")
    return value


def _bounded(key: str, value: Any, given: Any) -> Any:
    """``value`` (a float or a 3-tuple) if within :data:`BOUNDS`; ConfigError naming the key, the
    bound and its reason otherwise. ``given`` is the user's value, for the message."""
    bound = BOUNDS.get(key)
    if bound is None:
        return value
    unit = KEYS[key].unit
    for x in value if isinstance(value, tuple) else (value,):
        if bound.lo is not None and x < bound.lo:
            side, limit = ">=", bound.lo
        elif bound.hi is not None and x > bound.hi:
            side, limit = "<=", bound.hi
        else:
            continue
        raise ConfigError(f"sensor setting {key} must be {side} {limit:g} {unit} ({bound.why}), "
                          f"got {given!r}")
    return value


def _value(key: str, value: Any) -> Any:
    """A key's value in normal form (float, 3-tuple, bool, str or None); ConfigError (one line
    naming key and value) if it is not of the key's kind."""
    kind, unit = KEYS[key].kind, KEYS[key].unit
    if value is None and kind in ("rate", "std3"):
        return None  # rate: every control step; std3: not given (the density applies)
    if kind == "flag":
        if not isinstance(value, bool):
            raise ConfigError(f"sensor setting {key} must be true or false, got {value!r}")
        return value
    if kind == "name":
        if not isinstance(value, str) or not value:
            raise ConfigError(f"sensor setting {key} must be a sensor name, got {value!r}")
        return value
    if kind in ("std3", "vec3"):
        items = list(value) if isinstance(value, (list, tuple)) else [value] * 3
        if len(items) != 3:
            raise ConfigError(f"sensor setting {key} must be one number or a list of three [{unit}], got {value!r}")
        out = tuple(_number(key, v) for v in items)
        if kind == "std3" and min(out) < 0:
            raise ConfigError(f"sensor setting {key} must be >= 0 [{unit}], got {value!r}")
        return _bounded(key, out, value)
    x = _number(key, value)
    if kind == "rate" and x <= 0:
        raise ConfigError(f"sensor setting {key} must be a rate > 0 [Hz], got {value!r}")
    if kind == "positive" and x <= 0:
        raise ConfigError(f"sensor setting {key} must be > 0 [{unit}], got {value!r}")
    if kind in ("latency", "std", "gain") and x < 0:
        raise ConfigError(f"sensor setting {key} must be >= 0 [{unit}], got {value!r}")
    return _bounded(key, x, value)


@dataclass(frozen=True)
class SensorSettings:
    """The sensors and estimator of a flight (units in :data:`KEYS`); every value is checked at
    construction. The defaults are noise-free sensors on every control step with no latency,
    a heading sensor, no velocity measurement and no barometer, and the estimator's default
    gains (:class:`quadsim.sensing.estimator.EstimatorGains`)."""

    imu_rate: float | None = None
    imu_latency: float = 0.0
    gyro_noise_density: Vec3 = (0.0, 0.0, 0.0)
    gyro_noise: Vec3 | None = None
    gyro_random_walk: Vec3 = (0.0, 0.0, 0.0)
    gyro_bias: Vec3 = (0.0, 0.0, 0.0)
    accel_noise_density: Vec3 = (0.0, 0.0, 0.0)
    accel_noise: Vec3 | None = None
    accel_random_walk: Vec3 = (0.0, 0.0, 0.0)
    accel_bias: Vec3 = (0.0, 0.0, 0.0)
    position_rate: float | None = None
    position_latency: float = 0.0
    position_noise: Vec3 = (0.0, 0.0, 0.0)
    velocity: bool = False
    velocity_noise: Vec3 = (0.0, 0.0, 0.0)
    heading: bool = True
    heading_rate: float | None = None
    heading_latency: float = 0.0
    heading_noise: float = 0.0
    baro: bool = False
    baro_rate: float | None = None
    baro_latency: float = 0.0
    baro_noise: float = 0.0
    gyro_sensor: str = "gyro"
    accelerometer_sensor: str = "accelerometer"
    attitude_gain: float = EstimatorGains.attitude_gain
    gyro_bias_gain: float = EstimatorGains.gyro_bias_gain
    heading_gain: float = EstimatorGains.heading_gain
    heading_bias_gain: float = EstimatorGains.heading_bias_gain
    acceleration_noise: float = EstimatorGains.acceleration_noise
    accel_bias_noise: float = EstimatorGains.accel_bias_noise
    compensate_latency: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _value(f.name, getattr(self, f.name)))
        for sensor in ("gyro", "accel"):
            density = getattr(self, f"{sensor}_noise_density")
            if getattr(self, f"{sensor}_noise") is not None and any(density):
                raise ConfigError(f"sensor settings {sensor}_noise and {sensor}_noise_density are two ways to set "
                                  "the same noise: give one")

    def with_overrides(self, overrides: Mapping[str, Any]) -> SensorSettings:
        """A copy with ``overrides`` (key -> value) applied; ConfigError for an unknown key. A
        per-sample noise (gyro_noise, accel_noise) replaces the preset's density and vice versa."""
        unknown = [k for k in overrides if k not in KEYS]
        if unknown:
            raise ConfigError(f"unknown sensor setting {unknown[0]!r}; known: {', '.join(KEYS)}")
        values = dict(overrides)
        for sensor in ("gyro", "accel"):
            if f"{sensor}_noise" in values and f"{sensor}_noise_density" not in values:
                values[f"{sensor}_noise_density"] = 0.0
            if f"{sensor}_noise_density" in values and f"{sensor}_noise" not in values:
                values[f"{sensor}_noise"] = None
        return replace(self, **values)

    def gains(self) -> EstimatorGains:
        return EstimatorGains(self.attitude_gain, self.gyro_bias_gain, self.heading_gain, self.heading_bias_gain,
                              self.acceleration_noise, self.accel_bias_noise, self.compensate_latency)

    def check_rates(self, max_rate: float | None) -> None:
        """ConfigError if a sensor's rate is above ``max_rate`` [Hz] (the physics rate, when known)."""
        if max_rate is None:
            return
        for key in ("imu_rate", "position_rate", "heading_rate", "baro_rate"):
            rate = getattr(self, key)
            if rate is not None and rate > max_rate * (1 + 1e-9):
                raise ConfigError(f"sensor setting {key} = {rate:g} Hz is above the physics rate {max_rate:g} Hz")


#: Named presets (``ideal`` is None: no sensing component at all). Values and their sources are
#: in docs/sensing.md.
PRESETS: dict[str, SensorSettings | None] = {
    "ideal": None,
    # Indoor motion capture (OptiTrack/Vicon class) and an ADIS16448-class IMU at the control rate.
    "mocap": SensorSettings(
        gyro_noise_density=(3.394e-4,) * 3, gyro_random_walk=(3.8785e-5,) * 3,
        accel_noise_density=(4.0e-3,) * 3, accel_random_walk=(6.0e-3,) * 3,
        position_rate=200.0, position_latency=0.006, position_noise=(0.001,) * 3,
        heading_rate=200.0, heading_latency=0.006, heading_noise=0.005,
    ),
    # Outdoor: PX4 SITL's IMU at 250 Hz, a u-blox M8-class GNSS with velocity at 5 Hz and 120 ms,
    # a magnetometer-grade heading at 100 Hz and a barometer at 50 Hz as the height source.
    "gnss": SensorSettings(
        imu_rate=250.0,
        gyro_noise_density=(3.394e-4,) * 3, gyro_random_walk=(3.8785e-5,) * 3,
        accel_noise_density=(4.0e-3,) * 3, accel_random_walk=(6.0e-3,) * 3,
        position_rate=5.0, position_latency=0.12, position_noise=(1.0, 1.0, 1.5),
        velocity=True, velocity_noise=(0.1, 0.1, 0.15),
        heading_rate=100.0, heading_noise=0.02,
        baro=True, baro_rate=50.0, baro_noise=0.08,
        acceleration_noise=0.5, accel_bias_noise=0.05,
    ),
}


def sensor_settings(scenario) -> SensorSettings | None:
    """The sensor settings a scenario asks for (its preset, then its ``[sensors]`` keys), or None
    for ``ideal``. ConfigError for an unknown preset or key, a bad value, or keys given with the
    ideal preset (they would have no effect)."""
    name = scenario.sensors
    if name not in PRESETS:
        raise ConfigError(f"unknown sensors preset {name!r}; choose one of {', '.join(PRESETS)}")
    params = {k: v for k, v in scenario.sensor_params if k in KEYS}  # other components claim the rest
    base = PRESETS[name]
    if base is None:
        if params:
            key = min(params)
            raise ConfigError(f"sensor setting {key} has no effect with sensors = 'ideal' (the true state); "
                              f"choose a preset ({', '.join(k for k in PRESETS if k != 'ideal')}) to override")
        return None
    return base.with_overrides(params)


def whole_steps(key: str, seconds: float, dt: float) -> int:
    """A latency [s] as a whole number of control periods dt; ConfigError if it is not one."""
    n = round(seconds / dt)
    if not math.isclose(n * dt, seconds, rel_tol=1e-9, abs_tol=1e-12):
        raise ConfigError(f"sensor setting {key} = {seconds!r} s is not a whole number of control steps of {dt:g} s")
    return int(n)


def divisor(key: str, rate: float | None, dt: float) -> int:
    """Control steps per sample at ``rate`` [Hz] (None: 1); ConfigError unless the rate divides
    the control rate 1 / dt."""
    if rate is None:
        return 1
    control = 1.0 / dt
    if rate > control * (1 + 1e-9):
        raise ConfigError(f"sensor setting {key} = {rate:g} Hz is above the control rate {control:g} Hz "
                          "(sensors are sampled on control steps)")
    n = round(control / rate)
    if not math.isclose(n * rate, control, rel_tol=1e-9):
        raise ConfigError(f"sensor setting {key} = {rate:g} Hz does not divide the control rate {control:g} Hz")
    return int(n)


sensor_keys(*KEYS)


@checker
def _check(scenario) -> None:
    settings = sensor_settings(scenario)
    if settings is None:
        return
    if scenario.sensor_noise > 0:
        raise ConfigError(f"sensor_noise = {scenario.sensor_noise!r} and sensors = {scenario.sensors!r} are two "
                          "sensing models: give one (the preset has its own noise)")
    settings.check_rates(None if scenario.timestep is None else 1.0 / scenario.timestep)
