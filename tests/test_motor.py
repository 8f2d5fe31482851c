"""The motor law (quadsim.plant.motor) against its closed forms, and the plant settings that configure it.

Closed forms are written out here independently of the module: after a command step the motor
state is s(t) = v + (s0 - v) e^(-t/tau) with tau_up or tau_down by regime, and a reversal spins
down with tau_down until s = 0 at t0 = tau_down ln(1 + s0/|v|), then up with tau_up.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from quadsim.faults import FaultSchedule, parse_fault
from quadsim.plant import motor
from quadsim.errors import ConfigError
from quadsim.plant.physics import Plant
from quadsim.plant.settings import (
    KEYS,
    PRESETS,
    PlantSettings,
    file_settings,
    preset,
    resolve_plant_settings,
)
from quadsim.vehicle.model import DEFAULT_MODEL, load_spec, load_vehicle

H = 0.001  # physics step of the X-pro [s]
TAU_UP, TAU_DOWN = 0.06, 0.1  # deliberately different, so a wrong regime shows
K_F = 0.11  # the X-pro's k_f [N/V^2], only for readable magnitudes (the MuJoCo test reads the model's)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="module")
def u_eq(vehicle):
    return vehicle.params.hover_command()


def fly_motor(u_eq, rotor, u_step, n_steps, tau_up=TAU_UP, tau_down=TAU_DOWN):
    """MotorLaw at rest on hover; rotor ``rotor`` commanded ``u_step`` from t = 0. Returns the
    actuator controls (n_steps, 4), each applied over [k h, (k + 1) h)."""
    m = motor.MotorLaw(tau_up, tau_down)
    m.reset(u_eq)
    u = u_eq.copy()
    u[rotor] = u_step
    return np.array([m.step(u, H).copy() for _ in range(n_steps)])


def exponential(s0, v, tau, t):
    return v + (s0 - v) * np.exp(-t / tau)


def assert_thrust_matches(ctrl, s_ref):
    """Thrust k_f ctrl against k_f s|s| of the closed form, to 1e-6 relative (1e-12 N absolute
    where the closed form passes through zero)."""
    f, f_ref = K_F * ctrl, K_F * s_ref * np.abs(s_ref)
    np.testing.assert_allclose(f, f_ref, rtol=1e-6, atol=1e-12)


# --------------------------------------------------------------------------------------------
# The law against its closed forms
# --------------------------------------------------------------------------------------------


def test_spin_up_follows_the_tau_up_exponential(u_eq):
    n = 400
    ctrl = fly_motor(u_eq, 0, 150.0, n)
    t_end = (np.arange(n) + 1) * H  # ctrl_k is the state at the end of step k
    s_ref = exponential(math.sqrt(u_eq[0]), math.sqrt(150.0), TAU_UP, t_end)
    assert_thrust_matches(ctrl[:, 0], s_ref)
    assert np.all(np.diff(ctrl[:, 0]) > 0)
    # The other rotors sit on their command: exactly the ideal plant's ctrl.
    assert np.array_equal(ctrl[:, 1:], np.tile(u_eq[1:], (n, 1)))


def test_spin_down_follows_the_tau_down_exponential(u_eq):
    n = 400
    ctrl = fly_motor(u_eq, 1, 20.0, n)
    t_end = (np.arange(n) + 1) * H
    s_ref = exponential(math.sqrt(u_eq[1]), math.sqrt(20.0), TAU_DOWN, t_end)
    assert_thrust_matches(ctrl[:, 1], s_ref)
    # With tau_up in its place the thrust would be visibly different (the regime matters).
    wrong = exponential(math.sqrt(u_eq[1]), math.sqrt(20.0), TAU_UP, t_end)
    assert np.max(np.abs(K_F * ctrl[:, 1] - K_F * wrong * np.abs(wrong))) > 0.1


def test_reversal_spins_down_through_zero_then_up(u_eq):
    n = 500
    u_rev = -105.0  # about what the recovered vehicle commands of an inverted rotor
    ctrl = fly_motor(u_eq, 0, u_rev, n)
    s0, v = math.sqrt(u_eq[0]), -math.sqrt(-u_rev)
    t0 = TAU_DOWN * math.log(1.0 + s0 / abs(v))  # zero crossing of the tau_down exponential
    t_end = (np.arange(n) + 1) * H
    s_ref = np.where(t_end <= t0, exponential(s0, v, TAU_DOWN, t_end),
                     exponential(0.0, v, TAU_UP, t_end - t0))
    assert 0.01 < t0 < 0.5 * n * H  # both regimes are in the window
    assert_thrust_matches(ctrl[:, 0], s_ref)
    crossing = np.flatnonzero(np.diff(np.sign(ctrl[:, 0])))
    assert len(crossing) == 1 and abs((crossing[0] + 1) * H - t0) <= H


@pytest.mark.parametrize(
    "s0, u, tau_up, tau_down",
    [
        (7.25, 150.0, TAU_UP, TAU_DOWN),  # spin-up
        (7.25, 20.0, TAU_UP, TAU_DOWN),  # spin-down
        (7.25, -105.0, TAU_UP, TAU_DOWN),  # reversal, + to -
        (-3.0, 50.0, TAU_UP, TAU_DOWN),  # reversal, - to +
        (0.0, -30.0, TAU_UP, TAU_DOWN),  # from rest
        (5.0, 0.0, TAU_UP, TAU_DOWN),  # to rest
        (7.25, -105.0, 0.0, TAU_DOWN),  # instant spin-up after a lagged spin-down
        (7.25, -105.0, TAU_UP, 0.0),  # instant spin-down, lagged spin-up
    ],
)
def test_one_big_step_equals_many_small_ones(s0, u, tau_up, tau_down):
    v = motor.command_voltage(u)
    total = 0.25
    big = motor.advance_rotor(s0, v, tau_up, tau_down, total)
    rng = np.random.default_rng(14)
    for n in (10, 1000, 100_000):
        cuts = np.sort(rng.uniform(0.0, total, n - 1))
        steps = np.diff(np.concatenate([[0.0], cuts, [total]]))  # uneven steps summing to total
        s = s0
        for h in steps:
            s = motor.advance_rotor(s, v, tau_up, tau_down, float(h))
        assert abs(s - big) <= 1e-12 * max(1.0, abs(big)), (n, s, big)


def test_state_rate_matches_the_step():
    """rotor_rate is the derivative of advance_rotor in every regime (central differences)."""
    for s0, u in ((7.25, 150.0), (7.25, 20.0), (7.25, -105.0), (-2.0, 10.0)):
        v = motor.command_voltage(u)
        eps = 1e-7
        fd = (motor.advance_rotor(s0, v, TAU_UP, TAU_DOWN, eps) - s0) / eps
        assert fd == pytest.approx(motor.rotor_rate(s0, v, TAU_UP, TAU_DOWN), rel=1e-5)


def test_tau_zero_returns_the_command_bit_for_bit():
    rng = np.random.default_rng(0)
    edge = [0.0, -0.0, 1e-300, -219.04, 219.04, 52.528090909090906]
    u = np.concatenate([rng.uniform(-219.04, 219.04, 400), edge])
    u = u[: len(u) // 4 * 4].reshape(-1, 4)
    tau0 = np.zeros(4)
    s = rng.uniform(-14.8, 14.8, 4)  # any previous state
    ctrl = np.empty(4)
    for row in u:
        motor.motor_step(row, s, tau0, tau0, H, ctrl)
        assert ctrl.tobytes() == row.tobytes()  # the same bits, not sqrt(u)^2
    # sqrt(u)^2 would not do: for some commands it differs in the last bit.
    v = np.sqrt(np.abs(u.ravel()))
    assert np.any(v * v != np.abs(u.ravel()))


def test_instant_motor_flies_todays_plant_bit_for_bit(vehicle, u_eq):
    """A MuJoCo flight through MotorLaw(0, 0) and one with ctrl = u are the same, bit for bit."""
    rng = np.random.default_rng(3)
    commands = u_eq + rng.uniform(-3.0, 3.0, (300, 4))
    ideal, lagless = Plant(load_vehicle()), Plant(load_vehicle())
    ideal.reset()
    lagless.reset()
    m = motor.MotorLaw(0.0, 0.0)
    m.reset(u_eq)
    for u in commands:
        ideal.step(u)
        lagless.step(m.step(u, lagless.dt))
    assert ideal.data.qpos.tobytes() == lagless.data.qpos.tobytes()
    assert ideal.data.qvel.tobytes() == lagless.data.qvel.tobytes()


def test_a_lagged_motor_at_rest_on_hover_is_the_ideal_plant(u_eq):
    m = motor.MotorLaw(TAU_UP, TAU_DOWN)
    assert m.reset(u_eq).tobytes() == u_eq.tobytes()
    for _ in range(50):
        assert m.step(u_eq, H).tobytes() == u_eq.tobytes()


@pytest.mark.parametrize("n_delay", [0, 1, 5, 20])
def test_delay_line_delays_by_exactly_n_steps(n_delay):
    rng = np.random.default_rng(n_delay)
    u0 = np.array([52.5, 52.6, 52.7, 52.8])
    seq = rng.uniform(0.0, 219.0, (60, 4))
    buf = np.tile(u0, (n_delay, 1))
    head = np.zeros(1, dtype=np.int64)
    out = np.empty(4)
    for k, u in enumerate(seq):
        motor.delay_step(buf, head, u, out)
        expected = seq[k - n_delay] if k >= n_delay else u0
        assert out.tobytes() == expected.tobytes(), k


def test_simulate_is_the_plant_motor_on_a_sequence(u_eq):
    """The analytic model's motor (simulate) gives the same controls as stepping MotorLaw, with the
    delay applied first."""
    rng = np.random.default_rng(7)
    seq = u_eq + rng.uniform(-40.0, 40.0, (200, 4))
    seq[100:, 2] = -90.0  # a reversal on rotor 3
    ctrl, s = motor.simulate(seq, H, TAU_UP, TAU_DOWN, u0=u_eq, delay_steps=3)
    m = motor.MotorLaw(TAU_UP, TAU_DOWN, delay_steps=3)
    m.reset(u_eq)
    stepped = np.array([m.step(u, H).copy() for u in seq])
    assert ctrl.tobytes() == stepped.tobytes()
    assert s.shape == (201, 4) and s[-1].tobytes() == m.s.tobytes()
    np.testing.assert_array_equal(s[0], np.sqrt(u_eq))
    # Delay: the first three controls are the hover trim (the motors had not seen the new commands).
    assert ctrl[:3].tobytes() == np.tile(u_eq, (3, 1)).tobytes()


# --------------------------------------------------------------------------------------------
# Rotor inertia
# --------------------------------------------------------------------------------------------

J_R, K_OMEGA = 8e-4, 22.0


def test_gyroscopic_torque_of_constant_speed_rotors(vehicle):
    spin, axes = motor.rotor_spin_axes(vehicle.model, vehicle.body_id, vehicle.actuator_ids, vehicle.site_ids)
    s = np.array([7.0, 7.4, 6.9, 7.6])  # constant speeds: no reaction term
    omega = np.array([0.3, -0.2, 0.5])  # body FLU [rad/s]
    out = motor.rotor_inertia_torque(s, s, H, omega, spin, axes, J_R, K_OMEGA, np.empty(3))
    # Closed form: H = J_r k_omega (sum spin_i s_i) z = S z; tau = -Omega x H = S (-Omega_y, Omega_x, 0).
    big_s = J_R * K_OMEGA * float(np.dot(spin, s))
    np.testing.assert_allclose(out, [-big_s * omega[1], big_s * omega[0], 0.0], rtol=1e-14, atol=1e-18)
    assert abs(big_s) > 0  # the speeds were chosen unbalanced


def test_reaction_torque_of_an_accelerating_rotor():
    spin = np.array([-1.0, 1.0, -1.0, 1.0])
    axes = np.tile([0.0, 0.0, 1.0], (4, 1))
    before = np.array([7.0, 7.0, 7.0, 7.0])
    after = before + np.array([0.2, 0.0, 0.0, 0.0])
    out = motor.rotor_inertia_torque(before, after, H, np.zeros(3), spin, axes, J_R, K_OMEGA, np.empty(3))
    # -spin_1 J_r k_omega ds/dt about z: rotor 1 spins about -z, so speeding it up yaws the body +z.
    np.testing.assert_allclose(out, [0.0, 0.0, J_R * K_OMEGA * 0.2 / H], rtol=1e-14)


def test_rotor_angular_momentum_is_conserved_in_mujoco(vehicle):
    """Free-floating body (no gravity, no thrust): a rotor reversing through zero hands its angular
    momentum change to the body's yaw, exactly: I_z r = -spin J_r k_omega (s_end - s_0)."""
    v = load_vehicle()
    v.model.opt.gravity[:] = 0.0
    plant = Plant(v)
    plant.reset()
    plant.data.ctrl[:] = 0.0
    spin, axes = motor.rotor_spin_axes(v.model, v.body_id, v.actuator_ids, v.site_ids)
    m = motor.MotorLaw(TAU_UP, TAU_DOWN)
    m.reset(np.array([52.5, 0.0, 0.0, 0.0]))
    u = np.array([-105.0, 0.0, 0.0, 0.0])
    dof = slice(v.qvel_adr + 3, v.qvel_adr + 6)
    torque = np.empty(3)
    s0 = m.s.copy()
    for _ in range(400):
        before = m.s.copy()
        m.step(u, plant.dt)  # the thrust stays off: only the rotor's speed matters here
        omega = plant.data.qvel[dof]
        motor.rotor_inertia_torque(before, m.s, plant.dt, omega, spin, axes, J_R, K_OMEGA, torque)
        plant.data.qfrc_applied[dof] = torque
        mujoco.mj_step(plant.model, plant.data)
    i_z = v.params.inertia[2, 2]
    dh = spin[0] * J_R * K_OMEGA * (m.s[0] - s0[0])
    assert m.s[0] < 0 < s0[0]  # it did reverse
    # qvel[5] is the body FLU yaw rate; the body takes -dh.
    assert plant.data.qvel[v.qvel_adr + 5] * i_z == pytest.approx(-dh, rel=1e-9)


