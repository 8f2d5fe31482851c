"""Per-episode randomisation of the Gymnasium environments: faults, plant settings, vehicle.

Each distribution is opt-in (an environment argument that is None by default, so today's
episodes stay bit for bit), is checked when the environment is made (one ConfigError line), and
draws from the environment's ``np_random`` (seeded by ``reset(seed=...)``) a fixed number of
numbers per episode, in a fixed order, after the draws the environments made before
randomisation existed. What it draws is given back as fault specs (``info["faults"]``) and the
episode's ``[plant]`` table (``info["plant_params"]``: the environment's ``plant_params`` with
the drawn settings over them), so an episode can be flown again by ``quadsim run`` or by an
environment with fixed arguments.

* :class:`FaultDistribution` (``fault_distribution=``): one rotor fault per episode, with
  probability ``probability``: its kind uniformly from ``kinds``, its rotor uniformly from
  ``rotors``, its ``factor`` uniformly from the kind's range (rounded to 0.001), its onset
  uniformly from ``onset`` [s] (rounded to the physics step), permanent.
* :class:`PlantDistribution` (``plant_distribution=``): plant settings (``[plant]`` keys
  ``motor_tau``, ``motor_tau_up``, ``motor_tau_down`` [s], rounded to 0.1 ms; ``delay`` [s], a
  whole number of physics steps drawn uniformly from those in the range), on top of the
  environment's ``plant`` and ``plant_params``.
* :class:`VehicleDistribution` (``vehicle_distribution=``): the vehicle's mass, and with it its
  inertia, scaled by a factor from ``mass`` (rounded to 0.001; a ``mass:factor=F@0`` fault), and
  its centre of mass moved by up to ``com`` = (dx, dy, dz) [m] per body FRD axis (rounded to
  0.1 mm; a ``com:dx=..,dy=..,dz=..@0`` fault): the fault machinery's model edits
  (:mod:`quadsim.faults.body`), in force from t = 0 and undone at the next reset.

``True`` for any of them is its defaults (:data:`DEFAULT_FAULTS`, :data:`DEFAULT_PLANT`,
:data:`DEFAULT_VEHICLE`); a mapping gives the fields (faults: any of ``kinds``, ``rotors``,
``onset``, ``probability``, the rest default) or the ranges (plant and vehicle: exactly the
keys given are randomised).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsim.errors import ConfigError, QuadsimError

#: Default fault distribution: a loss of effectiveness to 20-90 % of the rotor's thrust, an
#: inversion at 30-100 % (the paper's case (b) is 50 %), or a stuck rotor; any rotor; onset
#: 1-4 s (FaultRecovery-v0's); every episode.
DEFAULT_FAULTS: dict[str, Any] = {
    "kinds": {"loe": (0.2, 0.9), "invert": (0.3, 1.0), "stuck": None},
    "rotors": (1, 2, 3, 4),
    "onset": (1.0, 4.0),
    "probability": 1.0,
}
#: Default plant distribution: the realistic preset's motor (60 ms up, 120 ms down, 2 ms delay)
#: with each time constant from half to 1.5 times its value, and a delay of 0-4 ms.
DEFAULT_PLANT: dict[str, tuple[float, float]] = {
    "motor_tau_up": (0.03, 0.09), "motor_tau_down": (0.06, 0.18), "delay": (0.0, 0.004)}
#: Default vehicle distribution: mass (and inertia) 0.9-1.2 times the model's (a payload of up to
#: 20 %), centre of mass within 1 cm of the model's per body axis.
DEFAULT_VEHICLE: dict[str, Any] = {"mass": (0.9, 1.2), "com": (0.01, 0.01, 0.01)}

#: The plant settings a PlantDistribution may draw.
PLANT_KEYS = ("motor_tau", "motor_tau_up", "motor_tau_down", "delay")


def _fmt(x: float) -> str:
    return format(round(float(x), 9), ".12g")


def _range(name: str, value: Any, lo_bound: float = -math.inf, hi_bound: float = math.inf) -> tuple[float, float]:
    """A (lo, hi) pair of finite numbers with lo_bound <= lo <= hi <= hi_bound (a numpy array of
    two numbers too)."""
    value = _listed(value)
    ok = (isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2
          and all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in value))
    if ok:
        lo, hi = float(value[0]), float(value[1])
        ok = math.isfinite(lo) and math.isfinite(hi) and lo_bound <= lo <= hi <= hi_bound
    if not ok:
        raise ConfigError(f"{name} must be a range (lo, hi) of numbers with {lo_bound:g} <= lo <= hi <= "
                          f"{hi_bound:g}, got {value!r}")
    return lo, hi


def _listed(value: Any) -> Any:
    """A 1-D numpy array as a list (of Python numbers), anything else as it is."""
    return value.tolist() if isinstance(value, np.ndarray) and value.ndim == 1 else value


def _table(name: str, value: Any, defaults: Mapping[str, Any]) -> dict[str, Any]:
    if value is True:
        return dict(defaults)
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name} must be None, True (the defaults) or a mapping, got {value!r}")
    return dict(value)


@dataclass(frozen=True)
class FaultDistribution:
    """One rotor fault per episode (module docstring). ``kinds``: kind -> factor range, or None
    for a kind without a factor (``stuck``, ``invert-torque``); ``rotors``: rotor numbers;
    ``onset``: (lo, hi) [s]; ``probability``: chance that an episode has the fault."""

    kinds: tuple[tuple[str, tuple[float, float] | None], ...]
    rotors: tuple[int, ...]
    onset: tuple[float, float]
    probability: float

    @classmethod
    def of(cls, value: Any, time_limit: float, n_rotors: int = 4) -> FaultDistribution | None:
        """The distribution an environment argument asks for (None: no randomisation)."""
        if value is None or value is False:
            return None
        given = _table("fault_distribution", value, DEFAULT_FAULTS)
        unknown = [k for k in given if k not in DEFAULT_FAULTS]
        if unknown:
            raise ConfigError(f"fault_distribution has no field {unknown[0]!r} "
                              f"(fields: {', '.join(DEFAULT_FAULTS)})")
        table = {**DEFAULT_FAULTS, **given}
        kinds = table["kinds"]
        if not isinstance(kinds, Mapping) or not kinds:
            raise ConfigError(f"fault_distribution kinds must be a mapping of fault kinds to factor ranges "
                              f"(None for a kind without a factor), got {kinds!r}")
        checked = tuple((kind, _kind(kind, factors)) for kind, factors in kinds.items())
        rotors = _listed(table["rotors"])
        if (isinstance(rotors, str) or not isinstance(rotors, Sequence) or not rotors
                or not all(isinstance(r, (int, np.integer)) and not isinstance(r, bool) and 1 <= r <= n_rotors
                           for r in rotors)):
            raise ConfigError(f"fault_distribution rotors must be a list of rotor numbers 1-{n_rotors}, "
                              f"got {rotors!r}")
        onset = _range("fault_distribution onset", table["onset"], 0.0, time_limit)
        p = table["probability"]
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
            raise ConfigError(f"fault_distribution probability must be a number in [0, 1], got {p!r}")
        return cls(checked, tuple(int(r) for r in rotors), onset, float(p))

    def draw(self, rng: np.random.Generator, h: float) -> tuple[str, ...]:
        """This episode's fault specs (none, or one); five numbers from ``rng`` either way."""
        has, k, r, f, t = rng.random(), rng.integers(len(self.kinds)), rng.integers(len(self.rotors)), \
            rng.random(), rng.random()
        if has >= self.probability:
            return ()
        kind, factors = self.kinds[int(k)]
        onset = round((self.onset[0] + t * (self.onset[1] - self.onset[0])) / h) * h
        keys = f"rotor={self.rotors[int(r)]}"
        if factors is not None:
            keys += f",factor={_fmt(round(factors[0] + f * (factors[1] - factors[0]), 3))}"
        return (f"{kind}:{keys}@{_fmt(onset)}",)


