"""The vehicle as a dm_control reinforcement-learning environment, with the same faults.

::

    from quadsim.rl.env import make_env

    env = make_env(faults=["invert:rotor=1,factor=0.5@2"], time_limit=10.0, random=0)
    timestep = env.reset()                       # StepType.FIRST
    while not timestep.last():
        u = policy(timestep.observation)         # (4,) rotor commands [V^2]
        timestep = env.step(u)

The physics is a :class:`dm_control.mujoco.Physics` wrapping the very ``MjModel`` that
:func:`quadsim.vehicle.model.load_vehicle` compiles (no second copy of the XML), so the
:class:`~faults.FaultSchedule` edits what the agent flies.

**Plant components.** ``plant``, ``plant_params``, ``sensors``, ``sensor_params`` and ``seed``
are the :class:`~quadsim.scenario.Scenario` keys of the same names, and the components they ask
for are built by the loop's own builder (:func:`quadsim.loop.components.scenario_components`): the
motor lag, command delay and rotor inertia (:mod:`quadsim.plant.actuators`), the air (:mod:`quadsim.plant.air`:
body and rotor drag, the ``wind``/``gust`` faults' air velocity) and the sensors and estimator
(:mod:`quadsim.sensing.sensors`). The environment runs the flight loop's step cycle
(:class:`quadsim.loop.cycle.Cycle`, the one ``quadsim run`` uses) at the physics rate, with the
agent's action in the controller slot, held over the agent period (:class:`PlantSteps`): every
physics step, events (the fault schedule's included), environment, sensing, command, actuator,
one ``mujoco.mj_step``; MuJoCo clamps the commands to the actuators' ``ctrlrange``. A fault
that starts between two agent steps acts from the next physics step, as in ``quadsim run``.
The agent's ``state`` is what a controller would measure (the estimate with ``sensors`` other
than ``ideal``, which also adds a ``true_state`` observation); reward and termination stay on
the truth.

Observations (float64): ``state`` (12,) the paper-frame state
``x = [U V W P Q R X Y Z phi theta psi]`` (body FRD velocity [m/s] and rates [rad/s], NED
position [m], ZYX Euler angles [rad]) as measured; ``reference`` (4,) ``[X Y Z psi]`` (NED [m],
[rad]): the initial hover pose held, or the paper's climb if ``climb`` is given; with
``sensors`` other than ``ideal``, ``true_state`` (12,), the plant's state in the same frame.
Actions: rotor commands u (4,) [V^2] in rotor order 1-4, bounds from the ctrlrange
(``[-u_max, u_max]`` bidirectional, ``[0, u_max]`` unidirectional). An action that is not 4
finite real numbers (another shape, strings, None, NaN, inf) is a ValueError naming what is
expected, raised by ``env.step`` before the physics moves (:func:`checked_action`).
Reward: ``-||p - r||`` [m], the true position error. An episode ends at ``time_limit`` (discount
1) or when the flight is lost by the loop's own test on the true state
(:func:`quadsim.loop.rollout.divergence_code`: non-finite state, MuJoCo instability warning, position
error > 10 m, tilt > 90 deg, the vehicle touching something), with discount 0. The fault
schedule is the loop's: model and environment faults (wind included) edit the physics, command
faults filter the action, and sensing faults act on the observed ``state``.
Randomness: the initial position is offset uniformly in ``[-initial_offset, initial_offset]``
per NED axis from the ``random`` generator (seed or ``numpy.random.RandomState``), as in
dm_control's suite. The plant components draw from their own generator (sensor noise, gusts):
episode 0 from ``numpy.random.default_rng(seed)``, the loop's generator for ``quadsim run
--seed``, episode e >= 1 from ``default_rng(SeedSequence(seed, spawn_key=(e,)))``. The same
``random`` and ``seed`` give the same episodes.
"""

from __future__ import annotations

import collections
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco.wrapper import MjModel
from dm_control.rl import control
from dm_env import specs

from quadsim import mujoco_log

from quadsim.faults import FaultSchedule, parse_fault
from quadsim import frames, references
from quadsim.loop.components import scenario_components
from quadsim.loop.cycle import Cycle
from quadsim.errors import ConfigError, as_float
from quadsim.loop.hooks import HOOKS, Component, FlightContext
from quadsim.loop.kernels import POSITION_LIMIT
from quadsim.plant.physics import vehicle_contacts, vehicle_geom_mask
from quadsim.loop.result import climb_reference
from quadsim.scenario import Scenario
from quadsim.vehicle.model import Vehicle, load_vehicle

