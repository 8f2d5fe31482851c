"""The sensor models (quadsim.sensing.sensors) and their place in the loop.

* the measurement streams: noise statistics against the configured density / std (chi-square,
  fixed seed), bias random walk, sample-and-hold at the configured rate, latency in whole steps;
* the loop: ideal = today's flight bit for bit, the compiled loop = the generic loop bit for bit,
  same seed = same bytes, noise-free sensors = the truth (which checks every frame change from
  MuJoCo's site sensors to the paper's state), the metrics on the truth;
* the settings: every bad value is one ConfigError line, at the scenario or when the flight is
  built, and exit 2 from the CLI.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from quadsim.cli.app import main
from quadsim.errors import ConfigError
from quadsim.loop.hooks import FlightContext
from quadsim.plant.physics import Plant
from quadsim.scenario import Scenario, scenario_from_dict
from quadsim.sensing.sensors import NOISE_BLOCK, PRESETS, Sensing, SensorSettings, position_samples, sensor_settings
from quadsim.loop.rollout import Rollout
from quadsim.vehicle.model import load_vehicle

DT = 1e-3
NOISELESS = {k: 0.0 for k in ("gyro_noise_density", "gyro_random_walk", "accel_noise_density", "accel_random_walk",
                              "position_noise", "heading_noise", "position_latency", "heading_latency")}


def standalone(settings: SensorSettings, seed: int = 0):
    """A Sensing component reset on the X-pro at its hover keyframe (level, at rest, 2 m up)."""
    vehicle = load_vehicle()
    plant = Plant(vehicle)
    x0 = plant.reset().copy()
    comp = Sensing(settings, vehicle, DT)
    ctx = FlightContext(plant.model, plant.data, vehicle, DT, plant.dt, np.random.default_rng(seed))
    comp.bind(ctx)
    comp.reset(ctx)
    return comp, x0


def run(comp: Sensing, n: int, truth, record):
    """Steps 0..n-1: events when due, then the sensing hook on truth(k) (12,); record(k) after."""
    for k in range(n):
        t = k * DT
        if t >= comp.next_change():
            comp.update(t)
        comp.sense(k, t, truth(k))
        record(k)


# --------------------------------------------------------------------------- the streams


def chi2_two_sided(z: np.ndarray) -> float:
    """Two-sided p-value of sum(z^2) for z standard normal."""
    cdf = stats.chi2.cdf(float(np.sum(z * z)), z.size)
    return 2 * min(cdf, 1 - cdf)


def test_noise_matches_the_configured_density_and_std():
    gyro_density = np.array([1e-3, 2e-3, 4e-3])  # rad/s/sqrt(Hz)
    accel_std = np.array([0.02, 0.05, 0.1])  # m/s^2 per sample
    settings = SensorSettings(imu_rate=250.0, gyro_noise_density=tuple(gyro_density), accel_noise=tuple(accel_std),
                              position_rate=100.0, position_noise=(0.001, 0.002, 0.003), velocity=True,
                              velocity_noise=(0.1, 0.2, 0.3), heading_rate=50.0, heading_noise=0.01,
                              baro=True, baro_rate=20.0, baro_noise=0.1)
    comp, x0 = standalone(settings, seed=7)
    ideal = {name: comp.measurement(name) for name in ("imu", "position", "heading", "baro")}  # at reset
    expected = {  # per-sample std written out from the settings: density * sqrt(rate), or the std
        "imu": np.concatenate([gyro_density * math.sqrt(250.0), accel_std]),
        "position": np.array([0.001, 0.002, 0.003, 0.1, 0.2, 0.3]),
        "heading": np.array([0.01]), "baro": np.array([0.1]),
    }
    divisor = {"imu": 4, "position": 10, "heading": 20, "baro": 50}
    seen = {name: [] for name in expected}
    held = {name: [] for name in expected}

    def record(k):
        for name in expected:
            m = comp.measurement(name)
            (seen if k % divisor[name] == 0 else held)[name].append((k, m))

    n = 40_000
    run(comp, n, lambda k: x0, record)
    for name, std in expected.items():
        z = (np.array([m for _, m in seen[name]]) - ideal[name]) / std
        assert len(z) == n // divisor[name]
        assert chi2_two_sided(z) > 1e-3, name
        for j in range(z.shape[1]):  # every channel on its own, and white (lag-1 correlation)
            assert chi2_two_sided(z[:, j]) > 1e-3, (name, j)
            rho = np.corrcoef(z[:-1, j], z[1:, j])[0, 1]
            assert abs(rho) < 4 / math.sqrt(len(z)), (name, j, rho)
        # Zero-order hold: between samples the value is the last sample's.
        samples = dict(seen[name])
        for k, m in held[name][:500]:
            np.testing.assert_array_equal(m, samples[k - k % divisor[name]])


def test_imu_bias_is_a_random_walk_of_the_configured_density():
    walk = np.array([1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.04])  # gyro [rad/s^2/sqrt(Hz)], accel [m/s^3/sqrt(Hz)]
    start = np.array([0.01, -0.02, 0.03, 0.1, -0.2, 0.3])
    settings = SensorSettings(imu_rate=500.0, gyro_random_walk=tuple(walk[:3]), accel_random_walk=tuple(walk[3:]),
                              gyro_bias=tuple(start[:3]), accel_bias=tuple(start[3:]))
    comp, x0 = standalone(settings, seed=3)
    np.testing.assert_array_equal(comp.sensor_bias("imu"), start)
    biases = []
    run(comp, 20_000, lambda k: x0, lambda k: biases.append(comp.sensor_bias("imu")) if k % 2 == 0 else None)
    steps = np.diff(np.vstack([start, biases]), axis=0) / (walk * math.sqrt(1 / 500.0))
    assert chi2_two_sided(steps) > 1e-3
    # With no white noise, the measurement is the ideal reading plus exactly the bias.
    ideal = comp.measurement("imu") - comp.sensor_bias("imu")
    np.testing.assert_allclose(ideal[:3], 0.0, atol=1e-12)  # at rest the gyro reads 0
    np.testing.assert_allclose(ideal[3:], [0.0, 0.0, -9.81], atol=1e-12)  # specific force: up, FRD z down


def test_latency_delivers_the_sample_taken_L_steps_earlier():
    settings = SensorSettings(position_rate=100.0, position_latency=0.025)
    comp, x0 = standalone(settings)

    def truth(k):
        x = x0.copy()
        x[6] = 0.01 * k  # moving north 10 m/s
        return x

    got = []
    run(comp, 300, truth, lambda k: got.append(comp.measurement("position")[0]))
    for k, m in enumerate(got):
        if k < 25:
            assert m == x0[6]  # the line was full of the reading at t = 0
        else:
            j = k - 25
            assert m == pytest.approx(0.01 * (j - j % 10), abs=1e-12)


# --------------------------------------------------------------------------- the loop

FAULT_B = "invert:rotor=1,factor=0.5@1"


def test_ideal_is_todays_flight_bit_for_bit():
    base = Scenario(controller="mm-l1", faults=(FAULT_B,), duration=1.5)
    ideal = Scenario(controller="mm-l1", faults=(FAULT_B,), duration=1.5, sensors="ideal")
    table = scenario_from_dict({"controller": "mm-l1", "faults": [FAULT_B], "duration": 1.5,
                                "sensors": {"preset": "ideal"}})
    assert ideal.to_dict() == base.to_dict()  # campaign keys stay as they were
    a = Rollout(base).run()
    for sc in (ideal, table):
        ro = Rollout(sc)
        assert not any(isinstance(c, Sensing) for c in ro.components)
        b = ro.run()
        for name in ("x", "u", "thrust", "measured", "active_model", "costs"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.measured[:-1], a.x[:-1])  # the controller saw the truth


@pytest.mark.parametrize("preset,controller,faults", [
    ("mocap", "l1", ("loe:rotor=1,factor=0.5@0.5",)),
    ("gnss", "mm-l1", (FAULT_B,)),
])
def test_compiled_loop_is_the_generic_loop_bit_for_bit(preset, controller, faults):
    ro = Rollout(Scenario(controller=controller, faults=faults, duration=1.5, sensors=preset, seed=11))
    assert ro.loop_path() == ("compiled", "quadsim.controllers.kernels:adaptive_command + quadsim.sensing.sensors:sense, fused loop")
    a, b = ro.run(), ro.run(compiled=False)
    for name in ("x", "u", "thrust", "measured"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if controller == "mm-l1":
        np.testing.assert_array_equal(a.active_model, b.active_model)
    assert not np.array_equal(a.measured[:-1], a.x[:-1])  # the controller did fly on the estimate


def test_same_seed_same_bytes_and_another_seed_other_noise():
    def fly(seed):
        return Rollout(Scenario(controller="l1", duration=1.2, sensors="mocap", seed=seed)).run()

    a, b, c = fly(5), fly(5), fly(6)
    for name in ("x", "u", "measured"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert not np.array_equal(a.measured, c.measured)
    # The flight is longer than a noise block, so refills happened, and the estimate is close.
    assert len(a.t) > NOISE_BLOCK
    assert np.max(np.abs(a.measured[:-1, 6:9] - a.x[:-1, 6:9])) < 0.01


def test_noise_free_sensors_reproduce_the_truth_through_a_tilting_flight():
    """Every frame change (MuJoCo's site gyro and accelerometer, FLU -> FRD, NED gravity, the
    Euler angles) and the estimator's integration, on a flight that rolls, pitches and yaws hard:
    MM-L1 recovering from an inverted rotor. The accelerometer's tilt correction is off (in a
    drag-free plant the accelerometer reads thrust along body z whatever the attitude, so it pulls
    a tilted estimate toward level: docs/sensing.md), and so are the bias adaptations; what is
    left is the explicit-Euler integration of the IMU reading, which is one physics step old."""
    params = dict(NOISELESS, position_rate=1000.0, heading_rate=1000.0, attitude_gain=0.0, gyro_bias_gain=0.0,
                  heading_bias_gain=0.0)
    sc = Scenario(controller="mm-l1", faults=("invert:rotor=1,factor=0.5@0.3",), duration=1.5, sensors="mocap",
                  sensor_params=params)
    r = Rollout(sc).run()
    assert not r.diverged and np.max(np.abs(np.degrees(r.x[:, 9:11]))) > 10.0  # it did tilt
    x, m = r.x[:-1], r.measured[:-1]
    # The gyro, rotated from the imu site's frame to body FRD, reads the body rates of the state
    # one physics step earlier, exactly.
    np.testing.assert_allclose(m[1:, 3:6], x[:-1, 3:6], rtol=0, atol=1e-12)
    err = m - x
    assert np.max(np.abs(err[:, 9:12])) < 5e-3  # attitude [rad] over a 27 deg pitch, 48 deg yaw
    assert np.max(np.abs(err[:, 0:3])) < 1e-2  # body velocity [m/s]: the accelerometer, rotated
    assert np.max(np.abs(err[:, 6:9])) < 1e-9  # position [m]: a noise-free sensor every step


def test_metrics_stay_on_the_truth():
    from quadsim.analysis.metrics import summarise

    r = Rollout(Scenario(controller="l1", duration=1.2, sensors="gnss", seed=1)).run()
    s = summarise(r)
    assert s["final_position_error"] == pytest.approx(
        float(np.mean(r.position_error[r.t >= r.t[-1] - 2.0])), rel=1e-12)
    assert not np.array_equal(r.measured[:-1, 6:9], r.x[:-1, 6:9])


# --------------------------------------------------------------------------- the settings


def scenario(**params):
    preset = params.pop("preset", "mocap")
    extra = {k: params.pop(k) for k in ("timestep", "sensor_noise", "control_rate") if k in params}
    return Scenario(controller="lqr", duration=0.01, sensors=preset, sensor_params=params, **extra)


@pytest.mark.parametrize("params,needle", [
    ({"preset": "bogus"}, "unknown sensors preset 'bogus'"),
    ({"gyro_noise_density": -1e-3}, "gyro_noise_density must be >= 0"),
    ({"position_noise": [0.1, -0.1, 0.1]}, "position_noise must be >= 0"),
    ({"position_noise": [0.1, 0.1]}, "position_noise must be one number or a list of three"),
    ({"position_rate": 0}, "position_rate must be a rate > 0"),
    ({"imu_rate": math.nan}, "imu_rate must be a finite number"),
    ({"baro_noise": math.inf}, "baro_noise must be a finite number"),
    ({"heading_latency": -0.001}, "heading_latency must be >= 0"),
    ({"position_rate": 2000.0, "timestep": 0.001}, "above the physics rate 1000 Hz"),
    ({"velocity": 1}, "velocity must be true or false"),
    ({"gyro_noise": 0.01, "gyro_noise_density": 0.001}, "two ways to set the same noise"),
    ({"acceleration_noise": 0.0}, "acceleration_noise must be > 0"),
    ({"nonsense": 1.0}, "unknown sensor setting 'nonsense'"),
    ({"preset": "ideal", "gyro_noise": 0.1}, "has no effect with sensors = 'ideal'"),
    ({"sensor_noise": 0.01}, "two sensing models"),
])
def test_bad_settings_are_one_line_errors_at_the_scenario(params, needle):
    with pytest.raises(ConfigError, match=None) as info:
        scenario(**params)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("params,needle", [
    ({"position_rate": 2000.0}, "above the physics rate 1000 Hz"),
    ({"position_rate": 1000.0, "control_rate": 500.0}, "above the control rate 500 Hz"),
    ({"position_rate": 300.0}, "does not divide the control rate 1000 Hz"),
    ({"position_latency": 0.0015}, "position_latency = 0.0015 s is not a whole number of control steps"),
    ({"imu_latency": 1e-4}, "imu_latency"),
    ({"gyro_sensor": "rate_gyro"}, "no sensor named 'rate_gyro'"),
    ({"accelerometer_sensor": "gyro"}, "sensor 'gyro' of the vehicle model is not an accelerometer"),
])
def test_settings_that_need_the_vehicle_or_the_control_rate_fail_when_the_flight_is_built(params, needle):
    sc = scenario(**params)  # values fine on their own
    with pytest.raises(ConfigError) as info:
        Rollout(sc)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


HUGE = 10**400  # a TOML integer no float can hold


@pytest.mark.parametrize("params,needle", [
    # Each of these once crashed the build (LinAlgError, OverflowError, ValueError, MemoryError).
    ({"position_noise": 1e10}, "position_noise must be <= 1000 m (a position noise above 1 km"),
    ({"position_noise": [0.1, 0.1, 1e160]}, "position_noise must be <= 1000 m"),
    ({"preset": "gnss", "velocity_noise": 1e160}, "velocity_noise must be <= 100 m/s"),
    ({"preset": "gnss", "baro_noise": 1e10}, "baro_noise must be <= 1000 m"),
    ({"accel_noise_density": 1e100}, "accel_noise_density must be <= 10 m/s^2/sqrt(Hz)"),
    ({"accel_noise": 1e160}, "accel_noise must be <= 1000 m/s^2"),
    ({"acceleration_noise": 1e300}, "acceleration_noise must be <= 100 m/s^2/sqrt(Hz)"),
    ({"accel_bias_noise": 1e-100}, "accel_bias_noise must be >= 1e-06 m/s^3/sqrt(Hz)"),
    ({"preset": "gnss", "baro_rate": 1e-300}, "baro_rate must be >= 0.01 Hz"),
    ({"position_rate": 1e-300}, "position_rate must be >= 0.01 Hz"),
    ({"imu_rate": 1e-10}, "imu_rate must be >= 0.01 Hz"),
    ({"position_latency": 1e300}, "position_latency must be <= 10 s"),
    ({"heading_latency": 1e10}, "heading_latency must be <= 10 s"),
    ({"position_rate": HUGE}, "position_rate must be a finite number, got an integer beyond a float's range"),
    ({"gyro_bias": [0, 0, HUGE]}, "gyro_bias must be a finite number, got an integer beyond"),
    ({"heading_gain": HUGE}, "heading_gain must be a finite number, got an integer beyond"),
])
def test_extreme_values_are_refused_at_the_scenario_naming_the_bound(params, needle):
    with pytest.raises(ConfigError) as info:
        scenario(**params)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("preset", ["mocap", "gnss"])
def test_every_bound_itself_builds_the_sensors(preset):
    """The bounds are not crash values themselves: each key at its limit, the others as the
    preset has them, builds the component (the filter's gains solve) at the control rate."""
    from quadsim.sensing.settings import BOUNDS

    vehicle = load_vehicle()
    for key, bound in BOUNDS.items():
        for limit in (bound.lo, bound.hi):
            if limit is None:
                continue
            settings = PRESETS[preset].with_overrides({key: limit})
            comp = Sensing(settings, vehicle, DT, steps=10)
            assert all(np.all(np.isfinite(k)) for k in comp.layout.gains_k), (key, limit)


@pytest.mark.parametrize("failure", ["raises", "nan"])
def test_a_riccati_failure_is_one_config_error_naming_the_noises(monkeypatch, failure):
    """Within the bounds, some combinations are still too ill-conditioned for the Riccati solver
    (measured: a 1 km position noise, 20 m/s^2/sqrt(Hz) acceleration noise and 1e-6 bias noise at
    5 Hz with a 250 Hz control rate, on this machine's LAPACK). Whatever the solver does then,
    raise or return NaN, the flight is refused before it flies with one line."""
    from quadsim.sensing import estimator

    def broken(*args):
        if failure == "raises":
            raise np.linalg.LinAlgError("Failed to find a finite solution.")
        return np.full((3, 2), np.nan)

    monkeypatch.setattr(estimator, "kalman_gain", broken)
    with pytest.raises(ConfigError) as info:
        Rollout(scenario(position_noise=1e3))
    text = str(info.value)
    assert "\n" not in text
    assert "north position filter has no steady-state Kalman gain" in text and "position noise 1000 m" in text


@pytest.mark.parametrize("toml,needle", [
    ('[sensors]\npreset = "mocap"\nposition_noise = 1e10\n', "position_noise must be <= 1000 m"),
    ('[sensors]\npreset = "mocap"\nacceleration_noise = 1e300\n', "acceleration_noise must be <= 100"),
    ('[sensors]\npreset = "gnss"\nbaro_rate = 1e-300\n', "baro_rate must be >= 0.01 Hz"),
    ('[sensors]\npreset = "mocap"\nposition_rate = 1e-300\n', "position_rate must be >= 0.01 Hz"),
    ('[sensors]\npreset = "mocap"\nimu_latency = 1' + "0" * 320 + "\n", "imu_latency must be a finite number"),
])
def test_cli_refuses_extreme_sensor_values_with_exit_2(tmp_path, capsys, toml, needle):
    path = tmp_path / "s.toml"
    path.write_text(toml)
    assert main(["run", str(path), "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_cli_refuses_a_bad_preset_with_exit_2(capsys):
    assert main(["run", "--sensors", "radar", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "unknown sensors preset 'radar'" in err and len(err.strip().splitlines()) == 1


def test_presets_resolve_and_tables_override():
    assert PRESETS["ideal"] is None
    assert sensor_settings(scenario(preset="ideal")) is None
    gnss = sensor_settings(scenario(preset="gnss", position_noise=[2.0, 2.0, 3.0], gyro_noise=0.01))
    assert gnss.position_noise == (2.0, 2.0, 3.0) and gnss.baro and gnss.velocity
    assert gnss.gyro_noise == (0.01,) * 3 and gnss.gyro_noise_density == (0.0,) * 3  # the std replaces the density
    sc = scenario_from_dict({"controller": "lqr", "sensors": {"preset": "mocap", "position_rate": 100}})
    assert sc.sensors == "mocap" and sensor_settings(sc).position_rate == 100.0


def test_rerun_draws_the_estimate_beside_the_truth_only_when_they_differ(tmp_path):
    from quadsim.viz.replay import read_recording
    from quadsim.viz.log import save_rrd

    found = {}
    for preset in ("ideal", "mocap"):
        ro = Rollout(Scenario(controller="lqr", duration=0.3, sensors=preset))
        path = save_rrd(ro.run(), ro.vehicle, tmp_path / f"{preset}.rrd")
        found[preset] = read_recording(path)["entities"]
    assert "/world/trajectory" in found["ideal"] and "/world/estimate" not in found["ideal"]
    est = found["mocap"]["/world/estimate"]
    assert est["static"] and "LineStrips3D" in est["archetypes"]


def test_estimate_columns_for_the_per_step_table():
    from quadsim.report.export import STATE_COLUMNS
    from quadsim.sensing.sensors import estimate_columns

    ideal = Rollout(Scenario(controller="lqr", duration=0.1)).run()
    assert estimate_columns(ideal, STATE_COLUMNS) == {}
    r = Rollout(Scenario(controller="lqr", duration=0.1, sensors="gnss")).run()
    cols = estimate_columns(r, STATE_COLUMNS)
    assert list(cols) == [f"est_{n}" for n in ("x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r")]
    np.testing.assert_array_equal(cols["est_z"], r.measured[:, 8])  # NED down [m]
    np.testing.assert_array_equal(cols["est_p"], r.measured[:, 3])  # body FRD roll rate [rad/s]


# --------------------------------------------------------------------------- the samples' record


@pytest.mark.parametrize("compiled", [None, False])
def test_position_samples_are_the_truth_at_their_rate_and_latency(compiled):
    """A noise-free position sensor at 100 Hz with a 20 ms latency, on a climb: the log holds the
    samples the estimator received, taken at t_j = j dt with j = 0, 10, 20, ... up to the last one
    that arrived (j + 20 < 500 control steps), each exactly the true position at t_j; on both loops."""
    params = dict(NOISELESS, position_rate=100.0, position_latency=0.02)
    ro = Rollout(Scenario(controller="lqr", duration=0.5, climb_start=0.0, climb_time=0.5, sensors="mocap",
                          sensor_params=params))
    r = ro.run(compiled=compiled)
    samples = position_samples(ro)
    j = np.arange(0, 500 - 20, 10)
    assert samples.shape == (len(j), 4) == (48, 4)
    assert samples[:, 0].tobytes() == r.t[j].tobytes()  # times taken, as the loop's t_k
    np.testing.assert_array_equal(samples[:, 1:], r.x[j, 6:9])  # -0.0 + 0.0 = 0.0: equal, not the same bytes
    assert samples[-1, 3] < samples[0, 3] - 1e-3  # it climbed (NED down decreased)


def test_the_samples_log_changes_nothing_and_fills_only_as_sized():
    """The same sensor with and without a log (steps = 0) gives the same estimates and
    measurements bit for bit; a log sized for fewer steps than flown keeps the first samples."""
    settings = SensorSettings(position_rate=200.0, position_latency=0.005, position_noise=(0.01,) * 3)
    plain, x0 = standalone(settings, seed=3)
    ctx = plain._ctx
    logged = Sensing(settings, ctx.vehicle, DT, steps=100)
    logged.bind(ctx)  # the same plant data, its own generator of the same seed
    rng = np.random.default_rng(3)
    logged.reset(FlightContext(ctx.model, ctx.data, ctx.vehicle, DT, ctx.physics_dt, rng))
    out = {}
    for name, comp in (("plain", plain), ("logged", logged)):
        rows = []
        for k in range(300):
            if k * DT >= comp.next_change():
                comp.update(k * DT)
            x = x0.copy()
            x[6] = 0.002 * k  # moving north 2 m/s
            rows.append(np.concatenate([comp.sense(k, k * DT, x), comp.measurement("position")]))
        out[name] = np.array(rows)
    assert out["plain"].tobytes() == out["logged"].tobytes()
    assert plain.position_samples().shape == (0, 4)
    got = logged.position_samples()
    assert got.shape == (100 // 5 + 1, 4)  # room for 100 steps' samples, no more
    j = np.arange(len(got)) * 5
    assert got[:, 0].tobytes() == (j * DT).tobytes()
    assert 0.003 < np.std(got[:, 1] - 0.002 * j) < 0.03  # the truth at t_j plus the noise (0.01 m)


def test_ideal_flights_have_no_position_samples():
    ro = Rollout(Scenario(controller="lqr", duration=0.05))
    ro.run()
    assert position_samples(ro) is None
