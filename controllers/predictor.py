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
:mod:`quadsim.controllers.models`). omega is diagonal, one effectiveness per rotor, which is what a
loss of effectiveness is; a full 4x4 omega wanders at Gamma = 1000 (paper notes).

Discretisation at the control period dt (stable at Gamma = 1000, where forward Euler on the
whole predictor/adaptation loop is not): each step first updates the estimates from the
current prediction error (Euler step of the adaptation law, projected and clipped), then
advances the predictor exactly (zero-order hold of A_m, precomputed) using the *new*
estimates. This semi-implicit (symplectic) ordering keeps the lightly damped
estimator modes near 240 rad/s stable at dt = 1 ms.

The arithmetic is in :mod:`quadsim.controllers.kernels` (compiled loops over all models, one
implementation shared with the simulator's compiled loop); this class owns the arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.controllers import kernels
from quadsim.controllers.design import Design


@dataclass(frozen=True)
class AdaptationBounds:
    """Boxes of the projection operator (Section 5 values by default)."""

    omega: tuple[float, float] = (0.25, 1.25)
    theta: float = 25.0
    sigma: float = 30.0
    sigma_u: float = 30.0


class PredictorBank:
    """M state predictors with their estimates, stacked on a leading model axis.

    Attributes (after :meth:`reset`), views into one packed buffer (write into them, do not
    rebind them; see :mod:`quadsim.controllers.kernels`):
        xhat: (M, 12) predicted states (paper frame).
        omega: (M, 4) diagonal input-gain estimates.
        theta: (M, 4, 12) state-dependent uncertainty estimates.
        sigma: (M, 4) matched disturbance estimates [V^2, ctrl units].
        sigma_u: (M, 8) unmatched disturbance estimates.
        xtilde: (M, 12) last prediction error xhat - x.

    ``gamma`` and ``bounds`` are fixed at construction, both per design unit (``design.command_unit``
    ctrl units; :func:`quadsim.controllers.design.command_unit`): ``effective_bounds`` are the boxes
    in ctrl units. The methods run
    the kernels of :mod:`quadsim.controllers.kernels`; :class:`~quadsim.controllers.adaptive.AdaptiveController`'s
    step calls those kernels on the bank's buffer directly (overriding a method here does not
    change it).
    """

    def __init__(self, design: Design, n_models: int, gamma: float, bounds: AdaptationBounds):
        self.design = design
        self.m = n_models
        self.gamma = float(gamma)
        self.bounds = bounds
        d = design
        self.packed = kernels.PackedArrays(kernels.bank_shapes(n_models))
        # omega, sigma and drive padded, theta stored column by column (kernels.bank_shapes): the
        # arrays they hold, as everyone else sees them.
        f = self.packed.views = kernels.bank_arrays(self.packed.views, n_models)
        f["zoh"][:] = np.hstack([d.phi, d.gam @ d.b, d.gam @ d.b_u])  # [Phi | Gamma_d B | Gamma_d B_u]
        f["gradient"][:] = np.vstack([(d.p @ d.b).T, (d.p @ d.b_u).T])  # [B^T P; B_u^T P]
        f["zoh_t"][:, :12] = f["zoh"].T  # the same numbers, column k of zoh contiguous (kernels.advance);
        # its last LANES - 12 columns stay zero (padding: the predictor's rows in whole vectors)
        f["gradient_t"][:, :12] = f["gradient"].T  # the same, for kernels.adapt
        # Gamma and the boxes are stated per design unit (u_ref ctrl units, Design.command_unit): theta
        # and sigma, in ctrl units, get Gamma u_ref^2 and boxes u_ref times theirs; omega and sigma_u
        # are unit-free. u_ref = 1 (the X-pro) leaves every number as given.
        u_ref = float(getattr(d, "command_unit", 1.0))
        self.effective_bounds = AdaptationBounds(bounds.omega, bounds.theta * u_ref, bounds.sigma * u_ref,
                                                 bounds.sigma_u)
        f["params"][:] = [self.gamma, d.dt, bounds.omega[0], bounds.omega[1], bounds.theta * u_ref,
                          bounds.sigma * u_ref, bounds.sigma_u, kernels.PROJECTION_EPS,
                          self.gamma * (u_ref * u_ref)]
        self.xhat = f["xhat"]
        self.omega = f["omega"]
        self.theta = f["theta"]
        self.sigma = f["sigma"]
        self.sigma_u = f["sigma_u"]
        self.xtilde = f["xtilde"]
        self.omega[:] = 1.0

    def reset(self, x0: np.ndarray) -> None:
        self.xhat[:] = x0
        self.omega[:] = 1.0
        self.theta[:] = 0.0
        self.sigma[:] = 0.0
        self.sigma_u[:] = 0.0
        self.xtilde[:] = 0.0

    def reset_model(self, i: int) -> None:
        """Restart model i's estimates from their priors (omega = 1, theta = sigma = 0)."""
        kernels.bank_reset_model(i, self.packed.buf)

    def error(self, x: np.ndarray) -> np.ndarray:
        """Prediction errors xtilde (M, 12) for the measured state x (12,)."""
        kernels.bank_error(np.asarray(x, dtype=float), self.packed.buf)
        return self.xtilde

    def adapt(self, x: np.ndarray, v_prev: np.ndarray) -> None:
        """One adaptation step (Eq. 15/24) from the current xtilde and the inputs v_prev (M, 4)
        that drove the predictors to it."""
        kernels.bank_adapt(np.asarray(x, dtype=float), np.asarray(v_prev, dtype=float), self.packed.buf)

    def matched(self, x: np.ndarray) -> np.ndarray:
        """theta_i x + sigma_i (M, 4): the matched uncertainty estimate without the omega term."""
        return kernels.bank_matched(np.asarray(x, dtype=float), self.packed.buf, np.empty((self.m, 4)))

    def predict(self, x: np.ndarray, v: np.ndarray) -> None:
        """Advance every predictor by dt with inputs v (M, 4) (zero-order hold, exact for A_m)."""
        kernels.bank_predict(np.asarray(x, dtype=float), np.asarray(v, dtype=float), self.packed.buf)
