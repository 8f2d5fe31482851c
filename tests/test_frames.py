"""Frame conversions between MuJoCo's state and the paper's x = [U V W P Q R X Y Z phi theta psi].

MuJoCo: z-up world (x north, y west, z up), body FLU, quaternion (w, x, y, z) body->world,
world-frame linear velocity, body-frame angular velocity. Paper: body FRD, NED, ZYX Euler.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsim import frames
from quadsim.frames import (
    PHI,
    PSI,
    THETA,
    euler_to_quat_mujoco,
    euler_to_rotation_ned,
    mujoco_to_paper,
    paper_to_mujoco,
    rotation_ned_to_euler,
)

RNG_SEED = 20230619


def _quat_about(axis: str, angle: float) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation by ``angle`` [rad] about world axis x, y or z."""
    q = np.zeros(4)
    q[0] = math.cos(angle / 2)
    q[1 + "xyz".index(axis)] = math.sin(angle / 2)
    return q


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Body->world rotation of a MuJoCo quaternion, written independently of quadsim.frames."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    )


def _random_paper_states(rng: np.random.Generator, n: int) -> np.ndarray:
    x = rng.normal(size=(n, 12)) * 3.0
    x[:, PHI] = rng.uniform(-math.pi + 1e-3, math.pi - 1e-3, n)
    x[:, THETA] = rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, n)
    x[:, PSI] = rng.uniform(-math.pi + 1e-3, math.pi - 1e-3, n)
    return x


def _level(qpos_xyz=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([*qpos_xyz, *quat], dtype=float)


# ---------------------------------------------------------------------------------- round trips


def test_paper_to_mujoco_to_paper_round_trip():
    rng = np.random.default_rng(RNG_SEED)
    for x in _random_paper_states(rng, 500):
        qpos, qvel = paper_to_mujoco(x)
        assert abs(np.linalg.norm(qpos[3:7]) - 1.0) < 1e-14
        back = mujoco_to_paper(qpos, qvel)
        np.testing.assert_allclose(back, x, rtol=0, atol=1e-12)


def test_mujoco_to_paper_to_mujoco_round_trip_with_quaternion_sign():
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(500):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        qpos = np.concatenate([rng.normal(size=3) * 5.0, quat])
        qvel = rng.normal(size=6) * 2.0
        x = mujoco_to_paper(qpos, qvel)
        # q and -q are the same rotation: the same paper state.
        x_neg = mujoco_to_paper(np.concatenate([qpos[:3], -quat]), qvel)
        np.testing.assert_allclose(x_neg, x, rtol=0, atol=1e-12)
        qpos_back, qvel_back = paper_to_mujoco(x)
        np.testing.assert_allclose(qpos_back[:3], qpos[:3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(qvel_back, qvel, rtol=0, atol=1e-12)
        # The quaternion comes back up to its sign.
        sign = 1.0 if np.dot(qpos_back[3:7], quat) >= 0 else -1.0
        np.testing.assert_allclose(sign * qpos_back[3:7], quat, rtol=0, atol=1e-12)


def test_out_argument_is_written_in_place():
    qpos = _level((1.0, 2.0, 3.0))
    qvel = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    out = np.full(12, np.nan)
    ret = mujoco_to_paper(qpos, qvel, out=out)
    assert ret is out
    np.testing.assert_array_equal(out, mujoco_to_paper(qpos, qvel))


def test_euler_rotation_round_trip_and_quaternion_agree():
    rng = np.random.default_rng(RNG_SEED + 2)
    t = frames.T_FLIP
    for x in _random_paper_states(rng, 200):
        phi, theta, psi = x[frames.EULER]
        r_ned = euler_to_rotation_ned(phi, theta, psi)
        np.testing.assert_allclose(r_ned @ r_ned.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(rotation_ned_to_euler(r_ned), [phi, theta, psi], atol=1e-12)
        # The MuJoCo quaternion is the same rotation seen in z-up / FLU axes: R_zup = T R_ned T.
        r_zup = _quat_to_matrix(euler_to_quat_mujoco(phi, theta, psi))
        np.testing.assert_allclose(r_zup, t @ r_ned @ t, atol=1e-14)


def test_rotation_is_transpose_of_the_papers_s_b():
    """Eq. (1): S_b maps NED to body; euler_to_rotation_ned is its transpose (body -> NED)."""
    rng = np.random.default_rng(RNG_SEED + 3)
    for phi, theta, psi in rng.uniform(-1.2, 1.2, size=(50, 3)):
        cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                                  math.cos(psi), math.sin(psi))
        s_b = np.array(
            [
                [ct * cp, ct * sp, -st],
                [sf * st * cp - cf * sp, cf * cp + sf * st * sp, ct * sf],
                [cf * st * cp + sf * sp, cf * st * sp - sf * cp, ct * cf],
            ]
        )
        np.testing.assert_allclose(euler_to_rotation_ned(phi, theta, psi), s_b.T, atol=1e-15)


# ------------------------------------------------------------------------- one case per axis


@pytest.mark.parametrize("angle", [0.3, -0.7])
def test_yaw_mujoco_positive_about_z_is_negative_psi(angle):
    x = mujoco_to_paper(_level(quat=_quat_about("z", angle)), np.zeros(6))
    assert x[PSI] == pytest.approx(-angle, abs=1e-14)
    assert x[PHI] == pytest.approx(0.0, abs=1e-14)
    assert x[THETA] == pytest.approx(0.0, abs=1e-14)


def test_yaw_right_turns_nose_east():
    """psi > 0 is a yaw to the right: from north toward east, i.e. toward MuJoCo's -y (y is west)."""
    qpos, _ = paper_to_mujoco(np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.4]))
    nose = _quat_to_matrix(qpos[3:7])[:, 0]  # body x axis in the z-up world
    assert nose[0] > 0 and nose[1] < 0
    assert math.atan2(-nose[1], nose[0]) == pytest.approx(0.4, abs=1e-14)


@pytest.mark.parametrize("angle", [0.25, -0.6])
def test_nose_up_pitch_is_positive_theta(angle):
    """A nose-up pitch raises the body x axis toward MuJoCo's +z: a *negative* rotation about
    MuJoCo's y (y left) and a positive theta in FRD."""
    quat = _quat_about("y", -angle)
    nose = _quat_to_matrix(quat)[:, 0]
    assert np.sign(nose[2]) == np.sign(angle)  # angle > 0: nose up
    x = mujoco_to_paper(_level(quat=quat), np.zeros(6))
    assert x[THETA] == pytest.approx(angle, abs=1e-14)
    assert x[PHI] == pytest.approx(0.0, abs=1e-14)
    assert x[PSI] == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("angle", [0.35, -0.5])
def test_right_wing_down_roll_is_positive_phi(angle):
    """phi > 0 puts the right wing (MuJoCo body -y) down: a positive rotation about MuJoCo's x."""
    quat = _quat_about("x", angle)
    right_wing = _quat_to_matrix(quat) @ np.array([0.0, -1.0, 0.0])
    assert np.sign(right_wing[2]) == -np.sign(angle)  # angle > 0: right wing below the origin
    x = mujoco_to_paper(_level(quat=quat), np.zeros(6))
    assert x[PHI] == pytest.approx(angle, abs=1e-14)
    assert x[THETA] == pytest.approx(0.0, abs=1e-14)
    assert x[PSI] == pytest.approx(0.0, abs=1e-14)


def test_climb_is_negative_z_and_positions_map_to_ned():
    qpos = _level((1.5, 2.0, 5.0))  # 1.5 m north, 2 m west, 5 m up
    qvel = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # climbing at 1 m/s
    x = mujoco_to_paper(qpos, qvel)
    assert x[frames.X] == pytest.approx(1.5)
    assert x[frames.Y] == pytest.approx(-2.0)  # west is negative east
    assert x[frames.Z] == pytest.approx(-5.0)
    assert x[frames.W] == pytest.approx(-1.0)  # level: body down-velocity is minus the climb rate
    assert x[frames.U] == pytest.approx(0.0) and x[frames.V] == pytest.approx(0.0)


def test_body_rates_map_flu_to_frd():
    qvel = np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.3])  # body FLU rates
    x = mujoco_to_paper(_level(quat=_quat_about("z", 0.8)), qvel)
    np.testing.assert_allclose(x[frames.RATES], [0.1, -0.2, -0.3], atol=1e-15)