def test_qfrc_applied_rotational_dofs_are_body_frame(vehicle):
    """rotor_inertia_torque's output goes into the free joint's qfrc_applied[3:6], which MuJoCo takes
    in the body frame: with the body tilted 60 deg about x, a torque about body z accelerates it
    about body z (qacc[3:6] is body-frame too), I_z dr/dt = tau."""
    v = load_vehicle()
    v.model.opt.gravity[:] = 0.0
    plant = Plant(v)
    plant.reset()
    plant.data.ctrl[:] = 0.0
    q = v.qpos_adr + 3
    plant.data.qpos[q : q + 4] = [math.cos(math.pi / 6), math.sin(math.pi / 6), 0.0, 0.0]
    dof = slice(v.qvel_adr + 3, v.qvel_adr + 6)
    plant.data.qvel[:] = 0.0
    plant.data.qfrc_applied[dof] = [0.0, 0.0, 0.3]
    mujoco.mj_forward(plant.model, plant.data)
    i_z = v.params.inertia[2, 2]
    np.testing.assert_allclose(plant.data.qacc[dof], [0.0, 0.0, 0.3 / i_z], atol=1e-12)


def test_callable_from_a_compiled_loop(u_eq):
    """The per-step functions compile into a caller's njit loop and give what the Python calls give."""
    from numba import njit

    @njit(nogil=True)
    def loop(u, s, tau_up, tau_down, h, buf, head, spin, axes, omega, n):
        ctrl = np.empty(4)
        ud = np.empty(4)
        torque = np.zeros(3)
        before = np.empty(4)
        for _ in range(n):
            before[:] = s
            motor.delay_step(buf, head, u, ud)
            motor.motor_step(ud, s, tau_up, tau_down, h, ctrl)
            motor.rotor_inertia_torque(before, s, h, omega, spin, axes, J_R, K_OMEGA, torque)
        return ctrl, torque

    u = u_eq.copy()
    u[1] = -60.0
    spin, axes = np.array([-1.0, 1.0, -1.0, 1.0]), np.tile([0.0, 0.0, 1.0], (4, 1))
    omega = np.array([0.1, 0.2, 0.0])
    taus = np.full(4, TAU_UP), np.full(4, TAU_DOWN)
    s_c = np.sqrt(u_eq)
    buf, head = np.tile(u_eq, (3, 1)), np.zeros(1, np.int64)
    ctrl_c, torque_c = loop(u, s_c, *taus, H, buf, head, spin, axes, omega, 50)
    m = motor.MotorLaw(TAU_UP, TAU_DOWN, delay_steps=3)
    m.reset(u_eq)
    torque = np.empty(3)
    for _ in range(50):
        before = m.s.copy()
        ctrl = m.step(u, H)
        motor.rotor_inertia_torque(before, m.s, H, omega, spin, axes, J_R, K_OMEGA, torque)
    assert ctrl_c.tobytes() == ctrl.tobytes() and s_c.tobytes() == m.s.tobytes()
    assert torque_c.tobytes() == torque.tobytes()