def _kind(kind: Any, factors: Any) -> tuple[float, float] | None:
    """A kind's factor range, checked by parsing the specs at both ends."""
    from quadsim.faults import fault_class, parse_fault

    try:
        cls = fault_class(kind)
    except (QuadsimError, KeyError, TypeError):
        cls = None
    if cls is None or "rotor" not in cls.keys:
        raise ConfigError(f"fault_distribution kinds: {kind!r} is not a rotor fault kind (e.g. loe, invert, kf, "
                          "stuck, invert-torque)")
    if ("factor" in cls.keys) != (factors is not None):
        need = "a factor range (lo, hi)" if "factor" in cls.keys else "None (it has no factor)"
        raise ConfigError(f"fault_distribution kinds: {kind!r} takes {need}, got {factors!r}")
    if factors is None:
        return None
    lo, hi = _range(f"fault_distribution kinds[{kind!r}]", factors)
    for x in (lo, hi):
        try:
            parse_fault(f"{kind}:rotor=1,factor={_fmt(round(x, 3))}@0")
        except QuadsimError as exc:
            raise ConfigError(f"fault_distribution kinds[{kind!r}]: {exc}") from None
    return lo, hi


def _steps(lo: float, hi: float, h: float) -> tuple[int, int]:
    """The first and last whole number of physics steps h [s] within [lo, hi] [s]."""
    return math.ceil(lo / h - 1e-9), math.floor(hi / h + 1e-9)


