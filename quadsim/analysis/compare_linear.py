"""``quadsim compare``'s linearisation check (:mod:`quadsim.analysis.compare`): finite-difference
Jacobians of the plant at hover (``mujoco.mjd_transitionFD`` of the semi-implicit Euler step,
and central differences of the RK4 step), converted to the paper's continuous-time
coordinates, against the closed-form A, B of Eq. (8).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import scipy.linalg

from quadsim import frames
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.analysis.open_loop import _compared_vehicle, _hover_state
from quadsim.errors import ConfigError
from quadsim.plant.physics import Plant
from quadsim.vehicle.model import Vehicle

#: Central-difference step of the linearisations (state tangent and command).
FD_EPS = 1e-6


def tangent_to_paper_jacobian(vehicle: Vehicle, qpos0: np.ndarray, qvel0: np.ndarray, eps: float = FD_EPS):
    """(12, 12) Jacobian of the paper state with respect to MuJoCo's tangent state at (qpos0, qvel0).

    Column j perturbs MuJoCo's tangent coordinate j (``dq`` via ``mj_integratePos``, then
    ``dv``) and differentiates :func:`quadsim.frames.mujoco_to_paper` centrally.
    Only the free joint is perturbed (the vehicle has no other degrees of freedom).
    """
    m = vehicle.model
    nv = m.nv
    if nv != 6:
        raise ConfigError(f"compare needs a vehicle whose only joint is its free joint (nv = 6), not {nv}")
    q, v = vehicle.qpos_adr, vehicle.qvel_adr

    def paper(dx: np.ndarray) -> np.ndarray:
        qpos = qpos0.copy()
        mujoco.mj_integratePos(m, qpos, dx[:nv], 1.0)
        qvel = qvel0 + dx[nv:]
        return frames.mujoco_to_paper(qpos[q : q + 7], qvel[v : v + 6])

    jac = np.zeros((12, 2 * nv))
    for j in range(2 * nv):
        dx = np.zeros(2 * nv)
        dx[j] = eps
        jac[:, j] = (paper(dx) - paper(-dx)) / (2 * eps)
    return jac


def continuous_from_euler(a_d: np.ndarray, b_d: np.ndarray, dt: float, nv: int):
    """Exact continuous-time Jacobians from MuJoCo's semi-implicit Euler step at an equilibrium.

    The step is ``v+ = v + dt a(q, v, u)``, ``q+ = q (+) dt v+``; linearised in tangent
    coordinates with ``J = [[J_qq, J_qv], [J_vq, J_vv]]`` and ``J_vu`` the continuous Jacobians,
    ``dv+ = dv + dt (J_vq dq + J_vv dv + J_vu du)`` and ``dq+ = dq + dt (J_qq dq + J_qv dv+)``.
    Solving these for J (no truncation error, unlike ``(A_d - I) / dt``):

    Returns:
        (A (2nv, 2nv), B (2nv, nu)) of ``d/dt [dq, dv] = A [dq, dv] + B du``.
    """
    eye = np.eye(nv)
    j_vq = a_d[nv:, :nv] / dt
    j_vv = (a_d[nv:, nv:] - eye) / dt
    j_vu = b_d[nv:] / dt
    j_qv = (a_d[:nv, nv:] / dt) @ np.linalg.inv(eye + dt * j_vv)
    j_qq = (a_d[:nv, :nv] - eye - dt * dt * j_qv @ j_vq) / dt
    # The scheme has no direct input term in the position update (q+ depends on u only through
    # v+), so J_qu is zero by construction; recovering it from b_d[:nv] = dt^2 J_qv J_vu would
    # divide finite-difference noise by dt^2.
    j_qu = np.zeros_like(j_vu)
    a = np.block([[j_qq, j_qv], [j_vq, j_vv]])
    b = np.vstack([j_qu, j_vu])
    return a, b


def continuous_from_zoh(a_d: np.ndarray, b_d: np.ndarray, dt: float):
    """Continuous (A, B) whose zero-order-hold discretisation is (A_d, B_d).

    ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]]``, so one matrix logarithm of the
    augmented transition matrix gives both A and B. Exact for a scheme that is the matrix
    exponential; RK4's map is its fourth-order Taylor polynomial, which equals the exponential
    when A^5 = 0 (the hover linearisation has A^4 = 0).
    """
    n, nu = b_d.shape
    aug = np.zeros((n + nu, n + nu))
    aug[:n, :n] = a_d
    aug[:n, n:] = b_d
    aug[n:, n:] = np.eye(nu)
    log = scipy.linalg.logm(aug)
    log = np.real_if_close(log, tol=1e6)
    if np.iscomplexobj(log):
        raise RuntimeError("matrix logarithm of the transition matrix is not real")
    log = log / dt
    return log[:n, :n], log[:n, n:]


def _step_jacobian_fd(model: mujoco.MjModel, data: mujoco.MjData, eps: float = FD_EPS):
    """Central differences of one ``mj_step`` in MuJoCo's tangent coordinates, any integrator.

    Same conventions as ``mjd_transitionFD`` (perturb with ``mj_integratePos``, difference with
    ``mj_differentiatePos``), written out because mjd_transitionFD refuses RK4.
    """
    nv, nu = model.nv, model.nu
    qpos0, qvel0, ctrl0 = data.qpos.copy(), data.qvel.copy(), data.ctrl.copy()
    time0 = data.time
    work = mujoco.MjData(model)

    def step(dx: np.ndarray, du: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(model, work)
        work.qpos[:] = qpos0
        mujoco.mj_integratePos(model, work.qpos, dx[:nv], 1.0)
        work.qvel[:] = qvel0 + dx[nv:]
        work.ctrl[:] = ctrl0 + du
        work.time = time0
        mujoco.mj_step(model, work)
        return work.qpos.copy(), work.qvel.copy()

    q_ref, v_ref = step(np.zeros(2 * nv), np.zeros(nu))

    def tangent(out: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        dq = np.zeros(nv)
        mujoco.mj_differentiatePos(model, dq, 1.0, q_ref, out[0])
        return np.concatenate([dq, out[1] - v_ref])

    a_d = np.zeros((2 * nv, 2 * nv))
    b_d = np.zeros((2 * nv, nu))
    for j in range(2 * nv):
        dx = np.zeros(2 * nv)
        dx[j] = eps
        a_d[:, j] = (tangent(step(dx, np.zeros(nu))) - tangent(step(-dx, np.zeros(nu)))) / (2 * eps)
    for j in range(nu):
        du = np.zeros(nu)
        du[j] = eps
        b_d[:, j] = (tangent(step(np.zeros(2 * nv), du)) - tangent(step(np.zeros(2 * nv), -du))) / (2 * eps)
    return a_d, b_d


def _relative_difference(a_fd, b_fd, a, b) -> dict[str, float]:
    ra = float(np.max(np.abs(a_fd - a)) / np.max(np.abs(a)))
    rb = float(np.max(np.abs(b_fd - b)) / np.max(np.abs(b)))
    return {"A": ra, "B": rb, "max": max(ra, rb)}


def linearisation(vehicle: Vehicle, timestep: float | None = None) -> dict[str, Any]:
    """Finite-difference linearisations of the plant at hover vs the analytic A, B of Eq. (8).

    Returns a dict with the paper-coordinate matrices (``A``, ``B`` analytic; ``A_fd``, ``B_fd``
    from mjd_transitionFD; ``A_rk4``, ``B_rk4`` from the RK4 step) and their relative
    differences, at ``timestep`` [s] (default the file's).
    """
    timestep = float(vehicle.model.opt.timestep) if timestep is None else timestep
    analytic = AnalyticModel(vehicle.params)
    a, b = analytic.linearise()
    actuators = vehicle.actuator_ids

    def at_hover(integrator: str) -> Plant:
        plant = Plant(_compared_vehicle(vehicle), timestep=timestep, integrator=integrator)
        _hover_state(plant)
        plant.data.ctrl[:] = 0.0
        plant.set_command(analytic.trim())
        mujoco.mj_forward(plant.model, plant.data)
        return plant

    # mjd_transitionFD of the semi-implicit Euler step.
    euler = at_hover("euler")
    m, d = euler.model, euler.data
    nv, nu = m.nv, m.nu
    jac = tangent_to_paper_jacobian(euler.vehicle, d.qpos.copy(), d.qvel.copy())
    jac_inv = np.linalg.inv(jac)
    a_d = np.zeros((2 * nv + m.na, 2 * nv + m.na))
    b_d = np.zeros((2 * nv + m.na, nu))
    mujoco.mjd_transitionFD(m, d, FD_EPS, 1, a_d, b_d, None, None)
    a_mj, b_mj = continuous_from_euler(a_d[: 2 * nv, : 2 * nv], b_d[: 2 * nv], euler.dt, nv)
    a_fd = jac @ a_mj @ jac_inv
    b_fd = (jac @ b_mj)[:, actuators]

    # The RK4 step the plant flies, through the matrix logarithm.
    rk4 = at_hover("rk4")
    a_d4, b_d4 = _step_jacobian_fd(rk4.model, rk4.data)
    a_mj4, b_mj4 = continuous_from_zoh(a_d4, b_d4, rk4.dt)
    a_rk4 = jac @ a_mj4 @ jac_inv
    b_rk4 = (jac @ b_mj4)[:, actuators]

    return {
        "A": a,
        "B": b,
        "A_fd": a_fd,
        "B_fd": b_fd,
        "A_rk4": a_rk4,
        "B_rk4": b_rk4,
        "transitionFD": _relative_difference(a_fd, b_fd, a, b),
        "rk4_step": _relative_difference(a_rk4, b_rk4, a, b),
        # Cross-check of the conversion: the naive first-order (A_d - I)/dt of the RK4 step.
        "rk4_first_order": _relative_difference(
            jac @ ((a_d4 - np.eye(2 * nv)) / rk4.dt) @ jac_inv, (jac @ (b_d4 / rk4.dt))[:, actuators], a, b
        ),
    }
