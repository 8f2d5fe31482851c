"""The closed loop: plant + controller + fault schedule + recorder, and the rollout result.

One control step at time t_k = k / control_rate:

1. record the plant state x_k (paper frame) and the reference r_k;
2. stop if the flight diverged (non-finite state, MuJoCo instability warning, position error
   > 10 m, tilt > 90 deg, or the vehicle touching the ground);
3. the fault schedule brings the MuJoCo model up to date for t_k;
4. the controller computes the rotor commands from the measured state (plus sensor noise
   if configured) and r_k; stuck-rotor faults may override some commands;
5. the plant advances one control period (physics substeps at the model's timestep).

The reference is the paper's altitude change (Section 5): X, Y and psi held at their initial
values, Z (NED, so up is negative) moving by ``-climb`` along a quintic (minimum-jerk) path
from ``climb_start`` over ``climb_time``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import controllers
from faults import FaultSchedule
from quadsim import frames
from quadsim.analytic import AnalyticModel
from quadsim.errors import ConfigError
from quadsim.feasibility import HoverFeasibility, hover_feasibility
from quadsim.plant import Plant
from quadsim.scenario import Scenario
from quadsim.vehicle import Vehicle, load_vehicle, read_params

POSITION_LIMIT = 10.0  # [m] position error beyond which a flight is lost


@dataclass
class RolloutResult:
    """Everything recorded in one flight, one row per control step.

    Attributes:
        scenario: the settings flown.
        t: (N,) times [s].
        x: (N, 12) paper-frame plant states (body FRD, NED, ZYX Euler).
        ref: (N, 4) reference [X, Y, Z, psi] (NED [m], [rad]).
        u: (N, 4) rotor commands as applied to the plant [V^2] (after saturation and stuck
            faults); the last row repeats the previous one (no command after the final state).
        active_model: (N,) active model index of a multiple-model controller, else None.
        costs: (N, M) switching costs J_i of Eq. (27), else None.
        signals: name -> (N, k) internal controller signals (estimates, prediction error).
        fault_events: [{"time", "event": "start"|"end", "spec"}] in time order.
        diverged: whether the flight was lost; diverged_at [s] and diverged_reason if so.
        hover: hover feasibility for the faults in force at the end of the flight.
        wall_time: wall-clock duration of the loop [s] (the only non-deterministic field).
    """

    scenario: Scenario
    t: np.ndarray
    x: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    active_model: np.ndarray | None
    costs: np.ndarray | None
    signals: dict[str, np.ndarray]
    fault_events: list[dict]
    diverged: bool
    diverged_at: float | None
    diverged_reason: str | None
    hover: HoverFeasibility
    wall_time: float
    model_names: list[str] = field(default_factory=list)

    @property
    def position_error(self) -> np.ndarray:
        """(N,) ||p - r|| [m]."""
        return np.linalg.norm(self.x[:, frames.POSITION] - self.ref[:, 0:3], axis=1)

    def mujoco_positions(self) -> np.ndarray:
        """(N, 3) positions in MuJoCo's z-up world [m] (for viewers)."""
        return self.x[:, frames.POSITION] * np.array([1.0, -1.0, -1.0])

    def mujoco_quaternions(self) -> np.ndarray:
        """(N, 4) body->world quaternions (w, x, y, z) in MuJoCo's z-up world."""
        e = self.x[:, frames.EULER]
        return np.array([frames.euler_to_quat_mujoco(*row) for row in e])


def climb_reference(scenario: Scenario, x0: np.ndarray):
    """The reference r(t) (4,) of the paper's altitude change, as a function of t [s]."""
    r0 = np.array([x0[frames.X], x0[frames.Y], x0[frames.Z], x0[frames.PSI]])
    dz = -scenario.climb
    t0, tc = scenario.climb_start, scenario.climb_time
    out = r0.copy()

    def ref(t: float) -> np.ndarray:
        s = min(max((t - t0) / tc, 0.0), 1.0)
        out[2] = r0[2] + dz * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        return out

    return ref


