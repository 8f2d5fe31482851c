"""A vehicle's own motor and rotor: the values a per-vehicle plant preset (``realistic``) uses.

``--plant realistic`` gives each vehicle a motor of *its* size, never another vehicle's. Each of
the preset's plant settings (:data:`quadsim.plant.settings.KEYS` except ``motor_tau``) comes, in
this order, from

1. the file's ``<custom><numeric name="realistic_KEY">`` (``realistic_motor_tau_up``,
   ``realistic_motor_tau_down``, ``realistic_delay``, ``realistic_rotor_inertia``,
   ``realistic_rotor_speed_constant``; ``realistic_motor_tau`` sets both time constants): what
   the vehicle's maker or an identification says;
2. else :func:`estimate_motor`, a first-principles estimate from the vehicle's own size (mass,
   rotor radius from its prop geoms, thrust per command, command limit), the derivation
   ``assets/draganfly_xpro/README.md`` ("Motor and rotor") makes by hand for the X-pro, with
   every assumption stated (:attr:`MotorEstimate.assumptions`, printed by ``quadsim vehicle``);
3. else refused (ConfigError naming the keys to add).

The ``realistic_`` keys are apart from the plain plant-setting numerics (``motor_tau``, ...),
which set the file's *default* plant (every flight without ``--plant``): a file can describe its
motor for the preset and still fly the paper's ideal actuator by default.

Whole physics steps: a preset's delay that is not a whole number of physics steps of the flight
is rounded to the nearest whole number (with a note, :attr:`PresetResolution.notes`); a delay
given as a flag or scenario key is not rounded (:meth:`quadsim.plant.settings.PlantSettings.delay_steps`
refuses it, naming ``--delay`` and ``--timestep``).

Frames and units: SI; "V" is the motor state s = sign(u) sqrt(|u|) in sqrt(ctrl units) (volts for
the X-pro, whose command is v^2), so the rotor speed constant k_omega is rad/s per sqrt(ctrl unit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadsim.errors import ConfigError

#: The plant settings a per-vehicle preset gives (``motor_tau`` is only a shorthand for both).
PRESET_SETTING_KEYS = ("motor_tau_up", "motor_tau_down", "delay", "rotor_inertia", "rotor_speed_constant")
#: Presets that resolve per vehicle.
VEHICLE_PRESETS = ("realistic",)

# Assumptions of the estimate: (value, unit, source). The X-pro's README derives its motor with the
# same ones.
AIR_DENSITY = (1.225, "kg/m^3", "ISA sea level (the rotor is sized for air, even when the plant has none)")
THRUST_COEFFICIENT = (0.10, "-", "static C_T = T / (rho n^2 D^4) of a typical fixed-pitch propeller (0.08-0.14)")
FIGURE_OF_MERIT = (0.65, "-", "hover figure of merit of a small propeller (0.5-0.75)")
NO_LOAD_RATIO = (1.3, "-", "motor no-load speed / rotor speed at the full command: a motor sized with "
                           "30 % headroom, the X-pro's 280 rpm/V motor on 14.8 V")
PROP_AREAL_MASS = (0.040 / (math.pi * 0.258 ** 2), "kg/m^2",
                   "propeller mass per disc area of the X-pro's 20-inch carbon propeller (40 g)")
BLADE_INERTIA_FACTOR = (0.6, "-", "a tapered blade has ~60 % of a uniform rod's inertia m D^2 / 12")
HUB_INERTIA_FRACTION = (0.10, "-", "motor bell and hub, on top of the blades (X-pro: 0.5e-4 of 5.8e-4 kg m^2)")
TAU_DOWN_RATIO = (2.0, "-", "tau_down / tau_up of the RotorS/PX4 Gazebo motor model (iris 0.025 / 0.0125 s): "
                            "a spin-down is driven by drag alone unless the ESC brakes")
LINK_DELAY = (0.002, "s", "a standard PWM ESC link (490 Hz frames, ArduPilot's ESC docs)")


@dataclass(frozen=True)
class MotorEstimate:
    """The first-principles motor of one vehicle.

    Attributes:
        settings: key -> value for :data:`PRESET_SETTING_KEYS` [s, s, s, kg m^2, rad/s per V].
        assumptions: (quantity, value, unit, source) of every number assumed.
        derived: (quantity, value, unit) of the intermediate results, in the order computed.
    """

    settings: dict[str, float]
    assumptions: list[tuple[str, float, str, str]]
    derived: list[tuple[str, float, str]]


def estimate_motor(params, radii: np.ndarray | None, given: dict[str, float] | None = None) -> MotorEstimate:
    """Estimate the motor and rotor of a vehicle from its size.

    Args:
        params: the vehicle's :class:`~quadsim.vehicle.params.VehicleParams` (mass, k_f and k_tau
            per ctrl unit, command limits).
        radii: (4,) rotor radii [m] (:func:`quadsim.vehicle.plausibility.prop_radii`), or None.
        given: plant settings the file states (a ``rotor_speed_constant`` there replaces the one
            estimated from C_T).

    The chain (linearised at hover, voltage-driven motor, mechanical pole only):
    c_T = C_T rho D^4 / (4 pi^2) [N/(rad/s)^2]; k_omega = sqrt(k_f / c_T) (or the file's, and then
    c_T = k_f / k_omega^2); hover thrust T0 = m g / 4, speed Omega0 = sqrt(T0 / c_T); hover torque
    Q0 = (k_tau / k_f) T0 from the vehicle's own reaction torque when k_tau/k_f is in the usual
    range of real propellers (:data:`quadsim.vehicle.plausibility.K_TAU_RATIO_RANGE`), else from
    momentum theory, P0 = T0^1.5 / sqrt(2 rho A) / FM, Q0 = P0 / Omega0 (the X-pro: its paper's
    k_tau/k_f is 15 times a real propeller's); drag slope dQ/dOmega = 2 Q0 / Omega0; full-command
    speed Omega_max = k_omega sqrt(u_max); a
    motor whose no-load speed is NO_LOAD_RATIO Omega_max and that holds Q(Omega_max) there has
    electrical damping K^2/R = Q0 Omega_max / ((NO_LOAD_RATIO - 1) Omega0^2); the rotor inertia
    J_r = (1 + hub) 0.6 m_p D^2 / 12 with m_p = areal mass x A; tau_up = J_r / (K^2/R + dQ/dOmega),
    tau_down = TAU_DOWN_RATIO tau_up, delay = LINK_DELAY.

    Raises:
        ConfigError: no rotor radius (no prop geoms), naming the keys that would give the motor.
    """
    if radii is None:
        raise ConfigError("the realistic plant preset cannot estimate this vehicle's motor: it has no rotor radius "
                          "(no cylinder geom named for a prop at each rotor); add the prop geoms, or give the motor "
                          "as <custom> numerics " + ", ".join("realistic_" + k for k in PRESET_SETTING_KEYS))
    rho, c_t, fm, nl, areal, blade, hub, down, delay = (a[0] for a in (
        AIR_DENSITY, THRUST_COEFFICIENT, FIGURE_OF_MERIT, NO_LOAD_RATIO, PROP_AREAL_MASS, BLADE_INERTIA_FACTOR,
        HUB_INERTIA_FRACTION, TAU_DOWN_RATIO, LINK_DELAY))
    radius = float(np.mean(radii))
    diameter, area = 2.0 * radius, math.pi * radius ** 2
    k_f = float(np.mean(params.thrust_coefficients))
    u_max = float(np.mean(np.abs(params.ctrl_range[:, 1])))
    given = given or {}
    if "rotor_speed_constant" in given and given["rotor_speed_constant"] > 0:
        k_omega = float(given["rotor_speed_constant"])
        c_speed = k_f / k_omega ** 2
    else:
        c_speed = c_t * rho * diameter ** 4 / (4.0 * math.pi ** 2)
        k_omega = math.sqrt(k_f / c_speed)
    t0 = params.weight / 4.0
    omega0 = math.sqrt(t0 / c_speed)
    from quadsim.vehicle.plausibility import K_TAU_RATIO_RANGE

    ratio = float(np.mean(np.abs(params.torque_coefficients))) / k_f
    if K_TAU_RATIO_RANGE[0] <= ratio <= K_TAU_RATIO_RANGE[1]:
        q0 = ratio * t0
        p0 = q0 * omega0
    else:
        p0 = t0 ** 1.5 / math.sqrt(2.0 * rho * area) / fm
        q0 = p0 / omega0
    drag_slope = 2.0 * q0 / omega0
    omega_max = k_omega * math.sqrt(u_max)
    damping = q0 * omega_max / ((nl - 1.0) * omega0 ** 2)
    j_r = (1.0 + hub) * blade * areal * area * diameter ** 2 / 12.0
    tau_up = j_r / (damping + drag_slope)
    settings = {"motor_tau_up": tau_up, "motor_tau_down": down * tau_up, "delay": delay, "rotor_inertia": j_r,
                "rotor_speed_constant": k_omega}
    assumptions = [(name, a[0], a[1], a[2]) for name, a in (
        ("air density", AIR_DENSITY), ("static thrust coefficient C_T", THRUST_COEFFICIENT),
        ("figure of merit", FIGURE_OF_MERIT), ("no-load speed ratio", NO_LOAD_RATIO),
        ("propeller areal mass", PROP_AREAL_MASS), ("blade inertia factor", BLADE_INERTIA_FACTOR),
        ("hub inertia fraction", HUB_INERTIA_FRACTION), ("tau_down / tau_up", TAU_DOWN_RATIO),
        ("command link delay", LINK_DELAY))]
    derived = [("rotor radius (prop geoms)", radius, "m"), ("thrust per command k_f", k_f, "N per ctrl unit"),
               ("speed thrust coefficient c_T", c_speed, "N/(rad/s)^2"),
               ("rotor speed constant k_omega" + (" (file)" if "rotor_speed_constant" in given else ""), k_omega,
                "rad/s per V"), ("hover thrust per rotor", t0, "N"),
               ("hover rotor speed", omega0, "rad/s"), ("hover power per rotor", p0, "W"),
               ("hover torque" + (" (the vehicle's k_tau/k_f)" if K_TAU_RATIO_RANGE[0] <= ratio <= K_TAU_RATIO_RANGE[1]
                                  else " (momentum theory)"), q0, "N m"), ("drag slope dQ/dOmega", drag_slope, "N m s"),
               ("full-command rotor speed", omega_max, "rad/s"), ("motor damping K^2/R", damping, "N m s"),
               ("rotor inertia", j_r, "kg m^2"), ("motor_tau_up", tau_up, "s")]
    return MotorEstimate(settings, assumptions, derived)


@dataclass(frozen=True)
class PresetResolution:
    """What a per-vehicle preset gives one vehicle.

    Attributes:
        name: the preset.
        values: key -> value for :data:`PRESET_SETTING_KEYS` (delay already whole physics steps).
        sources: key -> where the value comes from ("file <custom> realistic_KEY" or "estimate").
        estimate: the first-principles estimate (None if it could not be made; then every value
            came from the file).
        notes: one-line notes (a delay rounded to whole physics steps).
    """

    name: str
    values: dict[str, float]
    sources: dict[str, str]
    estimate: MotorEstimate | None = None
    notes: list[str] = field(default_factory=list)


def file_preset_numerics(model, name: str) -> dict[str, float]:
    """The file's ``<custom>`` numerics ``NAME_KEY`` (KEY a plant setting, ``NAME_motor_tau``
    included), by plant-setting key; checked as plant settings (ConfigError naming the numeric)."""
    from quadsim.plant.settings import file_settings

    return file_settings(model, prefix=f"{name}_")


def resolve_preset(vehicle, name: str, timestep: float | None = None) -> PresetResolution:
    """The values of per-vehicle preset ``name`` for ``vehicle`` (module docstring), the delay
    rounded to whole physics steps of ``timestep`` [s] (default the model's) with a note.

    Raises:
        ConfigError: an unknown per-vehicle preset; a value neither in the file nor estimable
            (naming the keys to add); a file numeric that is not a valid plant setting.
    """
    from quadsim.vehicle.plausibility import prop_radii

    if name not in VEHICLE_PRESETS:
        raise ConfigError(f"plant preset {name!r} does not resolve per vehicle (those that do: "
                          f"{', '.join(VEHICLE_PRESETS)})")
    given = file_preset_numerics(vehicle.model, name)
    values: dict[str, float] = {}
    sources: dict[str, str] = {}
    for key in PRESET_SETTING_KEYS:
        for spelled in (key, "motor_tau") if key.startswith("motor_tau_") else (key,):
            if spelled in given:
                values[key], sources[key] = given[spelled], f"file <custom> {name}_{spelled}"
                break
    estimate = None
    missing = [k for k in PRESET_SETTING_KEYS if k not in values]
    try:
        estimate = estimate_motor(vehicle.params, prop_radii(vehicle), given)
    except ConfigError as exc:
        if missing:
            raise ConfigError(f"{exc} (missing: {', '.join(name + '_' + k for k in missing)})") from None
    for key in missing:
        values[key], sources[key] = estimate.settings[key], "estimate from the vehicle's size"
    notes: list[str] = []
    dt = float(vehicle.model.opt.timestep) if timestep is None else float(timestep)
    if values["delay"] > 0 and dt > 0 and math.isfinite(dt):
        steps = round(values["delay"] / dt)
        whole = steps * dt
        if not math.isclose(whole, values["delay"], rel_tol=1e-9, abs_tol=1e-12):
            notes.append(f"the {name} preset's delay {values['delay']:g} s ({sources['delay']}) is rounded to "
                         f"{steps} physics step{'s' if steps != 1 else ''} of {dt:g} s = {whole:g} s")
            values["delay"] = whole
    return PresetResolution(name, values, sources, estimate, notes)


def preset_values(vehicle, name: str | None, timestep: float | None = None) -> dict[str, float] | None:
    """The plant-setting values of preset ``name`` for ``vehicle`` when it resolves per vehicle
    (:func:`resolve_preset`), else None (no preset, ``paper``, or no vehicle known: the fixed
    table :data:`quadsim.plant.settings.PRESETS`)."""
    if vehicle is None or name not in VEHICLE_PRESETS:
        return None
    return resolve_preset(vehicle, name, timestep).values


#: Options of the motor-aware controllers (quadsim.controllers.motor_l1) that describe the motor.
MOTOR_MODEL_OPTIONS = ("motor_tau_up", "motor_tau_down", "motor_delay", "rotor_inertia_ratio")


def motor_model_options(accepted, vehicle, command_unit: float = 1.0) -> dict[str, float]:
    """Default motor-model options of a motor-aware controller for ``vehicle``: its realistic
    motor (:func:`resolve_preset`), so the controller models this vehicle's motor, not the
    X-pro's. ``accepted``: the options the controller's factory takes (none of these: {}).
    ``rotor_inertia_ratio`` rho = J_r k_omega / |k_tau| [V s], per design unit (divided by
    sqrt(u_ref), ``command_unit``, as the controller multiplies it back). Empty when the vehicle's
    motor is the factories' default (the X-pro's, :data:`quadsim.plant.settings.PRESETS`) or it
    cannot be resolved (the factories' defaults then apply)."""
    from quadsim.plant.settings import PRESETS, PlantSettings

    if not all(k in accepted for k in MOTOR_MODEL_OPTIONS):
        return {}
    try:
        values = resolve_preset(vehicle, "realistic").values
    except ConfigError:
        return {}
    if PlantSettings(**values) == PRESETS["realistic"]:
        return {}
    k_tau = float(np.mean(np.abs(vehicle.params.torque_coefficients)))
    rho = values["rotor_inertia"] * values["rotor_speed_constant"] / k_tau / math.sqrt(command_unit)
    return {"motor_tau_up": values["motor_tau_up"], "motor_tau_down": values["motor_tau_down"],
            "motor_delay": values["delay"], "rotor_inertia_ratio": rho}


def describe_presets(vehicle) -> dict:
    """Per preset that resolves per vehicle: its values, their sources, the estimate's
    assumptions and intermediate results, notes; or the error that refuses it (JSON-ready)."""
    out = {}
    for name in VEHICLE_PRESETS:
        try:
            res = resolve_preset(vehicle, name)
        except ConfigError as exc:
            out[name] = {"error": str(exc)}
            continue
        est = res.estimate
        out[name] = {
            "values": res.values,
            "sources": res.sources,
            "notes": res.notes,
            "estimate": None if est is None else {
                "settings": est.settings,
                "assumptions": [{"quantity": q, "value": v, "unit": u, "source": s} for q, v, u, s in est.assumptions],
                "derived": [{"quantity": q, "value": v, "unit": u} for q, v, u in est.derived],
            },
        }
    return out
