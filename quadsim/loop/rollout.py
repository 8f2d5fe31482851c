"""The closed loop: plant, controller and the components at the loop's hooks.

One control step at time t_k = k / control_rate (the hooks of :mod:`quadsim.loop.hooks`):

1. record the plant state x_k (paper frame) and the reference r_k, and stop if the flight
   diverged (non-finite state, MuJoCo instability warning, position error > 10 m, tilt > 90 deg,
   or the vehicle touching the ground);
2. environment and model components act if an event of theirs is due (the fault schedule
   brings the MuJoCo model up to date for t_k);
3. sensing components turn x_k into the measurement;
4. the controller computes the rotor commands from the measurement and r_k;
5. command components filter them (stuck rotors, ...); MuJoCo's ctrlrange saturates;
6. the plant advances one control period (physics substeps at the model's timestep);
7. recorders (``on_step`` observers, recorder components) see the step.

The loop names no controller, fault or component. Two paths run it, with the same results
(``tests/test_speedpath.py``, ``tests/test_fused.py``):

* the **compiled path**, when the controller offers a compiled step
  (:meth:`quadsim.controllers.base.Controller.compiled`) and every sensing and command component a
  kernel: the step is one generated numba function (:mod:`quadsim.loop.stepgen`) doing steps 1
  and 3-5. It flies in one of two loops:

  - the **fused loop** (the default): one numba call (``fly``) runs every step from one event to
    the next whole, MuJoCo's ``mj_step`` called from compiled code (:mod:`quadsim.loop.native`),
    so Python runs only at the components' events (step 2), at a step that starts with a contact
    in the scene (it counts the vehicle's) and at the end;
  - the **per-step loop**: one numba call per step, then Python calls ``mujoco.mj_step``, for a
    flight with an observer of every step (step 7: ``on_step``, recorder components), or when
    MuJoCo's step cannot be called from compiled code in this process
    (:func:`quadsim.loop.native.fused_unavailable`).

  Both are the same bytes; ``quadsim bench`` measures what they cost.
* the **generic path**, for anything else (a user's own controller or component in Python,
  rotor actuators that are not contiguous in the model): the same steps written in Python.
  :meth:`Rollout.loop_path` says which path and loop a rollout takes, and why.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from quadsim import controllers, frames, references
from quadsim.references.reach import check_reachable, vehicle_label
from quadsim.controllers.base import CompiledStep
from quadsim.faults import FaultSchedule
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.loop import usercode
from quadsim.loop.budget import check_fault_edits, check_flight
from quadsim.loop.cycle import Cycle
from quadsim.loop.components import scenario_components
from quadsim.errors import ConfigError
from quadsim.analysis.feasibility import HoverFeasibility, hover_feasibility
from quadsim.loop.hooks import HOOKS, Component, FlightContext
from quadsim.loop.kernels import (BOTH, CONTACTS, CONTROL, DIVERGENCE_REASONS, OBSERVE, POSITION_LIMIT,  # noqa: F401
                                  flight_buffer)
from quadsim.plant.physics import Plant
from quadsim.plugins import load_plugins
from quadsim.loop.rates import design_warnings, hover_points, make_controller, plan_rates
from quadsim.loop.result import RolloutResult, climb_reference, climb_reference_table  # noqa: F401
from quadsim.loop.usercode import ControllerGuard
from quadsim.limits import check_physics_steps
from quadsim.scenario import Scenario
from quadsim.vehicle.model import Vehicle, load_vehicle, read_params

#: Most steps one call of the fused loop flies (about 0.1-0.3 s of wall time), so that a long
#: flight stays interruptible: Python handles signals between calls only.
FUSED_CHUNK = 10_000

#: On-step observer: ``on_step(k, t, x, r, u, controller)``.
OnStep = Callable[[int, float, np.ndarray, np.ndarray, np.ndarray, object], None]


@dataclass
class _Flight:
    """A flight ready to fly (:meth:`Rollout._begin`): which path (and, compiled, whether in the
    fused loop), its n steps, times t (n+1,)
    [s], the reference (its flat outputs, the table r = [X Y Z psi] (n+1, 4), and the table the
    controller gets: r with the feed-forward's columns after it for a controller that asks,
    :meth:`Controller.reference_inputs`), the observer of every step (or None) and the plugin
    controller's guard (or None)."""

    compiled: bool
    fused: bool
    n: int
    t_arr: np.ndarray
    flat: object
    refs: np.ndarray
    refs_ctrl: np.ndarray
    observer: OnStep | None
    guard: ControllerGuard | None


