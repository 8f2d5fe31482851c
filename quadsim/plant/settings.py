"""Plant settings: the motor, the command delay and the rotor inertia of the true plant.

The same keys in a scenario's ``[plant]`` table, as flags, and as ``<custom><numeric>`` entries
of the vehicle's MJCF file (so a user's model carries its own motors)::

    <custom>
      <numeric name="motor_tau" data="0.05"/>            <!-- [s], sets both time constants -->
      <numeric name="motor_tau_down" data="0.08"/>       <!-- [s], overrides motor_tau for spin-down -->
      <numeric name="delay" data="0.002"/>               <!-- [s], whole physics steps, <= 10 s -->
      <numeric name="rotor_inertia" data="8e-4"/>        <!-- [kg m^2] -->
      <numeric name="rotor_speed_constant" data="22"/>   <!-- [rad/s per V] -->
    </custom>

Resolution (:func:`resolve_plant_settings`), lowest to highest precedence: every key 0 (the paper's
ideal plant), the model file's numerics, a named preset (``paper`` is all zero, the paper's plant;
``realistic`` is the flown vehicle's own motor: its file's ``realistic_KEY`` numerics, else an
estimate from its size, :mod:`quadsim.vehicle.motor_estimate`; :data:`PRESETS` holds the X-pro's,
values and sources in ``assets/draganfly_xpro/README.md``; ``light`` is the paper's actuator on
the lighter physics of :mod:`quadsim.plant.light`), then explicit overrides. Within one layer,
``motor_tau`` sets both ``motor_tau_up`` and ``motor_tau_down``, and an explicit ``motor_tau_up`` or
``motor_tau_down`` of the same layer wins over it. The motor law itself is in :mod:`quadsim.plant.motor`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from quadsim.errors import ConfigError, as_float

if TYPE_CHECKING:
    import mujoco

#: Every plant-setting key, as in the ``[plant]`` table and the MJCF numerics.
KEYS = ("motor_tau", "motor_tau_up", "motor_tau_down", "delay", "rotor_inertia", "rotor_speed_constant")
_UNITS = {"motor_tau": "s", "motor_tau_up": "s", "motor_tau_down": "s", "delay": "s",
          "rotor_inertia": "kg m^2", "rotor_speed_constant": "rad/s per V"}
#: [s] the longest command delay. Real links from the flight controller through the ESC to the
#: motor take milliseconds (the realistic preset: 2 ms); a command 10 s late is a lost link,
#: not an actuator, and the delay line holds one row per physics step (10 s at 1 kHz: 10^4 rows;
#: 1e300 s would be more rows than memory can index).
MAX_DELAY = 10.0
#: The largest value of the other keys, and why: a brushless rotor reaches its speed in 20-150 ms
#: (the realistic preset: 60 ms up, 120 ms down), so a 10 s time constant is a motor that never
#: follows a flight's commands; the rotor inertia and speed constant are capped far above any
#: propeller (1600 and 450 times the realistic preset's), where the gyroscopic term stays finite.
LIMITS = {
    **{k: (10.0, "a rotor that takes 10 s to spin up is no actuator of a flight; a brushless one takes "
                 "20-150 ms") for k in ("motor_tau", "motor_tau_up", "motor_tau_down")},
    "delay": (MAX_DELAY, "a command that late is a lost link, not an actuator"),
    "rotor_inertia": (1.0, "1600 times the realistic preset's 6e-4 kg m^2: a flywheel, not a propeller"),
    "rotor_speed_constant": (1e4, "450 times the realistic preset's 22.4 rad/s per V"),
}


def _check(key: str, value: Any) -> float:
    """A setting's value as a float; ConfigError (one line naming key and value) unless it is a
    finite number >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"plant setting {key} must be a number [{_UNITS[key]}], got {value!r}")
    value = as_float(value, f"plant setting {key}")
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"plant setting {key} must be a finite number >= 0 [{_UNITS[key]}], got {value!r}")
    limit, why = LIMITS[key]
    if value > limit:
        raise ConfigError(f"plant setting {key} must be <= {limit:g} {_UNITS[key]} ({why}), got {value!r}")
    return value


def check_value(key: str, value: Any) -> float:
    """A plant setting's value as a float; ConfigError (one line naming key and value) unless it
    is a finite number >= 0 within :data:`LIMITS`."""
    return _check(key, value)


def check_layer(preset_name: str | None, overrides: Mapping[str, Any]) -> None:
    """Check a scenario's plant layer before a model is loaded: the preset's name, each
    override's key and value, and, on top of a preset (which gives every key), the settings
    together. Without a preset, rotor_inertia's need for a rotor_speed_constant is checked when
    the model file's numerics are known (:func:`resolve_plant_settings`): the file may give it."""
    if preset_name is not None:
        preset(preset_name).with_overrides(overrides)
        return
    unknown = [k for k in overrides if k not in KEYS]
    if unknown:
        raise ConfigError(f"unknown plant setting {unknown[0]!r}; known: {', '.join(KEYS)}")
    for key, value in overrides.items():
        _check(key, value)


