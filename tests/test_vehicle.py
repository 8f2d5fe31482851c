"""The Draganfly X-pro MJCF model and the parameters read from it (Section 5 of the paper).

Physics invariants: the hover keyframe holds, MuJoCo's actuator forces reproduce the mixing
matrix of Eq. (6) rotor by rotor, the parameters equal the paper's, a variant model is read
without code changes, random flight raises no MuJoCo warning, and bad models fail in one line.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.cli import app as cli
from quadsim.errors import ModelError
from quadsim.frames import T_FLIP
from quadsim.plant.physics import Plant
from quadsim.vehicle.model import ASSETS_DIR, DEFAULT_MODEL, load_vehicle

VEHICLE_XML = ASSETS_DIR / "draganfly_xpro" / "xpro.xml"

# Section 5 of the paper (and paper-notes.md), typed here on purpose: the test compares what is
# read from the MJCF with the paper, so the numbers must not come from the code under test.
MASS = 2.356
IX = IY = 0.1676
IZ = 0.29743
ARM = 0.5
K_F = 0.11
K_TAU = 0.052
V_MAX = 14.8
G = 9.81


def eq6_mixing(arm: float = ARM, k_f: float = K_F, k_tau: float = K_TAU) -> np.ndarray:
    """The paper's Eq. (6) times k_f: [T L M N] per unit command u_i = v_i^2, with d = k_tau/k_f."""
    d = k_tau / k_f
    return k_f * np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [0.0, -arm, 0.0, arm],
            [arm, 0.0, -arm, 0.0],
            [-d, d, -d, d],
        ]
    )


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


# ------------------------------------------------------------------------------ parameters


