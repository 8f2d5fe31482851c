"""A flight's settings: the same keys in a scenario TOML file and as CLI flags.

Example ``scenario.toml`` (every key optional; a CLI flag overrides the file)::

    controller = "mm-l1"
    faults = ["invert:rotor=1,factor=0.5@13"]   # or [[fault]] tables: kind, start, end, ramp, keys
    duration = 30.0          # [s]
    climb = 1.0              # altitude change [m] (up), the paper's Section 5 manoeuvre
    rotor_direction = "bidirectional"
    seed = 0
    control_rate = 1000.0    # [Hz]
    timestep = 0.001         # physics step [s]; default the model file's
    sensor_noise = 0.0       # std of white noise added to the measured state (paper units)
    plant = "realistic"      # plant preset (paper = the ideal actuator; default the model file's own)
    sensors = "ideal"        # sensing preset (ideal = the true state)

    [plant]                  # or a table: the preset and per-key overrides
    preset = "realistic"
    motor_tau = 0.05         # [s]

Every key with a flag (``--duration``, ``--plant``, ...) is generated from the
:class:`Scenario` field's metadata (:func:`flag_fields`): a new setting is one field.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from quadsim import builtins  # noqa: F401  (registers the built-in plant and sensing components)
from quadsim.limits import (  # noqa: F401  (the bounds, importable from here)
    BOUNDS, MAX_CLIMB, MAX_CONTROL_RATE, MAX_DURATION, MAX_PHYSICS_STEPS, MAX_TIMESTEP, MIN_CLIMB_TIME,
    MIN_CONTROL_RATE, MIN_TIMESTEP, check_physics_steps)
from quadsim.faults import Fault, fault_from_table, parse_fault
from quadsim.errors import ConfigError, SpecError, no_nul
from quadsim.vehicle.model import ROTOR_DIRECTIONS


def _flag(default: Any, help: str, *, choices: tuple[str, ...] | None = None, metavar: str | None = None):
    """A Scenario field that is also a command-line flag ``--name-with-dashes``."""
    return field(default=default, metadata={"help": help, "choices": choices, "metavar": metavar})


@dataclass(frozen=True)
class Scenario:
    """Settings of one rollout (all times in seconds, distances in metres).

    Attributes:
        controller: registry name (lqr, l1, mrac, mm-l1, mm-mrac).
        faults: fault specs in the grammar of :mod:`quadsim.faults.spec`.
        duration: flight time [s].
        climb: altitude gain of the reference [m]; X, Y and psi are held.
        climb_start: when the climb starts [s].
        climb_time: duration of the smooth (quintic) climb [s].
        rotor_direction: "bidirectional", "unidirectional", or None (default): as the model
            file's command limits say (one-way limits are flown one-way).
        model: MJCF file, or None for the Draganfly X-pro.
        seed: seed of the rollout's random generator (sensor noise).
        control_rate: controller rate [Hz]; the control period is a whole number of physics
            steps (see :mod:`quadsim.loop.rates` for the default's policy when it is not).
        sensor_noise: standard deviation of Gaussian noise on the measured state.
        unmatched: realisation of the unmatched term in L1 laws ("none" or "dc").
        models: model set of a multiple-model controller, e.g. "nominal,1,2,3,4,1+2" (see
            :func:`quadsim.controllers.models.parse_model_set`); "" for the controller's default
            (Section 5's nominal + four single-rotor inversions).
        controller_params: options of the controller's factory, from a ``[controller]`` table
            (``[controller]`` with ``name = "l1"``, ``gamma = 500.0``, ``k_filter = 40.0``...),
            as sorted (key, value) pairs; checked against the factory's keyword arguments.
        plugins: plugin files (``.py``) to load before the flight (see :mod:`quadsim.plugins`).
        timestep: physics step [s], or None (default) for the model file's own.
        plant: plant preset, "paper" (the ideal actuator of the paper, today's plant bit for bit),
            "realistic" (see :mod:`quadsim.plant.settings`), or None (default): the model file's
            own ``<custom>`` motor numerics (the X-pro has none: the paper's plant).
        plant_params: overrides from a ``[plant]`` table (motor_tau, delay, ...), as sorted pairs.
        sensors: sensing preset, "ideal" (the true state) or another registered one.
        sensor_params: overrides from a ``[sensors]`` table, as sorted pairs.
        reference: the reference kind the flight tracks (:mod:`quadsim.references`): "climb"
            (default, the paper's: the climb keys above), "hover", "circle", "lissajous",
            "waypoints", "csv" or a plugin's; from a ``[reference]`` table's ``kind`` or ``--reference``.
        reference_params: the reference's keys (the rest of the ``[reference]`` table), as
            sorted pairs, lists as tuples (hashable); checked against the kind before flying.
    """

    controller: str = _flag("l1", "controller name (lqr | l1 | mrac | mm-l1 | mm-mrac, or a plugin's), "
                                  "optionally with options as NAME:key=value,... (on quadsim run; e.g. "
                                  "lqr:feedforward=true)")
    faults: tuple[str, ...] = ()
    duration: float = _flag(30.0, "flight time [s]")
    climb: float = _flag(1.0, "altitude change of the reference [m]")
    climb_start: float = _flag(2.0, "when the climb starts [s]")
    climb_time: float = _flag(3.0, "duration of the smooth climb [s]")
    rotor_direction: str | None = _flag(None, "reversible motors or u >= 0 only (default: as the model file's limits)",
                                        choices=("bidirectional", "unidirectional"))
    model: str | None = _flag(None, "MJCF file of the vehicle (default the Draganfly X-pro)", metavar="PATH")
    seed: int = _flag(0, "seed of the rollout's random generator")
    control_rate: float = _flag(1000.0, "controller rate [Hz] (or the fastest whole multiple of the physics "
                                        "step below it)", metavar="HZ")
    sensor_noise: float = _flag(0.0, "std of white noise on every measured state (paper units)", metavar="STD")
    unmatched: str = _flag("none", "L1 unmatched-term realisation", choices=("none", "dc"))
    models: str = _flag("", "model set of mm-l1/mm-mrac, e.g. nominal,1,2,3,4,1+2", metavar="SET")
    controller_params: tuple[tuple[str, Any], ...] = ()
    plugins: tuple[str, ...] = ()
    timestep: float | None = _flag(None, "physics step [s] (default the model file's)", metavar="S")
    plant: str | None = _flag(None, "plant preset: paper (the ideal actuator) | realistic (motor, delay, rotor "
                                    "inertia) | light (paper, Euler integrator, contacts off while airborne); "
                                    "default the model file's own (the X-pro's: paper)", metavar="PRESET")
    plant_params: tuple[tuple[str, Any], ...] = ()
    sensors: str = _flag("ideal", "sensing preset (ideal = the true state)", metavar="PRESET")
    sensor_params: tuple[tuple[str, Any], ...] = ()
    reference: str = "climb"
    reference_params: tuple[tuple[str, Any], ...] = ()
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for key in ("controller", "rotor_direction", "unmatched"):
            value = getattr(self, key)
            if not isinstance(value, str) and not (key == "rotor_direction" and value is None):
                raise ConfigError(f"{key} must be a string, got {_short(value)}")
        if self.model is not None and not isinstance(self.model, str):
            raise ConfigError(f"model must be the path of an MJCF file, got {_short(self.model)}")
        if self.model is not None:
            no_nul(self.model, "model file")
        if isinstance(self.faults, str) or not all(isinstance(f, str) for f in self.faults):
            raise ConfigError(f"faults must be a list of fault spec strings, got {_short(self.faults)}")
        for key in ("duration", "climb", "climb_start", "climb_time", "control_rate", "sensor_noise"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{key} must be a finite number, got {_short(value)}")
        if self.duration <= 0:
            raise ConfigError(f"duration must be > 0 s, got {self.duration}")
        if self.control_rate <= 0:
            raise ConfigError(f"control_rate must be > 0 Hz, got {self.control_rate}")
        if self.climb_time <= 0 or self.climb_start < 0:
            raise ConfigError("climb_time must be > 0 and climb_start >= 0")
        if self.sensor_noise < 0:
            raise ConfigError(f"sensor_noise must be >= 0, got {self.sensor_noise}")
        if self.timestep is not None and (isinstance(self.timestep, bool) or not isinstance(self.timestep, (int, float))
                                          or not math.isfinite(self.timestep) or self.timestep <= 0):
            raise ConfigError(f"timestep must be a positive number of seconds, got {self.timestep!r}")
        for key, (lo, hi, unit, why_lo, why_hi) in BOUNDS.items():
            value = getattr(self, key)
            if value is None:
                continue
            size = abs(value) if key == "climb" else value
            what = "|climb|" if key == "climb" else key
            if lo is not None and size < lo:
                raise ConfigError(f"{what} must be >= {lo:g} {unit} ({why_lo}), got {value!r}")
            if hi is not None and size > hi:
                raise ConfigError(f"{what} must be <= {hi:g} {unit} ({why_hi}), got {value!r}")
        if self.timestep is not None:
            check_physics_steps(self.duration, self.timestep, "the scenario's")
        if self.rotor_direction is not None and self.rotor_direction not in ROTOR_DIRECTIONS:
            raise ConfigError(
                f"unknown rotor direction {self.rotor_direction!r}; choose one of {', '.join(ROTOR_DIRECTIONS)}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"seed must be an integer in [0, 2^63 - 1], got {_short(self.seed)}")
        if not isinstance(self.models, str):
            raise ConfigError(f"models must be a string like 'nominal,1,2,3,4', got {self.models!r}")
        if self.models:
            from quadsim.controllers.models import parse_model_set

            parse_model_set(self.models, mixing=np.eye(4))  # syntax only; the vehicle's comes later
        if self.unmatched not in ("none", "dc"):
            raise ConfigError(f"unmatched must be 'none' or 'dc', got {self.unmatched!r}")
        object.__setattr__(self, "faults", tuple(self.faults))
        for key in ("controller_params", "plant_params", "sensor_params"):
            params = getattr(self, key)
            if isinstance(params, dict):
                params = tuple(sorted(params.items()))
            # A nested table (``switching = {warmup = 0.5}``) is kept as sorted (key, value)
            # pairs too, so the scenario stays hashable (campaign keys, the envelope's dedup).
            params = tuple((k, tuple(sorted(v.items())) if isinstance(v, dict) else v) for k, v in params)
            object.__setattr__(self, key, tuple(params))
        for key in ("plant", "sensors"):
            if not isinstance(getattr(self, key), str) and not (key == "plant" and self.plant is None):
                raise ConfigError(f"{key} must be a preset name, got {_short(getattr(self, key))}")
        object.__setattr__(self, "plugins", tuple(self.plugins))
        for plugin in self.plugins:
            if not isinstance(plugin, str) or not plugin:
                raise ConfigError(f"plugins must be a list of file names, got {plugin!r}")
        from quadsim.loop.components import check_settings

        if self.plugins:  # a plugin's components claim their settings keys when it loads
            from quadsim.plugins import load_plugins

            load_plugins(self.plugins)
        check_settings(self)
        self._check_reference()

    def _check_reference(self) -> None:
        """The reference's kind and keys, checked by building it (one ConfigError line)."""
        from quadsim import references
        from quadsim.references.base import freeze

        if not isinstance(self.reference, str):
            raise ConfigError(f"reference must be a kind name, got {_short(self.reference)}")
        params = self.reference_params
        if isinstance(params, dict):
            params = params.items()
        try:
            params = tuple(sorted((str(k), freeze(v)) for k, v in params))
        except (TypeError, ValueError):
            raise ConfigError(f"reference_params must be a table of keys, got {_short(self.reference_params)}") from None
        object.__setattr__(self, "reference_params", params)
        references.of_scenario(self)

    def reference_is_default(self) -> bool:
        """Whether the flight tracks the paper's climb (no ``[reference]``, or ``climb``)."""
        return self.reference == "climb" and not self.reference_params

    def controller_options(self, mixing: np.ndarray | None = None) -> dict[str, Any]:
        """Keyword arguments for the controller's factory: the ``[controller]`` table, plus
        ``unmatched`` and ``models`` where they are set (the model set parsed for the vehicle's
        mixing matrix (4, 4)). :func:`controllers.make` refuses options the factory lacks."""
        options = dict(self.controller_params)
        if self.unmatched != "none":
            options.setdefault("unmatched", self.unmatched)
        if self.models:
            from quadsim.controllers.models import parse_model_set

            options.setdefault("models", parse_model_set(self.models, mixing=np.eye(4) if mixing is None else mixing))
        return options

    def parsed_faults(self) -> list[Fault]:
        """The fault specs parsed (SpecError on the first malformed one)."""
        return [parse_fault(s) for s in self.faults]

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain data. Keys added after the first campaigns (controller_params,
        plugins) appear only when set, so a campaign row's key stays what it was."""
        d = asdict(self)
        d["faults"] = list(self.faults)
        d.pop("extra")
        for key in ("controller_params", "plugins", "plant_params", "sensor_params"):
            if d[key]:
                d[key] = list(d[key]) if key == "plugins" else {k: _table(v) for k, v in d[key]}
            else:
                d.pop(key)
        for key, default in (("plant", None), ("sensors", "ideal")):
            if d[key] == default:
                d.pop(key)
        if d["timestep"] is None:  # absent, as before the key existed (campaign keys stay the same)
            d.pop("timestep")
        if self.reference_is_default():  # absent too: today's flights keep their keys
            d.pop("reference")
            d.pop("reference_params")
        else:
            from quadsim.references.base import thaw

            d["reference_params"] = {k: thaw(v) for k, v in self.reference_params}
            if not d["reference_params"]:
                d.pop("reference_params")
        return d

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy with the given keys replaced (keys that are None are ignored)."""
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})


SCENARIO_KEYS = tuple(f.name for f in fields(Scenario) if f.name != "extra")


def flag_fields() -> list:
    """The Scenario fields that are command-line flags (their metadata has a help text)."""
    return [f for f in fields(Scenario) if "help" in f.metadata]
#: Largest seed: campaign results store it as an SQLite INTEGER (signed 64 bits).
MAX_SEED = 2**63 - 1

def fault_warnings(scenario: Scenario) -> list[str]:
    """One line per fault that starts at or after the end of the flight: it never acts (an onset
    of 1e308 s is a valid number, and a typo of 130 for 13 is easy)."""
    out = []
    for spec, fault in zip(scenario.faults, scenario.parsed_faults()):
        if fault.start >= scenario.duration:
            out.append(f"fault {_short(spec)} starts at {fault.start:g} s, not before the end of the "
                       f"{scenario.duration:g} s flight: it never acts")
    return out


def _short(value: Any, limit: int = 60) -> str:
    """repr(value), cut to ``limit`` characters (a message stays one readable line)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def scenario_from_dict(data: dict[str, Any], source: str = "scenario", base_dir: Path | None = None,
                       overrides: dict[str, Any] | None = None) -> Scenario:
    """Build a Scenario from a TOML-like dict; unknown keys are errors naming the key. Plugin
    files (key ``plugins``) are loaded first, so their fault kinds and controllers are known;
    they and the ``model`` file are relative to ``base_dir`` (the file's directory; None: as
    given, i.e. the working directory). ``overrides`` (Scenario fields; None values ignored, as
    :meth:`Scenario.with_overrides`) replace the file's values *before* the settings are
    checked, so a flag can complete a file (``--sensors mocap`` for a file whose ``[sensors]``
    table sets a noise but no preset); ``faults`` replaces the file's faults and ``[[fault]]``
    tables."""
    data = dict(data)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if "plugins" in data:
        from quadsim.plugins import load_plugins, resolve_paths

        plugins = data["plugins"]
        if not isinstance(plugins, list):
            raise SpecError(f"{source}: 'plugins' must be a list of file names")
        try:
            for plugin in plugins:
                no_nul(plugin, "plugin file")
            data["plugins"] = resolve_paths(plugins, base_dir)
            load_plugins(data["plugins"])
        except ConfigError as exc:
            raise SpecError(f"{source}: {exc}") from None
    if isinstance(data.get("model"), str):
        no_nul(data["model"], f"{source}: model file", SpecError)
    if base_dir is not None and isinstance(data.get("model"), str) and data["model"]:
        # Every path in a file is relative to the file (as its plugins are), not to the cwd; a
        # built-in vehicle's name (``model = "crazyflie2"``) stays a name unless such a file exists.
        from quadsim.vehicle.model import BUILTIN_MODELS

        beside = (Path(base_dir) / data["model"]).resolve()
        if data["model"] not in BUILTIN_MODELS or beside.exists():
            data["model"] = str(beside)
    tables = data.pop("fault", [])
    if isinstance(data.get("reference"), dict):  # [reference] table: kind and its keys
        table = dict(data.pop("reference"))
        kind = table.pop("kind", None)
        if not isinstance(kind, str):
            from quadsim import references

            raise SpecError(f"{source}: [reference] needs kind = one of {', '.join(references.registered())}, "
                            f"got {_short(kind)}")
        data["reference"] = kind
        data["reference_params"] = table
    if isinstance(data.get("reference"), str) and isinstance(data.get("reference_params"), dict) \
            and base_dir is not None:  # a file's paths are relative to the file
        from quadsim import references

        try:
            path_keys = references.reference_class(data["reference"]).PATH_KEYS
        except ConfigError as exc:
            raise SpecError(f"{source}: {exc}") from None
        params = dict(data["reference_params"])
        for key in path_keys:
            if isinstance(params.get(key), str):
                no_nul(params[key], f"{source}: reference {key}", SpecError)
                params[key] = str((Path(base_dir) / params[key]).resolve())
        data["reference_params"] = params
    for key, name_key, params_key in (("controller", "name", "controller_params"), ("plant", "preset", "plant_params"),
                                      ("sensors", "preset", "sensor_params")):
        if isinstance(data.get(key), dict):  # [controller] / [plant] / [sensors] table
            table = dict(data.pop(key))
            name = table.pop(name_key, None)
            if name is not None:
                data[key] = name
            data[params_key] = tuple(sorted(table.items()))
    unknown = [k for k in data if k not in SCENARIO_KEYS]
    if unknown:
        raise SpecError(f"{source}: unknown key {unknown[0]!r} (keys: {', '.join(SCENARIO_KEYS)})")
    faults = data.pop("faults", [])
    if isinstance(faults, str):  # one spec, as a campaign's faults = "..." is one template
        faults = [faults]
    if not isinstance(faults, (list, tuple)) or not all(isinstance(s, str) for s in faults):
        raise SpecError(f"{source}: 'faults' must be a list of fault spec strings, got {_short(faults)}")
    faults = list(faults)
    if not isinstance(tables, (list, dict)):
        raise SpecError(f"{source}: 'fault' must be a [[fault]] table (kind, start, ...), got {_short(tables)}")
    try:
        for table in tables if isinstance(tables, list) else [tables]:
            faults.append(fault_from_table(table).spec())
        for s in faults:
            parse_fault(s)
    except SpecError as exc:
        raise SpecError(f"{source}: {exc}") from None
    for key in ("duration", "climb", "climb_start", "climb_time", "control_rate", "sensor_noise", "timestep"):
        if key in data and isinstance(data[key], int) and not isinstance(data[key], bool):
            try:
                data[key] = float(data[key])
            except OverflowError:
                raise SpecError(f"{source}: {key} must be a finite number, got {_short(data[key])}") from None
    # The file's own values are checked above; the overrides replace them before the settings
    # are checked together.
    if "faults" in given:
        faults = list(given.pop("faults"))
    data.update(given)
    try:
        return Scenario(faults=tuple(faults), **data)
    except (TypeError, ConfigError) as exc:
        raise SpecError(f"{source}: {exc}") from None


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; SpecError with one line naming ``what`` and the file if it cannot be read."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SpecError(f"cannot read {what} {path}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{what} {path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
                        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        detail = " ".join(str(exc).split())
        raise SpecError(f"{what} {path} is not valid TOML: {detail}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise SpecError(f"{what} {path} nests arrays or tables too deeply to read (hundreds of levels; "
                        "a scenario needs two)") from None


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read a scenario TOML file (SpecError with one line if unreadable or malformed), with
    ``overrides`` applied before the check (:func:`scenario_from_dict`)."""
    return scenario_from_dict(read_toml(path, "scenario"), source=str(path), base_dir=Path(path).resolve().parent,
                              overrides=overrides)


def _table(value: Any) -> Any:
    """A nested table kept as sorted (key, value) pairs (``Scenario.__post_init__``) as a dict
    again, for :meth:`Scenario.to_dict`; any other value as it is."""
    if isinstance(value, (tuple, list)) and value and all(
            isinstance(p, (tuple, list)) and len(p) == 2 and isinstance(p[0], str) for p in value):
        return {k: _table(v) for k, v in value}
    return value
