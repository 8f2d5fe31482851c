"""N vehicles as one ``gymnasium.vector.VectorEnv``, the same episodes as N single environments.

::

    import gymnasium
    import quadsim

    envs = gymnasium.make_vec("quadsim/FaultRecovery-v0", num_envs=64, vectorization_mode="vector_entry_point")
    obs, infos = envs.reset(seed=0)              # (64, 16); vehicle i seeded with 0 + i
    obs, rewards, terminated, truncated, infos = envs.step(actions)   # actions (64, 4) [V^2]
    envs.physics_steps_per_step                  # 10: physics steps of 1 ms per step

:class:`QuadsimVectorEnv` holds N :class:`quadsim.rl.gym.QuadsimEnv` (each its own vehicle,
MuJoCo model and data, fault schedule, plant components and generator) and steps them together:
the observation, reward, termination, truncation and info of vehicle i are what its single
environment returns for the same seed and actions (``tests/test_gym_vector.py``), built by the
single environment's own functions. Spaces: ``single_observation_space`` Box (16,) and
``single_action_space`` Box (4,) as the single environment's (docs/rl.md: state
``[U V W P Q R X Y Z phi theta psi]`` in body FRD [m/s, rad/s], NED [m], ZYX Euler [rad], then
the reference ``[X Y Z psi]``; rotor commands [V^2]); ``observation_space`` (N, 16) and
``action_space`` (N, 4) float64.

**Autoreset** is Gymnasium 1.x's default, next-step (``metadata["autoreset_mode"]`` is
``AutoresetMode.NEXT_STEP``): the step after vehicle i's episode ended resets it instead of
stepping it (its action is ignored, its reward 0, terminated and truncated False), as
``SyncVectorEnv`` does. ``autoreset_mode=`` (an ``AutoresetMode`` or its value, e.g.
``gymnasium.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point",
autoreset_mode=AutoresetMode.SAME_STEP)``) takes Gymnasium's other two as ``SyncVectorEnv``
takes them: ``SAME_STEP`` resets an ended vehicle in the step it ended, its last observation and
info in ``infos["final_obs"]`` and ``infos["final_info"]``; ``DISABLED`` never resets one (a step
with an ended vehicle is a RuntimeError before anything moves: reset it with ``reset_mask``).
``reset(seed=s)`` seeds vehicle i with ``s + i`` (a list or array gives one seed each; anything
else is a ValueError); a later automatic reset draws from the vehicle's own generator, as the single
environment's ``reset()`` does. ``reset(options={"reset_mask": mask})`` resets only the vehicles
of the boolean mask (N,). Infos are Gymnasium's vector infos: each key an array over the
vehicles with a boolean ``_key`` mask.

**The compiled lockstep.** A step checks all N actions first (a ValueError names the vehicle,
before any physics moves). Then every vehicle whose step holds no component's event, and whose
environment's ``step`` is :class:`~quadsim.rl.gym.QuadsimEnv`'s, is advanced by one compiled
call for all of them (:mod:`quadsim.loop.lockstep`, one call per combination of plant kernels):
each vehicle in turn, its action held, ``physics_steps_per_step`` physics steps of the loop's
cycle in compiled code (environment, sensing, command and actuator kernels, MuJoCo's ``mj_step``
called from compiled code) and the observe half of the step it ends on, as
:meth:`quadsim.rl.env.PlantSteps.step_many` and the task's ``after_step`` take them in Python.
Python then ends each one's step with the single environment's functions
(:meth:`QuadsimEnv._stepped`, or :meth:`QuadsimEnv._stepped_lean`, the same values each
computed once, where nothing they stand for is overridden); a MuJoCo warning during the call
makes the step unstable, as dm_control's PhysicsError does. The other vehicles (an event inside
the step, a subclass's own ``step``) take their environment's own ``step``,
whose physics is :meth:`~quadsim.rl.env.PlantSteps.step_many` (one ``mujoco.mj_step(model, data,
n)`` call where nothing acts per physics step, else the cycle in Python). Vehicles are advanced
one after another, each its whole step, not interleaved per physics step: stepping many MjData
in turn costs MuJoCo itself more, as their data leave the cache (:mod:`quadsim.batch`).
Measured in docs/speed.md ("The vector environment").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from quadsim.errors import ConfigError
from quadsim.rl.env import checked_action

__all__ = ["QuadsimVectorEnv"]


class QuadsimVectorEnv(VectorEnv):
    """N single environments stepped together (module docstring).

    Args:
        num_envs: N, a whole number >= 1.
        make: the single environment's factory (``quadsim.rl.gym.make_hover``, ...): a
            :class:`quadsim.rl.gym.QuadsimEnv` or a subclass.
        autoreset_mode: Gymnasium's ``AutoresetMode`` (or its value): ``NEXT_STEP`` (the
            default), ``SAME_STEP`` or ``DISABLED`` (module docstring).
        **kwargs: its keyword arguments.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, make: Callable[..., Any], autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ConfigError(f"autoreset_mode must be one of gymnasium.vector.AutoresetMode "
                              f"({', '.join(repr(m.value) for m in AutoresetMode)}), got {autoreset_mode!r}") from None
        #: Gymnasium's autoreset mode of this instance (also ``metadata["autoreset_mode"]``).
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.envs: list = [make(**kwargs) for _ in range(int(num_envs))]
        #: Per vehicle: whether the compiled lockstep may take its steps (its ``step`` is
        #: QuadsimEnv's), and whether they end with QuadsimEnv._stepped_lean (nothing it stands
        #: for is overridden): :meth:`quadsim.rl.gym.QuadsimEnv.lockstep_modes`.
        modes = [env.lockstep_modes() if hasattr(env, "lockstep_modes") else (False, False) for env in self.envs]
        self._lockstep_ok = [ok for ok, _ in modes]
        self._lean = [lean for _, lean in modes]
        first = self.envs[0]
        self.num_envs = int(num_envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        #: Physics steps (of the loop's cycle) each vehicle makes per :meth:`step`.
        self.physics_steps_per_step = first.physics_steps_per_step
        self._ctrlrange = np.stack([first.action_space.low, first.action_space.high], axis=1)
        self._obs = np.zeros((self.num_envs, *self.single_observation_space.shape), dtype=np.float64)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminations = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncations = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._reset_once = False

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        elif isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, (str, bytes)):
            # numpy's integers as Python's (Gymnasium's seeding takes only Python ints)
            seeds = [int(s) if isinstance(s, np.integer) else s for s in seed]
            if len(seeds) != n:
                raise ValueError(f"reset(seed=...) takes one seed per vehicle: {len(seeds)} for num_envs={n}")
        else:
            raise ValueError(f"reset(seed=...) takes None, a whole number s (vehicle i gets s + i) or one seed "
                             f"per vehicle, got {seed!r}")
        # Every seed checked before any vehicle is reset (Gymnasium's seeding takes None or an
        # int >= 0), so a bad one leaves every vehicle as it was.
        for i, s in enumerate(seeds):
            if s is not None and (isinstance(s, bool) or not isinstance(s, int) or s < 0):
                raise ValueError(f"reset(seed=...): vehicle {i}'s seed must be None or a whole number >= 0, got {s!r}")
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset(options=...) takes a dict (or None), got {options!r}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,) and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with a True value")
        elif not self._reset_once:
            raise ValueError("the first reset resets every vehicle (no reset_mask)")
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            self._obs[i], info = self.envs[i].reset(seed=seeds[i], options=options or None)
            infos = self._add_info(infos, info, int(i))
        self._terminations[mask] = False
        self._truncations[mask] = False
        self._autoreset[mask] = False
        self._reset_once = True
        # Gymnasium's VectorEnv.close does nothing once `closed` is set: a reset reopens the
        # vehicles, so the next close must close them again.
        self.closed = False
        return self._obs.copy(), infos

    def step(self, actions):
        if not self._reset_once:
            raise RuntimeError("call reset() before step(), and after close()")
        a = np.asarray(actions)
        n = self.num_envs
        if a.shape != (n, 4):
            raise ValueError(f"actions must be the rotor commands of each vehicle, shape ({n}, 4) [V^2]; "
                             f"got shape {a.shape}")
        if self.autoreset_mode is AutoresetMode.DISABLED and self._autoreset.any():
            raise RuntimeError(f"vehicle {int(np.flatnonzero(self._autoreset)[0])}'s episode has ended and "
                               "autoreset_mode is DISABLED: reset it first (reset(options={'reset_mask': mask}))")
        stepped = ~self._autoreset
        # Every action checked before any vehicle moves (all at once when all are numbers, each
        # vehicle's own check, which names what is wrong, otherwise).
        if not (a.dtype.kind in "iuf" and np.isfinite(a[stepped]).all()):
            for i in np.flatnonzero(stepped):
                try:
                    checked_action(a[i], self._ctrlrange)
                except ValueError as exc:
                    raise ValueError(f"vehicle {i}: {exc}") from None
        a = a.astype(np.float64)
        n_phys = self.physics_steps_per_step
        info_of: list[dict] = [{}] * n
        groups: dict[int, list[int]] = {}  # the compiled lockstep's vehicles, by generated module
        for i, env in enumerate(self.envs):
            if self._autoreset[i]:
                self._obs[i], info_of[i] = env.reset()
                self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False
                continue
            slot = self._lockstep_slot(i, n_phys)
            if slot is None:
                self._obs[i], self._rewards[i], self._terminations[i], self._truncations[i], info_of[i] = env.step(a[i])
            else:
                groups.setdefault(id(slot.module), []).append(i)
        for members in groups.values():
            self._step_lockstep(members, a, n_phys, info_of)
        ended = self._terminations | self._truncations
        if self.autoreset_mode is AutoresetMode.SAME_STEP and ended.any():
            # As SyncVectorEnv: the ended episode's last observation and info as final_obs and
            # final_info, then the vehicle reset in this step (its observation and info the reset's).
            infos: dict[str, Any] = {}
            for i in range(n):
                if ended[i]:
                    infos = self._add_info(infos, {"final_obs": self._obs[i].copy(), "final_info": info_of[i]}, i)
                    self._obs[i], info_of[i] = self.envs[i].reset()
                infos = self._add_info(infos, info_of[i], i)
            ended[:] = False
        else:
            infos = self._vector_infos(info_of)
        self._autoreset = ended
        return self._obs.copy(), self._rewards.copy(), self._terminations.copy(), self._truncations.copy(), infos

    def _vector_infos(self, info_of: list[dict]) -> dict[str, Any]:
        """Gymnasium's vector infos of every vehicle's info (``_add_info`` of vehicle 0, 1, ...),
        built key by key when every info has the same keys in the same order and no nested
        dict (each key's array and mask made by ``_add_info`` from vehicle 0's value, then each
        vehicle's value put in its row, as ``_add_info`` puts it); vehicle by vehicle otherwise."""
        keys = tuple(info_of[0])
        if any(tuple(info) != keys for info in info_of) or "final_obs" in keys or \
                any(isinstance(v, dict) for v in info_of[0].values()):
            infos: dict[str, Any] = {}
            for i, info in enumerate(info_of):
                infos = self._add_info(infos, info, i)
            return infos
        infos = {}
        for key in keys:
            part = self._add_info({}, {key: info_of[0][key]}, 0)
            array, mask = part[key], part["_" + key]
            for i in range(1, len(info_of)):
                array[i] = info_of[i][key]
            mask[:] = True
            infos[key], infos["_" + key] = array, mask
        return infos

    def _lockstep_slot(self, i: int, n: int):
        """The vehicle's compiled lockstep arrays for its next step, or None: its own
        ``step`` then (an environment whose ``step`` is not :class:`QuadsimEnv`'s, a
        dm_control physics that only logs warnings, or a step the Python cycle must take:
        :meth:`quadsim.rl.env.PlantSteps.lockstep_slot`)."""
        env = self.envs[i]
        if not self._lockstep_ok[i] or env._needs_reset:  # noqa: SLF001
            return None
        physics = env._physics  # noqa: SLF001
        if not physics._warnings_cause_exception:  # noqa: SLF001 - dm_control's flag
            return None
        return env._task.plant_steps.lockstep_slot(n)  # noqa: SLF001

    def _step_lockstep(self, members: list[int], a: np.ndarray, n: int, info_of: list[dict]) -> None:
        """The step of vehicles ``members`` (one generated module) in one compiled call
        (:mod:`quadsim.loop.lockstep`: each one's action held, its physics steps, its
        observation's measurement and true state), then each one's end of step as its own
        ``step`` ends it: a MuJoCo warning meanwhile is an unstable step (as dm_control's
        PhysicsError)."""
        from quadsim.loop import lockstep

        plants = [self.envs[i]._task.plant_steps for i in members]  # noqa: SLF001
        slots = [ps._slot for ps in plants]  # noqa: SLF001
        for i in members:
            self.envs[i]._on_action(a[i])  # noqa: SLF001 - as its step notes it (Track-v0: the effort)
        unstable = lockstep.step_group(slots, [ps.k for ps in plants], n, a[members])
        for j, i in enumerate(members):
            env, ps = self.envs[i], plants[j]
            ps.advanced(n)
            if self._lean[i]:
                out = env._stepped_lean(bool(unstable[j]), slots[j].xtrue)  # noqa: SLF001
            else:
                out = env._stepped(bool(unstable[j]))  # noqa: SLF001
            self._obs[i], self._rewards[i], self._terminations[i], self._truncations[i], info_of[i] = out

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple:
        """Each vehicle's environment's attribute ``name``, called with the arguments if it is
        callable (as ``SyncVectorEnv.call``)."""
        out = []
        for env in self.envs:
            value = getattr(env, name)
            out.append(value(*args, **kwargs) if callable(value) else value)
        return tuple(out)

    def get_attr(self, name: str) -> tuple:
        """Each vehicle's environment's attribute ``name``."""
        return tuple(getattr(env, name) for env in self.envs)

    def set_attr(self, name: str, values: Any) -> None:
        """Set each vehicle's environment's attribute ``name``: ``values`` a list or tuple, one
        per vehicle, or one value for all (as ``SyncVectorEnv.set_attr``; it was missing, so the
        call was an AttributeError)."""
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"set_attr takes one value per vehicle: {len(values)} for num_envs={self.num_envs}")
        for env, value in zip(self.envs, values, strict=True):
            setattr(env, name, value)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
        self._reset_once = False  # step() asks for a reset, which reopens the vehicles

    def __reduce_ex__(self, protocol):
        # pickle, copy.copy and copy.deepcopy come here (as QuadsimEnv.__reduce_ex__)
        raise TypeError(f"a {type(self).__name__} cannot be pickled or copied (each vehicle's MuJoCo model and "
                        "data, and the compiled steps that point into them, are its own): make another with "
                        "gymnasium.make_vec(ID, num_envs=N, ...); the same reset seed gives the same episodes")