def test_rotor_spin_follows_the_gear(vehicle):
    spin, axes = motor.rotor_spin_axes(vehicle.model, vehicle.body_id, vehicle.actuator_ids, vehicle.site_ids)
    np.testing.assert_array_equal(spin, [-1.0, 1.0, -1.0, 1.0])  # gear torque +k_tau -> spins about -z
    np.testing.assert_allclose(axes, np.tile([0.0, 0.0, 1.0], (4, 1)), atol=1e-15)
    v = load_vehicle()
    schedule = FaultSchedule([parse_fault("invert:rotor=1,factor=0.5@0")], v)
    schedule.update(0.0)
    flipped, _ = motor.rotor_spin_axes(v.model, v.body_id, v.actuator_ids, v.site_ids)
    np.testing.assert_array_equal(flipped, [1.0, 1.0, -1.0, 1.0])


# --------------------------------------------------------------------------------------------
# In MuJoCo: the actuator force is the motor's output
# --------------------------------------------------------------------------------------------


def test_mujoco_thrust_is_kf_s_abs_s_through_a_fault(u_eq):
    """Drive the X-pro plant with ctrl = motor output each physics step; MuJoCo's actuator force
    times the gear is k_f s|s| of the motor state, before and after an inversion fault flips
    rotor 1's gear (the fault acts on the motor's output, not on the motor)."""
    v = load_vehicle()
    plant = Plant(v)
    plant.reset()
    schedule = FaultSchedule([parse_fault("invert:rotor=1,factor=0.5@0.1")], v)
    schedule.reset()
    acts = v.actuator_ids
    k_f = v.params.thrust_coefficients  # read from the model's gears (FRD: along -z_FRD = up)
    m = motor.MotorLaw(TAU_UP, TAU_DOWN)
    m.reset(u_eq)
    u = u_eq.copy()
    u[0], u[2] = -105.0, 80.0  # a reversal and a spin-up
    checked_after_fault = False
    for k in range(300):
        t = k * plant.dt
        schedule.update(t)
        plant.set_command(m.step(u, plant.dt))
        mujoco.mj_step(plant.model, plant.data)
        thrust = plant.data.actuator_force[acts] * v.model.actuator_gear[acts, 2]
        factor = np.ones(4)
        if t >= 0.1:
            factor[0] = -0.5
            checked_after_fault = True
        np.testing.assert_allclose(thrust, factor * k_f * m.s * np.abs(m.s), rtol=1e-12, atol=1e-12)
    assert checked_after_fault and m.s[0] < 0


