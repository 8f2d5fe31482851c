"""Conversions between MuJoCo's state and the paper's state vector.

MuJoCo (the plant):
    world frame z-up: x north, y west, z up; body frame FLU (x forward, y left, z up);
    free-joint ``qpos = [px, py, pz, qw, qx, qy, qz]`` (position of the body origin in the world
    [m], unit quaternion body->world in (w, x, y, z) order) and ``qvel = [vx, vy, vz, wx, wy, wz]``
    (linear velocity of the body origin in the *world* frame [m/s], angular velocity in the
    *body* frame [rad/s]).

The paper (Souanef et al. 2023, Eq. 4):
    ``x = [U V W P Q R X Y Z phi theta psi]``: body FRD velocity [m/s] and rates [rad/s],
    NED position [m], ZYX Euler angles roll-pitch-yaw [rad]; the body->NED rotation is the
    transpose of S_b in Eq. (1).

Both frame changes are the rotation by pi about the x axis, ``T = diag(1, -1, -1)``:
NED = T * world_zup and FRD = T * FLU. So a climb (MuJoCo +z) is a *negative* Z, and a yaw to
the right (positive psi) is a negative rotation about MuJoCo's z. rerun shows MuJoCo's z-up
world, so logged positions are MuJoCo's, not NED.

The per-step conversion :func:`mujoco_to_paper` is scalar maths compiled by numba
(:func:`paper_state`): the simulator's compiled loop calls it directly (well under 0.1 us); a
call from Python costs about 1.4 us, half of what the same maths on Python floats did.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Rotation by pi about x; maps z-up world to NED and FLU body axes to FRD. Its own inverse.
T_FLIP = np.diag([1.0, -1.0, -1.0])
_FLIP = np.diag(T_FLIP).copy()


def ned_to_zup(p: np.ndarray) -> np.ndarray:
    """Positions (..., 3) from NED [m] to MuJoCo's z-up world [m]: (N, E, D) -> (N, -E, -D),
    :data:`T_FLIP` applied to each row (a new array)."""
    return np.asarray(p, dtype=float) * _FLIP

# Indices into the paper state, named once so no code indexes x by bare numbers.
U, V, W, P, Q, R, X, Y, Z, PHI, THETA, PSI = range(12)
VELOCITY = slice(0, 3)
RATES = slice(3, 6)
POSITION = slice(6, 9)
EULER = slice(9, 12)
STATE_NAMES = ("U", "V", "W", "P", "Q", "R", "X", "Y", "Z", "phi", "theta", "psi")


@njit(cache=True, nogil=True)
def paper_state(qpos: np.ndarray, qvel: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Compiled body of :func:`mujoco_to_paper` (same arguments; ``out`` required); the
    simulator's compiled loop calls it directly."""
    px, py, pz, qw, qx, qy, qz = qpos[0], qpos[1], qpos[2], qpos[3], qpos[4], qpos[5], qpos[6]
    vx, vy, vz, wx, wy, wz = qvel[0], qvel[1], qvel[2], qvel[3], qvel[4], qvel[5]
    # Body(FLU)->world(z-up) rotation matrix from the unit quaternion.
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # Body velocity in FLU is R^T v_world; FRD flips y and z.
    u_b = r00 * vx + r10 * vy + r20 * vz
    v_b = -(r01 * vx + r11 * vy + r21 * vz)
    w_b = -(r02 * vx + r12 * vy + r22 * vz)
    # R_ned = T R T, so R_ned[i, j] = t_i r_ij t_j with t = (1, -1, -1). ZYX Euler of R_ned:
    # theta = -asin(R_ned[2,0]) = asin(r20), phi = atan2(R_ned[2,1], R_ned[2,2]) = atan2(r21, r22),
    # psi = atan2(R_ned[1,0], R_ned[0,0]) = atan2(-r10, r00).
    theta = math.asin(max(-1.0, min(1.0, r20)))
    phi = math.atan2(r21, r22)
    psi = math.atan2(-r10, r00)
    out[0] = u_b
    out[1] = v_b
    out[2] = w_b
    out[3] = wx
    out[4] = -wy
    out[5] = -wz
    out[6] = px
    out[7] = -py
    out[8] = -pz
    out[9] = phi
    out[10] = theta
    out[11] = psi
    return out


