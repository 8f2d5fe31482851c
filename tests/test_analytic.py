"""The analytic model (Eqs. 5, 6, 8) and its agreement with the MuJoCo plant (quadsim compare)."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from quadsim.analysis import compare as compare_mod
from quadsim import frames
from quadsim.vehicle.analytic import AnalyticModel, output_matrix
from quadsim.analysis.compare import compare
from quadsim.frames import P, PHI, PSI, Q, R, THETA, U, V, W, X, Y, Z
from quadsim.vehicle.model import load_vehicle

# Section 5 numbers, typed here so the structure checks do not depend on the parameter reader.
MASS, IX, IY, IZ, ARM, K_F, K_TAU, G = 2.356, 0.1676, 0.1676, 0.29743, 0.5, 0.11, 0.052, 9.81


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="module")
def model(vehicle):
    return AnalyticModel(vehicle.params)


@pytest.fixture(scope="module")
def comparison(vehicle):
    """One full 5 s comparison, shared by the tests that read its numbers."""
    return compare(vehicle, seed=0, duration=5.0)


def _eq5(x: np.ndarray, thrust: float, moments: np.ndarray) -> np.ndarray:
    """Eq. (5) of the paper written out term by term (independent of AnalyticModel.rhs)."""
    u_, v_, w_, p_, q_, r_ = x[0:6]
    f, t, s = x[PHI], x[THETA], x[PSI]
    cf, sf, ct, st, cs, ss = math.cos(f), math.sin(f), math.cos(t), math.sin(t), math.cos(s), math.sin(s)
    lm, mm, nm = moments
    return np.array(
        [
            -G * st - (q_ * w_ - r_ * v_),
            G * ct * sf - (r_ * u_ - p_ * w_),
            -thrust / MASS + G * ct * cf - (p_ * v_ - q_ * u_),
            lm / IX - (IZ - IY) / IX * q_ * r_,
            mm / IY - (IX - IZ) / IY * r_ * p_,
            nm / IZ - (IY - IX) / IZ * p_ * q_,
            cs * ct * u_ + (cs * st * sf - ss * cf) * v_ + (cs * st * cf + ss * sf) * w_,
            ss * ct * u_ + (ss * st * sf + cs * cf) * v_ + (ss * st * cf - cs * sf) * w_,
            -st * u_ + ct * sf * v_ + ct * cf * w_,
            p_ + math.tan(t) * sf * q_ + math.tan(t) * cf * r_,
            cf * q_ - sf * r_,
            sf / ct * q_ + cf / ct * r_,
        ]
    )


def _eq6(u: np.ndarray) -> tuple[float, np.ndarray]:
    d = K_TAU / K_F
    f = K_F * u  # T_i = k_f v_i^2
    moments = [ARM * (f[3] - f[1]), ARM * (f[0] - f[2]), d * (-f[0] + f[1] - f[2] + f[3])]
    return float(f.sum()), np.array(moments)


# ---------------------------------------------------------------------------------- the model


def test_rhs_is_eq5_with_eq6(model):
    rng = np.random.default_rng(5)
    for _ in range(200):
        x = rng.normal(size=12)
        x[THETA] = rng.uniform(-1.3, 1.3)
        u = rng.uniform(-219.04, 219.04, size=4)
        thrust, moments = _eq6(u)
        np.testing.assert_allclose(model.rhs(x, u), _eq5(x, thrust, moments), rtol=1e-12, atol=1e-12)


def test_hover_trim_gives_zero_rhs(model):
    u_eq = model.trim()
    np.testing.assert_allclose(u_eq, MASS * G / (4 * K_F), rtol=1e-12)
    assert u_eq[0] == pytest.approx(52.53, abs=5e-3)  # paper-notes: 52.53 V^2, v = 7.25 V
    assert math.sqrt(u_eq[0]) == pytest.approx(7.25, abs=5e-3)
    np.testing.assert_allclose(model.rhs(np.zeros(12), u_eq), 0.0, atol=1e-13)
    # Hover is an equilibrium anywhere and at any heading, not at any other command.
    x = np.zeros(12)
    x[[X, Y, Z, PSI]] = [3.0, -2.0, -10.0, 1.1]
    np.testing.assert_allclose(model.rhs(x, u_eq), 0.0, atol=1e-13)
    assert abs(model.rhs(x, 1.01 * u_eq)[W]) > 0.05


def test_linearise_equals_finite_differences_of_rhs(model):
    a, b = model.linearise()
    x0, u0 = np.zeros(12), model.trim()
    eps = 1e-5
    a_fd = np.column_stack(
        [(model.rhs(x0 + eps * e, u0) - model.rhs(x0 - eps * e, u0)) / (2 * eps) for e in np.eye(12)]
    )
    b_fd = np.column_stack(
        [(model.rhs(x0, u0 + eps * e) - model.rhs(x0, u0 - eps * e)) / (2 * eps) for e in np.eye(4)]
    )
    assert np.max(np.abs(a_fd - a)) < 1e-7
    assert np.max(np.abs(b_fd - b)) < 1e-7
    a_num, b_num = model.linearise_numerically()
    assert np.max(np.abs(a_num - a)) < 1e-7 and np.max(np.abs(b_num - b)) < 1e-7


def test_linearisation_has_the_structure_of_eq8(model, vehicle):
    a, b = model.linearise()
    assert a.shape == (12, 12) and b.shape == (12, 4)
    expected_a = np.zeros((12, 12))
    expected_a[U, THETA] = -G
    expected_a[V, PHI] = G
    for kin, rate in ((X, U), (Y, V), (Z, W), (PHI, P), (THETA, Q), (PSI, R)):
        expected_a[kin, rate] = 1.0
    np.testing.assert_array_equal(a, expected_a)

    mix = vehicle.params.mixing
    expected_b = np.zeros((12, 4))
    expected_b[W] = -mix[0] / MASS
    expected_b[P] = mix[1] / IX
    expected_b[Q] = mix[2] / IY
    expected_b[R] = mix[3] / IZ
    np.testing.assert_allclose(b, expected_b, rtol=1e-12, atol=1e-15)
    # With the paper's numbers: B = B_f Mix, Mix from Eq. (6) with d = k_tau / k_f.
    np.testing.assert_allclose(b[W], -K_F / MASS, rtol=1e-12)
    np.testing.assert_allclose(b[P], [0, -ARM * K_F / IX, 0, ARM * K_F / IX], atol=1e-15)
    np.testing.assert_allclose(b[Q], [ARM * K_F / IY, 0, -ARM * K_F / IY, 0], atol=1e-15)
    np.testing.assert_allclose(b[R], np.array([-1, 1, -1, 1]) * K_TAU / IZ, rtol=1e-12)
    # (A, B) is controllable (rank 12), and the outputs are [X, Y, Z, psi].
    ctrb = np.hstack([np.linalg.matrix_power(a, k) @ b for k in range(12)])
    assert np.linalg.matrix_rank(ctrb) == 12
    c = output_matrix()
    assert [int(np.flatnonzero(row)[0]) for row in c] == [X, Y, Z, PSI]


# --------------------------------------------------------------------- MuJoCo vs analytic


def test_mujoco_matches_analytic_model_over_5_s(comparison):
    r = comparison
    assert r["duration"] == pytest.approx(5.0)
    assert r["timestep"] == pytest.approx(1e-3) and r["integrator"] == "rk4"
    assert r["max_position_difference"] < 1e-5
    assert r["max_attitude_difference"] < 1e-5
    assert r["max_velocity_difference"] < 1e-5
    assert r["max_rate_difference"] < 1e-5
    assert not r["plant_unstable"] and r["contacts"] == "disabled"
    # The sequence really excites the vehicle, and the attitude stays well below 90 deg.
    ex = r["excitation"]
    assert 0.1 < ex["max_tilt"] < math.radians(45)
    assert ex["max_rate"] > 0.3 and ex["max_speed"] > 1.0 and ex["max_displacement"] > 1.0


def test_linearisation_of_mujoco_equals_eq8(comparison):
    assert comparison["linearisation_difference"] < 1e-4
    lin = comparison["linearisation"]
    assert lin["transitionFD"]["max"] == comparison["linearisation_difference"]
    assert lin["rk4_step_logm"]["max"] < 1e-4
    # The first-order conversion (A_d - I)/dt is visibly worse: the logarithm matters.
    assert lin["rk4_step_first_order"]["max"] > 10 * lin["rk4_step_logm"]["max"]


def test_linearisation_matrices_from_mujoco(vehicle):
    lin = compare_mod.linearisation(vehicle)
    scale_a, scale_b = np.max(np.abs(lin["A"])), np.max(np.abs(lin["B"]))
    for a_key, b_key in (("A_fd", "B_fd"), ("A_rk4", "B_rk4")):
        assert np.max(np.abs(lin[a_key] - lin["A"])) < 1e-4 * scale_a
        assert np.max(np.abs(lin[b_key] - lin["B"])) < 1e-4 * scale_b
    # Signs straight from MuJoCo: nose-up pitch accelerates backwards, right roll to the right,
    # rotor 1 (front) pitches the nose up, rotor 2 (right) rolls left, rotor 1 yaws left.
    assert lin["A_fd"][U, THETA] == pytest.approx(-G, rel=1e-6)
    assert lin["A_fd"][V, PHI] == pytest.approx(G, rel=1e-6)
    assert lin["B_fd"][Q, 0] > 0 and lin["B_fd"][P, 1] < 0 and lin["B_fd"][R, 0] < 0
    assert lin["B_fd"][W, 0] == pytest.approx(-K_F / MASS, rel=1e-6)


def test_discrete_to_continuous_conversions_are_exact():
    """The two conversions of compare invert their discrete schemes exactly (no O(dt) error)."""
    import scipy.linalg

    rng = np.random.default_rng(8)
    nv, nu, dt = 6, 4, 1e-3
    eye = np.eye(nv)
    j_vq, j_vv, j_vu = rng.normal(size=(nv, nv)), rng.normal(size=(nv, nv)), rng.normal(size=(nv, nu))
    j_qv = eye + 0.1 * rng.normal(size=(nv, nv))
    j_qq = 0.1 * rng.normal(size=(nv, nv))
    # Semi-implicit Euler: v+ = v + dt (J_vq q + J_vv v + J_vu u), q+ = q + dt (J_qq q + J_qv v+).
    a_d = np.block([[eye + dt * j_qq + dt**2 * j_qv @ j_vq, dt * j_qv @ (eye + dt * j_vv)],
                    [dt * j_vq, eye + dt * j_vv]])
    b_d = np.vstack([dt**2 * j_qv @ j_vu, dt * j_vu])
    a, b = compare_mod.continuous_from_euler(a_d, b_d, dt, nv)
    np.testing.assert_allclose(a, np.block([[j_qq, j_qv], [j_vq, j_vv]]), atol=1e-9)
    np.testing.assert_allclose(b, np.vstack([np.zeros((nv, nu)), j_vu]), atol=1e-9)
    # Zero-order hold of a continuous system: expm of the augmented matrix.
    a_c, b_c = rng.normal(size=(12, 12)), rng.normal(size=(12, nu))
    aug = np.zeros((12 + nu, 12 + nu))
    aug[:12, :12], aug[:12, 12:] = a_c, b_c
    phi = scipy.linalg.expm(aug * dt)
    a2, b2 = compare_mod.continuous_from_zoh(phi[:12, :12], phi[:12, 12:], dt)
    np.testing.assert_allclose(a2, a_c, atol=1e-9)
    np.testing.assert_allclose(b2, b_c, atol=1e-9)


def test_tangent_to_paper_jacobian_at_hover(vehicle):
    """At hover every block of MuJoCo's tangent state maps to the paper's by T = diag(1, -1, -1):
    position and world velocity (level, so world = body axes), body rotation and rates."""
    qpos = np.zeros(vehicle.model.nq)
    qpos[vehicle.qpos_adr : vehicle.qpos_adr + 7] = [0.4, -0.3, 2.0, 1, 0, 0, 0]
    jac = compare_mod.tangent_to_paper_jacobian(vehicle, qpos, np.zeros(vehicle.model.nv))
    t = frames.T_FLIP
    expected = np.zeros((12, 12))
    expected[frames.POSITION, 0:3] = t
    expected[frames.EULER, 3:6] = t
    expected[frames.VELOCITY, 6:9] = t
    expected[frames.RATES, 9:12] = t
    np.testing.assert_allclose(jac, expected, atol=1e-9)


def test_comparison_detects_a_wrong_plant(vehicle):
    """The check can fail: a plant whose rotor-1 yaw gear has the wrong sign (the Menagerie
    Skydio X2 bug), or whose mass is 0.1 % off, differs from the analytic model by far more
    than the tolerance."""
    for edit in ("yaw_sign", "mass"):
        model = copy.copy(vehicle.model)
        if edit == "yaw_sign":
            model.actuator_gear[vehicle.actuator_ids[0], 5] *= -1
        else:
            model.body_mass[vehicle.body_id] *= 1.001
        wrong = dataclasses.replace(vehicle, model=model)  # params still the true vehicle's
        flown = compare_mod.fly_both(wrong, seed=0, duration=1.0)
        res = compare_mod.residuals(flown["x_plant"], flown["x_analytic"])
        assert max(res["position"].max(), res["attitude"].max()) > 1e-4, edit


def test_compare_is_deterministic_per_seed(vehicle):
    a = compare_mod.fly_both(vehicle, seed=3, duration=0.2)
    b = compare_mod.fly_both(vehicle, seed=3, duration=0.2)
    c = compare_mod.fly_both(vehicle, seed=4, duration=0.2)
    np.testing.assert_array_equal(a["u"], b["u"])
    np.testing.assert_array_equal(a["x_plant"], b["x_plant"])
    np.testing.assert_array_equal(a["x_analytic"], b["x_analytic"])
    assert not np.array_equal(a["u"], c["u"])


def test_compare_leaves_the_callers_model_alone(vehicle):
    timestep, integrator = vehicle.model.opt.timestep, vehicle.model.opt.integrator
    compare(vehicle, seed=1, duration=0.05)
    assert vehicle.model.opt.timestep == timestep and vehicle.model.opt.integrator == integrator


def test_compare_cli_json_and_plot(tmp_path, capsys):
    from quadsim.cli import app as cli

    png = tmp_path / "residuals.png"
    status = cli.main(["compare", "--json", "--duration", "0.3", "--seed", "2", "--plot", str(png)])
    out = capsys.readouterr().out
    assert status == 0
    lines = out.strip().splitlines()
    assert len(lines) == 1
    result = json.loads(lines[0])
    for key in ("max_position_difference", "max_attitude_difference", "linearisation_difference"):
        assert isinstance(result[key], float) and 0 <= result[key] < 1e-4
    assert result["seed"] == 2 and result["duration"] == pytest.approx(0.3)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--duration", "nan"], "--duration"),
        (["--duration", "-1"], "--duration"),
        (["--plot", "out.pdf"], ".png"),
    ],
)
def test_compare_cli_bad_flags_exit_2(argv, words, capsys):
    from quadsim.cli import app as cli

    status = cli.main(["compare", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and words in err[0]


def test_state_index_names_match_the_paper():
    assert frames.STATE_NAMES[U] == "U" and frames.STATE_NAMES[PSI] == "psi"
    assert (U, V, W, P, Q, R, X, Y, Z, PHI, THETA, PSI) == tuple(range(12))


# ------------------------------------------------ a user's file: its own physics options


X_QUAD = Path(__file__).resolve().parent / "fixtures" / "x_quad_100hz.xml"


def test_compare_flies_the_files_options_and_lists_what_the_analytic_model_leaves_out(tmp_path):
    """The 100 Hz X fixture (Euler, air density, CoM 2 cm below the origin): compared as written,
    the difference is large and every cause is listed; the same vehicle without those (built
    here: no air, CoM at the origin, RK4 at 1 kHz) matches the analytic model as the X-pro does."""
    import mujoco

    r = compare(load_vehicle(X_QUAD), seed=0, duration=2.0)
    assert (r["timestep"], r["integrator"], r["physics_options"]) == (0.01, "euler", "file")
    causes = " | ".join(r["left_out"])
    for words in ("fluid drag: the file sets density 1.225", "contacts", "euler integrator at 0.01 s"):
        assert words in causes, causes
    assert r["max_position_difference"] > 1e-3

    spec = mujoco.MjSpec.from_file(str(X_QUAD))
    spec.option.density = spec.option.viscosity = 0.0
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.body("quad").ipos = [0.0, 0.0, 0.0]
    path = tmp_path / "x_quad_clean.xml"
    path.write_text(spec.to_xml())
    ideal = compare(load_vehicle(path), seed=0, duration=2.0)
    assert [c.split(":")[0] for c in ideal["left_out"]] == ["contacts"]
    assert ideal["max_position_difference"] < 1e-5 and ideal["max_attitude_difference"] < 1e-5


def test_compare_models_the_com_offset_and_reports_it_apart_from_model_error(tmp_path):
    """The clean X fixture with its CoM 2 cm below and 1 cm ahead of the body origin: compared at
    the CoM the plant matches the analytic model as the X-pro does; what comparing the origin
    would have added (|R c - c|, millimetres here) is reported under com_offset, not counted."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(X_QUAD))
    spec.option.density = spec.option.viscosity = 0.0
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.body("quad").ipos = [0.01, 0.0, -0.02]
    path = tmp_path / "x_quad_com.xml"
    path.write_text(spec.to_xml())
    r = compare(load_vehicle(path), seed=0, duration=2.0)
    assert r["com_offset"]["com"] == pytest.approx([0.01, 0.0, 0.02]) and r["com_offset"]["modelled"] is True
    assert r["com_offset"]["max_origin_difference"] > 1e-3
    assert r["max_position_difference"] < 1e-5 and r["max_velocity_difference"] < 1e-5
    assert not any("CoM" in c for c in r["left_out"])


