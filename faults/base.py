"""The fault interface and the registry of fault kinds.

A fault has a start time, an optional end time and an optional ramp (gradual onset over
``ramp`` seconds), and acts at one hook of the flight loop (:mod:`quadsim.loop.hooks`), its
``hook``:

* ``"model"`` and ``"environment"`` faults contribute an edit of the MuJoCo model
  (:class:`ModelEdit`: gears, body, air) at their current ``level`` in [0, 1] (0 = no effect,
  1 = full effect). The :class:`~quadsim.faults.schedule.FaultSchedule` composes the edits of all active
  faults on a pristine copy of the model fields, so several faults on one rotor multiply, and
  reverting (a fault ending) restores the model bit-exactly.
* ``"command"`` and ``"sensing"`` faults are loop components themselves
  (:class:`quadsim.loop.hooks.Component`): the schedule tells them their level
  (:meth:`Fault.set_level`) and the loop calls their :meth:`~quadsim.loop.hooks.Component.filter` or
  :meth:`~quadsim.loop.hooks.Component.sense` every step (compiled when they offer a kernel).

A new kind is one class with ``@register``; nothing in the loop names it. Faults know only the
MuJoCo model and data they edit, or the signal they filter; never the controller.
"""

from __future__ import annotations

import math
import re
from abc import ABC
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from quadsim.errors import SpecError
from quadsim.loop.hooks import Component


@dataclass
class ModelEdit:
    """The model fields faults may change, as working copies the schedule writes back.

    Attributes:
        gear: (4, 6) actuator gears of rotors 1-4, MuJoCo site frame (FLU): [0 0 k_f 0 0 +-k_tau].
        com_shift_flu: (3,) added to the vehicle body's ipos [m], body FLU.
        mass_factor: multiplies the vehicle body's mass and inertia.
        wind_ned: (3,) velocity of the air [m/s] in the NED world (added by environment faults).
        density: air density [kg/m^3] for MuJoCo's fluid model while an environment fault is
            active (None: the model's own).
    """

    gear: np.ndarray
    com_shift_flu: np.ndarray
    mass_factor: float = 1.0
    wind_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    density: float | None = None


@dataclass(frozen=True)
class Key:
    """A key of a fault spec: its check and default (None = required)."""

    check: Callable[[float], bool]
    meaning: str
    default: float | None = None


def _rotor(value: float) -> bool:
    return float(value).is_integer() and 1 <= value <= 4


ROTOR = Key(_rotor, "a rotor number 1-4")