# --------------------------------------------------------------------------------------------
# Plant settings
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("motor_tau", -0.01, "motor_tau must be a finite number >= 0 [s], got -0.01"),
        ("motor_tau_up", float("nan"), "motor_tau_up must be a finite number >= 0 [s], got nan"),
        ("motor_tau_down", float("inf"), "motor_tau_down must be a finite number >= 0 [s], got inf"),
        ("delay", -0.002, "delay must be a finite number >= 0 [s], got -0.002"),
        ("rotor_inertia", "heavy", "rotor_inertia must be a number [kg m^2], got 'heavy'"),
        ("motor_tau", True, "motor_tau must be a number [s], got True"),
    ],
)
def test_bad_settings_are_one_line_errors_naming_key_and_value(key, value, words):
    with pytest.raises(ConfigError) as err:
        PlantSettings(**{key: value})
    assert words in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=key):  # the same through a scenario's overrides
        resolve_plant_settings(overrides={key: value})


def test_delay_must_be_whole_physics_steps():
    assert PlantSettings(delay=0.005).delay_steps(0.001) == 5
    assert PlantSettings(delay=0.0).delay_steps(0.001) == 0
    with pytest.raises(ConfigError) as err:
        PlantSettings(delay=0.0015).delay_steps(0.001)
    # The refusal names the flags that fix it (the nearest whole number of steps is 2).
    expected = ("plant setting delay = 0.0015 s is not a whole number of physics steps of 0.001 s: give --delay "
                "0.002 (the nearest whole number of steps), or a --timestep that divides it")
    assert str(err.value) == expected
    with pytest.raises(ConfigError, match="delay = 0.0015"):
        resolve_plant_settings(overrides={"delay": 0.0015}, timestep=0.001)


