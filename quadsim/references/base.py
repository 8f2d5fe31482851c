"""The reference plugin kind: what a flight tracks, as flat outputs of time.

A reference gives, at times t [s], the position, velocity, acceleration, jerk and snap (NED:
m, m/s, m/s^2, m/s^3, m/s^4) and the yaw psi with its rate and acceleration (rad, rad/s,
rad/s^2): the flat outputs of a quadrotor (:class:`Flat`). A kind is a :class:`Reference`
subclass registered with ``@references.register("name")``; its keys (a scenario's
``[reference]`` table, ``--reference KIND:key=value,...``) are its ``__init__``'s keyword
arguments, checked like a controller's options: an unknown key, a missing one or a value the
class refuses is one :class:`~quadsim.errors.ConfigError` line naming the kind, before flying.

Before each flight the loop calls :meth:`Reference.begin` with the vehicle's initial position
and yaw, then :meth:`Reference.at` on every control time at once. The controllers get
``r = [X, Y, Z, psi]`` of each step (:meth:`Flat.table`), as before references were a kind.
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsim.errors import ConfigError

#: The default kind: the paper's climb (its settings are the scenario's climb keys).
DEFAULT = "climb"

#: Derivative names, in the order of :class:`Flat`'s vector fields (position first).
ORDERS = ("position", "velocity", "acceleration", "jerk", "snap")


@dataclass
class Flat:
    """Flat outputs at N times: position..snap (N, 3) NED [m, m/s, ..., m/s^4]; yaw, yaw_rate,
    yaw_acceleration (N,) [rad, rad/s, rad/s^2]. At a scalar time (:meth:`Reference.at` of a
    float) the vectors are (3,) and the yaw values floats."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acceleration: np.ndarray

    def table(self) -> np.ndarray:
        """(N, 4) the controllers' reference rows [X, Y, Z, psi]."""
        return np.column_stack([self.position, self.yaw])

    def rows(self, n: int) -> Flat:
        """The first n rows (a flight lost early keeps the rows it flew)."""
        return Flat(*(getattr(self, f)[:n] for f in _FIELDS))

    @staticmethod
    def hold(position: np.ndarray, yaw: float, n: int) -> Flat:
        """A point held still: the position (3,) and yaw repeated n times, derivatives zero."""
        zeros = np.zeros((n, 3))
        return Flat(np.tile(np.asarray(position, dtype=float), (n, 1)), zeros, zeros.copy(), zeros.copy(),
                    zeros.copy(), np.full(n, float(yaw)), np.zeros(n), np.zeros(n))


_FIELDS = ("position", "velocity", "acceleration", "jerk", "snap", "yaw", "yaw_rate", "yaw_acceleration")

#: [m] the farthest a reference's position (each NED coordinate) may be from the origin: farther
#: than a multirotor flies in a day (at 8 m/s, 690 km), so a huge number is refused before it
#: reaches the plant, the export and a recording as an overflow.
MAX_DISTANCE = 1e6
#: [rad] the largest reference yaw: about 160 000 turns (a turn a second for a day is 86 400),
#: where a float still resolves 2e-10 rad.
MAX_YAW = 1e6
_FAR = {"position": (MAX_DISTANCE, "m", "farther than a multirotor flies in a day"),
        "yaw": (MAX_YAW, "rad", "160 000 turns")}


