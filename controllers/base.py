"""The controller interface and the registry of controller names.

A controller is designed on the analytic model only (:class:`~quadsim.controllers.design.Design`:
matrices, trim, limits) and never reads MuJoCo. Each control step the loop calls
:meth:`Controller.compute` with the time, the paper-frame state x (body FRD / NED / ZYX Euler,
see :mod:`quadsim.frames`) and the reference r = [X, Y, Z, psi] (NED [m], [rad]); it returns the
total rotor commands u [V^2] in rotor order 1-4.
"""

from __future__ import annotations

import inspect
import re
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from quadsim.controllers.design import Design
from quadsim.controllers.linear import LinearController, sampled_transition
from quadsim.errors import ConfigError


@dataclass(frozen=True)
class CompiledStep:
    """A controller's compiled form, which the simulator fuses into its compiled loop.

    The two kernels are named by import path (``"package.module:function"``), because the loop
    imports them into a generated module that numba can cache (a kernel passed as an object
    would be recompiled by every process). Both are numba ``@njit`` functions:

    * ``command(t, x, r, b, c) -> u``: the rotor commands u (4,) [V^2] for the time t [s], the
      measured paper-frame state x (12,) and the reference r (4,), from the buffers b and c
      (the controller's state and constants, float64 arrays it owns and updates in place);
    * ``record(row, b, c)``: the controller's signals after the step, into row (record_width,);
      "" if the controller records nothing.

    :meth:`Controller.decode_record` turns the recorded rows back into named signals.
    """

    command: str
    record: str
    b: np.ndarray
    c: np.ndarray
    record_width: int = 0


