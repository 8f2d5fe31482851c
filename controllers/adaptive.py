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

1. every model's prediction error and adaptation (:class:`~quadsim.controllers.predictor.PredictorBank`);
2. the switching costs J_i of Eq. (27) and, past the dwell time, a switch to the model with the
   lowest cost if it beats the active model's by the hysteresis factor;
3. the active model's control law gives u_a, and the command
   ``u_cmd = beta_a (u_eq + u_a + K_l x)``, saturated to the limits the controller knows;
4. each model's applied adaptive input ``v_i = beta_i^-1 u_cmd - u_eq - K_l x`` drives its
   predictor; inactive models' filter states follow v_i, so a switch is bumpless.

The arithmetic of a step is :func:`quadsim.controllers.kernels.adaptive_command` (compiled loops over the
models); this class validates the settings, owns the arrays and resets them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from quadsim.controllers import feedforward as feedforward_module
from quadsim.controllers import kernels
from quadsim.controllers.base import CompiledStep, Controller, options_of, registered
from quadsim.controllers.design import Design, adaptation_gain_scale
from quadsim.controllers.predictor import AdaptationBounds, PredictorBank
from quadsim.controllers.linear import LinearController, l1_reference_loop, state_feedback
from quadsim.controllers.models import ModelHypothesis
from quadsim.errors import ConfigError, as_float

UNMATCHED_MODES = ("none", "dc")
#: Values of SwitchingRule.settle: on, off, or resolved by the flight's reference.
SETTLE_CHOICES = (True, False, "auto")