def test_forward_flight_while_yawed_is_positive_u():
    """Yawed 90 deg right (nose east, MuJoCo -y) and flying along the nose at 2 m/s."""
    quat = _quat_about("z", -math.pi / 2)
    qvel = np.array([0.0, -2.0, 0.0, 0.0, 0.0, 0.0])  # world velocity toward east
    x = mujoco_to_paper(_level(quat=quat), qvel)
    assert x[PSI] == pytest.approx(math.pi / 2, abs=1e-14)
    np.testing.assert_allclose(x[frames.VELOCITY], [2.0, 0.0, 0.0], atol=1e-14)
    # Flying to the vehicle's right (south, MuJoCo -x, when the nose points east) is +V.
    x_south = mujoco_to_paper(_level(quat=quat), np.array([-2.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(x_south[frames.VELOCITY], [0.0, 2.0, 0.0], atol=1e-14)
    # The same eastward world velocity at zero yaw (nose north) is a slide to the right: +V.
    x_level = mujoco_to_paper(_level(), qvel)
    np.testing.assert_allclose(x_level[frames.VELOCITY], [0.0, 2.0, 0.0], atol=1e-14)


def test_column_quaternions_match_the_scalar_conversion():
    rng = np.random.default_rng(0)
    euler = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], size=(200, 3))
    expected = np.array([frames.euler_to_quat_mujoco(*e) for e in euler])
    np.testing.assert_allclose(frames.euler_rows_to_quat_mujoco(euler), expected, rtol=0, atol=1e-15)
