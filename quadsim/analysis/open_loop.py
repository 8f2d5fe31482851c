"""What ``quadsim compare`` (:mod:`quadsim.analysis.compare`) shares between its checks: the compared
copy of the plant and its hover state, an open-loop flight of a command sequence through the
plant (with the plant components of a scenario's settings) and through the analytic model
(:meth:`quadsim.vehicle.analytic.AnalyticModel.rhs`, one DOP853 solve per hold interval), the
per-sample residuals between two flights, and what the analytic model leaves out of a plant.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from scipy.integrate import solve_ivp

from quadsim import frames
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.plant.physics import Plant
from quadsim.vehicle.model import Vehicle

#: Physics step [s] and integrator of the X-pro asset (the compared plant takes the file's own).
TIMESTEP = 0.001
INTEGRATOR = "rk4"
#: Tolerances of the analytic integration.
RTOL = 1e-11
ATOL = 1e-12


def _compared_vehicle(vehicle: Vehicle) -> Vehicle:
    """A copy of the vehicle to compare (the caller's model is not touched), with contacts
    disabled: the floor of a scene is scenery, the analytic model flies in free space, and a
    seed or a long --duration that takes the vehicle below the floor must not void the check."""
    model = copy.copy(vehicle.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return dataclasses.replace(vehicle, model=model)


def _hover_state(plant: Plant) -> np.ndarray:
    """Reset the plant to hover: the keyframe's position (if any), level, at rest, trim command."""
    plant.reset(keyframe="hover")
    q, v = plant.vehicle.qpos_adr, plant.vehicle.qvel_adr
    plant.data.qpos[q + 3 : q + 7] = [1.0, 0.0, 0.0, 0.0]
    plant.data.qvel[v : v + 6] = 0.0
    mujoco.mj_forward(plant.model, plant.data)
    return plant.state().copy()


def _rotation(x: np.ndarray) -> np.ndarray:
    return frames.euler_to_rotation_ned(x[frames.PHI], x[frames.THETA], x[frames.PSI])


def _attitude_difference(xa: np.ndarray, xb: np.ndarray) -> float:
    """Geodesic angle between two attitudes [rad] (no Euler wrap-around or gimbal artefacts)."""
    r = _rotation(xa).T @ _rotation(xb)
    c = 0.5 * (np.trace(r) - 1.0)
    s = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return math.atan2(s, c)


def origin_to_com(x: np.ndarray, com: np.ndarray) -> np.ndarray:
    """Paper states (N, 12) of the body origin moved to the centre of mass ``com`` (3,) [m, body
    FRD from the origin]: position p + R c (NED), body velocity v + omega x c; attitude and rates
    are the body's. The analytic model's state is the CoM's (its mass, inertia and arms are about
    the CoM), so ``compare`` compares the plant there; a zero offset returns ``x`` itself."""
    com = np.asarray(com, dtype=float)
    if not np.any(com):
        return x
    out = x.copy()
    for k in range(len(x)):
        out[k, frames.POSITION] += _rotation(x[k]) @ com
        out[k, frames.VELOCITY] += np.cross(x[k, frames.RATES], com)
    return out


def origin_offset(x: np.ndarray, com: np.ndarray) -> float:
    """Largest distance [m] between where the body origin is and where it would be if the CoM
    offset only translated (|R c - c| over the states x (N, 12)): what comparing the plant's
    body origin with the analytic CoM would count as model error."""
    com = np.asarray(com, dtype=float)
    if not np.any(com):
        return 0.0
    return float(max(np.linalg.norm(_rotation(xk) @ com - com) for xk in x))


def _fly_plant(vehicle: Vehicle, u: np.ndarray, scenario, timestep: float | None, integrator: str | None,
               seed: int = 0) -> dict[str, Any]:
    """Fly the command sequence u (N, 4) [V^2] open loop through the MuJoCo plant (a copy of the
    model, contacts off) with the plant components ``scenario``'s settings build
    (:func:`quadsim.loop.components.scenario_components`: the delay at the command hook, the motor at
    the actuator hook, ...), run at every physics step in hook order as the flight loop runs them.

    Returns ``x`` (N+1, 12) paper states of the centre of mass (:func:`origin_to_com`; the body
    origin's when the CoM is there) from the hover state, ``x_origin`` the same of the body
    origin, ``u0`` (4,) the command in force at reset (the motors and the delay line start on it),
    ``unstable`` and ``dt``.
    """
    from quadsim.loop.components import scenario_components
    from quadsim.loop.cycle import Cycle
    from quadsim.loop.hooks import FlightContext

    plant = Plant(_compared_vehicle(vehicle), timestep=timestep, integrator=integrator)
    dt = plant.dt
    x = np.empty((u.shape[0] + 1, 12))
    x[0] = _hover_state(plant)
    model, data, acts = plant.model, plant.data, plant.vehicle.actuator_ids
    u0 = data.ctrl[acts].copy()
    components = [] if scenario is None else scenario_components(scenario, plant.vehicle, dt, dt)
    cycle = Cycle(components, model, data, plant.vehicle)
    cycle.reset(FlightContext(model, data, plant.vehicle, dt, dt, np.random.default_rng(seed)))
    cmd = np.empty(u.shape[1])
    for k in range(u.shape[0]):
        t = k * dt
        cycle.observe(k, t, x[k])  # the open-loop commands do not read the measurement
        cmd[:] = u[k]
        cycle.act(k, t, cmd)
        plant.state(out=x[k + 1])
    return {"x": origin_to_com(x, vehicle.params.com), "x_origin": x, "u0": u0, "unstable": plant.unstable(),
            "dt": dt}


def _fly_analytic(analytic: AnalyticModel, x0: np.ndarray, ctrl: np.ndarray, dt: float,
                  torque: Callable[[int, np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Integrate :meth:`AnalyticModel.rhs` from x0 with ctrl[k] (4,) [V^2] held over each interval
    [k dt, (k + 1) dt) (one solve per interval: the zero-order hold is exact) and, if given, the
    extra body torque ``torque(k, x_k)`` (3,) [N m, body FRD], also held over the interval.
    Returns the states (N+1, 12)."""
    inertia_inv = np.linalg.inv(analytic.params.inertia)
    x_out = np.empty((ctrl.shape[0] + 1, 12))
    x_out[0] = x = x0
    for k in range(ctrl.shape[0]):
        uk = ctrl[k]
        if torque is None:
            def rhs(_t, y, uk=uk):
                return analytic.rhs(y, uk)
        else:
            extra = np.zeros(12)
            extra[frames.RATES] = inertia_inv @ torque(k, x)

            def rhs(_t, y, uk=uk, extra=extra):
                return analytic.rhs(y, uk) + extra
        sol = solve_ivp(rhs, (0.0, dt), x, method="DOP853", rtol=RTOL, atol=ATOL, first_step=dt)
        if not sol.success:
            raise RuntimeError(f"analytic integration failed at t = {k * dt:.3f} s: {sol.message}")
        x = sol.y[:, -1]
        x_out[k + 1] = x
    return x_out


def integrate_analytic(analytic: AnalyticModel, x0: np.ndarray, u: np.ndarray, dt: float,
                       extra=None) -> np.ndarray:
    """The analytic model from x0 (12,) under the commands u (N, 4) [V^2], each held over dt [s]:
    (N + 1, 12) states, one DOP853 solve per hold interval. ``extra(x, u) -> (6,)`` is an
    optional wrench (body FRD) added to the rotors' (the air's drag terms)."""
    n = len(u)
    x_analytic = np.empty((n + 1, 12))
    x_analytic[0] = x0
    x = x0
    for k in range(n):
        uk = u[k]
        if extra is None:
            def f(_t, y, uk=uk):
                return analytic.rhs(y, uk)
        else:
            def f(_t, y, uk=uk):
                return analytic.rhs(y, uk, extra(y, uk))
        sol = solve_ivp(f, (0.0, dt), x, method="DOP853", rtol=RTOL, atol=ATOL, first_step=dt)
        if not sol.success:
            raise RuntimeError(f"analytic integration failed at t = {k * dt:.3f} s: {sol.message}")
        x = sol.y[:, -1]
        x_analytic[k + 1] = x
    return x_analytic


def residuals(x_plant: np.ndarray, x_analytic: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample differences: position, body velocity, body rate (Euclidean norms) and attitude
    (geodesic angle), each (N,)."""
    d = x_plant - x_analytic
    return {
        "position": np.linalg.norm(d[:, frames.POSITION], axis=1),
        "attitude": np.array([_attitude_difference(a, b) for a, b in zip(x_plant, x_analytic)]),
        "velocity": np.linalg.norm(d[:, frames.VELOCITY], axis=1),
        "rate": np.linalg.norm(d[:, frames.RATES], axis=1),
    }


def integrator_name(model: mujoco.MjModel) -> str:
    """The model's integrator as quadsim.plant.physics.INTEGRATORS names it."""
    from quadsim.plant.physics import INTEGRATORS

    return next(k for k, v in INTEGRATORS.items() if v == model.opt.integrator)


def left_out(vehicle: Vehicle, integrator: str, timestep: float) -> list[str]:
    """What the analytic model (rigid body in vacuum, state at the CoM, exact integration) leaves
    out of this vehicle's plant, one line each: fluid forces, a CoM away from the body origin,
    contacts, a low-order integrator."""
    model, p = vehicle.model, vehicle.params
    out = []
    if model.opt.density > 0 or model.opt.viscosity > 0:
        out.append(f"fluid drag: the file sets density {model.opt.density:g} kg/m^3, viscosity "
                   f"{model.opt.viscosity:g} Pa s (MuJoCo's fluid forces act on the plant only)")
    if np.any(model.opt.wind):
        out.append(f"wind {model.opt.wind.tolist()} m/s set in the file")
    from quadsim.vehicle.model import is_descendant

    colliding = [g for g in range(model.ngeom) if (model.geom_contype[g] or model.geom_conaffinity[g])
                 and is_descendant(model, int(model.geom_bodyid[g]), vehicle.body_id)]
    if colliding:
        out.append(f"contacts: {len(colliding)} collision geom(s) on the vehicle; disabled in the compared plant, "
                   "absent from the analytic model")
    if integrator != "rk4":
        out.append(f"integration error: MuJoCo's {integrator} integrator at {timestep:g} s is first order "
                   "(the analytic reference is integrated to rtol 1e-11)")
    return out