mujoco_log.install()  # dm_control's import set its own MuJoCo warning handler: quadsim's again


class QuadrotorPhysics(dm_mujoco.Physics):
    """dm_control Physics of one quadsim vehicle, with paper-frame read-outs.

    Build with :meth:`from_vehicle`; the Physics shares the vehicle's ``MjModel``. With
    :attr:`plant_steps` set (the task does it when the scenario has plant components),
    :meth:`step` runs the loop's cycle of hooks at every physics step instead of dm_control's
    plain step.
    """

    vehicle: Vehicle
    #: The plant components stepped at every physics step, or None (MuJoCo's step alone).
    plant_steps: PlantSteps | None = None  # set by the task at each episode's start

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle) -> QuadrotorPhysics:
        physics = cls.from_model(MjModel(vehicle.model))
        physics.vehicle = vehicle
        return physics

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps (dm_control's Environment calls this once per agent
        step with its ``n_sub_steps``).

        Without :attr:`plant_steps`, dm_control's own step (``mj_step`` n times, then
        ``mj_step1`` to bring position-dependent fields up to date). With it, n times the loop's
        cycle (:meth:`PlantSteps.step`), each ending in one ``mujoco.mj_step`` and no ``mj_step1``:
        as in ``quadsim run``, ``data.sensordata`` then holds the readings MuJoCo computed at the
        start of the last physics step, which is what the IMU model expects. MuJoCo warnings raise
        dm_control's PhysicsError either way."""
        steps = self.plant_steps
        if steps is None:
            super().step(nstep)
            return
        with self.check_invalid_state():
            steps.step_many(self, nstep)

    def paper_state(self) -> np.ndarray:
        """(12,) state x in the paper frame (see :mod:`quadsim.frames`)."""
        q, v = self.vehicle.qpos_adr, self.vehicle.qvel_adr
        return frames.mujoco_to_paper(self.data.qpos[q : q + 7], self.data.qvel[v : v + 6])

    def set_rotor_commands(self, u: np.ndarray) -> None:
        """Write rotor commands (4,) [V^2] to the rotor actuators (rotor order 1-4)."""
        self.data.ctrl[self.vehicle.actuator_ids] = u

    def rotor_commands(self) -> np.ndarray:
        """(4,) the rotor controls as MuJoCo applies them (clamped to the ctrlrange) [V^2]: the
        commands, or with a motor model the motor's output s|s| of the last physics step."""
        acts = self.vehicle.actuator_ids
        rng = self.model.actuator_ctrlrange[acts]
        return np.clip(self.data.ctrl[acts], rng[:, 0], rng[:, 1])

    def rotor_thrusts(self) -> np.ndarray:
        """(4,) rotor thrusts [N] MuJoCo applied over the last physics step: gear x actuator
        force, after gear faults and the motor (the loop's ``thrust`` record, ``f1..f4``)."""
        acts = self.vehicle.actuator_ids
        return self.model.actuator_gear[acts, 2] * self.data.actuator_force[acts]

    def hover_keyframe(self) -> int | None:
        key = mujoco.mj_name2id(self.model.ptr, mujoco.mjtObj.mjOBJ_KEY, "hover")
        return key if key >= 0 else None