@dataclass
class CompiledFlight:
    """One flight's compiled step and everything it is called with (:meth:`Rollout.compiled_flight`).

    ``step(k, phase, ncon, *args)`` with ``args`` = (qpos, qvel, warn, ctrl, f, b, c, force,
    views..., params...): the generated module's ``step`` (:mod:`quadsim.loop.stepgen`).
    ``fv`` are the flight buffer's views; ``gear`` the rotors' gears (MjModel view), copied
    into ``fv["gear_z"]`` at events; ``ctrlrange`` the rotors' ctrlrange (MjModel view)."""

    module: object
    args: tuple
    fv: dict
    gear: np.ndarray
    ctrlrange: np.ndarray


class Rollout:
    """A prepared flight: vehicle, plant, design, controller and components for one scenario.

    Build once, then :meth:`run`. ``components`` are extra :class:`~quadsim.loop.hooks.Component`
    plugins (run after the scenario's own at each hook); ``controller_options`` go to the
    controller factory (on top of the scenario's ``[controller]`` table).
    """

    def __init__(self, scenario: Scenario, vehicle: Vehicle | None = None,
                 components: Sequence[Component] = (), **controller_options):
        self.scenario = scenario
        load_plugins(scenario.plugins)  # a campaign worker's first sight of the scenario's plugins
        faults = scenario.parsed_faults()
        self.vehicle = vehicle or load_vehicle(scenario.model, scenario.rotor_direction)
        # Rate policy (quadsim.loop.rates): physics step, control period, and a note if they differ
        # from what was asked.
        self.rates = plan_rates(self.vehicle.model.opt.timestep, scenario.control_rate, scenario.timestep)
        if scenario.timestep is None:  # the model file's step (the scenario checked its own)
            check_physics_steps(scenario.duration, self.rates.timestep, "the model file's")
        self.plant = Plant(self.vehicle, timestep=scenario.timestep)
        self.substeps = self.rates.substeps
        self.dt = self.rates.control_period
        # Controllers are designed on the nominal vehicle's analytic model only.
        self.analytic = AnalyticModel(self.vehicle.params)
        self.design = controllers.make_design(self.analytic, self.dt)
        from quadsim.controllers.base import options_of, registered
        from quadsim.vehicle.motor_estimate import motor_model_options

        # A motor-aware controller models this vehicle's own motor unless told otherwise.
        motor = (motor_model_options(options_of(scenario.controller), self.vehicle, self.design.command_unit)
                 if scenario.controller in registered() else {})
        options = {**motor, **scenario.controller_options(self.vehicle.params.mixing), **controller_options}
        self.controller = make_controller(scenario.controller, self.design, options)
        #: The reference tracked (:mod:`quadsim.references`), checked before anything flies.
        self.reference = references.of_scenario(scenario)
        # Whether it is the paper's climb: the adaptive family's switching rule depends on it
        # (settle = "auto", quadsim.controllers.adaptive.SwitchingRule).
        if isinstance(self.controller, controllers.Controller):
            self.controller.for_reference(scenario.reference_is_default())
        x_start = self.plant.reset().copy()
        self.design_warnings = design_warnings(self.controller, self.design,
                                               hover_points(x_start, scenario.climb))
        # At least one step, and room for the results, before anything flies.
        check_flight(scenario.duration, self.dt, scenario.control_rate, self.controller.n_models)
        if not scenario.reference_is_default():  # a reference the vehicle cannot fly: refused now
            check_reachable(self.reference, self.vehicle.params,
                            np.arange(int(round(scenario.duration / self.dt)) + 1) * self.dt,
                            x_start[frames.POSITION], float(x_start[frames.PSI]), vehicle_label(self.vehicle))
        check_fault_edits(faults, self.vehicle)
        self.schedule = FaultSchedule(faults, self.vehicle)
        extra = list(components)
        for c in extra:
            if not isinstance(c, Component) or c.hook not in HOOKS:
                raise ConfigError(f"{c!r} is not a loop component (a quadsim.loop.hooks.Component with a hook in {HOOKS})")
        built = scenario_components(scenario, self.vehicle, self.dt, self.plant.dt)
        #: The flight's step cycle (:mod:`quadsim.loop.cycle`) over every component.
        self.cycle = Cycle([*built, self.schedule, *self.schedule.components(), *extra],
                           self.plant.model, self.plant.data, self.vehicle, self.substeps)
        #: Every component of the flight, in hook order (stable within a hook).
        self.components: list[Component] = self.cycle.components

    def loop_path(self, observed: bool = False) -> tuple[str, str]:
        """Which loop :meth:`run` takes: ``("compiled", what)`` with what the fused kernels and the
        loop (``"..., fused loop"``, or ``"..., per-step loop: why"``), or ``("generic", why)``.
        ``observed``: whether :meth:`run` gets an ``on_step`` observer (which sees every step, so
        the flight takes the per-step loop)."""
        form = self.controller.compiled()
        if form is None:
            return "generic", f"{type(self.controller).__name__} has no compiled step"
        if self.plant.loop_views() is None:
            return "generic", "the rotor actuators are not contiguous in the model"
        for c in self.components:
            why = c.per_step_python()
            if why:
                return "generic", why
        kernels = " + ".join([form.command] + [c.kernel().path for c in self._stepped()])  # in hook order
        why = self._per_step_reason(observed)
        return "compiled", f"{kernels}, fused loop" if why is None else f"{kernels}, per-step loop: {why}"

    def _per_step_reason(self, observed: bool) -> str | None:
        """Why a compiled flight takes the per-step loop, or None for the fused loop."""
        if observed or any(c.hook == "recorder" for c in self.components):
            return "an observer sees every step"
        from quadsim.loop.native import fused_unavailable

        return fused_unavailable()

    def _stepped(self) -> list[Component]:
        """The components that act every step through a kernel (:meth:`Cycle.stepped`)."""
        return self.cycle.stepped()

    def run(self, on_step: OnStep | None = None, *, compiled: bool | None = None,
            fused: bool | None = None) -> RolloutResult:
        """Fly the scenario.

        Args:
            on_step: optional observer called after every control step as
                ``on_step(k, t, x, r, u, controller)`` with the state x (12,) at t, the
                reference r (4,) and the applied command u (4,); for live viewers. Arrays are
                reused between calls: copy what you keep.
            compiled: None (default) takes the compiled path when :meth:`loop_path` allows it;
                False forces the generic path (same results, slower); True requires the compiled
                path (ConfigError if it is not available).
            fused: on the compiled path, None (default) takes the fused loop when
                :meth:`loop_path` allows it; False forces the per-step loop (same results); True
                requires the fused loop (ConfigError if it is not available).
        """
        flight = self._begin(on_step, compiled, fused)
        started = time.perf_counter()
        if flight.compiled:
            flown = self._fly_compiled(flight.n, flight.t_arr, flight.refs_ctrl, flight.observer, flight.fused)
        else:
            flown = self._fly_generic(flight.n, flight.t_arr, flight.refs_ctrl, flight.observer, flight.guard)
        return self._finish(flight, flown, time.perf_counter() - started)

    def _begin(self, on_step: OnStep | None = None, compiled: bool | None = None,
               fused: bool | None = None) -> _Flight:
        """Everything :meth:`run` does before the first step: the path and loop chosen, the
        plant, the components and the controller reset, the time grid and the reference table,
        the observers (also what :mod:`quadsim.batch` does for each of its vehicles)."""
        path, why = self.loop_path(observed=on_step is not None)
        if compiled is True and path != "compiled":
            raise ConfigError(f"no compiled loop for this rollout: {why}")
        use_compiled = path == "compiled" and compiled is not False
        per_step = (self._per_step_reason(on_step is not None) if use_compiled
                    else why if path != "compiled" else "the generic path was asked for (compiled=False)")
        if fused is True and per_step is not None:
            raise ConfigError(f"no fused loop for this rollout: {per_step}")
        use_fused = per_step is None and fused is not False
        sc = self.scenario
        plant, ctrl = self.plant, self.controller
        rng = np.random.default_rng(sc.seed)
        self.schedule.reset()  # the pristine model first: the reset state's sensor data is read from it
        x = plant.reset().copy()
        self.cycle.reset(FlightContext(plant.model, plant.data, self.vehicle, self.dt, plant.dt, rng))
        # A plugin controller is called through its guard: what it raises or returns wrong is one
        # line naming it (quadsim.loop.usercode); a built-in one is called as it is.
        guard = ControllerGuard(ctrl, sc.controller, ctrl.n_models) if usercode.is_user_code(ctrl) else None
        if guard is not None:
            guard.reset(x)
        else:
            ctrl.reset(x)
        n = int(round(sc.duration / self.dt))
        t_arr = np.arange(n + 1) * self.dt
        self.reference.begin(x[frames.POSITION], x[frames.PSI])
        flat = self.reference.at(t_arr)
        refs = flat.table()  # the controllers' r = [X Y Z psi] (the climb's: bit for bit as before)
        # A controller that takes a feed-forward gets its extra columns after [X Y Z psi]
        # (Controller.reference_inputs); every other controller, and every observer, gets r (4,).
        extra = ctrl.reference_inputs(flat) if guard is None else None
        refs_ctrl = refs if extra is None else np.column_stack([refs, np.asarray(extra, dtype=float)])
        recorders = [c for c in self.components if c.hook == "recorder"]
        observers = [o for o in ([on_step] if on_step else []) + [_recorder(c) for c in recorders]]
        observer = None
        if len(observers) == 1:
            observer = observers[0]
        elif observers:
            def observer(*a):  # noqa: E306 - every observer sees every step
                for o in observers:
                    o(*a)
        return _Flight(use_compiled, use_fused, n, t_arr, flat, refs, refs_ctrl, observer, guard)

    def _finish(self, flight: _Flight, flown: tuple, wall: float) -> RolloutResult:
        """The :class:`RolloutResult` of a flown flight (``flown`` as :meth:`_fly_generic`
        returns it; ``wall`` its wall time [s])."""
        sc, ctrl = self.scenario, self.controller
        t_arr, refs, flat = flight.t_arr, flight.refs, flight.flat
        m = ctrl.n_models
        last, code, xs, us, thrust, measured, active, costs, signals = flown
        rows = last + 1
        if rows >= 2:
            us[rows - 1] = us[rows - 2]
            thrust[rows - 1] = thrust[rows - 2]
            measured[rows - 1] = measured[rows - 2]
            if m:
                active[rows - 1] = active[rows - 2]
                costs[rows - 1] = costs[rows - 2]
            for arr in signals.values():
                arr[rows - 1] = arr[rows - 2]
        diverged_reason = DIVERGENCE_REASONS[code]
        t_end = float(t_arr[last])
        events = []
        for f in self.schedule.faults:
            if f.start <= t_end:
                events.append({"time": f.start, "event": "start", "spec": f.spec(), "hook": f.hook})
            if f.end is not None and f.end <= t_end:
                events.append({"time": f.end, "event": "end", "spec": f.spec(), "hook": f.hook})
        events.sort(key=lambda e: e["time"])
        hover = self.hover_feasibility_now(us[rows - 1])
        records: dict = {}
        for c in self.components:
            records.update(usercode.call(c, "records", t_end))
        return RolloutResult(
            **records,
            scenario=sc, t=t_arr[:rows], x=xs[:rows], ref=refs[:rows],
            reference_flat=flat.rows(rows), u=us[:rows], thrust=thrust[:rows],
            measured=measured[:rows],
            active_model=None if not m else active[:rows],
            costs=None if not m else costs[:rows],
            signals={k: v[:rows] for k, v in signals.items()},
            fault_events=events, diverged=diverged_reason is not None,
            diverged_at=t_end if diverged_reason is not None else None,
            diverged_reason=diverged_reason, hover=hover, wall_time=wall,
            model_names=[h.name for h in getattr(ctrl, "models", [])] if m else [],
            rates=self.rates, design_warnings=list(self.design_warnings),
            vehicle_warnings=list(self.vehicle.warnings), rotor_direction=self.vehicle.rotor_direction,
        )

    def _events(self, t: float) -> None:
        """Step 2 (and the sensing/command components' own events): every component whose
        next change is due at t acts."""
        self.cycle.events(t)

    def _next_event(self, k: int, t_arr: np.ndarray) -> int:
        """First step after k at which some component's event is due (len(t_arr) if none)."""
        change = self.cycle.next_change()
        event_k = int(np.searchsorted(t_arr, change, side="left")) if math.isfinite(change) else len(t_arr)
        return max(event_k, k + 1)

    def _fly_generic(self, n, t_arr, refs, on_step, guard: ControllerGuard | None = None):
        """The loop in Python, for any controller and components. Returns (last row, divergence
        code, states (N, 12), commands (N, 4), thrusts (N, 4), active model (N,) or None, costs
        (N, M) or None, signals name -> (N, k)), with N = n + 1 rows of which the first last + 1
        were flown. ``guard``: the controller's :class:`~quadsim.loop.usercode.ControllerGuard`
        (a plugin's), whose checked calls the loop makes instead of the controller's own."""
        plant, ctrl = self.plant, self.controller
        if guard is None:
            compute, signals_now = ctrl.compute, (lambda t: ctrl.signals())
            active_now = (lambda t, m: ctrl.active_model)
        else:
            compute, signals_now, active_now = guard.compute, guard.signals, guard.active_model
        from quadsim.loop.stepgen import divergence_code as compiled_divergence

        divergence_code = compiled_divergence()
        m = ctrl.n_models
        xs = np.full((n + 1, 12), np.nan)
        us = np.zeros((n + 1, 4))
        thrust = np.zeros((n + 1, 4))
        measured = np.full((n + 1, 12), np.nan)
        active = np.zeros(n + 1, dtype=int) if m else None
        costs = np.zeros((n + 1, m)) if m else None
        sig_arrays: dict[str, np.ndarray] = {}
        warnings_now, warnings_then = plant.warning_numbers, plant.warnings_at_reset
        cycle = self.cycle
        x = plant.state().copy()
        code, last = 0, n
        for k in range(n + 1):
            t = t_arr[k]
            r = refs[k]
            xs[k] = x
            code = divergence_code(x, r, warnings_now, warnings_then, plant.vehicle_contacts())
            if code:
                last = k
                break
            if k == n:
                break
            x_meas = cycle.observe(k, t, x)
            measured[k] = x_meas
            u = np.array(compute(t, x_meas, r), dtype=float)
            cycle.act(k, t, u, applied=us[k])
            cycle.thrust(out=thrust[k])
            if m:
                active[k] = active_now(t, m)
            for name, value in signals_now(t).items():
                arr = sig_arrays.get(name)
                if arr is None:
                    arr = sig_arrays[name] = np.zeros((n + 1, np.size(value)))
                arr[k] = value
            if costs is not None:
                costs[k] = sig_arrays["J"][k]
            if on_step is not None:
                on_step(k, t, x, r[:4], us[k], ctrl)
            plant.state(out=x)
        sig_arrays.pop("J", None)
        return last, code, xs, us, thrust, measured, active, costs, sig_arrays

    def _step_module(self, form: CompiledStep | None = None):
        """The generated step module for this rollout's kernels (see :mod:`quadsim.loop.stepgen`)."""
        from quadsim.loop.stepgen import build_step

        form = form or self.controller.compiled()
        stepped = self._stepped()
        paths = {h: [c.kernel().path for c in stepped if c.hook == h]
                 for h in ("environment", "sensing", "command", "actuator")}
        return build_step(form.command, form.record, paths["sensing"], paths["command"],
                          paths["environment"], paths["actuator"])

    def compiled_flight(self, n: int, t_arr: np.ndarray, refs: np.ndarray) -> CompiledFlight:
        """The compiled step of this flight and its arguments, with the flight buffer filled for
        n steps at times t_arr and the reference table refs (after :meth:`_begin`)."""
        plant, ctrl = self.plant, self.controller
        form = ctrl.compiled()
        module = self._step_module(form)
        model, data = plant.model, plant.data
        qpos, qvel, ctrl_view, ctrlrange = plant.loop_views()
        a0, a1 = self.vehicle.actuator_ids[0], self.vehicle.actuator_ids[-1] + 1
        force, gear = data.actuator_force[a0:a1], model.actuator_gear[a0:a1]
        warn = plant.warning_numbers
        b, c = form.b, form.c
        stepped = self._stepped()
        hooks = {comp.hook for comp in stepped}
        views = []
        if "environment" in hooks:
            views.append(model.opt.wind)
        if "sensing" in hooks:
            views.append(data.sensordata)
        if "actuator" in hooks:
            views.append(plant.free_joint_views()[1])
        order = ("environment", "sensing", "command", "actuator")
        params = tuple(views) + tuple(comp.kernel().params for h in order for comp in stepped if comp.hook == h)
        flight = flight_buffer(n, form.record_width, len(warn), refs.shape[1])
        f, fv = flight.buf, flight.views
        fv["t"][:] = t_arr
        fv["ref"][:] = refs
        fv["x"][:] = np.nan
        fv["ctrlrange"][:] = ctrlrange
        fv["warnings_at_reset"][:] = plant.warnings_at_reset
        fv["gear_z"][:] = gear[:, 2]
        return CompiledFlight(module, (qpos, qvel, warn, ctrl_view, f, b, c, force, *params), fv, gear, ctrlrange)

    def compiled_flown(self, cf: CompiledFlight, k: int, code: int) -> tuple:
        """What :meth:`_fly_compiled` returns, for a compiled flight that stopped at step k with
        divergence code ``code``."""
        fv = cf.fv
        xs, us, thrust, measured = fv["x"], fv["u"], fv["thrust"], fv["measured"]
        measured[k:] = np.nan  # rows not controlled (the last observed one, and any after a loss)
        active, costs, signals = self.controller.decode_record(fv["record"])
        if k == 0:
            signals = {}
        return k, code, xs, us, thrust, measured, active, costs, signals

    def _fly_compiled(self, n, t_arr, refs, on_step, fused: bool = False):
        """The compiled loop (see the module docstring): fused (``fly`` runs each stretch between
        events) or one compiled call per step; returns as :meth:`_fly_generic`."""
        plant, ctrl = self.plant, self.controller
        cf = self.compiled_flight(n, t_arr, refs)
        step, args, fv, gear, ctrlrange = cf.module.step, cf.args, cf.fv, cf.gear, cf.ctrlrange
        model, data, substeps = plant.model, plant.data, self.substeps
        fv_gear = fv["gear_z"]
        mj_step = mujoco.mj_step
        contacts = plant.vehicle_contacts
        if fused:
            from quadsim.loop.native import flight_ncon

            ncon_now = flight_ncon(data)  # None: this data's ncon did not read right; per step then
            if ncon_now is not None:
                return self.compiled_flown(cf, *self._fly_fused(cf, n, t_arr, ncon_now))
        next_event = self._next_event(-1, t_arr)
        code, k = 0, 0
        for k in range(n):
            if k == next_event:
                code = self._event_step(cf, k, t_arr)
                if code:
                    break
                next_event = self._next_event(k, t_arr)
            else:
                code = step(k, BOTH, contacts(), *args)
                if code:
                    break
            mj_step(model, data, substeps)
            if on_step is not None:
                on_step(k, t_arr[k], fv["x"][k], fv["ref"][k, :4], fv["u"][k], ctrl)
                fv["ctrlrange"][:] = ctrlrange  # in case the observer edited the model
                fv_gear[:] = gear[:, 2]
        else:
            k = n
            code = step(n, OBSERVE, contacts(), *args)
        return self.compiled_flown(cf, k, code)

    def _fly_fused(self, cf: CompiledFlight, n: int, t_arr: np.ndarray, ncon_now: np.ndarray) -> tuple[int, int]:
        """The fused loop: ``fly`` runs every stretch of steps up to the next event whole; Python
        takes the event steps, a step that starts with a contact in the scene (the vehicle's
        contacts counted as on the per-step loop) and the last observation. Returns (k, code):
        the step the flight stopped at and its divergence code."""
        fly, args, substeps = cf.module.fly, cf.args, self.substeps
        m, d = self.plant.model._address, self.plant.data._address
        next_event = self._next_event(-1, t_arr)
        k = 0
        while True:
            # At most FUSED_CHUNK steps a call: Python sees Ctrl-C (and other signals) between calls.
            stop = min(next_event, n, k + FUSED_CHUNK)
            code = 0
            if k < stop:
                k, code = fly(k, stop, substeps, m, d, ncon_now, *args)
            k, ended, next_event = self._after_fly(cf, k, code, n, t_arr, next_event)
            if ended is not None:
                return k, ended

    def _after_fly(self, cf: CompiledFlight, k: int, code: int, n: int, t_arr: np.ndarray,
                   next_event: int) -> tuple[int, int | None, int]:
        """What follows a return of the fused ``fly`` at step k with ``code`` (0 if it was not
        called), for this loop and :mod:`quadsim.batch`'s compiled group: a step that starts with
        a contact somewhere (the vehicle's contacts counted as on the per-step loop), a loss, the
        last observation, the end of a chunk or an event step. Returns (k, ended, next_event): the
        step to go on from (or where the flight ended), the divergence code if it ended there
        (None while it flies on) and the next event step."""
        plant = self.plant
        step, args = cf.module.step, cf.args
        if code == CONTACTS:  # step k starts with a contact somewhere: counted here
            code = step(k, BOTH, plant.vehicle_contacts(), *args)
            if code:
                return k, code, next_event
            mujoco.mj_step(plant.model, plant.data, self.substeps)
            return k + 1, None, next_event
        if code:
            return k, code, next_event
        if k == n:
            return n, step(n, OBSERVE, plant.vehicle_contacts(), *args), next_event
        if k < next_event:
            return k, None, next_event  # the end of a chunk, not an event
        code = self._event_step(cf, k, t_arr)
        if code:
            return k, code, next_event
        next_event = self._next_event(k, t_arr)
        mujoco.mj_step(plant.model, plant.data, self.substeps)
        return k + 1, None, next_event

    def _event_step(self, cf: CompiledFlight, k: int, t_arr: np.ndarray) -> int:
        """Step k of a compiled flight when a component's event is due at it (both loops): observe,
        let the components act (faults edit the model), then control. Returns the divergence code
        of the observation (the step is not controlled if it is nonzero)."""
        step, args = cf.module.step, cf.args
        code = step(k, OBSERVE, self.plant.vehicle_contacts(), *args)
        if code:
            return code
        self._events(t_arr[k])
        cf.fv["gear_z"][:] = cf.gear[:, 2]  # faults edit the gears at events only
        step(k, CONTROL, 0, *args)
        return 0

    def hover_feasibility_now(self, last_command: np.ndarray) -> HoverFeasibility:
        """Hover feasibility of the plant as the faults have left it."""
        v = self.vehicle
        params = read_params(v.model, v.body_id, v.actuator_ids, v.site_ids, v.rotor_direction)
        fixed = {i: float(last_command[i]) for i in self.schedule.stuck_commands}
        return hover_feasibility(params, fixed=fixed)