class Reference:
    """Base class of a reference kind. Subclasses take their keys as keyword arguments of
    ``__init__`` (check them there: raise ValueError or ConfigError with what is wrong) and
    implement :meth:`flat`; :meth:`begin` may be overridden to place the path where the vehicle
    starts (call ``super().begin`` to keep ``start_position`` and ``start_yaw``)."""

    kind = "?"
    #: Keys that name files: a scenario file's are taken relative to the file.
    PATH_KEYS: tuple[str, ...] = ()
    #: The yaw-law keys this kind takes besides its own (:mod:`quadsim.references.yaw`:
    #: ``yaw`` and ``yaw_rate``); the built-ins that move set them, a plugin may too.
    YAW_KEYS: tuple[str, ...] = ()
    #: The yaw law :func:`make` set from those keys (the default "hold" leaves flat() as it is).
    yaw_law = None

    start_position = np.zeros(3)
    start_yaw = 0.0

    def begin(self, position: np.ndarray, yaw: float) -> None:
        """Before a flight: the vehicle's initial NED position (3,) [m] and yaw [rad]."""
        self.start_position = np.array(position, dtype=float)
        self.start_yaw = float(yaw)

    def flat(self, t: np.ndarray) -> Flat:
        """The flat outputs at the times t (N,) [s], every field with N rows."""
        raise NotImplementedError

    def check_times(self, start: float, end: float) -> np.ndarray:
        """Times [s] in [start, end] at which the reachability check
        (:mod:`quadsim.references.reach`) reads the acceleration besides the flight's control
        times: where a peak may fall between two control steps (a segment shorter than a step,
        a frequency near a multiple of the control rate). Default: none."""
        return np.empty(0)

    def at(self, t: float | np.ndarray) -> Flat:
        """The flat outputs at t: a float, or an array of times (N,); checked (shapes, finite),
        so a plugin's mistake is one line naming the kind."""
        scalar = np.ndim(t) == 0
        times = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
        try:
            # An overflow is not a warning on stderr: it is the non-finite value refused below.
            with np.errstate(all="ignore"):
                out = self.flat(times)
                if self.yaw_law is not None and not self.yaw_law.identity and isinstance(out, Flat):
                    out = self.yaw_law.apply(out, times, self.start_yaw)
        except (ConfigError, KeyboardInterrupt):
            raise
        except Exception as exc:  # a plugin's bug: one line naming it
            raise ConfigError(f"reference {self.kind!r}: flat() raised {type(exc).__name__}: "
                              f"{' '.join(str(exc).split())}") from None
        if not isinstance(out, Flat):
            raise ConfigError(f"reference {self.kind!r}: flat() must return a references.Flat, got "
                              f"{type(out).__name__}")
        n = len(times)
        for name in _FIELDS:
            value = np.asarray(getattr(out, name), dtype=float)
            want = (n, 3) if name in ORDERS else (n,)
            if value.shape != want:
                raise ConfigError(f"reference {self.kind!r}: flat().{name} must be {want} for {n} times, "
                                  f"got {value.shape}")
            if not np.all(np.isfinite(value)):
                k = int(np.flatnonzero(~np.all(np.isfinite(value.reshape(n, -1)), axis=1))[0])
                raise ConfigError(f"reference {self.kind!r}: flat().{name} is not finite at t = {times[k]:g} s")
            limit = _FAR.get(name)
            if limit is not None and n:
                size = np.abs(value.reshape(n, -1)).max(axis=1)
                if np.any(size > limit[0]):
                    k = int(np.argmax(size > limit[0]))
                    raise ConfigError(f"reference {self.kind!r}: flat().{name} is {size[k]:.3g} {limit[1]} at "
                                      f"t = {times[k]:g} s, beyond {limit[0]:g} {limit[1]} ({limit[2]})")
            setattr(out, name, value[0] if scalar else value)
        if scalar:
            for name in ("yaw", "yaw_rate", "yaw_acceleration"):
                setattr(out, name, float(getattr(out, name)))
        return out


_REGISTRY: dict[str, type[Reference]] = {}


def register(name: str) -> Callable[[type[Reference]], type[Reference]]:
    """Class decorator adding a reference kind under ``name``; a duplicate name, one that is not
    a word of letters, digits, ``-``, ``_`` and ``.``, or a class that is not a
    :class:`Reference` raises ValueError."""

    def add(cls: type[Reference]) -> type[Reference]:
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
            raise ValueError(f"reference name {name!r} must be a non-empty word of letters, digits, '-', '_' "
                             "and '.' (it is typed as --reference NAME)")
        if not (isinstance(cls, type) and issubclass(cls, Reference)):
            raise ValueError(f"reference {name!r} must be a subclass of quadsim.references.Reference")
        if name in _REGISTRY:
            raise ValueError(f"reference {name!r} is already registered")
        cls.kind = name
        _REGISTRY[name] = cls
        return cls

    return add


def registered() -> tuple[str, ...]:
    """Names of the registered reference kinds, in registration order."""
    return tuple(_REGISTRY)


def reference_class(kind: str) -> type[Reference]:
    if kind not in _REGISTRY:
        raise ConfigError(f"unknown reference {kind!r}; choose one of {', '.join(_REGISTRY)}")
    return _REGISTRY[kind]


def keys_of(kind: str) -> dict[str, Any]:
    """The keys a kind takes, with their defaults (inspect.Parameter.empty if required)."""
    cls = reference_class(kind)
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    out = {("**" if p.kind is p.VAR_KEYWORD else p.name): p.default for p in params
           if p.kind is not p.VAR_POSITIONAL}
    out.update({k: _YAW_DEFAULTS[k] for k in cls.YAW_KEYS})
    return out


#: The yaw-law keys and their defaults (quadsim.references.yaw).
_YAW_DEFAULTS = {"yaw": "hold", "yaw_rate": 0.0}


