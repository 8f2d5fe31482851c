"""``quadsim compare``'s air check (:mod:`quadsim.analysis.compare`, ``--air``): the plant with one air
effect at a time against the analytic model with the same drag terms
(:func:`quadsim.plant.air.air_wrench`) and against the drag-free analytic model.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from quadsim import frames
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.analysis.open_loop import _compared_vehicle, _hover_state, integrate_analytic, residuals
from quadsim.plant.physics import Plant
from quadsim.vehicle.model import Vehicle


@dataclasses.dataclass(frozen=True)
class AirCase:
    """The air of ``compare``'s air check: density [kg/m^3], rotor_drag [N/(m/s)] and a steady
    wind (3,) [m/s, NED]."""

    density: float
    rotor_drag: float
    wind_ned: tuple[float, float, float]

    def effects(self) -> dict[str, AirCase]:
        """One case per effect this air has: body drag, rotor drag (both in still air) and the
        wind (with both drags)."""
        out = {}
        if self.density > 0:
            out["body_drag"] = AirCase(self.density, 0.0, (0.0, 0.0, 0.0))
        if self.rotor_drag > 0:
            out["rotor_drag"] = AirCase(0.0, self.rotor_drag, (0.0, 0.0, 0.0))
        if any(self.wind_ned) and (self.density > 0 or self.rotor_drag > 0):
            out["wind"] = self
        return out


def fly_air(vehicle: Vehicle, u: np.ndarray, case: AirCase, timestep: float | None = None,
            integrator: str | None = None) -> dict[str, Any]:
    """The command sequence u (N, 4) through the plant in this air (a copy of the model: the
    fluid model at ``case.density`` on the vehicle's fit, ``opt.wind``, the rotor-drag kernel
    each physics step) and through the analytic model with the same drag terms.

    Returns ``x_plant``, ``x_analytic`` (N + 1, 12), ``fluid_model``, ``max_drag`` (the largest
    drag force on the plant [N], from the analytic terms along its trajectory) and ``unstable``."""
    from quadsim.plant import air

    plant = Plant(_compared_vehicle(vehicle), timestep=timestep, integrator=integrator)
    model = plant.model
    settings = air.AirSettings(case.density, case.rotor_drag)
    fluid_model = air.configure_fluid(model, vehicle)
    model.opt.density = case.density
    wind_zup = frames.T_FLIP @ np.asarray(case.wind_ned, dtype=float)
    model.opt.wind[:] = wind_zup
    terms = air.AnalyticAir.of(vehicle, settings, model)
    buf = air.rotor_buffer(terms.rotors, case.rotor_drag)
    qvel, qfrc = plant.free_joint_views()
    acts = vehicle.actuator_ids
    x_plant = np.empty((len(u) + 1, 12))
    x_plant[0] = _hover_state(plant)
    for k in range(len(u)):
        plant.set_command(u[k])
        air.set_state(buf, x_plant[k], wind_zup)
        qfrc[:] = 0.0
        ctrl = plant.data.ctrl[acts]
        air.rotor_drag_kernel(k, 0.0, ctrl, qvel, qfrc, buf)
        plant.step()
        plant.state(out=x_plant[k + 1])
    wind = np.asarray(case.wind_ned, dtype=float)

    def extra(x, uk):
        return air.air_wrench(x, uk, wind, terms)

    x_analytic = integrate_analytic(AnalyticModel(vehicle.params), x_plant[0], u, plant.dt, extra)
    drag = max(float(np.linalg.norm(extra(x, uk)[0:3])) for x, uk in zip(x_plant[:-1], u))
    return {"x_plant": x_plant, "x_analytic": x_analytic, "fluid_model": fluid_model, "max_drag": drag,
            "unstable": plant.unstable()}


def _air_differences(x_a: np.ndarray, x_b: np.ndarray) -> dict[str, float]:
    res = residuals(x_a, x_b)
    return {f"max_{k}_difference": float(v.max()) for k, v in res.items()}


def air_effects(vehicle: Vehicle, u: np.ndarray, x_drag_free: np.ndarray, case: AirCase,
                timestep: float | None = None, integrator: str | None = None) -> dict[str, Any]:
    """Per effect of ``case`` (:meth:`AirCase.effects`): the plant with that air against (i) the
    analytic model with the drag terms (``drag_terms``) and (ii) the drag-free analytic
    trajectory x_drag_free (``drag_free``), as max position [m], attitude [rad], velocity [m/s]
    and rate [rad/s] differences, with the largest drag force [N] the effect exerted."""
    out: dict[str, Any] = {"density": case.density, "rotor_drag": case.rotor_drag,
                           "wind_ned": list(case.wind_ned), "effects": {}}
    for name, effect in case.effects().items():
        flown = fly_air(vehicle, u, effect, timestep, integrator)
        out["fluid_model"] = flown["fluid_model"] if effect.density > 0 else out.get("fluid_model", "none")
        out["effects"][name] = {
            "drag_terms": _air_differences(flown["x_plant"], flown["x_analytic"]),
            "drag_free": _air_differences(flown["x_plant"], x_drag_free),
            "max_drag_force": flown["max_drag"],
            "plant_unstable": bool(flown["unstable"]),
        }
    return out