class Rollout:
    """A prepared flight: vehicle, plant, design, controller and schedule for one scenario.

    Build once, then :meth:`run`. ``controller_options`` go to the controller factory.
    """

    def __init__(self, scenario: Scenario, vehicle: Vehicle | None = None, **controller_options):
        self.scenario = scenario
        faults = scenario.parsed_faults()
        self.vehicle = vehicle or load_vehicle(scenario.model, scenario.rotor_direction)
        self.plant = Plant(self.vehicle)
        steps = scenario.control_rate * self.plant.dt
        self.substeps = int(round(1.0 / steps))
        if self.substeps < 1 or not math.isclose(self.substeps * steps, 1.0, rel_tol=1e-9):
            raise ConfigError(
                f"control period 1/{scenario.control_rate} s is not a whole number of physics steps of {self.plant.dt} s"
            )
        self.dt = self.substeps * self.plant.dt
        # Controllers are designed on the nominal vehicle's analytic model only.
        self.analytic = AnalyticModel(self.vehicle.params)
        self.design = controllers.make_design(self.analytic, self.dt)
        options = dict(controller_options)
        if scenario.controller in ("l1", "mm-l1", "mrac", "mm-mrac"):
            options.setdefault("unmatched", scenario.unmatched)
        self.controller = controllers.make(scenario.controller, self.design, **options)
        self.schedule = FaultSchedule(faults, self.vehicle)

    def run(self, on_step: Callable[[int, float, np.ndarray, np.ndarray, np.ndarray, object], None] | None = None
            ) -> RolloutResult:
        """Fly the scenario.

        Args:
            on_step: optional observer called after every control step as
                ``on_step(k, t, x, r, u, controller)`` with the state x (12,) at t, the
                reference r (4,) and the applied command u (4,); for live viewers. Arrays are
                reused between calls: copy what you keep.
        """
        sc = self.scenario
        plant, ctrl, schedule = self.plant, self.controller, self.schedule
        rng = np.random.default_rng(sc.seed)
        schedule.reset()
        x = plant.reset().copy()
        ctrl.reset(x)
        reference = climb_reference(sc, x)
        n = int(round(sc.duration / self.dt))
        t_arr = np.arange(n + 1) * self.dt
        xs = np.full((n + 1, 12), np.nan)
        refs = np.zeros((n + 1, 4))
        us = np.zeros((n + 1, 4))
        m = ctrl.n_models
        active = np.zeros(n + 1, dtype=int) if m else None
        costs = np.zeros((n + 1, m)) if m else None
        sig_arrays: dict[str, np.ndarray] = {}
        diverged_reason: str | None = None
        last = n
        started = time.perf_counter()
        x_meas = np.empty(12)
        for k in range(n + 1):
            t = t_arr[k]
            r = reference(t)
            xs[k] = x
            refs[k] = r
            diverged_reason = _divergence(x, r, plant)
            if diverged_reason is not None:
                last = k
                break
            if k == n:
                break
            schedule.update(t)
            if sc.sensor_noise > 0:
                np.add(x, rng.normal(0.0, sc.sensor_noise, 12), out=x_meas)
            else:
                x_meas[:] = x
            u = ctrl.compute(t, x_meas, r).copy()
            u = schedule.apply_command(t, u)
            plant.step(u, self.substeps)
            us[k] = plant.command()
            if m:
                active[k] = ctrl.active_model
            for name, value in ctrl.signals().items():
                arr = sig_arrays.get(name)
                if arr is None:
                    arr = sig_arrays[name] = np.zeros((n + 1, value.size))
                arr[k] = value
            if costs is not None:
                costs[k] = sig_arrays["J"][k]
            if on_step is not None:
                on_step(k, t, x, r, us[k], ctrl)
            plant.state(out=x)
        wall = time.perf_counter() - started
        rows = last + 1
        if rows >= 2:
            us[rows - 1] = us[rows - 2]
            if m:
                active[rows - 1] = active[rows - 2]
                costs[rows - 1] = costs[rows - 2]
            for arr in sig_arrays.values():
                arr[rows - 1] = arr[rows - 2]
        t_end = float(t_arr[last])
        events = []
        for f in schedule.faults:
            if f.start <= t_end:
                events.append({"time": f.start, "event": "start", "spec": f.spec()})
            if f.end is not None and f.end <= t_end:
                events.append({"time": f.end, "event": "end", "spec": f.spec()})
        events.sort(key=lambda e: e["time"])
        hover = self.hover_feasibility_now(us[rows - 1])
        return RolloutResult(
            scenario=sc, t=t_arr[:rows], x=xs[:rows], ref=refs[:rows], u=us[:rows],
            active_model=None if active is None else active[:rows],
            costs=None if costs is None else costs[:rows],
            signals={k: v[:rows] for k, v in sig_arrays.items() if k != "J"},
            fault_events=events, diverged=diverged_reason is not None,
            diverged_at=t_end if diverged_reason is not None else None,
            diverged_reason=diverged_reason, hover=hover, wall_time=wall,
            model_names=[h.name for h in getattr(ctrl, "models", [])] if m else [],
        )

    def hover_feasibility_now(self, last_command: np.ndarray) -> HoverFeasibility:
        """Hover feasibility of the plant as the faults have left it."""
        v = self.vehicle
        params = read_params(v.model, v.body_id, v.actuator_ids, v.site_ids, v.rotor_direction)
        fixed = {i: float(last_command[i]) for i in self.schedule._stuck}
        return hover_feasibility(params, fixed=fixed)


def _divergence(x: np.ndarray, r: np.ndarray, plant: Plant) -> str | None:
    if not np.all(np.isfinite(x)):
        return "non-finite state"
    if plant.unstable():
        return "MuJoCo instability warning"
    dx, dy, dz = x[6] - r[0], x[7] - r[1], x[8] - r[2]
    if dx * dx + dy * dy + dz * dz > POSITION_LIMIT * POSITION_LIMIT:
        return f"position error > {POSITION_LIMIT:g} m"
    if math.cos(x[frames.PHI]) * math.cos(x[frames.THETA]) < 0.0:
        return "tilt > 90 deg"
    if plant.in_contact():
        return "ground contact"
    return None


def run_scenario(scenario: Scenario, **controller_options) -> RolloutResult:
    """Build and fly one scenario."""
    return Rollout(scenario, **controller_options).run()