def test_unknown_preset_and_key():
    with pytest.raises(ConfigError) as err:
        preset("racing")
    assert str(err.value) == "unknown plant preset 'racing'; choose one of paper, realistic, light"
    with pytest.raises(ConfigError, match="unknown plant preset 'racing'"):
        resolve_plant_settings(preset_name="racing")
    with pytest.raises(ConfigError, match="unknown plant setting 'motr_tau'"):
        resolve_plant_settings(overrides={"motr_tau": 0.05})


def test_rotor_inertia_needs_a_speed_constant():
    with pytest.raises(ConfigError, match="rotor_inertia = 0.0008 needs rotor_speed_constant > 0"):
        PlantSettings(rotor_inertia=8e-4)


def test_presets(vehicle):
    paper = preset("paper")
    assert paper.is_ideal and paper.tau_up == paper.tau_down == 0.0
    assert resolve_plant_settings(vehicle.model) == paper  # the X-pro file carries no numerics
    realistic = preset("realistic")
    assert realistic.has_motor and realistic.tau_down >= realistic.tau_up > 0
    assert realistic.delay_steps(vehicle.model.opt.timestep) >= 0  # a whole number of the file's steps
    assert realistic.has_rotor_inertia and realistic.rotor_speed_constant > 0
    assert set(PRESETS) == {"paper", "realistic", "light"}
    assert PRESETS["light"] == paper  # its lighter physics is quadsim.plant.light's, its actuator the paper's