def mujoco_to_paper(qpos: np.ndarray, qvel: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Paper state ``x`` (12,) from one free joint's ``qpos`` (7,) and ``qvel`` (6,).

    Args:
        qpos: ``[px, py, pz, qw, qx, qy, qz]``, z-up world [m], quaternion (w, x, y, z).
        qvel: ``[vx, vy, vz, wx, wy, wz]``, world linear velocity [m/s], body FLU rates [rad/s].
        out: optional (12,) array to write into (no allocation on the control path).

    Returns:
        ``[U V W P Q R X Y Z phi theta psi]`` in body FRD / NED / ZYX Euler [m, m/s, rad, rad/s].
    """
    if out is None:
        out = np.empty(12)
    paper_state(np.asarray(qpos, dtype=float), np.asarray(qvel, dtype=float), out)
    return out


def euler_to_rotation_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body FRD -> NED rotation matrix (3, 3) for ZYX Euler angles [rad]: Rz(psi) Ry(theta) Rx(phi).

    This is the transpose of the paper's S_b, Eq. (1).
    """
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def rotation_ned_to_euler(r_ned: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``[phi, theta, psi]`` [rad] of a body FRD -> NED rotation matrix."""
    theta = math.asin(max(-1.0, min(1.0, -float(r_ned[2, 0]))))
    return np.array([math.atan2(r_ned[2, 1], r_ned[2, 2]), theta, math.atan2(r_ned[1, 0], r_ned[0, 0])])


def euler_to_quat_mujoco(phi: float, theta: float, psi: float) -> np.ndarray:
    """MuJoCo body->world quaternion (w, x, y, z) for the paper's ZYX Euler angles [rad].

    Conjugating by T_FLIP negates rotations about y and z, so the z-up quaternion is
    ``qz(-psi) * qy(-theta) * qx(phi)``.
    """
    cz, sz = math.cos(-psi / 2), math.sin(-psi / 2)
    cy, sy = math.cos(-theta / 2), math.sin(-theta / 2)
    cx, sx = math.cos(phi / 2), math.sin(phi / 2)
    return np.array(
        [
            cz * cy * cx + sz * sy * sx,
            cz * cy * sx - sz * sy * cx,
            cz * sy * cx + sz * cy * sx,
            sz * cy * cx - cz * sy * sx,
        ]
    )


def euler_rows_to_quat_mujoco(euler: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) for (N, 3) ZYX Euler angles [rad]: :func:`euler_to_quat_mujoco`
    on whole columns (one numpy pass instead of a Python call per row)."""
    e = np.asarray(euler, dtype=float)
    cx, sx = np.cos(e[:, 0] / 2), np.sin(e[:, 0] / 2)
    cy, sy = np.cos(-e[:, 1] / 2), np.sin(-e[:, 1] / 2)
    cz, sz = np.cos(-e[:, 2] / 2), np.sin(-e[:, 2] / 2)
    return np.column_stack([
        cz * cy * cx + sz * sy * sx,
        cz * cy * sx - sz * sy * cx,
        cz * sy * cx + sz * cy * sx,
        sz * cy * cx - cz * sy * sx,
    ])


def paper_to_mujoco(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free-joint ``(qpos (7,), qvel (6,))`` from a paper state ``x`` (12,); inverse of mujoco_to_paper."""
    x = np.asarray(x, dtype=float)
    r_ned = euler_to_rotation_ned(x[PHI], x[THETA], x[PSI])
    qpos = np.empty(7)
    qpos[0:3] = T_FLIP @ x[POSITION]
    qpos[3:7] = euler_to_quat_mujoco(x[PHI], x[THETA], x[PSI])
    qvel = np.empty(6)
    qvel[0:3] = T_FLIP @ (r_ned @ x[VELOCITY])
    qvel[3:6] = T_FLIP @ x[RATES]
    return qpos, qvel
