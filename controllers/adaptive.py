"""Adaptive controllers built from a predictor bank, a control law and a switching rule.

One class serves the four adaptive controllers of the paper:

=========  ======================  =====================  ==========
name       models                  control law            Gamma
=========  ======================  =====================  ==========
l1         nominal                 L1 low-pass (16)-(17)  1000
mm-l1      nominal + 4 degraded    L1 low-pass (25)-(26)  1000
mrac       nominal                 certainty equivalence  50
mm-mrac    nominal + 4 degraded    certainty equivalence  50
=========  ======================  =====================  ==========

With one model nothing switches and the loop is exactly Eqs. (10)-(17). The MRAC is the
indirect (predictor-based) MRAC that the paper compares with (its ref. [48], Tan, Tao & Qi):
the same identifier, with the control computed from the estimates by certainty equivalence,
``u = omega_hat^-1 (K_g r - theta_hat x - sigma_hat)``, i.e. without the L1 low-pass filter.

Each control step, for the measured state x and reference r:

1. every model's prediction error and adaptation (:class:`~controllers.estimator.PredictorBank`);
2. the switching costs J_i of Eq. (27) and, past the dwell time, a switch to the model with the
   lowest cost if it beats the active model's by the hysteresis factor;
3. the active model's control law gives u_a, and the command
   ``u_cmd = beta_a (u_eq + u_a + K_l x)``, saturated to the limits the controller knows;
4. each model's applied adaptive input ``v_i = beta_i^-1 u_cmd - u_eq - K_l x`` drives its
   predictor; inactive models' filter states follow v_i, so a switch is bumpless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.base import Controller
from controllers.design import Design
from controllers.estimator import AdaptationBounds, PredictorBank
from controllers.models import ModelHypothesis
from quadsim.errors import ConfigError

UNMATCHED_MODES = ("none", "dc")


@dataclass(frozen=True)
class SwitchingRule:
    """Switching logic of Eq. (27): J_i = c1 |xtilde_i|^2 + c2 int exp(-c3 (t - tau)) |xtilde_i|^2 dtau.

    The model with the lowest J becomes active when, additionally, at least ``dwell`` seconds
    have passed since the last switch and ``J_new < hysteresis * J_active``. The paper assumes
    arbitrary switching (dwell 0, hysteresis 1); those settings chattered on the MuJoCo plant
    (paper notes), hence the defaults c1 = 0, c2 = 1, c3 = 2, dwell 1 s, hysteresis 0.5.
    At a switch the new model's predictor restarts at the plant state, x_hat(t_k) = x(t_k), as
    Section 4.1 states, and (by default) its estimates restart from their priors.
    """

    c1: float = 0.0
    c2: float = 1.0
    c3: float = 2.0
    dwell: float = 1.0
    hysteresis: float = 0.5
    reset_predictor: bool = True  # xhat(t_k) = x(t_k) for the model switched to (Section 4.1)
    # Also restart its estimates from the priors omega = 1, theta = sigma = 0: while inactive, a
    # model adapts to data its hypothesis does not describe, and starting the new active model
    # from those estimates left omega_hat at a bound and the loop chattering (measured: 5 V^2
    # per step after inverting rotor 1; with the reset, 0.002).
    reset_estimates: bool = True

    def __post_init__(self) -> None:
        for key in ("c1", "c2", "c3", "dwell"):
            if not math.isfinite(getattr(self, key)) or getattr(self, key) < 0:
                raise ConfigError(f"switching {key} must be a finite number >= 0")
        if not 0 < self.hysteresis <= 1:
            raise ConfigError("switching hysteresis must be in (0, 1]")


class AdaptiveController(Controller):
    """L1 or certainty-equivalence adaptive control over a set of models.

    Args:
        design: analytic design (K_l, A_m, P, K_g, ...).
        models: the model set; index 0 should be the nominal model.
        law: "l1" (low-pass filter D(s) = 1/s with gain K) or "ce" (certainty equivalence).
        gamma: adaptation gain.
        bounds: projection boxes.
        k_filter: K of the L1 filter (K = k_filter * I), 160 in Section 5.
        unmatched: realisation of H_m^-1 H_um sigma_u in the control law: "none" (dropped) or
            "dc" (its static gain (C A_m^-1 B)^-1 C A_m^-1 B_u). The exact term is improper by
            three orders here, so it cannot be realised as written; see the README.
        switching: rule of Eq. (27); ignored with one model.
    """

    def __init__(self, design: Design, models: list[ModelHypothesis], law: str, gamma: float,
                 bounds: AdaptationBounds | None = None, k_filter: float = 160.0,
                 unmatched: str = "none", switching: SwitchingRule | None = None,
                 adapt_theta: bool = True):
        super().__init__(design)
        if law not in ("l1", "ce"):
            raise ConfigError(f"unknown control law {law!r}")
        if unmatched not in UNMATCHED_MODES:
            raise ConfigError(f"unmatched must be one of {', '.join(UNMATCHED_MODES)}, got {unmatched!r}")
        if not math.isfinite(gamma) or gamma <= 0:
            raise ConfigError(f"adaptation gain must be > 0, got {gamma}")
        if not models:
            raise ConfigError("a model set needs at least one model")
        self.models = list(models)
        self.law = law
        self.k_filter = float(k_filter)
        self.unmatched = unmatched
        self.switching = switching or SwitchingRule()
        m = len(self.models)
        self.bank = PredictorBank(design, m, gamma, bounds or AdaptationBounds(), adapt_theta=adapt_theta)
        self._beta = np.stack([h.beta for h in self.models])  # (M, 4, 4)
        self._beta_active = self._beta[0]
        self._beta_inv_t = np.stack([np.linalg.inv(h.beta).T for h in self.models])  # (M, 4, 4)
        cam_inv = np.linalg.solve(design.a_m, np.eye(12))
        self._unmatched_gain = np.linalg.solve(design.c @ cam_inv @ design.b, design.c @ cam_inv @ design.b_u)
        self._decay = math.exp(-self.switching.c3 * design.dt)
        self._u = np.zeros((m, 4))  # filter state (L1) / last law output (CE), model coordinates
        self._v = np.zeros((m, 4))  # applied adaptive input, model coordinates
        self._cost_int = np.zeros(m)
        self._cost = np.zeros(m)
        self._active = 0
        self._last_switch = 0.0
        self._cmd = np.zeros(4)

    @property
    def n_models(self) -> int:
        return len(self.models) if len(self.models) > 1 else 0

    @property
    def active_model(self) -> int | None:
        return self._active if len(self.models) > 1 else None

    def reset(self, x0: np.ndarray) -> None:
        """Start at x0 with the command at trim: the adaptive input is -K_l x0 in model 0's
        coordinates (so u_eq + u + K_l x0 = u_eq), and each model's v_i follows from it."""
        d = self.design
        x0 = np.asarray(x0, dtype=float)
        self.bank.reset(x0)
        base = d.u_eq + d.k_l @ x0
        np.subtract(d.u_eq @ self._beta_inv_t, base, out=self._v)
        self._u[:] = self._v
        self._cost_int[:] = 0.0
        self._cost[:] = 0.0
        self._active = 0
        self._beta_active = self._beta[0]
        self._last_switch = 0.0

    def _switch(self, t: float, x: np.ndarray) -> None:
        rule = self.switching
        best = int(np.argmin(self._cost))
        if best == self._active or t - self._last_switch < rule.dwell:
            return
        if self._cost[best] < rule.hysteresis * self._cost[self._active]:
            self._active = best
            self._beta_active = self._beta[best]
            self._last_switch = t
            if rule.reset_predictor:
                self.bank.xhat[best] = x
            if rule.reset_estimates:
                self.bank.reset_model(best)
            # The new model's filter state is already its applied input v_best: bumpless.

    def compute(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        d = self.design
        bank = self.bank
        xt = bank.error(x)
        bank.adapt(x, self._v)
        a = self._active
        if len(self.models) > 1:
            e2 = np.einsum("ij,ij->i", xt, xt)
            rule = self.switching
            self._cost_int *= self._decay
            self._cost_int += d.dt * e2
            self._cost[:] = rule.c1 * e2 + rule.c2 * self._cost_int
            self._switch(t, x)
            a = self._active

        # Control law of the active model (model coordinates).
        target = d.k_g @ r - (bank.theta[a] @ x + bank.sigma[a])
        if self.unmatched == "dc":
            target = target - self._unmatched_gain @ bank.sigma_u[a]
        omega = bank.omega[a]
        if self.law == "l1":
            # u' = K (target - omega u): exact ZOH of the first-order filter per channel.
            rate = self.k_filter * omega
            decay = np.exp(-rate * d.dt)
            self._u[a] = decay * self._u[a] + (1.0 - decay) * (target / omega)
        else:
            self._u[a] = target / omega

        # Command, saturation, and the applied input in every model's coordinates.
        base = d.u_eq + d.k_l @ x
        cmd = self._beta_active @ (base + self._u[a])
        np.clip(cmd, d.u_min, d.u_max, out=self._cmd)
        np.subtract(self._cmd @ self._beta_inv_t, base, out=self._v)  # (M, 4)
        active_u = self._u[a].copy()
        self._u[:] = self._v  # inactive filters follow their applied input
        self._u[a] = active_u
        bank.predict(x, self._v)
        return self._cmd

    def signals(self) -> dict[str, np.ndarray]:
        a = self._active
        out = {
            "prediction_error": np.array([np.linalg.norm(self.bank.xtilde[a])]),
            "omega_hat": self.bank.omega[a].copy(),
            "sigma_hat": self.bank.sigma[a].copy(),
        }
        if len(self.models) > 1:
            out["J"] = self._cost.copy()
        return out