def test_motor_tau_sets_both_and_explicit_ones_win():
    s = PlantSettings(motor_tau=0.05)
    assert (s.tau_up, s.tau_down) == (0.05, 0.05)
    s = PlantSettings(motor_tau=0.05, motor_tau_down=0.08)
    assert (s.tau_up, s.tau_down) == (0.05, 0.08)
    r = preset("realistic").with_overrides({"motor_tau": 0.03})  # a flag on top of a preset
    assert (r.tau_up, r.tau_down) == (0.03, 0.03) and r.delay == preset("realistic").delay
    r = preset("realistic").with_overrides({"motor_tau": 0.03, "motor_tau_up": 0.01})
    assert (r.tau_up, r.tau_down) == (0.01, 0.03)


def _xpro_with_numerics(numerics: dict[str, list[float]]) -> mujoco.MjModel:
    spec = load_spec(DEFAULT_MODEL)
    for name, data in numerics.items():
        spec.add_numeric(name=name, data=data)
    return spec.compile()


def test_a_model_carries_its_own_settings():
    model = _xpro_with_numerics({"motor_tau": [0.04], "motor_tau_down": [0.09], "delay": [0.003],
                                 "unrelated": [1.0, 2.0]})
    assert file_settings(model) == {"motor_tau": 0.04, "motor_tau_down": 0.09, "delay": 0.003}
    s = resolve_plant_settings(model)
    assert (s.tau_up, s.tau_down, s.delay) == (0.04, 0.09, 0.003)
    # A preset replaces the file's values; overrides win over both.
    assert resolve_plant_settings(model, "paper").is_ideal
    s = resolve_plant_settings(model, overrides={"delay": 0.0, "motor_tau_up": None})
    assert (s.tau_up, s.tau_down, s.delay) == (0.04, 0.09, 0.0)
    with pytest.raises(ConfigError, match="model numeric 'delay' must hold one value, it holds 2"):
        file_settings(_xpro_with_numerics({"delay": [0.001, 0.002]}))
    with pytest.raises(ConfigError, match="motor_tau must be a finite number >= 0"):
        file_settings(_xpro_with_numerics({"motor_tau": [-1.0]}))
    assert set(file_settings(_xpro_with_numerics({k: [0.0] for k in KEYS}))) == set(KEYS)


def test_custom_numerics_change_no_physics(u_eq):
    """Settings in the MJCF are data only: the compiled model steps bit for bit as the shipped one."""
    plain = load_spec(DEFAULT_MODEL).compile()
    tagged = _xpro_with_numerics({"motor_tau": [0.0]})
    for name in ("body_mass", "body_inertia", "body_ipos", "actuator_gear", "actuator_ctrlrange", "key_ctrl"):
        assert np.array_equal(getattr(plain, name), getattr(tagged, name)), name
    assert (plain.opt.timestep, plain.opt.integrator) == (tagged.opt.timestep, tagged.opt.integrator)
    states = []
    for model in (plain, tagged):
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        rng = np.random.default_rng(5)
        for _ in range(300):
            data.ctrl[:] = u_eq + rng.uniform(-5.0, 5.0, 4)
            mujoco.mj_step(model, data)
        states.append(np.concatenate([data.qpos, data.qvel]).tobytes())
    assert states[0] == states[1]