@dataclass(frozen=True)
class PlantSettings:
    """Motor, delay and rotor inertia of the plant; all zero is the paper's ideal actuator.

    Attributes:
        motor_tau: both motor time constants [s], unless motor_tau_up/down are given; None if unset.
        motor_tau_up: spin-up time constant [s] (|s| growing toward |v|, same side of zero).
        motor_tau_down: spin-down time constant [s] (toward a smaller |v|, and down through zero).
        delay: command transport delay [s]; must be a whole number of physics steps, at most
            :data:`MAX_DELAY` (10 s).
        rotor_inertia: J_r of each rotor (propeller + motor rotor) about its axis [kg m^2].
        rotor_speed_constant: k_omega, rotor speed per unit motor state [rad/s per V]; needed (> 0)
            when rotor_inertia > 0.

    Every value is checked at construction (ConfigError naming the key and value). After it,
    ``motor_tau_up`` and ``motor_tau_down`` are always set (``motor_tau`` fills the one not given,
    else 0) and ``motor_tau`` is their common value or None.
    """

    motor_tau: float | None = None
    motor_tau_up: float | None = None
    motor_tau_down: float | None = None
    delay: float = 0.0
    rotor_inertia: float = 0.0
    rotor_speed_constant: float = 0.0

    def __post_init__(self) -> None:
        for key in KEYS:
            value = getattr(self, key)
            if value is None and key in ("motor_tau", "motor_tau_up", "motor_tau_down"):
                continue
            object.__setattr__(self, key, _check(key, value))
        # Normal form: both time constants set; motor_tau is their common value, or None if they
        # differ. So equal settings compare equal however they were spelled (use with_overrides,
        # not dataclasses.replace, to change motor_tau afterwards).
        up, down = _first(self.motor_tau_up, self.motor_tau), _first(self.motor_tau_down, self.motor_tau)
        object.__setattr__(self, "motor_tau_up", up)
        object.__setattr__(self, "motor_tau_down", down)
        object.__setattr__(self, "motor_tau", up if up == down else None)
        if self.rotor_inertia > 0 and self.rotor_speed_constant <= 0:
            raise ConfigError(
                f"plant setting rotor_inertia = {self.rotor_inertia!r} needs rotor_speed_constant > 0 "
                "[rad/s per V] (the rotor speed is k_omega times the motor state)"
            )

    @property
    def tau_up(self) -> float:
        """Spin-up time constant [s] (a float: ``motor_tau_up`` after construction)."""
        return float(self.motor_tau_up)

    @property
    def tau_down(self) -> float:
        """Spin-down time constant [s]."""
        return float(self.motor_tau_down)

    @property
    def has_motor(self) -> bool:
        """Whether the rotors lag their commands (either time constant > 0)."""
        return self.tau_up > 0 or self.tau_down > 0

    @property
    def has_rotor_inertia(self) -> bool:
        return self.rotor_inertia > 0

    @property
    def is_ideal(self) -> bool:
        """True for the paper's plant: no lag, no delay, no rotor inertia."""
        return not (self.has_motor or self.delay > 0 or self.has_rotor_inertia)

    def delay_steps(self, timestep: float) -> int:
        """The delay in physics steps of ``timestep`` [s]; ConfigError if it is not a whole number."""
        if not math.isfinite(timestep) or timestep <= 0:
            raise ConfigError(f"physics timestep must be a positive number of seconds, got {timestep!r}")
        n = round(self.delay / timestep)
        if n == 0 and self.delay > 0:
            raise ConfigError(f"plant setting delay = {self.delay!r} s is less than half a physics step of "
                              f"{timestep!r} s: it would round to no delay; give delay 0, or a whole number of "
                              "steps (--delay, or a smaller --timestep)")
        if not math.isclose(n * timestep, self.delay, rel_tol=1e-9, abs_tol=1e-12):
            raise ConfigError(
                f"plant setting delay = {self.delay!r} s is not a whole number of physics steps "
                f"of {timestep!r} s: give --delay {n * timestep:g} (the nearest whole number of steps), "
                f"or a --timestep that divides it"
            )
        return int(n)

    def with_overrides(self, overrides: Mapping[str, Any]) -> PlantSettings:
        """A copy with ``overrides`` (key -> value) applied as one layer (see the module docstring):
        ``motor_tau`` there resets both time constants unless the same mapping gives them."""
        unknown = [k for k in overrides if k not in KEYS]
        if unknown:
            raise ConfigError(f"unknown plant setting {unknown[0]!r}; known: {', '.join(KEYS)}")
        values = {"motor_tau_up": self.tau_up, "motor_tau_down": self.tau_down, "delay": self.delay,
                  "rotor_inertia": self.rotor_inertia, "rotor_speed_constant": self.rotor_speed_constant}
        if "motor_tau" in overrides:
            tau = _check("motor_tau", overrides["motor_tau"])
            values["motor_tau_up"] = values["motor_tau_down"] = tau
        for key, value in overrides.items():
            if key != "motor_tau":
                values[key] = value
        return PlantSettings(**values)

    def as_dict(self) -> dict[str, float]:
        """The values by key (motor_tau only when both time constants are equal), for JSON."""
        return {k: v for k, v in asdict(self).items() if v is not None}