@dataclass(frozen=True)
class SwitchingRule:
    """Switching logic of Eq. (27): J_i = c1 |xtilde_i|^2 + c2 int exp(-c3 (t - tau)) |xtilde_i|^2 dtau.

    The model with the lowest J becomes active when, additionally, at least ``dwell`` seconds
    have passed since the last switch (the first switch may come at any time) and
    ``J_new < hysteresis * J_active``. The paper assumes
    arbitrary switching (dwell 0, hysteresis 1); those settings chattered on the MuJoCo plant
    (paper notes), hence the defaults c1 = 0, c2 = 1, c3 = 2, dwell 1 s, hysteresis 0.5.
    At a switch the new model's predictor restarts at the plant state, x_hat(t_k) = x(t_k), as
    Section 4.1 states, and (by default) its estimates restart from their priors.

    ``warmup`` [s of flight time] holds every switch back until the costs have integrated that
    long (default 0: the paper's rule). At take-off each J_i is a few steps' prediction error, so
    on measured states (``--sensors mocap``) the ratio of two costs is noise, and one seed in four
    switched to a wrong model in the first millisecond and fell (docs/sensing.md). A warm-up of
    1/c3 = 0.5 s lets the integral fill; a fault before it is answered at t = warmup.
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
    warmup: float = 0.0
    # The model switched to settles for the dwell time. With its estimates restarted from the
    # priors, its prediction error then is its own convergence, not evidence against its
    # hypothesis, so it is not added to its cost (which only decays). Without it, on a
    # figure-eight, mm-l1 switched to rotor 1 inverted within 30 ms of the fault, and one dwell
    # later back to the nominal model, whose estimates had had time to absorb the fault in
    # sigma_hat, and lost the vehicle (docs/controllers.md). Default "auto": off on the paper's
    # climb (its rule as published: on, it changed 12 of the paper sweep's lost flights,
    # factor-0.25 inversions, lost either way), on for any other reference; the flight resolves
    # it (:meth:`resolved`, called by the loop through Controller.for_reference). true or false
    # always wins; a rule never resolved flies "auto" as off (the paper's rule).
    settle: bool | str = "auto"
    # No switch while the active model's cost is at most this (default 0: the paper's rule, opt-in).
    # 1e-6 is a prediction error of about sqrt(c3 J) = 1.4e-3 (m, m/s, rad, rad/s) held for the
    # cost's memory: every model explains the data and the ratio of two costs is noise. On a
    # figure-eight without a fault mm-l1 with the feed-forward switched to "rotor 3 inverted" at
    # J_0 = 8.7e-8 vs 4.4e-8 and was lost; the paper's inversion switches at J_0 = 2.8e-4. Not the
    # default: with mocap sensing, 12 of the envelope's flights switch at take-off at J_0 = 8.6e-7,
    # and their published results would change (docs/controllers.md).
    floor: float = 0.0

    def __post_init__(self) -> None:
        for key in ("c1", "c2", "c3", "dwell", "warmup", "floor"):
            value = as_float(getattr(self, key), f"switching {key}")
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"switching {key} must be a finite number >= 0")
        if not 0 < self.hysteresis <= 1:
            raise ConfigError("switching hysteresis must be in (0, 1]")
        if self.settle not in SETTLE_CHOICES or not isinstance(self.settle, (bool, str)):
            raise ConfigError(f"switching settle must be true, false or \"auto\", got {self.settle!r}")

    def resolved(self, paper_climb: bool) -> SwitchingRule:
        """The rule flown on a flight whose reference is the paper's climb (``paper_climb``) or
        another one: ``settle = "auto"`` becomes False on the climb (the paper's rule), True on
        any other reference; a rule with settle true or false is returned as it is."""
        if self.settle != "auto":
            return self
        return replace(self, settle=not paper_climb)

    def settles(self) -> bool:
        """Whether the kernel settles the model switched to: settle true ("auto" unresolved: no)."""
        return self.settle is True

    @classmethod
    def of(cls, value: object, default: SwitchingRule | None = None) -> SwitchingRule:
        """The rule a controller option names: a SwitchingRule as it is; None the ``default``
        (else the class defaults); a table of fields (a ``switching = {warmup = 0.5}`` table of
        a scenario file, as a dict or as the sorted (key, value) pairs a Scenario keeps) replaces
        those fields of the default. ConfigError for anything else or an unknown field."""
        base = default if default is not None else cls()
        if value is None:
            return base
        if isinstance(value, cls):
            return value
        if isinstance(value, tuple) and all(isinstance(p, tuple) and len(p) == 2 for p in value):
            value = dict(value)
        if not isinstance(value, dict):
            raise ConfigError(f"switching must be a table of {', '.join(f.name for f in fields(cls))}, "
                              f"got {type(value).__name__}")
        names = [f.name for f in fields(cls)]
        for key, v in value.items():
            if key not in names:
                raise ConfigError(f"switching has no field {key!r} (fields: {', '.join(names)})")
            if key == "settle":
                if v not in SETTLE_CHOICES or not isinstance(v, (bool, str)):
                    raise ConfigError(f"switching settle must be true, false or \"auto\", got {v!r}")
            elif isinstance(getattr(base, key), bool):  # a flag
                if not isinstance(v, bool):
                    raise ConfigError(f"switching {key} must be true or false, got {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"switching {key} must be a number, got {v!r}")
        return replace(base, **{k: (as_float(v, f"switching {k}") if not isinstance(v, (bool, str)) else v)
                                for k, v in value.items()})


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
        feedforward: add the reference's feed-forward u_ff (quadsim.controllers.feedforward) to
            K_g r (default False: the paper's law).
    """

    def __init__(self, design: Design, models: list[ModelHypothesis], law: str, gamma: float,
                 bounds: AdaptationBounds | None = None, k_filter: float = 160.0,
                 unmatched: str = "none", switching: SwitchingRule | None = None, feedforward: bool = False):
        super().__init__(design)
        #: Add the reference's feed-forward u_ff to K_g r (quadsim.controllers.feedforward).
        self.feedforward = feedforward_module.check_flag(feedforward)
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
        self.switching = SwitchingRule.of(switching)
        m = len(self.models)
        self.bank = PredictorBank(design, m, gamma, bounds or AdaptationBounds())
        # All arrays of the step live in one packed buffer (views below), see quadsim.controllers.kernels.
        self.packed = kernels.PackedArrays(kernels.controller_shapes(m))
        f = self.packed.views
        rule = self.switching
        f["beta"][:] = np.stack([h.beta for h in self.models])  # (M, 4, 4)
        f["beta_inv_t"][:] = np.stack([np.linalg.inv(h.beta).T for h in self.models])  # (M, 4, 4)
        f["k_l"][:] = design.k_l
        f["k_g"][:] = design.k_g
        f["limits"][:] = [design.u_eq, design.u_min, design.u_max]
        cam_inv = np.linalg.solve(design.a_m, np.eye(12))
        f["unmatched_gain"][:] = np.linalg.solve(design.c @ cam_inv @ design.b, design.c @ cam_inv @ design.b_u)
        f["params"][:] = [design.dt, float(law == "l1"), float(unmatched == "dc"), self.k_filter, rule.c1,
                          rule.c2, math.exp(-rule.c3 * design.dt), rule.dwell, rule.hysteresis,
                          float(rule.reset_predictor), float(rule.reset_estimates), rule.warmup,
                          float(rule.settles()), rule.floor]
        self._beta_inv_t = f["beta_inv_t"]
        self._u = f["u"]  # filter state (L1) / last law output (CE), model coordinates
        self._v = f["v"]  # applied adaptive input, model coordinates
        self._cost_int = f["cost_int"]
        self._cost = f["cost"]
        self._mode = f["mode"]  # [active model, time of the last switch]

    @property
    def n_models(self) -> int:
        return len(self.models) if len(self.models) > 1 else 0

    def for_reference(self, paper_climb: bool) -> None:
        """The switching rule resolved for the flight's reference (:meth:`SwitchingRule.resolved`:
        ``settle = "auto"`` off on the paper's climb, on for any other reference); ``switching``
        is then the rule flown."""
        self.switching = self.switching.resolved(paper_climb)
        self.packed.views["params"][kernels.CP_SETTLE] = float(self.switching.settles())

    @property
    def active_model(self) -> int | None:
        return int(self._mode[kernels.M_ACTIVE]) if len(self.models) > 1 else None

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
        self._mode[kernels.M_ACTIVE] = 0.0  # model 0 active
        # No switch has happened yet: the dwell time separates switches, it does not hold the
        # first one back (counted from take-off, it left a fault before t = dwell unanswered).
        self._mode[kernels.M_LAST_SWITCH] = -math.inf

    def compute(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Steps 1-4 of the module docstring, in :func:`quadsim.controllers.kernels.adaptive_command`."""
        return kernels.adaptive_command(float(t), np.asarray(x, dtype=float), np.asarray(r, dtype=float),
                                        self.bank.packed.buf, self.packed.buf)

    def reference_inputs(self, flat) -> np.ndarray | None:
        """u_ff (N, 4) [V^2] with ``feedforward = true`` (quadsim.controllers.feedforward), added
        to K_g r in every model's law; else None (zeros for a yaw that leaves (-pi, pi]:
        feedforward.reference_columns)."""
        return feedforward_module.reference_columns(self.design, flat, self.feedforward)

    def rate_options(self, options: dict[str, object]) -> dict[str, object] | None:
        """Below 1 kHz and unless the user set ``gamma``, the adaptation gain this was built with
        (its factory's default) times :func:`quadsim.controllers.design.adaptation_gain_scale` (dt), so
        the Euler adaptation step dt Gamma stays at its 1 kHz value (Gamma 1000 -> 100 at
        100 Hz, where the paper's makes the sampled loop unstable); None at 1 kHz and faster, or
        when the controller's factory takes no ``gamma`` or its default is not a number (None: a
        factory that scales it itself, as the motor-aware ones do)."""
        scale = adaptation_gain_scale(self.dt)
        if scale == 1.0 or "gamma" in options or self.name not in registered():
            return None
        if not isinstance(options_of(self.name).get("gamma"), (int, float)):
            return None
        return {**options, "gamma": self.bank.gamma * scale}

    def linear_loop(self) -> LinearController | None:
        """The loop the margins analyse (quadsim.analysis.margins): for the L1 law its reference system
        (filter K = ``k_filter``, omega = 1), the Gamma -> inf limit of the implemented law; for
        certainty equivalence the ideal model following, u = K_g r at the nominal plant, which
        leaves the baseline K_l x. The active model's loop for several models (the degraded
        ones only pre-invert a rotor)."""
        if self.law == "l1":
            return l1_reference_loop(self.design.k_l, self.k_filter)
        return state_feedback(self.design.k_l, "MRAC ideal model following: baseline K_l x + K_g r")

    def sampled_loops(self, points: list[np.ndarray]) -> dict[str, float]:
        """``adaptive``: the implemented law sampled at dt and linearised at each hover point
        (:func:`quadsim.controllers.discrete.spectral_radius`: nominal model, this Gamma, K and unmatched
        mode), the largest over the points (the origin if there are none)."""
        from quadsim.controllers.discrete import spectral_radius

        return {"adaptive": max(spectral_radius(self.design, self.law, self.bank.gamma, self.k_filter,
                                                self.unmatched, x0) for x0 in (points or [None]))}

    def design_checks(self) -> dict:
        """Per model: the Lyapunov solution P and, for the L1 law, condition (18) (MRAC has no
        filter, so no condition (18))."""
        from quadsim.controllers.checks import design_report

        bounds = self.bank.effective_bounds  # in ctrl units: L = 12 theta_max meets B in ctrl units
        full = design_report(self.design, theta_max=bounds.theta, omega_box=bounds.omega, k_filter=self.k_filter)
        if self.law != "l1":
            full = {k: v for k, v in full.items() if not k.startswith(("gbar", "condition", "L"))}
        return {"gamma": self.bank.gamma,
                "models": {str(i): {"name": h.name, **full} for i, h in enumerate(self.models)}}

    def compiled(self) -> CompiledStep | None:
        cls = type(self)
        if any(getattr(cls, n) is not getattr(AdaptiveController, n) for n in ("compute", "signals", "reset")):
            return None  # a subclass that changes the step runs its own Python code
        return CompiledStep("quadsim.controllers.kernels:adaptive_command", "quadsim.controllers.kernels:adaptive_record",
                            self.bank.packed.buf, self.packed.buf, kernels.RECORD_J + max(len(self.models), 1))

    def decode_record(self, record: np.ndarray):
        m = self.n_models
        active = record[:, kernels.RECORD_ACTIVE].astype(int) if m else None
        costs = np.ascontiguousarray(record[:, kernels.RECORD_J :]) if m else None
        signals = {
            "prediction_error": np.ascontiguousarray(record[:, kernels.RECORD_PE : kernels.RECORD_PE + 1]),
            "omega_hat": np.ascontiguousarray(record[:, kernels.RECORD_OMEGA]),
            "sigma_hat": np.ascontiguousarray(record[:, kernels.RECORD_SIGMA]),
        }
        return active, costs, signals

    def signals(self) -> dict[str, np.ndarray]:
        """prediction_error |xtilde_a| (1,), omega_hat (4,) and sigma_hat (4,) of the active model a,
        and with several models the costs J (M,) (as the compiled loop records them)."""
        m = len(self.models)
        row = np.zeros(kernels.RECORD_J + m)
        kernels.adaptive_record(row, self.bank.packed.buf, self.packed.buf)
        out = {
            "prediction_error": row[kernels.RECORD_PE : kernels.RECORD_PE + 1],
            "omega_hat": row[kernels.RECORD_OMEGA],
            "sigma_hat": row[kernels.RECORD_SIGMA],
        }
        if m > 1:
            out["J"] = row[kernels.RECORD_J :]
        return out
