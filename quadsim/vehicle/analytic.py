"""The paper's analytic quadrotor model, built from :class:`~quadsim.vehicle.model.VehicleParams`.

- :meth:`AnalyticModel.rhs` is the nonlinear Newton-Euler model, Eqs. (3), (5) and (6):
  ``xdot = f(x, u)`` with the paper state ``x = [U V W P Q R X Y Z phi theta psi]`` (body FRD,
  NED, ZYX Euler; see :mod:`quadsim.frames`) and the rotor commands ``u`` [V^2].
- :meth:`AnalyticModel.trim` is the hover equilibrium ``u_eq``.
- :meth:`AnalyticModel.linearise` gives the hover linearisation of Eq. (8), A (12x12) and
  B (12x4), in deviations from the trim: ``d(dx)/dt = A dx + B du``.

Like the paper, the model puts the body origin at the centre of mass; the forces and moments
of each rotor are the columns of ``VehicleParams.wrench`` (Eq. 6 for the X-pro, Eq. 19 when the
CoM is shifted).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadsim import frames
from quadsim.vehicle.params import VehicleParams


@dataclass(frozen=True)
class AnalyticModel:
    """Rigid-body model of Eq. (5) with the mixing of Eq. (6), derived from vehicle parameters."""

    params: VehicleParams
    _inertia_inv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_inertia_inv", np.linalg.inv(self.params.inertia))

    @property
    def n_inputs(self) -> int:
        return self.params.wrench.shape[1]

    def rhs(self, x: np.ndarray, u: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
        """Time derivative of the paper state, Eq. (5).

        Args:
            x: (12,) paper state [m/s, rad/s, m, rad].
            u: (4,) total rotor commands [V^2] (not deviations).
            extra: optional (6,) wrench added to the rotors', body FRD: force [N] and moment
                about the CoM [N m] (the air's drag terms, :func:`quadsim.plant.air.air_wrench`).

        Returns:
            (12,) dx/dt.
        """
        p = self.params
        vel = x[frames.VELOCITY]
        omega = x[frames.RATES]
        phi, theta, psi = x[frames.EULER]
        r_ned = frames.euler_to_rotation_ned(phi, theta, psi)
        wrench = p.wrench @ u
        if extra is not None:
            wrench = wrench + extra
        # Eq. (2): gravity in body axes, F_g = m S_b [0 0 g]^T = m R_ned^T [0 0 g]^T.
        f_body = wrench[0:3] + p.mass * p.gravity * r_ned[2, :]
        moment = wrench[3:6]
        vel_dot = f_body / p.mass - np.cross(omega, vel)
        omega_dot = self._inertia_inv @ (moment - np.cross(omega, p.inertia @ omega))
        pos_dot = r_ned @ vel
        sf, cf = np.sin(phi), np.cos(phi)
        tt, ct = np.tan(theta), np.cos(theta)
        euler_dot = np.array(
            [
                omega[0] + tt * (sf * omega[1] + cf * omega[2]),
                cf * omega[1] - sf * omega[2],
                (sf * omega[1] + cf * omega[2]) / ct,
            ]
        )
        return np.concatenate([vel_dot, omega_dot, pos_dot, euler_dot])

    def trim(self) -> np.ndarray:
        """Hover trim ``u_eq`` (4,) [V^2]: thrust equals weight, zero moments, x_eq = 0."""
        return self.params.hover_command()

    def linearise(self) -> tuple[np.ndarray, np.ndarray]:
        """Hover linearisation of Eq. (8): ``A`` (12, 12) and ``B`` (12, 4) in closed form.

        A has Udot = -g theta, Vdot = g phi and the kinematic identities Xdot = U ... psidot = R;
        B = B_f * mixing, with the force rows divided by m and the moment rows by I.
        """
        p = self.params
        g = p.gravity
        a = np.zeros((12, 12))
        a[frames.U, frames.THETA] = -g
        a[frames.V, frames.PHI] = g
        a[6:12, 0:6] = np.eye(6)
        b = np.zeros((12, self.n_inputs))
        b[0:3] = p.wrench[0:3] / p.mass
        b[3:6] = self._inertia_inv @ p.wrench[3:6]
        return a, b

    def linearise_numerically(self, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Central-difference Jacobians of :meth:`rhs` at the hover trim (for checking Eq. 8)."""
        x0 = np.zeros(12)
        u0 = self.trim()
        a = np.zeros((12, 12))
        b = np.zeros((12, self.n_inputs))
        for j in range(12):
            dx = np.zeros(12)
            dx[j] = eps
            a[:, j] = (self.rhs(x0 + dx, u0) - self.rhs(x0 - dx, u0)) / (2 * eps)
        for j in range(self.n_inputs):
            du = np.zeros(self.n_inputs)
            du[j] = eps
            b[:, j] = (self.rhs(x0, u0 + du) - self.rhs(x0, u0 - du)) / (2 * eps)
        return a, b


#: Output matrix C (4, 12) selecting [X, Y, Z, psi] (Section 2): the only four outputs for which
#: C A_m^-1 B is invertible, so the reference prefilter K_g exists.
def output_matrix() -> np.ndarray:
    c = np.zeros((4, 12))
    for row, idx in enumerate((frames.X, frames.Y, frames.Z, frames.PSI)):
        c[row, idx] = 1.0
    return c
