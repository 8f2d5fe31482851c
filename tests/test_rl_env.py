"""The dm_control environment: dm_env conventions, faults in the physics, determinism."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest

from quadsim import frames
from quadsim.errors import ConfigError, SpecError
from quadsim.rl.env import make_env

DT = 0.01  # [s] control timestep used below


def hover_command(env) -> np.ndarray:
    return np.asarray(env.physics.vehicle.params.hover_command(), dtype=float)


def test_specs_match_observations_and_ctrlrange():
    env = make_env(random=0, time_limit=0.05, control_timestep=DT)
    obs_spec = env.observation_spec()
    first = env.reset()
    assert set(first.observation) == set(obs_spec) == {"state", "reference"}
    ts = first
    observations = [first.observation]
    while not ts.last():
        ts = env.step(hover_command(env))
        observations.append(ts.observation)
    for obs in observations:
        for name, spec in obs_spec.items():
            spec.validate(obs[name])  # raises on a shape or dtype mismatch
            assert obs[name].shape == spec.shape and obs[name].dtype == spec.dtype, name

    u_max = 14.8**2
    bi = env.action_spec()
    assert bi.shape == (4,) and bi.dtype == np.float64
    np.testing.assert_allclose(bi.minimum, [-u_max] * 4)
    np.testing.assert_allclose(bi.maximum, [u_max] * 4)
    bi.validate(hover_command(env))
    uni = make_env(rotor_direction="unidirectional", random=0).action_spec()
    np.testing.assert_allclose(uni.minimum, [0.0] * 4)
    np.testing.assert_allclose(uni.maximum, [u_max] * 4)
    with pytest.raises(ValueError):
        uni.validate(np.array([-1.0, 50.0, 50.0, 50.0]))


def test_step_types_reward_and_discount():
    env = make_env(random=1, time_limit=0.05, control_timestep=DT)
    first = env.reset()
    assert first.step_type == dm_env.StepType.FIRST and first.reward is None and first.discount is None
    types = []
    for _ in range(5):
        ts = env.step(hover_command(env))
        types.append(ts.step_type)
        x, r = ts.observation["state"], ts.observation["reference"]
        assert ts.reward == pytest.approx(-np.linalg.norm(x[frames.POSITION] - r[0:3]), abs=1e-12)
    assert types == [dm_env.StepType.MID] * 4 + [dm_env.StepType.LAST]
    assert ts.discount == 1.0  # the time limit is a truncation, not a terminal state
    assert env.step(hover_command(env)).step_type == dm_env.StepType.FIRST  # stepping after LAST resets


def test_lost_flight_terminates_with_zero_discount():
    env = make_env(random=0, time_limit=5.0, control_timestep=DT, initial_offset=0.0)
    env.reset()
    steps = 0
    ts = env.step(np.zeros(4))  # motors off: free fall from 2 m onto the floor
    while not ts.last():
        ts = env.step(np.zeros(4))
        steps += 1
    assert ts.discount == 0.0
    assert env.physics.data.time < 5.0 - DT  # ended by the loss, not by the time limit


def test_inversion_fault_changes_acceleration_as_eq6_says():
    """Rotor 1 inverted (factor 1) under the hover command: thrust drops by 2 k_f u_h, so the
    body accelerates down at g/2, and the front rotor's moment change 2 k_f u_h l pitches the
    nose down at 2 k_f u_h l / I_yy (FRD: Q decreases). Before the onset nothing moves."""
    onset = 0.045  # between agent steps: the fault acts from the physics step starting at 0.045 s
    faulty = make_env(faults=["invert:rotor=1@0.045"], random=0, initial_offset=0.0, control_timestep=DT)
    nominal = make_env(random=0, initial_offset=0.0, control_timestep=DT)
    u = hover_command(faulty)
    p = faulty.physics.vehicle.params
    k_f, arm, i_yy, g = p.thrust_coefficients[0], p.arm_lengths[0], p.inertia[1, 1], p.gravity
    obs_f = [faulty.reset().observation["state"]]
    obs_n = [nominal.reset().observation["state"]]
    for _ in range(6):
        obs_f.append(faulty.step(u).observation["state"])
        obs_n.append(nominal.step(u).observation["state"])
    n_before = int(np.floor(onset / DT))  # the last observation before the onset
    for k in range(n_before + 1):
        np.testing.assert_array_equal(obs_f[k], obs_n[k])  # identical until the onset
    # Within the agent step that holds the onset, the fault acts from the onset's physics step on:
    assert obs_f[n_before + 1][frames.W] != obs_n[n_before + 1][frames.W]
    # Over the next agent step, faulty throughout:
    dw = obs_f[n_before + 2][frames.W] - obs_f[n_before + 1][frames.W]
    dq = obs_f[n_before + 2][frames.Q] - obs_f[n_before + 1][frames.Q]
    assert dw / DT == pytest.approx(g / 2, rel=1e-3)  # W is body-down velocity: falling
    assert dq / DT == pytest.approx(-2 * k_f * u[0] * arm / i_yy, rel=1e-3)
    assert abs(obs_n[-1][frames.W]) < 1e-9 and abs(obs_n[-1][frames.Q]) < 1e-9  # nominal hover stays put


def test_same_seed_same_episode():
    def episode(env, actions):
        out = [env.reset().observation["state"]]
        for a in actions:
            out.append(env.step(a).observation["state"])
        return np.array(out)

    gen = np.random.default_rng(0)
    base = np.full(4, 52.5)
    actions = [base + gen.uniform(-5, 5, 4) for _ in range(30)]
    specs = ["loe:rotor=2,factor=0.3@0.1", "stuck:rotor=4@0.2"]
    a = make_env(faults=specs, random=7, control_timestep=DT)
    b = make_env(faults=specs, random=7, control_timestep=DT)
    first = episode(a, actions)
    np.testing.assert_array_equal(first, episode(b, actions))
    other = episode(make_env(faults=specs, random=8, control_timestep=DT), actions)
    assert not np.array_equal(first[0], other[0])  # another seed, another initial offset


def test_reset_restores_the_unfaulted_model():
    """A second episode replays the first exactly: the schedule's edits of the shared MjModel
    (gear, stuck command) are undone by reset, not carried over."""
    specs = ["invert:rotor=1,factor=0.5@0.1", "stuck:rotor=4@0.2"]
    env = make_env(faults=specs, random=0, initial_offset=0.0, control_timestep=DT)
    gear0 = env.physics.model.actuator_gear.copy()
    u = np.full(4, 52.5)

    def episode():
        out = [env.reset().observation["state"]]
        for k in range(40):
            out.append(env.step(u + k).observation["state"])
        return np.array(out)

    first = episode()
    assert not np.array_equal(env.physics.model.actuator_gear, gear0)  # the fault is in force
    np.testing.assert_array_equal(first, episode())
    env.reset()
    np.testing.assert_array_equal(env.physics.model.actuator_gear, gear0)


def test_malformed_fault_is_a_spec_error():
    with pytest.raises(SpecError, match="rotor"):
        make_env(faults=["invert:rotor=7@1"])


def test_the_environment_ends_an_episode_by_the_loops_own_divergence_test():
    """Upside down (tilt > 90 deg) is a lost flight for the loop (quadsim.loop.rollout.divergence_code),
    and the environment ends the episode on the same test, with discount 0."""
    from quadsim.rl.env import make_env
    from quadsim.loop.rollout import DIVERGENCE_REASONS, divergence_code

    env = make_env(time_limit=2.0, random=0)
    env.reset()
    assert not env.step(np.full(4, 52.5)).last()
    physics, task = env.physics, env.task
    q = task._vehicle.qpos_adr
    physics.data.qpos[q + 3 : q + 7] = [0.0, 1.0, 0.0, 0.0]  # half a turn about x: upside down
    x = physics.paper_state()
    code = divergence_code(x, task.reference(physics), physics.data.warning.number,
                           task._warnings_at_reset, 0)
    assert DIVERGENCE_REASONS[code] == "tilt > 90 deg"
    step = env.step(np.full(4, 52.5))
    assert step.last() and step.discount == 0.0


# ------------------------------------------------------------------ the plant components


H = 0.001  # [s] the X-pro's physics step
N_SUB = int(round(DT / H))  # physics steps per agent step


def flown(env, actions):
    """Reset, then one env step per action: the observations (len(actions) + 1 rows each, by
    key) and the rotor thrusts [N] MuJoCo applied over the last physics step of each agent step."""
    ts = env.reset()
    obs = {k: [v] for k, v in ts.observation.items()}
    thrust = []
    for a in actions:
        ts = env.step(a)
        for k, v in ts.observation.items():
            obs[k].append(v)
        thrust.append(env.physics.rotor_thrusts().copy())
    return {k: np.array(v) for k, v in obs.items()}, np.array(thrust)


def loop_flight(monkeypatch, actions, faults=(), **scenario_keys):
    """quadsim.loop.rollout.Rollout at the physics rate with an open-loop controller that sends action K
    over physics steps [K N_SUB, (K + 1) N_SUB): the loop's own flight of the same commands."""
    from quadsim.controllers.base import _REGISTRY, Controller
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    class OpenLoop(Controller):
        def reset(self, x0):
            pass

        def compute(self, t, x, r):
            return np.array(actions[min(int(round(t / H)) // N_SUB, len(actions) - 1)], dtype=float)

    monkeypatch.setitem(_REGISTRY, "test-open-loop", OpenLoop)
    scenario = Scenario(controller="test-open-loop", faults=tuple(faults), duration=len(actions) * DT,
                        control_rate=1.0 / H, **scenario_keys)
    return Rollout(scenario).run()


def random_actions(n, seed=0):
    gen = np.random.default_rng(seed)
    return [np.full(4, 52.5) + gen.uniform(-5, 5, 4) for _ in range(n)]


def test_the_default_environment_builds_no_plant_component():
    for env in (make_env(random=0), make_env(random=0, plant="paper")):
        assert env.task.components == [env.task.schedule]  # the fault schedule alone, no plant component
    actions = random_actions(10)
    a, _ = flown(make_env(random=4, control_timestep=DT), actions)
    b, _ = flown(make_env(random=4, control_timestep=DT, plant="paper"), actions)
    np.testing.assert_array_equal(a["state"], b["state"])  # the paper preset is today's plant


def test_motor_lag_follows_the_closed_form_after_a_step_in_the_action():
    """Motor law (quadsim/plant/motor.py): s(t) = v + (s0 - v) e^(-t/tau), tau_up while |s| grows toward
    |v|, tau_down while it falls; thrust k_f s|s| over each physics step from s at its end. After
    a step in the action at an agent step, the thrust at the end of each later agent step is that
    closed form at m agent periods, to rounding; without the motor it jumps at once."""
    tau_up, tau_down = 0.03, 0.06
    env = make_env(random=0, initial_offset=0.0, control_timestep=DT,
                   plant_params={"motor_tau_up": tau_up, "motor_tau_down": tau_down})
    ideal = make_env(random=0, initial_offset=0.0, control_timestep=DT)
    p = env.physics.vehicle.params
    k_f, u_h = np.asarray(p.thrust_coefficients, dtype=float), hover_command(env)
    stepped = u_h * np.array([1.5, 0.6, 1.0, 1.0])  # rotor 1 spins up, rotor 2 down
    actions = [u_h] * 3 + [stepped] * 6
    _, thrust = flown(env, actions)
    _, thrust_ideal = flown(ideal, actions)
    # At trim the motor is the ideal plant.
    np.testing.assert_allclose(thrust[:3], np.tile(k_f * u_h, (3, 1)), rtol=1e-14)
    np.testing.assert_allclose(thrust_ideal[3:], np.tile(k_f * stepped, (6, 1)), rtol=1e-14)
    s0, v = np.sqrt(u_h), np.sqrt(stepped)
    tau = np.array([tau_up, tau_down, tau_up, tau_down])
    for m in range(1, 7):
        s = v + (s0 - v) * np.exp(-m * DT / tau)
        np.testing.assert_allclose(thrust[2 + m], k_f * s * np.abs(s), rtol=1e-12, atol=1e-12)
    assert thrust[3, 0] < 0.5 * (k_f[0] * stepped[0] + k_f[0] * u_h[0])  # less than half-way after 10 ms
    motor = next(c for c in env.task.components if c.hook == "actuator")
    s6 = v + (s0 - v) * np.exp(-6 * DT / tau)
    np.testing.assert_allclose(motor.state(), s6, rtol=1e-12)


@pytest.mark.parametrize("keys, faults", [
    ({}, ("invert:rotor=1,factor=0.5@0.0125", "stuck:rotor=2@0.02")),  # the paper's plant
    ({"plant": "realistic"}, ()),
    ({"plant_params": {"density": 1.204, "rotor_drag": 0.138}},
     ("wind:vx=3,vy=-2@0", "gust:intensity=7.7@0.05")),
    ({"sensors": "mocap", "seed": 3}, ()),
    ({"sensors": "gnss", "plant": "realistic", "plant_params": {"rotor_drag": 0.138}, "seed": 5},
     ("wind:vx=3,vy=-2,ramp=0.05@0.013", "invert:rotor=1,factor=0.5@0.045", "stuck:rotor=3@0.07")),
], ids=["paper+faults", "realistic", "air+wind+gust", "mocap", "gnss+realistic+faults-between-agent-steps"])
def test_the_environment_flies_the_loops_plant_bit_for_bit(monkeypatch, keys, faults):
    """The env and quadsim.loop.rollout.Rollout (the loop at the physics rate, an open-loop controller
    holding each action over the agent period) fly the same commands: the same true states,
    rotor thrusts and measured states, bit for bit (motor, delay, rotor inertia, drag, wind,
    gusts and sensor noise from the same seed; faults at physics steps between agent steps)."""
    actions = random_actions(12, seed=1)
    env = make_env(faults=list(faults), random=0, initial_offset=0.0, control_timestep=DT, **keys)
    obs, thrust = flown(env, actions)
    result = loop_flight(monkeypatch, actions, faults, **keys)
    rows = np.arange(len(actions) + 1) * N_SUB
    truth = obs.get("true_state", obs["state"])
    np.testing.assert_array_equal(truth, result.x[rows])
    np.testing.assert_array_equal(thrust, result.thrust[rows[1:] - 1])
    np.testing.assert_array_equal(obs["state"][:-1], result.measured[rows[:-1]])


def test_a_steady_wind_drags_the_vehicle_as_the_analytic_air_says():
    """A 3.6 m/s wind (NED (3, -2, 0)) with the air on: over the first agent period from hover at
    rest, the NED horizontal velocity gained is the analytic body plus rotor drag
    (quadsim.plant.air_terms.air_wrench at the hover state and command) over the mass, to 1 % (the drag
    falls by ~0.3 % as the vehicle picks up speed), and it points downwind."""
    from quadsim.plant.air import AirSettings
    from quadsim.plant.air_terms import AnalyticAir, air_wrench
    from quadsim.vehicle.model import load_vehicle

    wind = np.array([3.0, -2.0, 0.0])
    env = make_env(faults=["wind:vx=3,vy=-2@0"], random=0, initial_offset=0.0, control_timestep=DT,
                   plant_params={"density": 1.204, "rotor_drag": 0.138})
    u_h = hover_command(env)
    obs, _ = flown(env, [u_h])
    x0, x1 = obs["state"]
    air = AnalyticAir.of(load_vehicle(), AirSettings(1.204, 0.138))
    force_frd = air_wrench(x0, u_h, wind, air)[0:3]
    r = frames.euler_to_rotation_ned(*x0[frames.PHI:frames.PSI + 1])
    accel_ned = r @ force_frd / env.physics.vehicle.params.mass
    gained = (frames.euler_to_rotation_ned(*x1[9:12]) @ x1[frames.U:frames.W + 1])[0:2] / DT
    np.testing.assert_allclose(gained, accel_ned[0:2], rtol=1e-2)
    assert gained @ wind[0:2] > 0.9 * np.linalg.norm(gained) * np.linalg.norm(wind[0:2])  # downwind
    still, _ = flown(make_env(random=0, initial_offset=0.0, control_timestep=DT,
                              plant_params={"density": 1.204, "rotor_drag": 0.138}), [u_h])
    assert np.max(np.abs(still["state"][1][frames.U:frames.W + 1])) < 1e-9  # no wind, no drag at rest


def test_mocap_observations_carry_noise_of_the_configured_size_and_the_seed_fixes_them():
    """sensors="mocap": the motion-capture position samples the estimator is given differ from the
    true position by white noise of the preset's 1 mm (heading 5 mrad), the observed state is the
    estimate (within a few mm of the truth, never equal to it), the truth is in ``true_state``,
    and the same seeds give the same observations while another sensor seed does not."""
    from quadsim.sensing.sensors import PRESETS, Sensing

    n = 100
    env = make_env(random=0, initial_offset=0.0, control_timestep=DT, sensors="mocap", seed=3)
    sensing = next(c for c in env.task.components if isinstance(c, Sensing))
    u_h = hover_command(env)
    env.reset()
    pos_err, head_err, est_err = [], [], []
    for _ in range(n):
        ts = env.step(u_h)
        x_true = ts.observation["true_state"]
        np.testing.assert_array_equal(x_true, env.physics.paper_state())
        pos_err.append(sensing.measurement("position") - x_true[frames.POSITION])
        head_err.append(sensing.measurement("heading")[0] - x_true[frames.PSI])
        est_err.append(ts.observation["state"][frames.POSITION] - x_true[frames.POSITION])
    preset = PRESETS["mocap"]
    # The open-loop hover stays put, so the samples' error is the noise alone (300 and 100 draws).
    assert np.std(pos_err) == pytest.approx(preset.position_noise[0], rel=0.15)
    assert np.abs(np.mean(pos_err)) < 3 * preset.position_noise[0] / np.sqrt(3 * n)
    assert np.std(head_err) == pytest.approx(preset.heading_noise, rel=0.25)
    est_rms = np.sqrt(np.mean(np.square(est_err)))
    assert 1e-5 < est_rms < 3 * preset.position_noise[0]

    actions = [u_h] * 20
    first, _ = flown(make_env(random=0, control_timestep=DT, sensors="mocap", seed=3), actions)
    again, _ = flown(make_env(random=0, control_timestep=DT, sensors="mocap", seed=3), actions)
    other, _ = flown(make_env(random=0, control_timestep=DT, sensors="mocap", seed=4), actions)
    for key in ("state", "true_state"):
        np.testing.assert_array_equal(first[key], again[key])
    np.testing.assert_array_equal(first["true_state"], other["true_state"])  # open loop: same truth
    assert not np.array_equal(first["state"], other["state"])  # other noise


def test_each_episode_draws_new_sensor_noise_the_same_way_every_time():
    actions = [np.full(4, 52.5)] * 5
    a = make_env(random=0, control_timestep=DT, sensors="mocap", seed=2)
    b = make_env(random=0, control_timestep=DT, sensors="mocap", seed=2)
    a1, a2 = flown(a, actions)[0], flown(a, actions)[0]
    b1, b2 = flown(b, actions)[0], flown(b, actions)[0]
    np.testing.assert_array_equal(a2["state"], b2["state"])
    np.testing.assert_array_equal(a1["state"], b1["state"])
    assert not np.array_equal(a1["state"] - a1["true_state"], a2["state"] - a2["true_state"])


def test_with_sensors_the_specs_name_the_true_state():
    env = make_env(random=0, time_limit=0.03, control_timestep=DT, sensors="gnss")
    spec = env.observation_spec()
    assert list(spec) == ["state", "reference", "true_state"]
    obs, _ = flown(env, [hover_command(env)] * 3)
    for name, s in spec.items():
        for row in obs[name]:
            s.validate(row)


@pytest.mark.parametrize("keys, match", [
    ({"plant": "fast"}, "unknown plant preset 'fast'"),
    ({"plant_params": {"motor_tau": -0.1}}, "motor_tau must be a finite number >= 0"),
    ({"plant_params": {"warp": 1.0}}, "unknown plant setting 'warp'"),
    ({"plant_params": {"delay": 0.0015}}, "not a whole number of physics steps"),
    ({"plant_params": "motor_tau=0.1"}, "plant_params must be a mapping"),
    ({"sensors": "lidar"}, "unknown sensors preset 'lidar'"),
    ({"sensors": "mocap", "sensor_params": {"position_noise": -1.0}}, "position_noise must be >= 0"),
    ({"sensors": "mocap", "sensor_params": {"position_rate": 300.0}}, "does not divide"),
    ({"sensor_params": {"position_noise": 0.01}}, "no effect with sensors = 'ideal'"),
    ({"seed": -1}, "seed must be an integer"),
])
def test_bad_plant_and_sensor_settings_are_one_line_config_errors(keys, match):
    with pytest.raises(ConfigError, match=match) as info:
        make_env(**keys)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kwargs, words", [
    ({"sensors": "mocap", "sensor_params": [("position_noise", 0.1), ("position_noise", 0.2)]},
     "sensor_params gives 'position_noise' twice"),
    ({"faults": "invert:rotor=1,factor=0.5@2"}, "faults must be a list of fault spec strings"),
    ({"time_limit": "10"}, "time_limit must be a number"),
    ({"control_timestep": None}, "control_timestep must be a number"),
    ({"initial_offset": "0.1"}, "initial_offset must be a number"),
    ({"random": "x"}, "random must be a seed"),
    ({"random": -1}, "random must be a seed in [0, 2^32 - 1]"),
    ({"time_limit": 10 ** 400}, "time_limit must be a finite number"),
])
def test_hostile_arguments_are_one_line_config_errors(kwargs, words):
    with pytest.raises(ConfigError) as info:
        make_env(**kwargs)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_numpy_integers_are_seeds_as_python_integers_are():
    a = make_env(sensors="mocap", seed=np.int64(3), random=np.int64(1), time_limit=0.05)
    b = make_env(sensors="mocap", seed=3, random=1, time_limit=0.05)
    ta, tb = a.reset(), b.reset()
    np.testing.assert_array_equal(ta.observation["state"], tb.observation["state"])
