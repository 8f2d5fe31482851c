"""State predictors and adaptation laws of the L1 controller, for a bank of M models at once.

For each model i (M = 1 for the single-model controller) this is the state predictor of
Eq. (14)/(23),

    d(xhat_i)/dt = A_m xhat_i + B (omega_i v_i + theta_i x + sigma_i) + B_u sigma_u_i,

and the adaptation laws of Eq. (15)/(24) with xtilde_i = xhat_i - x,

    d(omega_i)/dt   = Gamma Proj(omega_i,   -(B^T P xtilde_i) * v_i)      (diagonal omega)
    d(theta_i)/dt   = Gamma Proj(theta_i,   -(B^T P xtilde_i) x^T)
    d(sigma_i)/dt   = Gamma Proj(sigma_i,   -(B^T P xtilde_i))
    d(sigma_u_i)/dt = Gamma Proj(sigma_u_i, -(B_u^T P xtilde_i)).

v_i is the adaptive input *actually applied*, expressed in model i's coordinates (see
:mod:`controllers.models`). omega is diagonal, one effectiveness per rotor, which is what a
loss of effectiveness is; a full 4x4 omega wanders at Gamma = 1000 (paper notes).

Discretisation at the control period dt (stable at Gamma = 1000, where forward Euler on the
whole predictor/adaptation loop is not): each step first updates the estimates from the
current prediction error (Euler step of the adaptation law, projected and clipped), then
advances the predictor exactly (zero-order hold of A_m, precomputed) using the *new*
estimates. This semi-implicit (symplectic) ordering keeps the lightly damped
estimator modes near 240 rad/s stable at dt = 1 ms.

All models are updated together as stacked arrays, so M models cost little more than one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.design import Design
from controllers.projection import bounded_step


@dataclass(frozen=True)
class AdaptationBounds:
    """Boxes of the projection operator (Section 5 values by default)."""

    omega: tuple[float, float] = (0.25, 1.25)
    theta: float = 25.0
    sigma: float = 30.0
    sigma_u: float = 30.0


class PredictorBank:
    """M state predictors with their estimates, stacked on a leading model axis.

    Attributes (after :meth:`reset`):
        xhat: (M, 12) predicted states (paper frame).
        omega: (M, 4) diagonal input-gain estimates.
        theta: (M, 4, 12) state-dependent uncertainty estimates.
        sigma: (M, 4) matched disturbance estimates [V^2].
        sigma_u: (M, 8) unmatched disturbance estimates.
        xtilde: (M, 12) last prediction error xhat - x.
    """

    def __init__(self, design: Design, n_models: int, gamma: float, bounds: AdaptationBounds,
                 adapt_theta: bool = True, adapt_unmatched: bool = True):
        self.design = design
        self.m = n_models
        self.gamma = float(gamma)
        self.bounds = bounds
        self.adapt_theta = adapt_theta
        self.adapt_unmatched = adapt_unmatched
        d = design
        self._pb = d.p @ d.b  # (12, 4)
        self._pbu = d.p @ d.b_u  # (12, 8)
        self._phi_t = d.phi.T.copy()
        self._gb_t = (d.gam @ d.b).T.copy()  # (4, 12)
        self._gbu_t = (d.gam @ d.b_u).T.copy()  # (8, 12)
        self.xhat = np.zeros((n_models, 12))
        self.omega = np.ones((n_models, 4))
        self.theta = np.zeros((n_models, 4, 12))
        self.sigma = np.zeros((n_models, 4))
        self.sigma_u = np.zeros((n_models, 8))
        self.xtilde = np.zeros((n_models, 12))

    def reset(self, x0: np.ndarray) -> None:
        self.xhat[:] = x0
        self.omega[:] = 1.0
        self.theta[:] = 0.0
        self.sigma[:] = 0.0
        self.sigma_u[:] = 0.0
        self.xtilde[:] = 0.0

    def reset_model(self, i: int) -> None:
        """Restart model i's estimates from their priors (omega = 1, theta = sigma = 0)."""
        self.omega[i] = 1.0
        self.theta[i] = 0.0
        self.sigma[i] = 0.0
        self.sigma_u[i] = 0.0

    def error(self, x: np.ndarray) -> np.ndarray:
        """Prediction errors xtilde (M, 12) for the measured state x (12,)."""
        np.subtract(self.xhat, x, out=self.xtilde)
        return self.xtilde

    def adapt(self, x: np.ndarray, v_prev: np.ndarray) -> None:
        """One adaptation step (Eq. 15/24) from the current xtilde and the inputs v_prev (M, 4)
        that drove the predictors to it."""
        dt, gam, b = self.design.dt, self.gamma, self.bounds
        g = self.xtilde @ self._pb  # (M, 4) = (B^T P xtilde)^T
        bounded_step(self.omega, -gam * g * v_prev, dt, b.omega[0], b.omega[1])
        if self.adapt_theta:
            bounded_step(self.theta, -gam * g[:, :, None] * x[None, None, :], dt, -b.theta, b.theta)
        bounded_step(self.sigma, -gam * g, dt, -b.sigma, b.sigma)
        if self.adapt_unmatched:
            bounded_step(self.sigma_u, -gam * (self.xtilde @ self._pbu), dt, -b.sigma_u, b.sigma_u)

    def matched(self, x: np.ndarray) -> np.ndarray:
        """theta_i x + sigma_i (M, 4): the matched uncertainty estimate without the omega term."""
        return self.theta @ x + self.sigma

    def predict(self, x: np.ndarray, v: np.ndarray) -> None:
        """Advance every predictor by dt with inputs v (M, 4) (zero-order hold, exact for A_m)."""
        drive = self.omega * v + self.matched(x)
        self.xhat = self.xhat @ self._phi_t + drive @ self._gb_t + self.sigma_u @ self._gbu_t
