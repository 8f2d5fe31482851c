"""The registry of plant and sensing components that are settings of a scenario rather than timed
faults: their builders, their settings checkers and the ``[plant]`` keys they claim.

The registry imports none of its members: each component module registers its builder
(:func:`builder`), checker (:func:`checker`) and keys (:func:`plant_keys`) when it is imported.
The built-in ones are imported by :mod:`quadsim.builtins` (which :mod:`quadsim.scenario`
imports); a plugin file's register when the file is loaded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from quadsim.loop.hooks import Component


@dataclass
class BuildContext:
    """What a component builder may read: the scenario, the vehicle, the control period dt [s]
    and MuJoCo's timestep physics_dt [s]."""

    scenario: Any
    vehicle: Any
    dt: float
    physics_dt: float


#: Builders of the plant components a scenario's settings ask for, in the order they run:
#: ``builder(ctx: BuildContext) -> list[Component]``; see :func:`builder`.
BUILDERS: list[Callable[[BuildContext], list[Component]]] = []
#: Setting checkers, ``checker(scenario) -> None`` (ConfigError on a bad preset, key or value),
#: run when a Scenario is made, before any model is loaded.
CHECKERS: list[Callable[[Any], None]] = []


#: Keys a ``[plant]`` table may hold, claimed by the modules that read them (:func:`plant_keys`).
PLANT_KEYS: list[str] = []


def plant_keys(*keys: str) -> None:
    """Claim ``[plant]`` table keys for a module's builder (others are refused by name)."""
    PLANT_KEYS.extend(k for k in keys if k not in PLANT_KEYS)


def builder(fn):
    """Register a component builder (decorator)."""
    BUILDERS.append(fn)
    return fn


def checker(fn):
    """Register a settings checker (decorator)."""
    CHECKERS.append(fn)
    return fn


def check_settings(scenario) -> None:
    """Every registered checker on a new Scenario, after refusing unclaimed ``[plant]`` keys."""
    for key, _ in scenario.plant_params:
        if key not in PLANT_KEYS:
            from quadsim.errors import ConfigError

            raise ConfigError(f"unknown plant setting {key!r}; known: {', '.join(PLANT_KEYS)}")
    for check in CHECKERS:
        check(scenario)


def scenario_components(scenario, vehicle=None, dt: float = 0.0, physics_dt: float = 0.0) -> list[Component]:
    """The plant components a :class:`~quadsim.scenario.Scenario`'s settings ask for."""
    ctx = BuildContext(scenario, vehicle, dt, physics_dt)
    out: list[Component] = []
    for build in BUILDERS:
        out.extend(build(ctx))
    return out
