"""The rate policy: which physics step a flight takes and how often its controller runs.

The physics step is the model file's ``<option timestep>`` unless the scenario sets
``timestep`` (``--timestep S``). The controller runs every n physics steps, n a whole number:

- if the requested ``control_rate`` is a whole number of physics steps, exactly that;
- else, with the default control rate (:data:`DEFAULT_CONTROL_RATE`, 1 kHz), the fastest whole
  multiple of the physics step not faster than it: n = ceil(1 / (control_rate * timestep)).
  A 100 Hz model file (timestep 0.01 s) is flown with the controller at 100 Hz, and the plan's
  ``note`` says so (the commands print it on stderr);
- else (a control rate the user chose that does not fit) a ConfigError that names the nearest
  rates that do fit and the ``--timestep`` that would make the requested one fit.

The controllers are then designed for the control period they actually run at
(:func:`controllers.make_design` with ``dt`` = the plan's ``control_period``), and
:func:`controllers.discrete.discrete_loop` says whether that discrete loop is stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadsim.errors import ConfigError

#: The control rate a scenario asks for when it does not say [Hz] (the paper's 1 kHz).
DEFAULT_CONTROL_RATE = 1000.0


@dataclass(frozen=True)
class RatePlan:
    """Physics and control rates of one flight.

    Attributes:
        timestep: physics step [s].
        timestep_source: "file" (the model's option) or "scenario" (``timestep`` / ``--timestep``).
        substeps: physics steps per control period (>= 1).
        control_period: substeps * timestep [s].
        requested_rate: the scenario's control_rate [Hz].
        note: one line saying how the plan differs from the request, or None.
    """

    timestep: float
    timestep_source: str
    substeps: int
    control_period: float
    requested_rate: float
    note: str | None = None

    @property
    def control_rate(self) -> float:
        """The rate the controller runs at [Hz]."""
        return 1.0 / self.control_period


def plan_rates(file_timestep: float, control_rate: float, timestep: float | None = None) -> RatePlan:
    """The rate plan for a model whose file says ``file_timestep`` [s], a requested
    ``control_rate`` [Hz] and an optional physics ``timestep`` override [s] (see the module
    docstring). ConfigError for a non-positive timestep or a chosen rate that does not fit."""
    source = "file" if timestep is None else "scenario"
    h = float(file_timestep if timestep is None else timestep)
    if not math.isfinite(h) or h <= 0:
        raise ConfigError(f"physics timestep must be a positive number of seconds, got {h}")
    from quadsim.scenario import MAX_TIMESTEP, MIN_TIMESTEP  # the range, and why: quadsim.scenario.BOUNDS

    if not MIN_TIMESTEP <= h <= MAX_TIMESTEP:
        raise ConfigError(f"{'the model file' if source == 'file' else 'the scenario'}'s physics timestep {h:g} s is "
                          f"outside [{MIN_TIMESTEP:g}, {MAX_TIMESTEP:g}] s (finer is over 10^6 steps per simulated "
                          "second, coarser leaves the attitude dynamics unresolved); set --timestep")
    if not math.isfinite(control_rate) or control_rate <= 0:
        raise ConfigError(f"control_rate must be > 0 Hz, got {control_rate}")
    ratio = 1.0 / (control_rate * h)  # physics steps per requested control period
    n = int(round(ratio))
    if n >= 1 and math.isclose(n, ratio, rel_tol=1e-9):
        return RatePlan(h, source, n, n * h, control_rate)
    if control_rate != DEFAULT_CONTROL_RATE:
        lo = max(1, math.floor(ratio))
        options = sorted({lo, lo + 1} if ratio > 1 else {1})
        rates = " or ".join(f"{1.0 / (k * h):g} Hz ({k} step{'s' if k > 1 else ''})" for k in options)
        raise ConfigError(
            f"control period 1/{control_rate:g} s is not a whole number of physics steps of {h:g} s; "
            f"use --control-rate {rates}, or --timestep {1.0 / (max(1, round(ratio)) * control_rate):g}"
        )
    n = max(1, math.ceil(ratio - 1e-9))
    period = n * h
    where = "the model file's" if source == "file" else "the scenario's"
    note = (f"control at {1.0 / period:g} Hz (every {n} physics step{'s' if n > 1 else ''} of {where} "
            f"{h:g} s), the fastest whole multiple not above {control_rate:g} Hz; "
            f"the controllers are designed for that period (--timestep S to change the physics step)")
    return RatePlan(h, source, n, period, control_rate, note)


def hover_points(x_start, climb: float) -> list:
    """The flight's two hover equilibria (paper state (12,), at rest): at the start position and
    heading, and ``climb`` [m] above it (NED: Z - climb)."""
    import numpy as np

    from quadsim import frames

    start = np.zeros(12)
    for i in (frames.X, frames.Y, frames.Z, frames.PSI):
        start[i] = x_start[i]
    end = start.copy()
    end[frames.Z] -= climb
    return [start, end]


def loop_stability(controller, design, points=None) -> dict:
    """Spectral radius of the sampled loop at the design's control period for the baseline
    (K_l alone) and, for the built-in adaptive controllers, the adaptive loop linearised at each
    hover point of ``points`` (the largest; :func:`controllers.discrete.spectral_radius`);
    ``stable`` is whether all are below 1."""
    from controllers.adaptive import AdaptiveController
    from controllers.discrete import spectral_radius

    out = {"control_period": design.dt, "baseline": spectral_radius(design, None)}
    if isinstance(controller, AdaptiveController):
        out["adaptive"] = max(spectral_radius(design, controller.law, controller.bank.gamma, controller.k_filter,
                                              controller.unmatched, x0) for x0 in (points or [None]))
    out["stable"] = bool(max(v for k, v in out.items() if k != "control_period") < 1.0)
    return out


def design_warnings(controller, design, points=None) -> list[str]:
    """One line per loop that is unstable when sampled at the design's control period (empty
    when the design is stable at the rate it is flown at); ``points`` as :func:`loop_stability`."""
    s = loop_stability(controller, design, points)
    rate = 1.0 / design.dt
    out = []
    for loop in ("baseline", "adaptive"):
        if loop in s and s[loop] >= 1.0:
            what = "LQR baseline (K_l)" if loop == "baseline" else f"adaptive loop of {controller.name or 'the controller'}"
            out.append(f"the {what} is unstable sampled at {rate:g} Hz (spectral radius {s[loop]:.4g} >= 1 at hover): "
                       "expect a lost or oscillating flight; a faster control rate (--timestep) or a smaller gamma is needed")
    return out


def make_controller(name: str, design, options: dict):
    """``controllers.make(name, design, **options)`` for the control period ``design.dt``: a
    controller whose factory takes an adaptation gain ``gamma`` (the built-in adaptive family,
    or a user's with the same option) and is flown slower than 1 kHz gets that gain's default
    scaled by :func:`controllers.design.adaptation_gain_scale`, unless ``gamma`` is given."""
    import inspect

    import controllers
    from controllers.design import adaptation_gain_scale

    scale = adaptation_gain_scale(design.dt)
    default = controllers.options_of(name).get("gamma", inspect.Parameter.empty)
    if scale != 1.0 and "gamma" not in options and isinstance(default, (int, float)):
        options = {**options, "gamma": default * scale}
    return controllers.make(name, design, **options)