def _first(*values: float | None) -> float:
    for v in values:
        if v is not None:
            return float(v)
    return 0.0


#: Named presets. Each gives every key, so a preset replaces what the model file says.
#: ``realistic`` here is the Draganfly X-pro's: a motor and propeller of its size (0.258 m radius,
#: 5.8 N hover thrust per rotor, 14.8 V; each value's source and how well it is pinned down are in
#: assets/draganfly_xpro/README.md, "Motor and rotor (the realistic preset)"). A flight resolves
#: ``realistic`` per vehicle (:func:`resolve_plant_settings` with the vehicle): the vehicle file's
#: ``realistic_KEY`` numerics, else an estimate from its own size
#: (:mod:`quadsim.vehicle.motor_estimate`); this table is what the X-pro's file states, and the
#: value used where no vehicle is known.
PRESETS: dict[str, PlantSettings] = {
    "paper": PlantSettings(motor_tau_up=0.0, motor_tau_down=0.0, delay=0.0, rotor_inertia=0.0,
                           rotor_speed_constant=0.0),
    "realistic": PlantSettings(motor_tau_up=0.060, motor_tau_down=0.120, delay=0.002, rotor_inertia=6.0e-4,
                               rotor_speed_constant=22.4),
    # The lighter plant for bulk learning: the paper's ideal actuator here; its integrator (Euler)
    # and contacts (off while airborne) are the keys of quadsim.plant.light, which reads the name.
    "light": PlantSettings(motor_tau_up=0.0, motor_tau_down=0.0, delay=0.0, rotor_inertia=0.0,
                           rotor_speed_constant=0.0),
}


def preset(name: str) -> PlantSettings:
    """A preset by name; ConfigError naming it if there is no such preset."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown plant preset {name!r}; choose one of {', '.join(PRESETS)}") from None


def file_settings(model: mujoco.MjModel, prefix: str = "") -> dict[str, float]:
    """The plant settings a compiled model carries as ``<custom><numeric>`` entries named
    ``prefix + KEY``, by key (``prefix`` "realistic_": a per-vehicle preset's numerics,
    :func:`quadsim.vehicle.motor_estimate.file_preset_numerics`).

    MuJoCo exposes custom numerics as ``model.numeric_adr``/``numeric_size`` into
    ``model.numeric_data``, looked up by name (``mj_name2id(..., mjOBJ_NUMERIC, name)``). Each must
    hold one value; ConfigError (one line, naming the numeric) otherwise or if it is not a valid
    setting (:func:`check_value`).
    """
    import mujoco  # here, not at the top: the controllers import this module's presets, never MuJoCo

    found: dict[str, float] = {}
    for key in KEYS:
        numeric = prefix + key
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, numeric)
        if i < 0:
            continue
        adr, size = int(model.numeric_adr[i]), int(model.numeric_size[i])
        if size != 1:
            raise ConfigError(f"model numeric {numeric!r} must hold one value, it holds {size}")
        try:
            found[key] = _check(key, float(model.numeric_data[adr]))
        except ConfigError as exc:
            if not prefix:  # the message names the key, which is the numeric's name
                raise
            raise ConfigError(f"model numeric {numeric!r}: {exc}") from None
    return found


def resolve_plant_settings(
    model: mujoco.MjModel | None = None,
    preset_name: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    timestep: float | None = None,
    preset_values: Mapping[str, float] | None = None,
) -> PlantSettings:
    """The plant settings of a flight: zeros < the model's numerics < a preset < overrides.

    Args:
        model: the compiled vehicle model whose ``<custom>`` numerics give the defaults (None: none;
            default ``vehicle.model``).
        preset_name: "paper", "realistic", or None for the model's own values.
        overrides: scenario ``[plant]`` keys / flags (only :data:`KEYS`; the caller handles ``plant``
            and ``timestep``); None values are ignored, so unset flags can be passed through.
        timestep: physics step [s] the delay must divide; default the model's (if a model is given).
        preset_values: the named preset's values for the vehicle flown, when the preset resolves
            per vehicle (``realistic``: :func:`quadsim.vehicle.motor_estimate.preset_values`, its
            file's ``realistic_KEY`` numerics, else an estimate from its size, the delay rounded
            to whole physics steps); None: :data:`PRESETS`.

    Raises:
        ConfigError: an unknown preset or key, a negative or non-finite value, a delay that is not
            a whole number of physics steps, rotor inertia without a speed constant, a per-vehicle
            preset the vehicle gives no values for.
    """
    if timestep is None and model is not None:
        timestep = float(model.opt.timestep)
    settings = PlantSettings()
    if model is not None:
        settings = settings.with_overrides(file_settings(model))
    if preset_name is not None:
        settings = preset(preset_name) if preset_values is None else PlantSettings(**preset_values)
    if overrides:
        settings = settings.with_overrides({k: v for k, v in overrides.items() if v is not None})
    if timestep is not None:
        settings.delay_steps(timestep)
    return settings