@dataclass(frozen=True)
class PlantDistribution:
    """Plant settings drawn uniformly per episode: key -> (lo, hi) (module docstring)."""

    ranges: tuple[tuple[str, tuple[float, float]], ...]

    @classmethod
    def of(cls, value: Any, h: float) -> PlantDistribution | None:
        """The distribution an environment argument asks for (None: no randomisation); ``h``
        the physics step [s] (a delay range must hold a whole number of steps)."""
        if value is None or value is False:
            return None
        table = _table("plant_distribution", value, DEFAULT_PLANT)
        from quadsim.plant.settings import LIMITS

        out = []
        for key in sorted(table):
            if key not in PLANT_KEYS:
                raise ConfigError(f"plant_distribution cannot draw {key!r} (it draws {', '.join(PLANT_KEYS)})")
            lo, hi = _range(f"plant_distribution {key} [s]", table[key], 0.0, LIMITS[key][0])
            if key == "delay" and _steps(lo, hi, h)[1] < _steps(lo, hi, h)[0]:
                raise ConfigError(f"plant_distribution delay {lo:g}-{hi:g} s holds no whole physics step "
                                  f"of {h:g} s")
            out.append((key, (lo, hi)))
        if not out:
            raise ConfigError("plant_distribution is empty: give the settings to draw, True for the defaults, "
                              "or None")
        return cls(tuple(out))

    def draw(self, rng: np.random.Generator, h: float) -> dict[str, float]:
        """This episode's ``[plant]`` settings; one number from ``rng`` per key, in key order.
        The delay is a whole number of physics steps h [s]: uniform on those within the range."""
        out = {}
        for key, (lo, hi) in self.ranges:
            u = rng.random()
            if key == "delay":
                first, last = _steps(lo, hi, h)
                out[key] = float(_fmt((first + min(int(u * (last - first + 1)), last - first)) * h))
            else:
                out[key] = round(lo + u * (hi - lo), 4)
        return out


@dataclass(frozen=True)
class VehicleDistribution:
    """Mass (and inertia) scale and centre-of-mass offset, as ``mass`` and ``com`` faults at t = 0."""

    mass: tuple[float, float] | None
    com: tuple[float, float, float] | None

    @classmethod
    def of(cls, value: Any) -> VehicleDistribution | None:
        if value is None or value is False:
            return None
        table = _table("vehicle_distribution", value, DEFAULT_VEHICLE)
        unknown = [k for k in table if k not in DEFAULT_VEHICLE]
        if unknown:
            raise ConfigError(f"vehicle_distribution cannot draw {unknown[0]!r} (it draws mass, com)")
        if not table:
            raise ConfigError("vehicle_distribution is empty: give mass and/or com, True for the defaults, "
                              "or None")
        from quadsim.faults.body import MAX_MASS_FACTOR, MAX_SHIFT, MIN_MASS_FACTOR

        mass = table.get("mass")
        if mass is not None:
            mass = _range("vehicle_distribution mass (a factor)", mass, MIN_MASS_FACTOR, MAX_MASS_FACTOR)
        com = _listed(table.get("com"))
        if mass is None and com is None:
            raise ConfigError("vehicle_distribution draws nothing (mass and com both None): give mass and/or com, "
                              "True for the defaults, or None")
        if com is not None:
            ok = (isinstance(com, Sequence) and not isinstance(com, str) and len(com) == 3
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= MAX_SHIFT
                          for v in com))
            if not ok:
                raise ConfigError(f"vehicle_distribution com must be three half-widths (dx, dy, dz) in [0, "
                                  f"{MAX_SHIFT:g}] m, got {com!r}")
            com = tuple(float(v) for v in com)
        return cls(mass, com)

    def draw(self, rng: np.random.Generator) -> tuple[str, ...]:
        """This episode's vehicle faults (at t = 0); one number for the mass, three for the
        centre of mass, when they are drawn."""
        out = []
        if self.mass is not None:
            lo, hi = self.mass
            out.append(f"mass:factor={_fmt(round(lo + rng.random() * (hi - lo), 3))}@0")
        if self.com is not None:
            d = [round(float(w * (2 * rng.random() - 1)), 4) for w in self.com]
            out.append(f"com:dx={_fmt(d[0])},dy={_fmt(d[1])},dz={_fmt(d[2])}@0")
        return tuple(out)
