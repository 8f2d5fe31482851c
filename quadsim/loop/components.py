"""The registry of plant and sensing components that are settings of a scenario rather than timed
faults: their builders, their settings checkers and the ``[plant]`` keys they claim.

The registry imports none of its members: each component module registers its builder
(:func:`builder`), checker (:func:`checker`) and keys (:func:`plant_keys`) when it is imported.
The built-in ones are imported by :mod:`quadsim.builtins` (which :mod:`quadsim.scenario`
imports); a plugin file's register when the file is loaded.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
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

    def setting(self, key: str, default: Any = None) -> Any:
        """The value of ``key`` in the scenario's ``[plant]`` or ``[sensors]`` table (a key the
        builder claimed with :func:`register`), or ``default`` if the scenario does not set it."""
        for table in (self.scenario.plant_params, self.scenario.sensor_params):
            for k, v in table:
                if k == key:
                    return v
        return default


#: Builders of the plant components a scenario's settings ask for, in the order they run:
#: ``builder(ctx: BuildContext) -> list[Component]``; see :func:`builder`.
BUILDERS: list[Callable[[BuildContext], list[Component]]] = []
#: Setting checkers, ``checker(scenario) -> None`` (ConfigError on a bad preset, key or value),
#: run when a Scenario is made, before any model is loaded.
CHECKERS: list[Callable[[Any], None]] = []


#: Keys a ``[plant]`` table may hold, claimed by the modules that read them (:func:`plant_keys`).
PLANT_KEYS: list[str] = []
#: Keys a ``[sensors]`` table may hold, claimed by the modules that read them (:func:`sensor_keys`).
SENSOR_KEYS: list[str] = []


def plant_keys(*keys: str) -> None:
    """Claim ``[plant]`` table keys for a module's builder (others are refused by name)."""
    PLANT_KEYS.extend(k for k in keys if k not in PLANT_KEYS)


def sensor_keys(*keys: str) -> None:
    """Claim ``[sensors]`` table keys for a module's builder (others are refused by name)."""
    SENSOR_KEYS.extend(k for k in keys if k not in SENSOR_KEYS)


def builder(fn):
    """Register a component builder (decorator)."""
    BUILDERS.append(fn)
    return fn


def checker(fn):
    """Register a settings checker (decorator)."""
    CHECKERS.append(fn)
    return fn


def register(*, plant: Sequence[str] = (), sensors: Sequence[str] = (),
             check: Callable[[Any], None] | None = None):
    """Register a component builder with the settings it owns (decorator): the one path for a
    plant or sensing component that is a setting of the scenario rather than a timed fault.

    ``builder(ctx: BuildContext) -> list[Component]`` runs for every flight and returns the
    components the scenario's settings ask for (none when its keys are unset); it reads its keys
    with :meth:`BuildContext.setting`. ``plant`` and ``sensors`` are the keys it claims in the
    scenario's ``[plant]`` and ``[sensors]`` tables (a key nobody claims is refused by name);
    ``check(scenario)``, if given, refuses bad values when the scenario is made, before anything
    is built (raise :class:`quadsim.errors.ConfigError`). A component may sit at any hook
    (environment, model, sensing, command, actuator, recorder)."""
    for key in (*plant, *sensors):
        if not isinstance(key, str) or not key.isidentifier():
            raise ValueError(f"a settings key must be a name (letters, digits, _), got {key!r}")
    taken = [k for k in plant if k in PLANT_KEYS] + [k for k in sensors if k in SENSOR_KEYS]
    if taken:
        raise ValueError(f"settings key {taken[0]!r} is already claimed by another component")

    def decorate(fn):
        if not callable(fn):
            raise ValueError(f"components.register decorates a builder function, got {fn!r}")
        plant_keys(*plant)
        sensor_keys(*sensors)
        if check is not None:
            checker(check)
        return builder(fn)

    return decorate


def check_settings(scenario) -> None:
    """Every registered checker on a new Scenario, after refusing unclaimed ``[plant]`` and
    ``[sensors]`` keys."""
    from quadsim.errors import ConfigError

    for key, _ in scenario.plant_params:
        if key not in PLANT_KEYS:
            raise ConfigError(f"unknown plant setting {key!r}; known: {', '.join(PLANT_KEYS)}")
    for key, _ in scenario.sensor_params:
        if key not in SENSOR_KEYS:
            raise ConfigError(f"unknown sensor setting {key!r}; known: {', '.join(SENSOR_KEYS)}")
    for check in CHECKERS:
        check(scenario)


def scenario_components(scenario, vehicle=None, dt: float = 0.0, physics_dt: float = 0.0) -> list[Component]:
    """The plant components a :class:`~quadsim.scenario.Scenario`'s settings ask for."""
    ctx = BuildContext(scenario, vehicle, dt, physics_dt)
    out: list[Component] = []
    for build in BUILDERS:
        out.extend(build(ctx))
    return out
