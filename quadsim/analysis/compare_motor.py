"""``quadsim compare``'s motor check (:mod:`quadsim.analysis.compare`): the plant with the motor against
the analytic model with the same motor, and the design model's residual per effect
(:data:`EFFECTS`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsim import frames
from quadsim.plant import motor
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.analysis.open_loop import _compared_vehicle, _fly_analytic, _fly_plant
from quadsim.plant.settings import PlantSettings
from quadsim.vehicle.model import Vehicle


@dataclass(frozen=True)
class Effect:
    """One way the plant departs from the design model (the motorless rigid body).

    Attributes:
        name: its key in ``residual_by_effect``.
        description: what it is, for the text report.
        isolate: the plant settings with only this effect, from the compared plant's settings
            (:class:`quadsim.plant.settings.PlantSettings` -> the same).
    """

    name: str
    description: str
    isolate: Callable[[PlantSettings], PlantSettings]


def _only_settings(*keys: str) -> Callable[[PlantSettings], PlantSettings]:
    """An isolate function keeping the plant-setting ``keys`` and zeroing the others."""

    def isolate(settings: PlantSettings) -> PlantSettings:
        values = {"motor_tau_up": 0.0, "motor_tau_down": 0.0, "delay": 0.0, "rotor_inertia": 0.0,
                  "rotor_speed_constant": 0.0}
        values.update({k: getattr(settings, k) for k in keys})
        return PlantSettings(**values)

    return isolate


#: The effects ``residual_by_effect`` reports one at a time, in order, before ``all`` (every
#: effect of the compared plant together). To add one, append an :class:`Effect` whose isolate
#: function gives the plant with it alone.
EFFECTS: tuple[Effect, ...] = (
    Effect("lag", "motor lag (tau_up, tau_down)", _only_settings("motor_tau_up", "motor_tau_down")),
    Effect("delay", "command transport delay", _only_settings("delay")),
    Effect("rotor_inertia", "rotor inertia (reaction and gyroscopic torques)",
           _only_settings("rotor_inertia", "rotor_speed_constant")),
)


def plant_scenario(settings: PlantSettings):
    """A :class:`quadsim.scenario.Scenario` whose plant is exactly ``settings`` (the ``paper`` preset,
    so none of the file's numerics, with every setting given explicitly), for building its
    components with :func:`quadsim.loop.components.scenario_components`."""
    from quadsim.scenario import Scenario

    return Scenario(plant="paper", plant_params=tuple(sorted(settings.as_dict().items())))


def fly_motor(vehicle: Vehicle, u: np.ndarray, settings: PlantSettings, x_analytic: np.ndarray,
              timestep: float | None = None, integrator: str | None = None, seed: int = 0) -> dict[str, Any]:
    """The plant with the motor of ``settings`` against the analytic model with the same motor, and
    the plants of :data:`EFFECTS` (and ``all``) for the motorless model's residual.

    The analytic model with the motor gets what MuJoCo applies: ``ctrl`` from
    :func:`quadsim.plant.motor.simulate` (delay, then the motor law with the kernel's zero-order hold: the
    control over [t_k, t_k + h) is s(t_k + h)|s(t_k + h)|) from the command the plant was reset
    on, and with rotor inertia the torque of :func:`quadsim.plant.motor.rotor_inertia_torque` from the
    motor states at t_k and t_k + h and the analytic body rate at t_k, held over the step (body
    FLU in the kernel; FRD here).

    Args:
        u: (N, 4) the excitation [V^2]; x_analytic: (N+1, 12) the motorless analytic flight.

    Returns:
        ``x_plant`` and ``x_analytic`` (N+1, 12) of the motor plant and the motor analytic model,
        ``ctrl`` (N, 4) the controls MuJoCo applied [V^2], ``effects``: name -> (N+1, 12) plant
        states (``all`` included), ``settings``: name -> the PlantSettings flown, ``unstable``.
    """
    flights: dict[PlantSettings, dict[str, Any]] = {}

    def plant_with(s: PlantSettings) -> dict[str, Any]:
        if s not in flights:  # equal settings fly once (an effect the plant lacks is the ideal plant)
            scenario = None if s.is_ideal else plant_scenario(s)
            flights[s] = _fly_plant(vehicle, u, scenario, timestep, integrator, seed)
        return flights[s]

    full = plant_with(settings)
    dt = full["dt"]
    ctrl, s = motor.simulate(u, dt, settings.tau_up, settings.tau_down, u0=full["u0"],
                             delay_steps=settings.delay_steps(dt))
    torque = None
    if settings.has_rotor_inertia:
        v = _compared_vehicle(vehicle)
        spin, axes = motor.rotor_spin_axes(v.model, v.body_id, v.actuator_ids, v.site_ids)
        out = np.zeros(3)

        def torque(k: int, x: np.ndarray) -> np.ndarray:
            omega_flu = frames.T_FLIP @ x[frames.RATES]
            motor.rotor_inertia_torque(s[k], s[k + 1], dt, omega_flu, spin, axes, settings.rotor_inertia,
                                       settings.rotor_speed_constant, out)
            return frames.T_FLIP @ out

    if settings.is_ideal:
        x_motor_analytic = x_analytic  # ctrl = u bit for bit, no torque: the same integration
    else:
        x_motor_analytic = _fly_analytic(AnalyticModel(vehicle.params), full["x"][0], ctrl, dt, torque)
    isolated = {e.name: e.isolate(settings) for e in EFFECTS}
    isolated["all"] = settings
    effects = {name: plant_with(st)["x"] for name, st in isolated.items()}
    return {"x_plant": full["x"], "x_analytic": x_motor_analytic, "ctrl": ctrl, "effects": effects,
            "settings": isolated, "unstable": any(f["unstable"] for f in flights.values())}
