"""The vehicle as Gymnasium environments, over the same step cycle as ``quadsim run``.

::

    import gymnasium
    import quadsim  # registers quadsim/Hover-v0 and quadsim/FaultRecovery-v0

    env = gymnasium.make("quadsim/FaultRecovery-v0")
    obs, info = env.reset(seed=1)               # info["faults"]: this episode's fault specs
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))

    envs = gymnasium.make_vec("quadsim/Hover-v0", num_envs=8, vectorization_mode="vector_entry_point")

:class:`QuadsimEnv` is a thin Gymnasium face on the dm_control environment's task and physics
(:mod:`quadsim.rl.env`: :class:`~quadsim.rl.env.FaultyHover`, :class:`~quadsim.rl.env.QuadrotorPhysics`,
:class:`~quadsim.rl.env.PlantSteps`), so every physics step is the loop's
:class:`quadsim.loop.cycle.Cycle` with the agent's action in the controller slot, held over the
agent period: the same faults, plant components and sensors as ``quadsim run`` and
:func:`quadsim.rl.env.make_env` (whose arguments it takes, and checks the same way).

**Spaces.** Observation: Box (16,) float64, ``[state (12,), reference (4,)]``: ``state`` is the
paper-frame state ``x = [U V W P Q R X Y Z phi theta psi]`` as measured (body FRD velocity [m/s]
and rates [rad/s], NED position [m], ZYX Euler angles [rad]; the estimate with ``sensors`` other
than ``ideal``, whose true state is ``info["true_state"]``), ``reference`` is ``[X Y Z psi]``
(NED [m], [rad]). Action: Box (4,) float64, the rotor commands u [V^2] in rotor order 1-4 within
the actuators' ctrlrange (``[-u_max, u_max]`` bidirectional, ``[0, u_max]`` unidirectional);
MuJoCo clamps a value outside it; an action that is not 4 finite numbers is a ValueError before
the physics moves. One step is :attr:`QuadsimEnv.physics_steps_per_step` physics steps
(``control_timestep`` / 0.001 s).

**Reward, ends.** Reward ``-||p - r||`` [m], the true position error after the step.
``terminated`` when the loop's divergence test fails on the true state
(:func:`quadsim.loop.rollout.divergence_code`: non-finite state, a MuJoCo instability warning,
position error > 10 m, tilt > 90 deg, the vehicle touching something); ``truncated`` at
``time_limit``.

**Randomness, per episode, from ``reset(seed=...)``** (Gymnasium's ``np_random``; the same seed
gives the same episode): with ``onset=(lo, hi)``, a fault onset t0 drawn uniformly from
``[lo, hi]`` and rounded to the physics step (0.001 s); every fault is shifted by the same
amount so that the earliest starts at t0 (relative timing and durations kept; the episode's
specs are ``info["faults"]``); then the initial position offset, uniform in
``[-initial_offset, initial_offset]`` per NED axis; then the plant components' seed (sensor
noise, gusts; ``info["seed"]``: the episode's sensing is that of ``quadsim run --seed SEED``).
Opt-in, after those draws (so that without them every episode is as before, bit for bit):
``fault_distribution``, ``plant_distribution`` and ``vehicle_distribution``
(:mod:`quadsim.rl.randomize`: a rotor fault, ``[plant]`` motor and delay settings, mass and
centre-of-mass edits), reported in ``info["faults"]`` and ``info["plant_params"]``.

Registered ids (:mod:`quadsim.rl.gym_ids`, by ``import quadsim`` when gymnasium is installed):
``quadsim/Track-v0`` (:mod:`quadsim.rl.track`: follow a reference path), ``quadsim/Hover-v0``
(:func:`make_hover`: hold the hover pose, no fault) and
``quadsim/FaultRecovery-v0`` (:func:`make_fault_recovery`: :data:`FAULT_RECOVERY_FAULTS` with
the onset drawn from :data:`FAULT_RECOVERY_ONSET`), each with a ``vector_entry_point``
(:class:`quadsim.rl.vector.QuadsimVectorEnv`, a ``gymnasium.vector.VectorEnv`` of N of them,
with Gymnasium's next-step autoreset). Keyword arguments of ``gymnasium.make`` go to
:class:`QuadsimEnv`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from dm_control.rl.control import PhysicsError, compute_n_steps
from gymnasium import spaces

from quadsim import frames
from quadsim.errors import ConfigError
from quadsim.faults import parse_fault
from quadsim.plant.settings import KEYS as PLANT_SETTING_KEYS
from quadsim.loop.kernels import POSITION_LIMIT
from quadsim.plant.physics import vehicle_contacts
from quadsim.rl.env import FaultyHover, _faults, _number, _pairs, make_env
from quadsim.rl.randomize import FaultDistribution, PlantDistribution, VehicleDistribution
from quadsim.rl.vector import QuadsimVectorEnv

#: FaultRecovery-v0's fault: rotor 1 loses half its effectiveness and reverses (the paper's case (b)).
FAULT_RECOVERY_FAULTS = ("invert:rotor=1,factor=0.5@2",)
#: FaultRecovery-v0's onset distribution: uniform on [1, 4] s (of a 10 s episode).
FAULT_RECOVERY_ONSET = (1.0, 4.0)
_SEED_BOUND = 2**31 - 1


def shifted_faults(specs: Sequence[str], onset: float) -> tuple[str, ...]:
    """The fault specs moved in time by one amount so that the earliest starts at ``onset`` [s]
    (relative timing and each fault's end kept)."""
    if not specs:
        return ()
    faults = [parse_fault(s) for s in specs]
    shift = onset - min(f.start for f in faults)
    out = []
    for spec, f in zip(specs, faults, strict=True):
        head = spec.strip().rsplit("@", 1)[0]
        when = _time(f.start + shift) + ("" if f.end is None else f"-{_time(f.end + shift)}")
        out.append(f"{head}@{when}")
    return tuple(out)


#: An episode's default length [s] (``time_limit``).
TIME_LIMIT = 10.0


def _time(t: float) -> str:
    return format(round(t, 9), ".12g")


def _onset(onset: Any, time_limit: float) -> tuple[float, float] | None:
    if onset is None:
        return None
    if isinstance(onset, np.ndarray) and onset.ndim == 1:
        onset = onset.tolist()
    if isinstance(onset, str) or not isinstance(onset, Sequence) or len(onset) != 2:
        raise ConfigError(f"onset must be a pair (lo, hi) of seconds or None, got {onset!r}")
    lo, hi = (_number("onset", v) for v in onset)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi <= time_limit):
        raise ConfigError(f"onset must be (lo, hi) with 0 <= lo <= hi <= time_limit = {time_limit:g} s, "
                          f"got {tuple(onset)!r}")
    return lo, hi