def test_parameters_read_from_mjcf_equal_section_5(vehicle):
    p = vehicle.params
    assert p.mass == pytest.approx(MASS, rel=1e-12)
    assert p.gravity == pytest.approx(G, rel=1e-12)
    np.testing.assert_allclose(p.inertia, np.diag([IX, IY, IZ]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(p.com, 0.0, atol=1e-12)
    np.testing.assert_allclose(p.arm_lengths, ARM, atol=1e-12)
    np.testing.assert_allclose(p.thrust_coefficients, K_F, atol=1e-12)
    np.testing.assert_allclose(np.abs(p.torque_coefficients), K_TAU, atol=1e-12)
    # Rotor order 1 front, 2 right, 3 rear, 4 left, in body FRD.
    np.testing.assert_allclose(
        p.rotor_positions, [[ARM, 0, 0], [0, ARM, 0], [-ARM, 0, 0], [0, -ARM, 0]], atol=1e-12
    )
    # Eq. (6) yaw row: rotors 1 and 3 give -d, rotors 2 and 4 +d (about +z_FRD, down).
    np.testing.assert_array_equal(p.spin_signs, [-1, 1, -1, 1])
    np.testing.assert_allclose(p.mixing, eq6_mixing(), rtol=0, atol=1e-14)
    # The d that makes Eq. (6) consistent with the per-rotor torques.
    assert K_TAU / K_F == pytest.approx(0.4727, abs=1e-4)


@pytest.mark.parametrize(
    ("direction", "low"), [("bidirectional", -V_MAX**2), ("unidirectional", 0.0)]
)
def test_command_limits_from_the_battery(direction, low):
    v = load_vehicle(rotor_direction=direction)
    assert V_MAX**2 == pytest.approx(219.04)
    np.testing.assert_allclose(v.params.ctrl_range, np.tile([low, V_MAX**2], (4, 1)), atol=1e-12)
    np.testing.assert_allclose(v.model.actuator_ctrlrange[v.actuator_ids], v.params.ctrl_range)
    assert v.rotor_direction == direction


# ------------------------------------------------------------------------------------ hover


def test_hover_keyframe_controls_sum_to_weight(vehicle):
    key = mujoco.mj_name2id(vehicle.model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    assert key >= 0
    ctrl = vehicle.model.key_ctrl[key][vehicle.actuator_ids]
    assert ctrl.sum() == pytest.approx(MASS * G / K_F, rel=1e-12)
    np.testing.assert_allclose(ctrl, MASS * G / (4 * K_F), rtol=1e-12)
    np.testing.assert_allclose(vehicle.params.hover_command(), ctrl, rtol=1e-12)


def test_hover_keyframe_holds_for_two_seconds(vehicle):
    plant = Plant(vehicle)
    plant.reset(keyframe="hover")
    start = plant.data.qpos[vehicle.qpos_adr : vehicle.qpos_adr + 3].copy()
    assert np.all(plant.data.qvel == 0)
    steps = int(round(2.0 / plant.dt))
    plant.step(n=steps)  # the keyframe's controls, untouched
    assert plant.time == pytest.approx(2.0)
    drift = np.linalg.norm(plant.data.qpos[vehicle.qpos_adr : vehicle.qpos_adr + 3] - start)
    assert drift < 1e-6
    assert np.linalg.norm(plant.data.qvel) < 1e-6
    assert not plant.unstable() and not plant.in_contact()
    # Not trivially still: 1 % less thrust falls measurably in the same 2 s.
    plant.reset(keyframe="hover")
    plant.step(0.99 * plant.command(), n=steps)
    fall = start[2] - plant.data.qpos[vehicle.qpos_adr + 2]
    assert fall == pytest.approx(0.5 * 0.01 * G * 2.0**2, rel=1e-6)


# ------------------------------------------------------------------------ Eq. (6) from MuJoCo


def _wrench_frd(model, data, qpos_adr: int, qvel_adr: int) -> np.ndarray:
    """Body FRD force and moment from qfrc_actuator of a free joint.

    qfrc_actuator[0:3] is the force in the world (z-up) frame; [3:6] the moment about the body
    origin in the body FLU frame (MuJoCo's free-joint rotational dofs are body-frame).
    """
    quat = data.qpos[qpos_adr + 3 : qpos_adr + 7]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    rot = rot.reshape(3, 3)  # body FLU -> world
    f_world = data.qfrc_actuator[qvel_adr : qvel_adr + 3]
    m_body = data.qfrc_actuator[qvel_adr + 3 : qvel_adr + 6]
    return np.concatenate([T_FLIP @ rot.T @ f_world, T_FLIP @ m_body])


def test_actuator_forces_reproduce_eq6_rotor_by_rotor(vehicle):
    """One rotor at a time, at a tilted, moving state: MuJoCo's generalised actuator force,
    converted to body FRD, is column i of [0 0 -T; L M N] from Eq. (6), and it comes from rotor
    i's own site (J_site^T of that site's wrench, not any other's)."""
    model = vehicle.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(6)
    q, v = vehicle.qpos_adr, vehicle.qvel_adr
    quat = rng.normal(size=4)
    data.qpos[q : q + 7] = [0.3, -1.2, 4.0, *(quat / np.linalg.norm(quat))]
    data.qvel[v : v + 6] = rng.normal(size=6)
    mix = eq6_mixing()
    u = 37.5  # [V^2]
    for i, act in enumerate(vehicle.actuator_ids):
        data.ctrl[:] = 0.0
        data.ctrl[act] = u
        mujoco.mj_forward(model, data)
        wrench = _wrench_frd(model, data, q, v) / u
        expected = np.array([0.0, 0.0, -mix[0, i], *mix[1:4, i]])
        np.testing.assert_allclose(wrench, expected, rtol=0, atol=1e-13)
        np.testing.assert_allclose(wrench, vehicle.params.wrench[:, i], rtol=0, atol=1e-13)

        # The same generalised force from rotor i's site Jacobian and its gear.
        jacp = np.zeros((3, model.nv))
        jacr = np.zeros((3, model.nv))
        forces = []
        for site in vehicle.site_ids:
            mujoco.mj_jacSite(model, data, jacp, jacr, site)
            rot = data.site_xmat[site].reshape(3, 3)
            gear = model.actuator_gear[act]
            forces.append(jacp.T @ (rot @ gear[0:3]) * u + jacr.T @ (rot @ gear[3:6]) * u)
        np.testing.assert_allclose(forces[i], data.qfrc_actuator, rtol=0, atol=1e-12)
        for j in range(4):
            if j != i:
                assert np.max(np.abs(forces[j] - data.qfrc_actuator)) > 1.0


def test_gear_inversion_negates_exactly_one_rotor():
    """Flipping rotor 2's gear (an inversion fault) negates its wrench and nothing else."""
    vehicle = load_vehicle()
    model = vehicle.model
    gear = model.actuator_gear.copy()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    try:
        cols = []
        for flip in (False, True):
            if flip:
                model.actuator_gear[vehicle.actuator_ids[1]] *= -1
            col = []
            for act in vehicle.actuator_ids:
                data.ctrl[:] = 0.0
                data.ctrl[act] = 1.0
                mujoco.mj_forward(model, data)
                col.append(data.qfrc_actuator.copy())
            cols.append(np.array(col))
    finally:
        model.actuator_gear[:] = gear
    np.testing.assert_allclose(cols[1][1], -cols[0][1], atol=1e-14)
    for j in (0, 2, 3):
        np.testing.assert_array_equal(cols[1][j], cols[0][j])


# -------------------------------------------------------------------------------- variants


def test_variant_mjcf_is_read_without_code_change(tmp_path):
    """A different quadrotor built with MjSpec from the asset (shorter arms, heavier, other
    inertia and rotor coefficients), saved as MJCF: its parameters are read as built."""
    spec = mujoco.MjSpec.from_file(str(VEHICLE_XML))
    arm, mass, k_f, k_tau = 0.37, 3.1, 0.13, 0.041
    inertia = [0.21, 0.19, 0.33]
    body = spec.body("xpro")
    body.mass = mass
    body.inertia = inertia
    for i, (dx, dy) in enumerate([(1, 0), (0, -1), (-1, 0), (0, 1)]):
        spec.site(f"rotor{i + 1}").pos = [arm * dx, arm * dy, 0.0]
        sign = 1.0 if i % 2 == 0 else -1.0
        spec.actuator(f"rotor{i + 1}").gear = [0, 0, k_f, 0, 0, sign * k_tau]
    spec.key("hover").ctrl = [mass * G / (4 * k_f)] * 4
    spec.compile()
    path = tmp_path / "variant.xml"
    path.write_text(spec.to_xml())

    v = load_vehicle(path)
    p = v.params
    assert p.mass == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(np.diag(p.inertia), inertia, rtol=1e-12)
    np.testing.assert_allclose(p.arm_lengths, arm, atol=1e-12)
    np.testing.assert_allclose(p.mixing, eq6_mixing(arm, k_f, k_tau), atol=1e-13)
    np.testing.assert_allclose(p.hover_command(), mass * G / (4 * k_f), rtol=1e-12)
    default = load_vehicle().params
    assert not np.allclose(p.mixing, default.mixing)

    # The variant's own hover keyframe holds too.
    plant = Plant(v)
    plant.reset(keyframe="hover")
    z0 = plant.data.qpos[v.qpos_adr + 2]
    plant.step(n=1000)
    assert abs(plant.data.qpos[v.qpos_adr + 2] - z0) < 1e-6


def test_payload_variant_adds_mass(vehicle):
    v = load_vehicle(payload=0.5)
    assert v.params.mass == pytest.approx(MASS + 0.5, rel=1e-12)
    np.testing.assert_allclose(v.params.hover_command(), (MASS + 0.5) * G / (4 * K_F), rtol=1e-12)
    assert vehicle.params.mass == pytest.approx(MASS)  # the loaded default is untouched


# ------------------------------------------------------------------- Menagerie-style model test


@pytest.mark.parametrize("direction", ["bidirectional", "unidirectional"])
def test_random_controls_raise_no_mujoco_warning(direction):
    """The scene stepped 4 s with seeded random controls across the whole control range: no
    MuJoCo warning of any kind (as MuJoCo Menagerie's model test)."""
    v = load_vehicle(DEFAULT_MODEL, rotor_direction=direction)
    model = v.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(1234)
    low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    moved = 0.0
    while data.time < 4.0:
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data, 10)
        moved = max(moved, float(np.linalg.norm(data.qvel)))
    counts = [data.warning[i].number for i in range(len(data.warning))]
    assert counts == [0] * len(counts), dict(zip(mujoco.mjtWarning.__members__, counts))
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert moved > 1.0  # the controls really flew the vehicle around


# ------------------------------------------------------------------------------ bad models


def _bad_models(tmp_path):
    missing = tmp_path / "no_such_model.xml"
    malformed = tmp_path / "malformed.xml"
    malformed.write_text("<mujoco><worldbody><body name='a'>\n<geom size='0.1'/>\n</worldbody>\n")
    spec = mujoco.MjSpec.from_file(str(VEHICLE_XML))
    spec.delete(spec.actuator("rotor4"))
    spec.delete(spec.key("hover"))
    spec.compile()
    three = tmp_path / "three_rotors.xml"
    three.write_text(spec.to_xml())
    return {"missing": (missing, "not found"), "malformed": (malformed, "cannot parse"),
            "three": (three, "3 site actuators")}


@pytest.mark.parametrize("case", ["missing", "malformed", "three"])
def test_bad_model_raises_one_line_model_error(tmp_path, case):
    path, words = _bad_models(tmp_path)[case]
    with pytest.raises(ModelError) as err:
        load_vehicle(path)
    message = str(err.value)
    assert "\n" not in message
    assert words in message and str(path) in message


@pytest.mark.parametrize("case", ["missing", "malformed", "three"])
def test_bad_model_via_cli_exits_2_with_one_line(tmp_path, case, capsys):
    path, words = _bad_models(tmp_path)[case]
    status = cli.main(["compare", "--model", str(path)])
    captured = capsys.readouterr()
    assert status == 2
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("quadsim compare: error:") and words in lines[0]
    assert "Traceback" not in captured.err


# ------------------------------------------------------------------- quadsim vehicle (issue 16)


def test_quadsim_vehicle_json_of_the_x_pro_is_the_paper(capsys):
    """`quadsim vehicle --json` of the X-pro: Section 5's parameters and Eq. (6), the hover
    command m g / (4 k_f), two-way limits +-14.8^2, the file's RK4 at 1 kHz, no warning."""
    import json

    assert cli.main(["vehicle", "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    d = json.loads(captured.out)
    assert d["mass"] == pytest.approx(MASS, rel=1e-12) and d["gravity"] == pytest.approx(G)
    np.testing.assert_allclose(d["inertia"], np.diag([IX, IY, IZ]), atol=1e-12)
    np.testing.assert_allclose(d["com"], 0.0, atol=1e-12)
    np.testing.assert_allclose(d["mixing"], eq6_mixing(), atol=1e-14)
    assert d["mixing_rank"] == 4 and d["mixing_condition"] == pytest.approx(1.0)
    rotors = d["rotors"]
    np.testing.assert_allclose([r["position"] for r in rotors],
                               [[ARM, 0, 0], [0, ARM, 0], [-ARM, 0, 0], [0, -ARM, 0]], atol=1e-12)
    np.testing.assert_allclose([r["k_f"] for r in rotors], K_F, atol=1e-14)
    # Eq. (6)'s yaw row -d, +d, -d, +d (about +z_FRD, down): rotors 2 and 4 spin counter-clockwise.
    np.testing.assert_allclose([r["k_tau"] for r in rotors], [-K_TAU, K_TAU, -K_TAU, K_TAU], atol=1e-14)
    assert [r["spin"] for r in rotors] == ["cw", "ccw", "cw", "ccw"]
    assert all(r["ctrl_range"] == pytest.approx([-V_MAX**2, V_MAX**2]) and not r["one_way"] for r in rotors)
    assert d["rotor_direction"] == d["file_rotor_direction"] == "bidirectional" and d["one_way"] is False
    np.testing.assert_allclose(d["hover_command"], MASS * G / (4 * K_F), rtol=1e-12)
    assert d["hover_margin"] == pytest.approx(V_MAX**2 - MASS * G / (4 * K_F))
    # Yaw authority at hover, in closed form: zero roll and pitch moments force u2 = u4 = b and
    # u1 = u3 = a, the weight 2a + 2b = w = m g / k_f, so N = 2 k_tau (b - a) is largest with
    # b = u_max (then a = w/2 - u_max, inside the two-way range): N_max = k_tau (4 u_max - w).
    u_max, w = V_MAX**2, MASS * G / K_F
    assert d["authority"]["yaw"] == pytest.approx([-K_TAU * (4 * u_max - w), K_TAU * (4 * u_max - w)], rel=1e-9)
    assert d["physics"]["timestep"] == 0.001 and d["physics"]["integrator"] == "rk4"
    assert d["warnings"] == []


def test_built_in_vehicles_are_found_by_name_inside_the_package(tmp_path, monkeypatch):
    """``--model crazyflie2`` (and ``model = "crazyflie2"`` in a scenario file) is the shipped
    file, found through the installed package (importlib.resources), from any directory; a file
    of that name in the working directory wins, as a path."""
    from quadsim.scenario import load_scenario
    from quadsim.vehicle.model import ASSETS_DIR, model_path

    import quadsim.assets

    assert ASSETS_DIR == Path(quadsim.assets.__file__).parent
    monkeypatch.chdir(tmp_path)
    assert model_path("crazyflie2") == ASSETS_DIR / "crazyflie2" / "scene.xml"
    assert model_path("xpro") == model_path(None) == DEFAULT_MODEL
    assert load_vehicle("crazyflie2").params.mass == pytest.approx(load_vehicle(ASSETS_DIR / "crazyflie2" / "scene.xml").params.mass)
    (tmp_path / "s.toml").write_text('model = "crazyflie2"\n')
    assert model_path(load_scenario(tmp_path / "s.toml").model) == ASSETS_DIR / "crazyflie2" / "scene.xml"
    (tmp_path / "crazyflie2").write_text("not a model")
    assert model_path("crazyflie2") == Path("crazyflie2")  # the user's own file, by its path