class PlantSteps:
    """A flight's components run at every physics step as :mod:`quadsim.loop.rollout`'s generic loop runs
    them, with the control period equal to the physics step h and the agent's action in place of
    the controller's output (held until the next action).

    Physics step k, at t_k = k h, is two halves:

    * :meth:`observe`: every component whose event is due at t_k acts (hook order: the fault
      schedule before the actuator components, which re-assert their air after it), environment
      components write the air's velocity, and the sensing components turn the true state x_k
      into the measurement (the estimate, with sensors);
    * :meth:`step`: command components filter the held action (the delay line, then stuck
      rotors), the result goes to MuJoCo's controls, actuator components edit those controls
      and the free joint's applied forces (motor, rotor inertia, rotor drag), one ``mj_step``.

    The task runs the observe half of the step an agent action ends on when it ends
    (``after_step``), so the agent's observation is the measurement at that time; the next
    :meth:`step` does not run it again. Each component's own Python method is called (which
    calls its compiled kernel), so the values are the loop's.

    Args:
        components: the flight's components (any order; sorted into hook order, stable).
        vehicle: the flown vehicle (actuator ids, free joint addresses).
        h: the physics step [s].
    """

    def __init__(self, components: Sequence[Component], vehicle: Vehicle, h: float):
        self.components: list[Component] = sorted(components, key=lambda c: HOOKS.index(c.hook))
        self._vehicle = vehicle
        self.h = float(h)
        #: Index of the physics step the plant is at (its state is x_k).
        self.k = 0
        self._observed = -1
        self._measured = np.zeros(12)
        self._action = np.zeros(len(vehicle.actuator_ids))
        self._cycle: Cycle | None = None
        #: The compiled lockstep's arrays of this episode (:meth:`lockstep_slot`), or None: built
        #: again after any observe half run in Python (an event may replace a kernel's buffer).
        self._slot = None
        self._next_change = math.inf  # the components' next change, while the slot holds

    def reset(self, physics: QuadrotorPhysics, rng: np.random.Generator) -> None:
        """Prepare for an episode from the physics' present state (the loop's reset): derived
        quantities computed with the rotors on (``mj_forward``), every component bound and reset
        with this episode's generator, the held command the reset's controls (the hover trim)."""
        model, data = physics.model.ptr, physics.data.ptr
        mujoco.mj_forward(model, data)
        self._cycle = Cycle(self.components, model, data, self._vehicle, substeps=1)
        self._cycle.reset(FlightContext(model, data, self._vehicle, self.h, self.h, rng))
        self.k, self._observed = 0, -1
        self._slot = None
        self._action[:] = data.ctrl[self._vehicle.actuator_ids]

    def hold(self, action: np.ndarray) -> None:
        """The agent's rotor commands (4,) [V^2], held from the next physics step on."""
        self._action[:] = np.asarray(action, dtype=float)

    def observe(self, physics: QuadrotorPhysics) -> np.ndarray:
        """The first half of physics step k (once per k): :meth:`Cycle.observe` (events,
        environment, sensing). Returns the measured state (12,) (paper frame) at t_k; an internal
        array, copy what you keep."""
        if self._observed == self.k:
            return self._measured
        k = self.k
        self._slot = None  # events may act here (and replace a kernel's buffer)
        self._measured = np.array(self._cycle.observe(k, k * self.h, physics.paper_state()), dtype=float)
        self._observed = k
        return self._measured

    def lockstep_slot(self, n: int):
        """The arrays with which compiled code can take the next n physics steps as :meth:`step_many`
        would (:mod:`quadsim.loop.lockstep`: a :class:`~quadsim.loop.lockstep.Slot`), or None
        when it cannot: step k's observe half not yet run, an event due at one of the steps
        k + 1 .. k + n (events run in Python), a component that needs Python at every step,
        arrays that are not plain float64 vectors, rotor actuators not four contiguous ones,
        or MuJoCo's step not callable from compiled code here
        (:func:`quadsim.loop.native.fused_unavailable`)."""
        cycle = self._cycle
        if cycle is None or self._observed != self.k:
            return None
        if self._slot is None:
            # Built after the observe half that ran the last events: the components' next
            # change is then fixed until the next events run (in Python, which drops the slot),
            # as the loop's fused path takes it from one event to the next.
            self._slot = self._build_slot()
            self._next_change = cycle.next_change()
        if not self._slot or (self.k + n) * self.h >= self._next_change:
            return None
        return self._slot

    def _build_slot(self):
        """The episode's :class:`~quadsim.loop.lockstep.Slot`, or False if there is none."""
        from quadsim.loop import lockstep
        from quadsim.loop.native import fused_unavailable

        cycle, vehicle = self._cycle, self._vehicle
        acts = np.asarray(vehicle.actuator_ids)
        if fused_unavailable() is not None or any(c.per_step_python() for c in cycle.components) \
                or len(acts) != 4 or not np.array_equal(acts, np.arange(acts[0], acts[0] + 4)):
            return False
        model, data = cycle.model, cycle.data
        q, v = vehicle.qpos_adr, vehicle.qvel_adr
        stepped = cycle.stepped()
        paths = {h: [c.kernel().path for c in stepped if c.hook == h]
                 for h in ("environment", "sensing", "command", "actuator")}
        views = [view for view, hook in ((model.opt.wind, "environment"), (data.sensordata, "sensing"),
                                         (cycle.qfrc, "actuator")) if paths[hook]]
        params = [c.kernel().params for h in ("environment", "sensing", "command", "actuator")
                  for c in stepped if c.hook == h]
        arrays = (data.qpos[q:q + 7], data.qvel[v:v + 6], data.ctrl[acts[0]:acts[0] + 4], self._action,
                  np.zeros(4), np.zeros(12), np.zeros(12), np.zeros(12), *views, *params)
        if not all(lockstep.plain(a) for a in arrays):
            return False
        module = lockstep.build_agent_steps(paths["sensing"], paths["command"], paths["environment"],
                                            paths["actuator"])
        return lockstep.Slot(module, arrays, data.warning.number, model._address, data._address, self.h)

    def advanced(self, n: int) -> None:
        """Compiled code took the next n physics steps and step k + n's observe half with the
        :meth:`lockstep_slot`'s arrays: the counters and the measurement as :meth:`step_many`
        and :meth:`observe` leave them."""
        self.k += n
        self._observed = self.k
        self._measured = self._slot.meas.copy()

    def step(self, physics: QuadrotorPhysics) -> None:
        """Physics step k with the held action (its observe half first, if not yet run):
        :meth:`Cycle.act`."""
        self.observe(physics)
        self._cycle.act(self.k, self.k * self.h, self._action.copy())
        self.k += 1

    def step_many(self, physics: QuadrotorPhysics, n: int) -> None:
        """n physics steps with the held action: n times :meth:`step`, or, when no component
        acts at every physics step (no environment kernel, sensing, command or actuator
        component) and none has an event due at the physics steps k + 1 .. k + n - 1, one
        ``mujoco.mj_step(model, data, n)`` with the held action in the rotor controls. That is
        the same arithmetic: the cycle would only write the same controls before each
        ``mj_step``, and its observe halves would act on nothing (step k's ran already; the
        task runs step k + n's after the step)."""
        cycle = self._cycle
        per_step = cycle.environment or cycle.sensing or cycle.command or cycle.actuator
        if per_step or n < 2 or (self.k + n - 1) * self.h >= cycle.next_change():
            for _ in range(n):
                self.step(physics)
            return
        self.observe(physics)
        data = physics.data.ptr
        data.ctrl[self._vehicle.actuator_ids] = self._action
        mujoco.mj_step(physics.model.ptr, data, n)
        self.k += n


