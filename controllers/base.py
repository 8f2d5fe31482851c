"""The controller interface and the registry of controller names.

A controller is designed on the analytic model only (:class:`~controllers.design.Design`:
matrices, trim, limits) and never reads MuJoCo. Each control step the loop calls
:meth:`Controller.compute` with the time, the paper-frame state x (body FRD / NED / ZYX Euler,
see :mod:`quadsim.frames`) and the reference r = [X, Y, Z, psi] (NED [m], [rad]); it returns the
total rotor commands u [V^2] in rotor order 1-4.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from controllers.design import Design
from quadsim.errors import ConfigError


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
    """Class/factory decorator adding a controller under ``name``; a duplicate name raises."""

    def add(factory: Callable[..., Controller]) -> Callable[..., Controller]:
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return add


def registered() -> tuple[str, ...]:
    """Names of all registered controllers, in registration order."""
    return tuple(_REGISTRY)


def make(name: str, design: Design, **options: object) -> Controller:
    """Build the controller registered as ``name``; ConfigError for an unknown name."""
    if name not in _REGISTRY:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(_REGISTRY)}")
    return _REGISTRY[name](design, **options)