class Controller(ABC):
    """Base class of all controllers.

    Attributes:
        name: registry name (e.g. "l1").
        design: the analytic design it was built from.
        dt: control period [s].
    """

    name: ClassVar[str] = ""

    def __init__(self, design: Design):
        self.design = design
        self.dt = design.dt

    @abstractmethod
    def reset(self, x0: np.ndarray) -> None:
        """Reset internal states for a flight starting at the paper-frame state x0 (12,)."""

    @abstractmethod
    def compute(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Rotor commands (4,) [V^2] for time t [s], state x (12,) and reference r (4,)."""

    def signals(self) -> dict[str, np.ndarray]:
        """Internal signals after the last compute, for logging (name -> array; copied)."""
        return {}

    def reference_inputs(self, flat) -> np.ndarray | None:
        """Extra columns (N, k) of the reference rows, from the flight's flat outputs ``flat``
        (a :class:`quadsim.references.Flat` of N control times, NED): a controller that takes a
        feed-forward returns them and then gets r = [X, Y, Z, psi, extra...] (4 + k,) at each
        step; None (the default) keeps r = [X, Y, Z, psi]. The loop asks built-in controllers
        only; a plugin controller always gets r (4,). The built-ins with ``feedforward = true``
        return the input feed-forward u_ff (N, 4) [V^2] of :mod:`quadsim.controllers.feedforward`."""
        return None

    def for_reference(self, paper_climb: bool) -> None:
        """Told once, after it is built and before its first flight, whether the flight's
        reference is the paper's climb (``paper_climb`` True: no ``[reference]``, or ``climb``)
        or another one; the loop calls it on every :class:`Controller`. Default: nothing. The
        adaptive family resolves its switching rule's ``settle = "auto"`` here
        (:class:`quadsim.controllers.adaptive.SwitchingRule`)."""

    def design_checks(self) -> dict:
        """What ``quadsim design-check`` reports about this controller beyond its analytic design
        (A_m's poles, reported for every controller): plain JSON data."""
        return {}

    def compiled(self) -> CompiledStep | None:
        """This controller's compiled step, or None (the loop then calls :meth:`compute` from
        Python: the same results, slower). A subclass that overrides :meth:`compute` but keeps
        a parent's compiled step must return None here."""
        return None

    def decode_record(self, record: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None,
                                                          dict[str, np.ndarray]]:
        """From the rows (N, record_width) its compiled ``record`` kernel wrote: the active model
        (N,) int or None, the switching costs J (N, M) or None, and the other signals (name ->
        (N, k)), as :meth:`signals` names them."""
        return None, None, {}

    # ---------------------------------------------------------------- what the analyses ask
    # quadsim.loop.rates and quadsim.analysis.margins ask a controller these three questions instead of
    # testing its class; the defaults are right for any controller (docs/controllers.md).

    def rate_options(self, options: dict[str, object]) -> dict[str, object] | None:
        """The factory options to build this controller with at its control period ``self.dt``
        [s], given the ``options`` the user set (which this must not change in place); None to
        keep it as built. :func:`quadsim.loop.rates.make_controller` builds the controller with
        ``options``, asks, and builds it again with the answer if there is one.

        Default None: no rate constraint on any option (the options mean the same at every
        control rate). The adaptive family overrides it to hold the Euler adaptation step
        dt Gamma at its 1 kHz value (:func:`quadsim.controllers.design.adaptation_gain_scale`)."""
        return None

    def linear_loop(self) -> LinearController | None:
        """This controller as a continuous-time linear system about hover, on the design's
        linearisation (:class:`quadsim.controllers.linear.LinearController`: x_c' = a x_c + b_x x + b_u u_p,
        u_cmd = c x_c + d_x x + d_u u_p; x the paper state (12,), deviations from hover; u_p and
        u_cmd (4,) [V^2], deviations from u_eq, rotor order 1-4), or None if it has none.

        ``quadsim design-check`` computes the margins at the plant input from it
        (:func:`quadsim.analysis.margins.margins_of`) and, by default, the sampled loop's stability
        (:meth:`sampled_loops`). Default None: the margins are reported as ``loop: null`` with
        the reason, and only the design's baseline is checked sampled. A controller that is (or
        is linearised as) state feedback u = u_eq + K x + ... returns
        ``quadsim.controllers.linear.state_feedback(K, "what it is")``."""
        return None

    def sampled_loops(self, points: list[np.ndarray]) -> dict[str, float]:
        """Spectral radius [-] of each of this controller's own loops sampled at its control
        period ``self.dt`` (the plant holding each command for one period), the largest over the
        hover points ``points`` (paper states (12,) at rest), by loop name; the loop is stable
        iff below 1. The design's baseline K_l is checked for every controller
        (:func:`quadsim.loop.rates.loop_stability`, key ``baseline``) and is not repeated here.

        Default: ``{"linear": radius}`` of :meth:`linear_loop` sampled as a digital controller
        runs it (:func:`quadsim.controllers.linear.sampled_transition`; a description about hover, the
        same at every point), or ``{}`` without one."""
        loop = self.linear_loop()
        if loop is None:
            return {}
        m = sampled_transition(self.design.a, self.design.b, loop, self.dt)
        return {"linear": float(np.max(np.abs(np.linalg.eigvals(m))))}

    @property
    def n_models(self) -> int:
        """Number of models of a multiple-model controller; 0 for others."""
        return 0

    @property
    def active_model(self) -> int | None:
        """Index of the active model (0 nominal, i = rotor i inverted); None if not multiple-model."""
        return None


_REGISTRY: dict[str, Callable[..., Controller]] = {}


def register(name: str) -> Callable[[Callable[..., Controller]], Callable[..., Controller]]:
    """Class/factory decorator adding a controller under ``name``; a duplicate name, or one that is
    not a word of letters, digits, ``-``, ``_`` and ``.`` (it is typed on command lines and listed
    in campaign specs), raises ValueError."""

    def add(factory: Callable[..., Controller]) -> Callable[..., Controller]:
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
            raise ValueError(f"controller name {name!r} must be a non-empty word of letters, digits, '-', '_' "
                             "and '.' (it is typed as --controller NAME)")
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return add


def registered() -> tuple[str, ...]:
    """Names of all registered controllers, in registration order."""
    return tuple(_REGISTRY)


def builtin() -> tuple[str, ...]:
    """Names of the controllers quadsim itself registers (those whose factory is defined in
    :mod:`quadsim.controllers`), in registration order: :func:`registered` without any plugin's."""
    return tuple(n for n, f in _REGISTRY.items() if getattr(f, "__module__", "").startswith("quadsim.controllers"))


def options_of(name: str) -> dict[str, object]:
    """The keyword options the factory of ``name`` takes, with their defaults (inspect.Parameter.empty
    if required); a factory with ``**kwargs`` lists ``"**"``."""
    if name not in _REGISTRY:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(_REGISTRY)}")
    out: dict[str, object] = {}
    for i, (key, p) in enumerate(inspect.signature(_REGISTRY[name]).parameters.items()):
        if i == 0 or p.kind is p.VAR_POSITIONAL:
            continue  # the design
        out["**" if p.kind is p.VAR_KEYWORD else key] = p.default
    return out


def make(name: str, design: Design, **options: object) -> Controller:
    """Build the controller registered as ``name``: ConfigError for an unknown name, an option
    its factory does not take, or a value the factory rejects."""
    accepted = options_of(name)
    if "**" not in accepted:
        for key in options:
            if key not in accepted:
                names = ", ".join(accepted) or "none"
                raise ConfigError(f"controller {name!r} takes no option {key!r} (options: {names})")
    for key, value in options.items():
        where = _huge_integer(value, key)
        if where is not None:  # TOML integers have no size limit; float() of one this big raises
            raise ConfigError(f"controller {name!r}: option {where} must be a finite number, got an integer "
                              "beyond a float's range (1.8e308)")
    try:
        return _REGISTRY[name](design, **options)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigError(f"controller {name!r}: {exc}") from None


def _huge_integer(value: object, where: str) -> str | None:
    """The option path (``switching.warmup``) of the first integer in ``value`` (a number, or a
    table as a dict or as (key, value) pairs, or a list) that no float can hold; None if none."""
    if isinstance(value, int) and not isinstance(value, bool):
        return where if abs(value) > sys.float_info.max else None
    if isinstance(value, dict):
        value = list(value.items())
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
                found = _huge_integer(item[1], f"{where}.{item[0]}")
            else:
                found = _huge_integer(item, f"{where}[{i}]")
            if found is not None:
                return found
    return None