def checked_action(action: Any, ctrlrange: np.ndarray) -> np.ndarray:
    """The agent's action as rotor commands (4,) float64 [V^2]; ValueError (naming the shape, the
    units and the ctrlrange ``ctrlrange`` (4, 2)) unless it is 4 finite real numbers. Values
    outside the ctrlrange are taken: MuJoCo clamps them, as it clamps a controller's."""
    from quadsim.loop.usercode import shown

    lo, hi = ctrlrange[:, 0], ctrlrange[:, 1]
    bounds = (f"[{lo[0]:g}, {hi[0]:g}]" if np.all(lo == lo[0]) and np.all(hi == hi[0])
              else ", ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi)))
    expected = (f"the rotor commands u: 4 finite real numbers [V^2], shape (4,), rotor order 1-4, in the "
                f"ctrlrange {bounds} (MuJoCo clamps to it)")
    try:
        a = np.asarray(action)
    except Exception:  # noqa: BLE001 - an agent's object may refuse to be an array any way it likes
        a = None
    if a is None or a.dtype.kind not in "iuf":
        raise ValueError(f"action must be {expected}; got {shown(action)}")
    if a.shape != (4,):
        raise ValueError(f"action must be {expected}; got shape {a.shape}")
    a = a.astype(float)
    if not np.isfinite(a).all():
        raise ValueError(f"action must be {expected}; got {a.tolist()}")
    return a


def _pairs(key: str, params: Mapping[str, Any] | Sequence[tuple[str, Any]]) -> tuple[tuple[str, Any], ...]:
    """A settings table as the Scenario's sorted (key, value) pairs; ConfigError unless it is a
    mapping, a sequence of (name, value) pairs or None (no settings)."""
    if params is None:  # as the argument's default, (): nothing set
        return ()
    items = params.items() if isinstance(params, Mapping) else params

    def pair(p: Any) -> bool:
        return isinstance(p, (tuple, list)) and len(p) == 2 and isinstance(p[0], str)

    if isinstance(items, str) or not isinstance(items, Iterable) or not all(pair(p) for p in items):
        raise ConfigError(f"{key} must be a mapping of setting names to values, got {params!r}")
    names = [p[0] for p in items]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise ConfigError(f"{key} gives {twice!r} twice")
    return tuple(sorted(((name, value) for name, value in items), key=lambda p: p[0]))


def _faults(faults: Any) -> tuple[str, ...]:
    """The fault specs as a tuple; ConfigError unless a sequence of spec strings (a single
    string would otherwise be read character by character)."""
    if isinstance(faults, str) or not isinstance(faults, Sequence) or not all(isinstance(f, str) for f in faults):
        raise ConfigError(f"faults must be a list of fault spec strings, got {faults!r}")
    return tuple(faults)


def _reference_spec(reference: Any) -> tuple[str, tuple]:
    """The Scenario's (reference, reference_params) of a spec string or None (the climb)."""
    if reference is None:
        return "climb", ()
    if not isinstance(reference, str):
        raise ConfigError(f"reference must be a reference spec KIND[:key=value,...] (e.g. "
                          f"'circle:radius=1,speed=0.5') or None, got {reference!r}")
    return references.parse_reference(reference)


def _number(name: str, value: Any) -> float:
    """``value`` as a float; ConfigError (one line) for a string, a bool or anything else."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    return as_float(value, name)


def _random_state(random: Any) -> np.random.RandomState:
    """dm_control's convention: a RandomState as it is, else a seed (int >= 0) or None."""
    if isinstance(random, np.random.RandomState):
        return random
    if random is not None and (isinstance(random, bool) or not isinstance(random, (int, np.integer))):
        raise ConfigError(f"random must be a seed (an integer >= 0), a numpy RandomState or None, got {random!r}")
    try:
        return np.random.RandomState(None if random is None else int(random))
    except ValueError:
        raise ConfigError(f"random must be a seed in [0, 2^32 - 1], got {random!r}") from None


#: Physics steps of a tracked reference evaluated at once (:meth:`FaultyHover.track_point`).
TRACK_BLOCK = 1024


def start_state(physics: QuadrotorPhysics) -> np.ndarray:
    """(12,) the paper-frame state an episode starts from before its offset: the hover keyframe's
    pose (the model's qpos0 without one), at rest; read from the model, the physics untouched."""
    key = physics.hover_keyframe()
    qpos = physics.model.key_qpos[key] if key is not None else physics.model.qpos0
    q = physics.vehicle.qpos_adr
    return frames.mujoco_to_paper(np.array(qpos[q : q + 7], dtype=float), np.zeros(6))


def check_track(reference: references.Reference, physics: QuadrotorPhysics, time_limit: float) -> None:
    """ConfigError (one line) if the vehicle cannot fly ``reference`` over an episode of
    ``time_limit`` [s], begun at the start pose: the check ``quadsim run --reference`` makes
    (:func:`quadsim.references.reach.check_reachable`, at every physics step of the episode)."""
    from quadsim.references.reach import check_reachable, vehicle_label

    h = float(physics.vehicle.model.opt.timestep)
    x0 = start_state(physics)
    n = int(round(time_limit / h)) + 1
    # In stretches of CHECK_CHUNK steps, so the memory is bounded (all at once, a day-long
    # episode, 8.6e7 steps, would need some 30 GB). Each stretch ends on the next one's first
    # step, so the reference's own check times (peaks between two steps) in [t_0, t_end] are
    # each in one stretch or on a boundary of two; an episode within one stretch is checked as before.
    for start in range(0, n, CHECK_CHUNK):
        times = np.arange(start, min(n, start + CHECK_CHUNK + 1)) * h
        check_reachable(reference, physics.vehicle.params, times, x0[frames.POSITION], float(x0[frames.PSI]),
                        vehicle_label(physics.vehicle))


#: Physics steps per stretch of :func:`check_track` (65.5 s at 1 kHz; a few tens of MB).
CHECK_CHUNK = 1 << 16


class FaultyHover(control.Task):
    """Hold the reference with rotor commands while the fault schedule changes the plant.

    Args:
        faults: fault specs (``KIND[:key=value,...]@START[-END]``), times from episode start [s].
        vehicle: the vehicle whose model the physics steps (faults edit it).
        climb: altitude gain of the reference [m] (the paper's quintic climb), 0 = hover.
        initial_offset: half-width of the uniform initial position offset [m].
        random: seed or ``numpy.random.RandomState`` (dm_control convention).
        plant, plant_params, sensors, sensor_params, seed: the Scenario keys of the plant
            components (see :func:`make_env`); ConfigError for a bad preset, key or value.
        components: the plant components (:attr:`built`) of an earlier task of the same plant and
            sensing settings, reused instead of built again (the built-in builders read neither
            the faults nor the seed; building the estimator solves Riccati equations, tens of
            ms). Each episode resets them, as it resets this task's own.
        reference: a reference spec ``KIND[:key=value,...]`` of :mod:`quadsim.references` (e.g.
            ``"circle:radius=1,speed=0.5"``), begun each episode at the hover pose (before the
            initial offset), as ``quadsim run --reference``; None: the hover pose held, or the
            paper's climb with ``climb`` (today's reference, bit for bit).
    """

    def __init__(self, faults: Sequence[str], vehicle: Vehicle, climb: float = 0.0,
                 initial_offset: float = 0.1, random: int | np.random.RandomState | None = None, *,
                 plant: str | None = None, plant_params: Mapping[str, Any] | Sequence[tuple[str, Any]] = (),
                 sensors: str = "ideal", sensor_params: Mapping[str, Any] | Sequence[tuple[str, Any]] = (),
                 seed: int = 0, components: Sequence[Component] | None = None, reference: str | None = None):
        initial_offset = _number("initial_offset", initial_offset)
        if not math.isfinite(initial_offset) or initial_offset < 0:
            raise ConfigError(f"initial_offset must be a finite distance >= 0 m, got {initial_offset}")
        self.random = _random_state(random)
        self.fault_specs = _faults(faults)
        if isinstance(seed, np.integer):  # numpy's integers are seeds as Python's are
            seed = int(seed)
        self.schedule = FaultSchedule([parse_fault(s) for s in self.fault_specs], vehicle)
        kind, keys = _reference_spec(reference)
        self.scenario = Scenario(
            faults=self.fault_specs, climb=climb, rotor_direction=vehicle.rotor_direction, plant=plant,
            plant_params=_pairs("plant_params", plant_params), sensors=sensors,
            sensor_params=_pairs("sensor_params", sensor_params), seed=seed, reference=kind, reference_params=keys)
        #: The reference kind tracked (:mod:`quadsim.references`), or None: :func:`climb_reference`.
        self.track = None if reference is None else references.of_scenario(self.scenario)
        self._flat_time, self._flat = None, None
        self._h = float(vehicle.model.opt.timestep)
        self.initial_offset = initial_offset
        self._vehicle = vehicle
        self._reference = None
        self._vehicle_geom = vehicle_geom_mask(vehicle.model, vehicle.body_id)
        self._warnings_at_reset = None
        # The loop's builder, with the control period the physics step (the loop at the physics
        # rate): the same components, with the same checks, as `quadsim run` builds.
        h = float(vehicle.model.opt.timestep)
        built = scenario_components(self.scenario, vehicle, h, h) if components is None else list(components)
        #: The plant components the scenario's settings asked for (without the faults).
        self.built: list[Component] = built
        #: The flight's step cycle (the built components, the schedule and its faults), run at
        #: every physics step.
        self.plant_steps = PlantSteps([*built, self.schedule, *self.schedule.components()], vehicle, h)
        #: The flight's components in hook order.
        self.components: list[Component] = self.plant_steps.components
        self._true_state = self.scenario.sensors != "ideal"
        self._episode = 0

    def flight_rng(self, episode: int) -> np.random.Generator:
        """The plant components' generator of episode ``episode`` (0-based): the loop's
        ``default_rng(seed)`` first, then independent children of the same seed."""
        return np.random.default_rng(np.random.SeedSequence(self.scenario.seed,
                                                            spawn_key=(episode,) if episode else ()))

    def initialize_episode(self, physics: QuadrotorPhysics) -> None:
        self.schedule.reset()  # pristine model: the previous episode's faults are gone
        key = physics.hover_keyframe()
        physics.reset(key)
        x0 = physics.paper_state().copy()
        if self.track is None:
            self._reference = climb_reference(self.scenario, x0)
        else:  # begun where the hover pose is, as the loop begins it at the vehicle's start
            self.track.begin(x0[frames.POSITION], float(x0[frames.PSI]))
            self._flat_time, self._flat = None, None
            self._reference = self._track_row
        offset_ned = self.random.uniform(-self.initial_offset, self.initial_offset, size=3)
        q = self._vehicle.qpos_adr
        physics.data.qpos[q : q + 3] += frames.T_FLIP @ offset_ned  # NED -> MuJoCo z-up world
        self._warnings_at_reset = physics.data.warning.number.copy()
        physics.plant_steps = self.plant_steps
        self.plant_steps.reset(physics, self.flight_rng(self._episode))
        self.plant_steps.observe(physics)  # step 0's events and measurement, on the actuated reset
        self._episode += 1

    def before_step(self, action: np.ndarray, physics: QuadrotorPhysics) -> None:
        rng = physics.model.actuator_ctrlrange[self._vehicle.actuator_ids]
        # Checked before anything moves: a bad action is a ValueError naming what is expected.
        self.plant_steps.hold(checked_action(action, rng))  # the cycle runs in physics.step

    def after_step(self, physics: QuadrotorPhysics) -> None:
        self.plant_steps.observe(physics)

    def reference(self, physics: QuadrotorPhysics) -> np.ndarray:
        """(4,) reference [X Y Z psi] at the physics time (NED [m], [rad])."""
        return self._reference(physics.data.time).copy()

    def track_point(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The tracked reference at the physics step k = round(t / h) nearest t [s], at
        t_k = k h (the time the cycle gives step k): ``[X Y Z psi]`` (4,) (NED [m], [rad]) and the
        velocity (3,) (NED [m/s]); only with a ``reference``. Evaluated for :data:`TRACK_BLOCK`
        physics steps at once (one vectorised call of the kind's ``at``, instead of one per
        agent step); internal arrays, copy what you keep."""
        k = int(round(float(t) / self._h))
        block = k // TRACK_BLOCK
        if self._flat_time != block:
            f = self.track.at(np.arange(block * TRACK_BLOCK, (block + 1) * TRACK_BLOCK) * self._h)
            self._flat, self._flat_time = (f.table(), f.velocity), block
        j = k - block * TRACK_BLOCK
        return self._flat[0][j], self._flat[1][j]

    def _track_row(self, t: float) -> np.ndarray:
        return self.track_point(t)[0]

    def get_observation(self, physics: QuadrotorPhysics) -> collections.OrderedDict:
        x = self.plant_steps.observe(physics).copy()  # sensing faults are among its components
        obs = collections.OrderedDict(state=x, reference=self.reference(physics))
        if self._true_state:
            obs["true_state"] = physics.paper_state().copy()
        return obs

    def observation_spec(self, physics: QuadrotorPhysics) -> collections.OrderedDict:
        out = collections.OrderedDict(state=specs.Array((12,), np.float64, name="state"),
                                      reference=specs.Array((4,), np.float64, name="reference"))
        if self._true_state:
            out["true_state"] = specs.Array((12,), np.float64, name="true_state")
        return out

    def action_spec(self, physics: QuadrotorPhysics) -> specs.BoundedArray:
        rng = physics.model.actuator_ctrlrange[self._vehicle.actuator_ids]
        return specs.BoundedArray((4,), np.float64, minimum=rng[:, 0].copy(), maximum=rng[:, 1].copy(),
                                  name="rotor_commands")

    def position_error(self, physics: QuadrotorPhysics) -> float:
        """||p - r|| [m]."""
        x = physics.paper_state()
        return float(np.linalg.norm(x[frames.POSITION] - self.reference(physics)[0:3]))

    def get_reward(self, physics: QuadrotorPhysics) -> float:
        err = self.position_error(physics)
        return -err if math.isfinite(err) else -POSITION_LIMIT

    def get_termination(self, physics: QuadrotorPhysics) -> float | None:
        from quadsim.loop.rollout import divergence_code

        d = physics.data
        code = divergence_code(physics.paper_state(), self.reference(physics), d.warning.number,
                               self._warnings_at_reset, vehicle_contacts(d, self._vehicle_geom))
        return 0.0 if code else None


def make_env(faults: Sequence[str] = (), rotor_direction: str = "bidirectional", time_limit: float = 10.0,
             control_timestep: float = 0.01, climb: float = 0.0, initial_offset: float = 0.1,
             model: str | None = None, random: int | np.random.RandomState | None = None, *,
             plant: str | None = None, plant_params: Mapping[str, Any] | Sequence[tuple[str, Any]] = (),
             sensors: str = "ideal", sensor_params: Mapping[str, Any] | Sequence[tuple[str, Any]] = (),
             seed: int = 0, reference: str | None = None) -> control.Environment:
    """A dm_control Environment of the quadsim vehicle with a fault schedule and plant components.

    Args:
        faults: fault specs, e.g. ``["invert:rotor=1,factor=0.5@2"]`` (SpecError if malformed).
        rotor_direction: "bidirectional" or "unidirectional" (sets the action bounds).
        time_limit: episode length [s].
        control_timestep: agent period [s], a whole number of physics steps (0.001 s).
        climb: altitude gain of the reference [m] (0 = hold the hover pose).
        initial_offset: half-width of the random initial position offset [m].
        model: MJCF file (default the Draganfly X-pro).
        random: seed or RandomState of the episode randomness (initial offset).
        plant: plant preset, "paper" (the ideal actuator) or "realistic" (motor lag, delay, rotor
            inertia), or None: the model file's own numerics (the X-pro has none).
        plant_params: ``[plant]`` table: motor_tau, motor_tau_up, motor_tau_down, delay [s],
            rotor_inertia [kg m^2], rotor_speed_constant [rad/s per V]; the air's density
            [kg/m^3] and rotor_drag [N per m/s] (a mapping or (key, value) pairs).
        sensors: sensing preset, "ideal" (the true state), "mocap" or "gnss".
        sensor_params: ``[sensors]`` table overrides (keys of :data:`quadsim.sensing.sensors.KEYS`).
        seed: seed of the plant components' generator (sensor noise, gusts), an int >= 0.
        reference: a reference spec of :mod:`quadsim.references` to track instead of the hover
            pose or the climb, e.g. ``"circle:radius=1,speed=0.5"`` (:class:`FaultyHover`).

    Raises:
        ConfigError: one line, for a bad time limit, agent period, preset, key or value.
    """
    from quadsim.scenario import MAX_CLIMB, MAX_DURATION

    time_limit = _number("time_limit", time_limit)
    control_timestep = _number("control_timestep", control_timestep)
    if not math.isfinite(time_limit) or time_limit <= 0:
        raise ConfigError(f"time_limit must be a positive number of seconds, got {time_limit}")
    if time_limit > MAX_DURATION:  # the same bound as a flight's duration, and why: quadsim.scenario
        raise ConfigError(f"time_limit must be <= {MAX_DURATION:g} s (a day; a multirotor's battery lasts under "
                          f"an hour), got {time_limit:g}")
    if not math.isfinite(control_timestep) or not 0 < control_timestep <= time_limit:
        raise ConfigError(f"control_timestep must be a number of seconds in (0, time_limit = {time_limit:g}], "
                          f"got {control_timestep:g}")
    for name, value, limit, why in (("climb", climb, MAX_CLIMB, "above any multirotor's ceiling"),
                                    ("initial_offset", initial_offset, 1e3, "an episode starts within an arena")):
        value = _number(name, value)
        if not math.isfinite(value) or abs(value) > limit:
            raise ConfigError(f"{name} must be a finite number within +-{limit:g} m ({why}), got {value:g}")
    if model is not None and not isinstance(model, (str, os.PathLike)):
        raise ConfigError(f"model must be the path of an MJCF file or None, got {model!r}")
    vehicle = load_vehicle(model, rotor_direction)
    physics = QuadrotorPhysics.from_vehicle(vehicle)
    task = FaultyHover(faults, vehicle, climb=climb, initial_offset=initial_offset, random=random,
                       plant=plant, plant_params=plant_params, sensors=sensors, sensor_params=sensor_params,
                       seed=seed, reference=reference)
    if task.track is not None:  # a reference the vehicle cannot fly: refused now, as quadsim run does
        check_track(task.track, physics, time_limit)
    try:
        return control.Environment(physics, task, time_limit=time_limit, control_timestep=control_timestep)
    except ValueError as exc:
        raise ConfigError(f"control_timestep: {exc}") from None