def _recorder(component: Component) -> OnStep:
    """A recorder component's ``record`` as the loop calls it: a plugin's exception is one line
    naming it (:mod:`quadsim.loop.usercode`)."""
    if not usercode.is_user_code(component):
        return component.record

    def record(k, t, x, r, u, controller):
        try:
            component.record(k, t, x, r, u, controller)
        except BaseException as exc:
            usercode.raised(component, "record", t, exc)
            raise

    return record


def divergence_code(x: np.ndarray, r: np.ndarray, warnings_now: np.ndarray, warnings_at_reset: np.ndarray,
                    vehicle_contacts: int) -> int:
    """The loop's test of a lost flight, for code that steps a plant itself (the RL environment):
    0 if the flight goes on, else the index of its reason in :data:`DIVERGENCE_REASONS`. x is the
    paper-frame state (12,), r the reference (4,), the warnings MjData.warning.number now and at
    reset, vehicle_contacts the number of contacts involving the vehicle."""
    from quadsim.loop.stepgen import divergence_code as compiled_divergence

    return int(compiled_divergence()(
        np.asarray(x, dtype=float), np.asarray(r, dtype=float), warnings_now, warnings_at_reset, vehicle_contacts))


def run_scenario(scenario: Scenario, **controller_options) -> RolloutResult:
    """Build and fly one scenario."""
    return Rollout(scenario, **controller_options).run()