class QuadsimEnv(gymnasium.Env):
    """One vehicle as a ``gymnasium.Env`` (module docstring: spaces, reward, ends, randomness).

    Args:
        faults: fault specs, e.g. ``["invert:rotor=1,factor=0.5@2"]`` (SpecError if malformed).
        onset: ``(lo, hi)`` [s]: draw each episode's fault onset uniformly from it (the faults'
            own start times otherwise).
        rotor_direction, time_limit, control_timestep, climb, initial_offset, model, plant,
        plant_params, sensors, sensor_params: as :func:`quadsim.rl.env.make_env`.
        render_mode: None only (use ``quadsim replay`` on a saved flight to watch one).
        fault_distribution, plant_distribution, vehicle_distribution: per-episode randomisation,
            None (off, the default), True (the defaults) or a mapping
            (:mod:`quadsim.rl.randomize`; ConfigError for a bad one).
    """

    metadata = {"render_modes": []}

    def __init__(self, faults: Sequence[str] = (), onset: Sequence[float] | None = None,
                 rotor_direction: str = "bidirectional", time_limit: float = TIME_LIMIT,
                 control_timestep: float = 0.01, climb: float = 0.0, initial_offset: float = 0.1,
                 model: str | None = None, *, plant: str | None = None,
                 plant_params: Mapping[str, Any] | Sequence[tuple[str, Any]] = (), sensors: str = "ideal",
                 sensor_params: Mapping[str, Any] | Sequence[tuple[str, Any]] = (),
                 render_mode: str | None = None, fault_distribution: Any = None, plant_distribution: Any = None,
                 vehicle_distribution: Any = None):
        if render_mode is not None:
            raise ConfigError(f"render_mode must be None (quadsim's environments do not render), "
                              f"got {render_mode!r}")
        faults = _faults(faults)
        # make_env checks every argument as the dm_control environment does, and builds the
        # physics (the vehicle's MjModel) and the first task on it.
        dm = make_env(faults, rotor_direction, time_limit, control_timestep, climb, initial_offset, model,
                      random=0, plant=plant, plant_params=plant_params, sensors=sensors, sensor_params=sensor_params)
        self._physics = dm.physics
        self._task: FaultyHover = dm.task
        self._settings = dict(climb=climb, initial_offset=initial_offset, plant=plant,
                              plant_params=plant_params, sensors=sensors, sensor_params=sensor_params)
        self.faults = tuple(faults)
        self.onset = _onset(onset, float(time_limit))
        if self.onset is not None and not self.faults:
            raise ConfigError("onset randomises the faults' start; give faults too")
        #: The per-episode randomisation asked for (:mod:`quadsim.rl.randomize`), or None each.
        self.fault_distribution = FaultDistribution.of(fault_distribution, float(time_limit),
                                                       len(self._physics.vehicle.actuator_ids))
        self.plant_distribution = PlantDistribution.of(plant_distribution, self._physics.timestep())
        self.vehicle_distribution = VehicleDistribution.of(vehicle_distribution)
        #: The plant components built from the environment's own settings (an episode with drawn
        #: plant settings replaces their motor and delay).
        self._built = list(self._task.built)
        self.time_limit = float(time_limit)
        self.control_timestep = float(control_timestep)
        #: Physics steps (of the loop's cycle) per environment step.
        self.physics_steps_per_step = int(compute_n_steps(self.control_timestep, self._physics.timestep()))
        self._step_limit = self.time_limit / self.control_timestep
        acts = self._physics.vehicle.actuator_ids
        rng = self._physics.model.actuator_ctrlrange[acts]
        self.action_space = spaces.Box(rng[:, 0].copy(), rng[:, 1].copy(), shape=(4,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(16,), dtype=np.float64)
        key = self._physics.hover_keyframe()
        #: (4,) the rotor commands of the model's hover keyframe [V^2] (the trim each episode
        #: starts from; zeros without the keyframe): a baseline for a scripted policy.
        self.hover_command = (self._physics.model.key_ctrl[key][acts].copy() if key is not None
                              else np.zeros(4))
        self._steps = 0
        self._episode_faults = self.faults
        self._episode_seed = 0
        self._episode_plant: dict[str, float] = {}
        self._needs_reset = True

    # -- the episode -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:  # None and {} are no options; anything else was meant to do something
            keys = sorted(map(str, options)) if isinstance(options, Mapping) else None
            raise ConfigError(f"reset takes no options (got {keys if keys is not None else repr(options)}): "
                              "faults, onset, plant and the distributions are the environment's arguments, "
                              "e.g. gymnasium.make(ID, faults=[...])")
        super().reset(seed=seed)
        rng = self.np_random
        faults = self.faults
        if self.onset is not None:
            lo, hi = self.onset
            h = self._physics.timestep()
            faults = shifted_faults(self.faults, round(float(rng.uniform(lo, hi)) / h) * h)
        offset_seed, plant_seed = (int(s) for s in rng.integers(0, _SEED_BOUND, size=2))
        # Randomisation draws after the draws above, so that without it episodes are unchanged,
        # and with it an episode's onset, offset and noise seed are those of the same seed
        # without it (a fixed environment given the drawn specs flies the same episode).
        settings = dict(self._settings, **self._episode_options(rng))
        h = self._physics.timestep()
        if self.fault_distribution is not None:
            faults = (*faults, *self.fault_distribution.draw(rng, h))
        drawn = {} if self.plant_distribution is None else self.plant_distribution.draw(rng, h)
        if self.vehicle_distribution is not None:
            faults = (*faults, *self.vehicle_distribution.draw(rng))
        components = self._built
        if drawn:  # the episode's [plant] table: the environment's, with the drawn values over it
            drawn = {**dict(_pairs("plant_params", self._settings["plant_params"])), **drawn}
            settings["plant_params"] = drawn
            components = self._drawn_components(settings)
        if faults[:len(self.faults)] != self.faults and any(parse_fault(f).hook == "environment" for f in faults):
            # The air's components read the wind and gust faults' times when built: an episode
            # whose onset moved them builds its own (the task builds them from its scenario).
            components = None
        # The old schedule restores the pristine model before the new one records it as pristine.
        self._task.schedule.reset()
        # A task for this episode's faults and seeds, on the plant components built once (as the
        # dm_control environment keeps one task, and its components, for all its episodes).
        self._task = FaultyHover(faults, self._physics.vehicle, random=offset_seed, seed=plant_seed,
                                 components=components, **settings)
        with self._physics.reset_context():  # as dm_control's Environment.reset
            self._task.initialize_episode(self._physics)
        self._episode_faults, self._episode_seed, self._episode_plant = faults, plant_seed, drawn
        self._steps = 0
        self._needs_reset = False
        return self._observation(), self._info()

    def _episode_options(self, rng: np.random.Generator) -> dict[str, Any]:
        """More of this episode's task arguments, drawn after the seeds (none here; Track-v0
        draws its reference)."""
        return {}

    def _drawn_components(self, settings: dict[str, Any]) -> list:
        """The plant components with this episode's drawn plant settings: the motor and the
        delay built anew by the loop's own builder, the other components (sensors, air) the
        environment's, kept (their estimator is designed once). Motor and delay come first, as
        the builders run (:mod:`quadsim.builtins`); the task sorts them into hook order."""
        from quadsim.loop.components import scenario_components
        from quadsim.plant.actuators import CommandDelay, Motor
        from quadsim.scenario import Scenario

        vehicle, h = self._physics.vehicle, self._physics.timestep()
        scenario = Scenario(rotor_direction=vehicle.rotor_direction, plant=settings["plant"], climb=0.0,
                            plant_params=tuple(sorted((k, v) for k, v in settings["plant_params"].items()
                                                      if k in PLANT_SETTING_KEYS)))
        built = scenario_components(scenario, vehicle, h, h)
        actuators = [c for c in built if isinstance(c, (CommandDelay, Motor))]
        return [*actuators, *(c for c in self._built if not isinstance(c, (CommandDelay, Motor)))]

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step(), after an episode ends and after close()")
        self._on_action(action)
        physics, task = self._physics, self._task
        task.before_step(action, physics)  # ValueError for a bad action, before anything moves
        unstable = False
        try:
            physics.step(self.physics_steps_per_step)
        except PhysicsError:  # a MuJoCo warning (dm_control raises it): the episode is lost
            unstable = True
        return self._stepped(unstable)

    def _on_action(self, action) -> None:
        """What a subclass notes of the agent's action before the step (nothing here; Track-v0
        its effort): called by :meth:`step` and by the vector environment's compiled lockstep
        with the action as given, which the step then checks."""

    def _stepped(self, unstable: bool):
        """What :meth:`step` returns once the physics has advanced (``unstable``: a MuJoCo warning
        was raised meanwhile): also the end of a step the vector environment advanced in
        compiled code (:mod:`quadsim.rl.vector`)."""
        physics, task = self._physics, self._task
        task.after_step(physics)
        self._steps += 1
        reward = self._reward()
        terminated = unstable or task.get_termination(physics) is not None
        truncated = not terminated and self._steps >= self._step_limit
        self._needs_reset = terminated or truncated
        return self._observation(), reward, bool(terminated), bool(truncated), self._info()

    def _stepped_lean(self, unstable: bool, x: np.ndarray):
        """:meth:`_stepped` computed once each: the true state ``x`` (12,) (paper frame, as
        ``physics.paper_state()`` gives it: the vector environment's compiled step computes it
        with the same :func:`quadsim.frames.paper_state`), the reference at the physics time and
        the position error, which :meth:`_reward`, ``get_termination``, :meth:`_observation`
        and :meth:`_info` each compute again; the same functions on the same numbers, so the
        same bytes. Only for an environment that overrides none of them (:meth:`lean`), after
        the vector environment's compiled step."""
        physics, task = self._physics, self._task
        measured = task.plant_steps.observe(physics)  # task.after_step (the measurement at the step's end)
        self._steps += 1
        data = physics.data.ptr
        t = data.time
        ref = task._reference(t).copy()  # noqa: SLF001 - the task's reference function (task.reference)
        # np.linalg.norm of a 1-d float array is sqrt(d.dot(d)): the same dot and a correctly
        # rounded square root, without norm's argument handling (3 of its 4 us here).
        d = x[frames.POSITION] - ref[0:3]
        err = math.sqrt(d.dot(d))
        reward = -err if math.isfinite(err) else -POSITION_LIMIT
        # divergence_code's compiled test on the same arrays (physics._warnings: dm_control's
        # view of data.warning.number)
        code = _divergence()(x, ref, physics._warnings, task._warnings_at_reset,  # noqa: SLF001
                             vehicle_contacts(data, task._vehicle_geom))  # noqa: SLF001
        terminated = unstable or code != 0
        truncated = not terminated and self._steps >= self._step_limit
        self._needs_reset = terminated or truncated
        obs = np.concatenate([measured.copy(), ref]).astype(np.float64)
        info = {"time": float(t), "position_error": err, "faults": self._episode_faults, "seed": self._episode_seed}
        if self.plant_distribution is not None:
            info["plant_params"] = dict(self._episode_plant)
        if task._true_state:  # noqa: SLF001
            info["true_state"] = x.copy()
        return obs, reward, bool(terminated), bool(truncated), info

    def lean(self) -> bool:
        """Whether :meth:`_stepped_lean` is this environment's :meth:`_stepped`: neither the
        environment's reward, observation and info nor its task's are overridden."""
        cls = type(self)
        return (type(self._task) is FaultyHover and all(getattr(cls, name) is getattr(QuadsimEnv, name)
                                                        for name in _LEAN_METHODS))

    def lockstep_modes(self) -> tuple[bool, bool]:
        """For the vector environment (:mod:`quadsim.rl.vector`): whether its compiled lockstep
        may take this environment's steps (its ``step`` is this class's), and whether it may
        end them with :meth:`_stepped_lean` (:meth:`lean`)."""
        ok = type(self).step is QuadsimEnv.step
        return ok, ok and self.lean()

    def _reward(self) -> float:
        """The step's reward: ``-||p - r||`` [m] on the true state (the task's)."""
        return float(self._task.get_reward(self._physics))

    def _observation(self) -> np.ndarray:
        obs = self._task.get_observation(self._physics)
        return np.concatenate([obs["state"], obs["reference"]]).astype(np.float64)

    def _info(self) -> dict[str, Any]:
        info = {"time": float(self._physics.data.time),
                "position_error": self._task.position_error(self._physics), "faults": self._episode_faults, "seed": self._episode_seed}
        if self.plant_distribution is not None:
            info["plant_params"] = dict(self._episode_plant)
        if self._task._true_state:  # noqa: SLF001 - the task says whether the state is estimated
            info["true_state"] = self._physics.paper_state().copy()
        return info

    def close(self) -> None:
        self._task.schedule.reset()  # the vehicle's model as it was loaded
        self._needs_reset = True  # the episode is over: step() asks for a reset, which reopens it

    def __reduce_ex__(self, protocol):
        # pickle, copy.copy and copy.deepcopy all come here. Copied attribute by attribute, the
        # copy lost the physics' vehicle (dm_control's Physics copies itself without it) and
        # the compiled steps' buffers would still point into this environment's MuJoCo data.
        raise TypeError(f"a {type(self).__name__} cannot be pickled or copied (its MuJoCo model and data, "
                        "and the compiled steps that point into them, are this environment's): make "
                        "another with the same arguments (gymnasium.make(ID, ...)); the same reset seed "
                        "gives the same episode")


#: The methods :meth:`QuadsimEnv._stepped_lean` stands for (none may be overridden).
_LEAN_METHODS = ("step", "_stepped", "_reward", "_observation", "_info")


@functools.cache
def _divergence():
    """The compiled divergence test (:func:`quadsim.loop.stepgen.divergence_code`), looked up once."""
    from quadsim.loop.stepgen import divergence_code as compiled

    return compiled()


def make_hover(**kwargs: Any) -> QuadsimEnv:
    """``quadsim/Hover-v0``: hold the hover pose, no fault (unless ``faults`` are given)."""
    return QuadsimEnv(**kwargs)


def make_fault_recovery(**kwargs: Any) -> QuadsimEnv:
    """``quadsim/FaultRecovery-v0``: :data:`FAULT_RECOVERY_FAULTS` with the onset drawn per
    episode from :data:`FAULT_RECOVERY_ONSET` (both can be given instead)."""
    if kwargs.get("fault_distribution") is None:  # a fault distribution replaces the fixed fault
        kwargs.setdefault("faults", FAULT_RECOVERY_FAULTS)
        if "onset" not in kwargs:
            limit = kwargs.get("time_limit", TIME_LIMIT)
            if isinstance(limit, (int, float)) and not isinstance(limit, bool) and 0 < limit < FAULT_RECOVERY_ONSET[1]:
                # the default onset would be refused as an onset the user never gave
                raise ConfigError(f"quadsim/FaultRecovery-v0 draws its fault's onset from {FAULT_RECOVERY_ONSET} s by "
                                  f"default, beyond time_limit = {limit:g} s: give onset=(lo, hi) within the "
                                  f"episode, or time_limit >= {FAULT_RECOVERY_ONSET[1]:g} s")
            kwargs["onset"] = FAULT_RECOVERY_ONSET
    return QuadsimEnv(**kwargs)


def make_hover_vec(num_envs: int = 1, **kwargs: Any) -> QuadsimVectorEnv:
    return QuadsimVectorEnv(num_envs, make_hover, **kwargs)


def make_fault_recovery_vec(num_envs: int = 1, **kwargs: Any) -> QuadsimVectorEnv:
    return QuadsimVectorEnv(num_envs, make_fault_recovery, **kwargs)
