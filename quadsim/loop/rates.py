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
:func:`quadsim.controllers.discrete.discrete_loop` says whether that discrete loop is stable.
"""

from __future__ import annotations

import math
import numbers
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
    from quadsim.limits import MAX_TIMESTEP, MIN_TIMESTEP  # the range, and why: quadsim.scenario.BOUNDS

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
    """Spectral radius of the sampled loop at the design's control period: ``baseline``, the
    design's K_l alone (every controller is handed it, :func:`quadsim.controllers.discrete.spectral_radius`),
    and each loop the controller reports of its own
    (:meth:`quadsim.controllers.base.Controller.sampled_loops` at the hover points ``points``: for the
    adaptive family ``adaptive``, the implemented law; by default ``linear``, the controller's
    :meth:`~quadsim.controllers.base.Controller.linear_loop` sampled, or nothing without one);
    ``stable`` is whether all are below 1."""
    from quadsim.controllers.discrete import spectral_radius

    out = {"control_period": design.dt, "baseline": spectral_radius(design, None)}
    own = controller.sampled_loops(list(points or []))
    for key, value in own.items():
        if key in ("control_period", "baseline", "stable") or not isinstance(value, numbers.Real) or isinstance(value, bool):
            raise ConfigError(f"controller {controller.name or type(controller).__name__!r}: sampled_loops() must map "
                              f"loop names other than control_period, baseline and stable to numbers, got {key!r}: {value!r}")
        out[key] = float(value)
    out["stable"] = bool(max(v for k, v in out.items() if k != "control_period") < 1.0)
    return out


def design_warnings(controller, design, points=None) -> list[str]:
    """One line per loop that is unstable when sampled at the design's control period (empty
    when the design is stable at the rate it is flown at); ``points`` as :func:`loop_stability`."""
    s = loop_stability(controller, design, points)
    rate = 1.0 / design.dt
    out = []
    for loop, radius in s.items():
        if loop in ("control_period", "stable") or not radius >= 1.0:
            continue
        what = "LQR baseline (K_l)" if loop == "baseline" else f"{loop} loop of {controller.name or 'the controller'}"
        out.append(f"the {what} is unstable sampled at {rate:g} Hz (spectral radius {radius:.4g} >= 1 at hover): "
                   "expect a lost or oscillating flight; a faster control rate (--timestep) or a smaller gamma is needed")
    return out


def make_controller(name: str, design, options: dict):
    """``controllers.make(name, design, **options)`` for the control period ``design.dt``, then
    rebuilt with the options the controller asks for at that period if it asks
    (:meth:`quadsim.controllers.base.Controller.rate_options`: by default it does not; the built-in
    adaptive family, flown slower than 1 kHz without a ``gamma``, asks for its default gain
    scaled by :func:`quadsim.controllers.design.adaptation_gain_scale`). A controller whose factory
    leaves its ``name`` empty is given the registered ``name`` (the warnings name it)."""
    ctrl = _build(name, design, options)
    asked = ctrl.rate_options(dict(options))
    if asked is None:
        return ctrl
    if not isinstance(asked, dict):
        raise ConfigError(f"controller {name!r}: rate_options() must return a dict of options or None, "
                          f"got {type(asked).__name__}")
    return _build(name, design, asked)


def _build(name: str, design, options: dict):
    from quadsim import controllers

    ctrl = controllers.make(name, design, **options)
    if not ctrl.name:
        try:
            ctrl.name = name
        except AttributeError:  # a controller with read-only attributes keeps its own
            pass
    return ctrl