def test_compare_timestep_and_integrator_flags_override_the_file(capsys):
    from quadsim.cli import app as cli

    assert cli.main(["compare", "--json", "--model", str(X_QUAD), "--duration", "0.2", "--timestep", "0.001",
                     "--integrator", "rk4"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert (r["timestep"], r["integrator"], r["physics_options"]) == (0.001, "rk4", "overridden")
    assert not any("integrator" in c for c in r["left_out"])
    assert cli.main(["compare", "--timestep", "0"]) == 2
    assert "--timestep" in capsys.readouterr().err


# ------------------------------------------------ the motor: the design model's error, by effect


@pytest.fixture(scope="module")
def motor_comparison(vehicle):
    """The realistic preset (tau_up 60 ms, tau_down 120 ms, 2 ms delay, rotor inertia) over 2 s."""
    return compare(vehicle, seed=0, duration=2.0, plant="realistic", keep_series=True)


def test_analytic_model_with_the_same_motor_matches_the_motor_plant(motor_comparison):
    """Fed exactly what MuJoCo applies (the delay and the motor law with the kernel's timing, and
    the rotor-inertia torque), the analytic model follows the motor plant as the rigid body follows
    the ideal plant; the motor's controls really differ from the commands."""
    r = motor_comparison
    wm = r["with_motor_model"]
    assert wm["max_position_difference"] < 1e-5 and wm["max_attitude_difference"] < 1e-5
    assert wm["max_velocity_difference"] < 1e-5 and wm["max_rate_difference"] < 1e-5
    assert wm["max_control_difference"] > 5.0  # [V^2]: the lag and the delay change the controls
    assert r["motor"] == {"motor_tau_up": 0.06, "motor_tau_down": 0.12, "delay": 0.002, "rotor_inertia": 6e-4,
                          "rotor_speed_constant": 22.4, "preset": "realistic", "delay_steps": 2,
                          "ideal": False}
    assert not r["plant_unstable"]


def test_the_motor_models_timing_matters(vehicle):
    """The check can fail: with a lag and a delay (no rotor inertia, so the controls are all that
    differ), the analytic model fed s(t_k + h)|s(t_k + h)| over [t_k, t_k + h) (the Motor kernel's
    timing) follows the plant to 1e-5 m; fed the same controls one step later, s(t_k)|s(t_k)|,
    it misses by far more."""
    import mujoco

    from quadsim.plant import motor
    from quadsim.plant.settings import PlantSettings

    st = PlantSettings(motor_tau_up=0.06, motor_tau_down=0.12, delay=0.002)
    flown = compare_mod.fly_both(vehicle, seed=0, duration=2.0)
    h = flown["dt"]
    key = mujoco.mj_name2id(vehicle.model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    u0 = vehicle.model.key_ctrl[key][vehicle.actuator_ids]  # the plant is reset on the hover keyframe
    _, s = motor.simulate(flown["u"], h, st.tau_up, st.tau_down, u0=u0, delay_steps=st.delay_steps(h))
    x_plant = compare_mod._fly_plant(vehicle, flown["u"], compare_mod.plant_scenario(st), None, None)["x"]
    analytic = AnalyticModel(vehicle.params)
    miss = {}
    for name, states in (("kernel", s[1:]), ("one step late", s[:-1])):
        x = compare_mod._fly_analytic(analytic, flown["x_plant"][0], states * np.abs(states), h)
        miss[name] = compare_mod.residuals(x_plant, x)["position"].max()
    assert miss["kernel"] < 1e-5 < miss["one step late"], miss


def test_design_model_residual_is_reported_per_effect(motor_comparison):
    """The motorless model against the plant with each effect alone and with all: every effect
    of the realistic preset costs far more than the models' own agreement, the lag most; each
    effect's plant has that effect's settings and no other."""
    r = motor_comparison
    by = r["residual_by_effect"]
    assert list(by) == ["lag", "delay", "rotor_inertia", "all"]
    agreement = r["with_motor_model"]["max_position_difference"]
    for name, e in by.items():
        assert e["max_position_difference"] > 1e4 * max(agreement, 1e-12), name
    assert by["lag"]["max_position_difference"] > max(by["delay"]["max_position_difference"],
                                                      by["rotor_inertia"]["max_position_difference"])
    assert by["lag"]["settings"]["delay"] == 0 and by["lag"]["settings"]["rotor_inertia"] == 0
    assert by["delay"]["settings"]["delay"] == 0.002 and by["delay"]["settings"]["motor_tau_up"] == 0
    assert by["rotor_inertia"]["settings"]["rotor_inertia"] == 6e-4
    assert by["rotor_inertia"]["settings"]["motor_tau_down"] == 0
    assert by["rotor_inertia"]["settings"]["delay"] == 0
    flown = {k: v for k, v in r["motor"].items() if k not in ("preset", "delay_steps", "ideal")}
    assert by["all"]["settings"] == flown
    # The series behind the numbers: the same maxima.
    s = r["series"]
    assert s["effect_position"]["lag"].max() == by["lag"]["max_position_difference"]
    assert s["with_motor_position"].max() == r["with_motor_model"]["max_position_difference"]


def test_without_a_motor_every_effect_is_the_rigid_body_check(comparison):
    """The paper's plant (the X-pro file has no motor numerics): no motor, and the motor model and
    each effect's plant are the ideal plant, so they report the rigid-body agreement itself."""
    r = comparison
    assert r["motor"]["ideal"] and r["motor"]["delay_steps"] == 0
    assert r["with_motor_model"]["max_position_difference"] == r["max_position_difference"]
    assert r["with_motor_model"]["max_control_difference"] == 0.0
    for name, e in r["residual_by_effect"].items():
        assert e["max_position_difference"] == r["max_position_difference"], name


def test_compare_cli_motor_flags(capsys):
    from quadsim.cli import app as cli

    assert cli.main(["compare", "--json", "--duration", "0.2", "--motor-tau", "0.02", "--delay", "0.003"]) == 0
    r = json.loads(capsys.readouterr().out)
    m = r["motor"]
    assert (m["motor_tau_up"], m["motor_tau_down"], m["delay_steps"]) == (0.02, 0.02, 3)
    assert r["with_motor_model"]["max_position_difference"] < 1e-5
    assert set(r["residual_by_effect"]) == {"lag", "delay", "rotor_inertia", "all"}
    for key in ("max_position_difference", "max_attitude_difference", "linearisation_difference"):
        assert key in r
    assert cli.main(["compare", "--duration", "0.2", "--plant", "realistic"]) == 0
    out = capsys.readouterr().out
    assert "design model residual" in out and "rotor_inertia" in out


@pytest.mark.parametrize(("argv", "words"), [
    (["--plant", "nope"], "unknown plant preset 'nope'"),
    (["--delay", "0.0015"], "not a whole number of physics steps"),
    (["--motor-tau", "-1"], "motor_tau must be a finite number >= 0"),
    (["--delay", "nan"], "--delay must be a finite number"),
])
def test_compare_cli_bad_motor_flags_exit_2(argv, words, capsys):
    from quadsim.cli import app as cli

    assert cli.main(["compare", "--duration", "0.1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