def make(kind: str, keys: dict[str, Any] | tuple = ()) -> Reference:
    """Build the reference ``kind`` from its keys (a dict or (key, value) pairs): ConfigError
    for an unknown kind or key, a missing key, or a value the kind refuses."""
    keys = dict(keys)
    accepted = keys_of(kind)
    if "**" not in accepted:
        for key in keys:
            if key not in accepted:
                raise ConfigError(f"reference {kind!r} takes no key {key!r} (keys: {', '.join(accepted) or 'none'})")
    missing = [k for k, v in accepted.items() if v is inspect.Parameter.empty and k not in keys and k != "**"]
    if missing:
        raise ConfigError(f"reference {kind!r} needs the key {missing[0]!r}")
    cls = _REGISTRY[kind]
    law = {k: keys.pop(k) for k in cls.YAW_KEYS if k in keys}
    try:
        with np.errstate(all="ignore"):  # an overflow is the kind's own check's to name, not a warning
            ref = cls(**{k: thaw(v) for k, v in keys.items()})
        if cls.YAW_KEYS:
            from quadsim.references.yaw import YawLaw

            ref.yaw_law = YawLaw.of(law.get("yaw", _YAW_DEFAULTS["yaw"]), law.get("yaw_rate", 0.0))
        return ref
    except KeyboardInterrupt:
        raise
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith(f"reference {kind!r}") else f"reference {kind!r}: {text}") from None
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigError(f"reference {kind!r}: {' '.join(str(exc).split())}") from None
    except Exception as exc:  # a plugin's bug: one line naming it
        raise ConfigError(f"reference {kind!r}: __init__ raised {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())}") from None


def of_scenario(scenario) -> Reference:
    """The reference a scenario flies: its ``reference`` kind with its ``reference_params``; the
    default ``climb`` takes the scenario's ``climb``, ``climb_start`` and ``climb_time``."""
    kind, params = scenario.reference, dict(scenario.reference_params)
    if kind == DEFAULT:
        if params:
            raise ConfigError(f"reference 'climb' takes no keys (its settings are the scenario's climb, "
                              f"climb_start and climb_time), got {next(iter(params))!r}")
        params = {"climb": scenario.climb, "climb_start": scenario.climb_start, "climb_time": scenario.climb_time}
    return make(kind, params)


def freeze(value: Any) -> Any:
    """A key's value made hashable (lists as tuples, tables as sorted pairs), for Scenario."""
    if isinstance(value, dict):
        return tuple(sorted((k, freeze(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    return value


def thaw(value: Any) -> Any:
    """:func:`freeze` undone for lists (tuples as lists), for the kinds and for to_dict."""
    if isinstance(value, tuple):
        return [thaw(v) for v in value]
    return value


# ------------------------------------------------------------------------------ checking helpers

def number(value: Any, what: str, *, positive: bool = False, nonnegative: bool = False,
           distance: bool = False) -> float:
    """A finite number (ValueError naming ``what`` otherwise); ``distance``: a length [m] within
    :data:`MAX_DISTANCE` (a huge one loses the vehicle's start to rounding)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    try:
        x = float(value)
    except OverflowError:
        raise ValueError(f"{what} {value!r} is too large") from None
    if not math.isfinite(x):
        raise ValueError(f"{what} must be finite, got {value!r}")
    if positive and x <= 0:
        raise ValueError(f"{what} must be > 0, got {value!r}")
    if nonnegative and x < 0:
        raise ValueError(f"{what} must be >= 0, got {value!r}")
    if distance and abs(x) > MAX_DISTANCE:
        raise ValueError(f"{what} must be within {MAX_DISTANCE:g} m (farther than a multirotor flies in a day), "
                         f"got {value!r}")
    return x


def vector(value: Any, what: str, sizes: tuple[int, ...] = (3,), *, distance: bool = False) -> np.ndarray:
    """A list of finite numbers of one of the given lengths (ValueError otherwise); ``distance``:
    each a length [m] within :data:`MAX_DISTANCE` (:func:`number`)."""
    if not isinstance(value, (list, tuple)) or len(value) not in sizes:
        want = " or ".join(str(s) for s in sizes)
        raise ValueError(f"{what} must be a list of {want} numbers, got {value!r}")
    return np.array([number(v, f"{what}[{i}]", distance=distance) for i, v in enumerate(value)])


def scalar_key(kind: str, key: str) -> bool:
    """Whether the key ``key`` of the kind ``kind`` takes one number or string, not a list (a
    campaign spec's list for it is then an axis): from the annotation of ``__init__``'s keyword
    (``float``, ``float | None``, ``str``: yes; one naming a list, tuple, array or table: no),
    else from its default (a number or a string). False for a key the kind does not take."""
    param = inspect.signature(reference_class(kind).__init__).parameters.get(key)
    if param is None or param.kind in (param.VAR_KEYWORD, param.VAR_POSITIONAL):
        return False
    if param.annotation is not inspect.Parameter.empty:
        words = set(re.findall(r"[A-Za-z_]+", str(param.annotation)))
        if words & {"list", "tuple", "List", "Tuple", "Sequence", "ndarray", "dict", "Mapping"}:
            return False
        if words & {"float", "int", "str"}:
            return True
    default = param.default
    return isinstance(default, (int, float, str)) and not isinstance(default, bool)