class Fault(Component, ABC):
    """Base of all fault kinds.

    Args:
        start: onset time [s] (>= 0).
        end: time the fault clears [s] (> start), or None for permanent.
        ramp: duration of a linear onset [s] (0 = abrupt); kinds may not support it.
        **values: the kind's keys (see ``keys``).
    """

    kind: ClassVar[str] = ""
    #: A valid spec of this kind; the test suite flies and parses every registered kind's.
    example: ClassVar[str] = ""
    hook: ClassVar[str] = "model"
    keys: ClassVar[dict[str, Key]] = {}
    supports_ramp: ClassVar[bool] = True

    def __init__(self, start: float, end: float | None = None, ramp: float = 0.0, **values: float):
        if not math.isfinite(start) or start < 0:
            raise SpecError(f"{self.kind}: start time must be a finite number >= 0, got {start}")
        if end is not None and (not math.isfinite(end) or end <= start):
            raise SpecError(f"{self.kind}: end time {end} must be after start time {start}")
        if not math.isfinite(ramp) or ramp < 0:
            raise SpecError(f"{self.kind}: ramp must be a finite number of seconds >= 0, got {ramp}")
        if ramp and not self.supports_ramp:
            raise SpecError(f"{self.kind}: does not support a ramp")
        for name in values:
            if name not in self.keys:
                known = ", ".join(list(self.keys) + ["ramp"]) or "none"
                raise SpecError(f"{self.kind}: unknown key {name!r} (keys: {known})")
        self.values: dict[str, float] = {}
        for name, key in self.keys.items():
            if name in values:
                value = float(values[name])
            elif key.default is not None:
                value = key.default
            else:
                raise SpecError(f"{self.kind}: missing key {name!r} ({key.meaning})")
            if not math.isfinite(value) or not key.check(value):
                raise SpecError(f"{self.kind}: {name}={values.get(name, value)} is not {key.meaning}")
            self.values[name] = value
        self.start = float(start)
        self.end = None if end is None else float(end)
        self.ramp = float(ramp)

    @property
    def rotor_index(self) -> int:
        """0-based rotor index (for kinds with a rotor key)."""
        return int(self.values["rotor"]) - 1

    def level(self, t: float) -> float:
        """Effect level at time t [s]: 0 before start and after end, ramping to 1 over ``ramp``."""
        if t < self.start or (self.end is not None and t >= self.end):
            return 0.0
        if self.ramp > 0:
            return min(1.0, (t - self.start) / self.ramp)
        return 1.0

    def levels(self, t: np.ndarray) -> np.ndarray:
        """:meth:`level` at many times at once: (N,) levels for the times t (N,) [s]."""
        t = np.asarray(t, dtype=float)
        on = t >= self.start
        if self.end is not None:
            on &= t < self.end
        ramp = np.minimum(1.0, (t - self.start) / self.ramp) if self.ramp > 0 else 1.0
        return np.where(on, ramp, 0.0)

    def edit(self, edit: ModelEdit, level: float) -> None:  # noqa: B027 - optional hook
        """Apply this fault's change at ``level`` to the working copy (model and environment
        kinds)."""

    def set_level(self, level: float) -> None:  # noqa: B027 - optional hook
        """Told by the schedule when this fault's level changes (command and sensing kinds)."""

    def fixed_commands(self) -> dict[int, float]:
        """Rotor index (0-based) -> command [V^2] this fault currently imposes (stuck rotors),
        for the hover-feasibility check."""
        return {}

    def spec(self) -> str:
        """This fault in the spec grammar ``KIND[:key=value,...]@START[-END]``."""
        items = [f"{k}={_fmt(v)}" for k, v in self.values.items()]
        if self.ramp:
            items.append(f"ramp={_fmt(self.ramp)}")
        keys = (":" + ",".join(items)) if items else ""
        when = _fmt(self.start) + (f"-{_fmt(self.end)}" if self.end is not None else "")
        return f"{self.kind}{keys}@{when}"

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.spec()}>"


def scaled(level: float, full: float) -> float:
    """A factor at fault level ``level`` in [0, 1]: 1 at level 0, ``full`` at 1, linear between."""
    return 1.0 + (full - 1.0) * level


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


_REGISTRY: dict[str, type[Fault]] = {}


#: The hooks a fault kind may sit at: every hook of the loop but the recorder. The schedule
#: applies environment and model faults as edits at their events; the others are components
#: of the flight at their hook (:meth:`quadsim.faults.schedule.FaultSchedule.components`).
FAULT_HOOKS = ("environment", "model", "sensing", "command", "actuator")


def register(cls: type[Fault]) -> type[Fault]:
    """Class decorator adding a fault kind under ``cls.kind``; a duplicate kind, a hook not in
    :data:`FAULT_HOOKS`, or an ``example`` (optional) that is not a spec of the kind raises
    ValueError."""
    if not isinstance(cls.kind, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", cls.kind):
        raise ValueError(f"fault kind {cls.kind!r} must be a non-empty word of letters, digits, '-', '_' and '.' "
                         "(it starts a spec KIND:key=value@START)")
    if cls.kind in _REGISTRY:
        raise ValueError(f"fault kind {cls.kind!r} is already registered")
    if cls.hook not in FAULT_HOOKS:
        raise ValueError(f"fault kind {cls.kind!r}: hook {cls.hook!r} is not one of {', '.join(FAULT_HOOKS)}")
    example = getattr(cls, "example", "")
    if not isinstance(example, str) or (example and not example.startswith((cls.kind + ":", cls.kind + "@"))):
        raise ValueError(f"fault kind {cls.kind!r}: example {example!r} is not a spec of the kind "
                         f"('{cls.kind}:key=value@START'; the attribute is optional)")
    _REGISTRY[cls.kind] = cls
    return cls


def kinds() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def fault_class(kind: str) -> type[Fault]:
    if kind not in _REGISTRY:
        raise SpecError(f"unknown fault kind {kind!r}; kinds: {', '.join(_REGISTRY)}")
    return _REGISTRY[kind]
