"""``quadsim/Track-v0``: follow a reference path of :mod:`quadsim.references` with rotor commands.

::

    import gymnasium, quadsim

    env = gymnasium.make("quadsim/Track-v0", reference="circle:radius=1,speed=0.5")
    obs, info = env.reset(seed=0)         # info["reference"]: this episode's reference spec

:class:`TrackEnv` is :class:`quadsim.rl.gym.QuadsimEnv` (the same cycle, faults, plant
components, sensors and per-episode randomisation) whose task tracks a reference kind instead of
holding the hover pose: the reference is begun each episode at the hover pose, before the
initial offset, as ``quadsim run --reference`` begins it at the vehicle's start.

**Reference.** ``reference`` is one spec ``KIND[:key=value,...]`` (``quadsim run --reference``'s
grammar), or a sequence of specs of which each episode flies one, drawn uniformly from the
environment's ``np_random`` after the seeds (see :mod:`quadsim.rl.gym`); the default is
:data:`TRACK_REFERENCES`.

**Observation**, Box (22,) float64: ``[state (12), reference (4), e_p (3), e_v (3)]``:

* ``state``: ``[U V W P Q R X Y Z phi theta psi]`` as measured (body FRD velocity [m/s], rates
  [rad/s], NED position [m], ZYX Euler angles [rad]; the estimate with sensors);
* ``reference``: ``[X Y Z psi]`` of the reference now (NED [m], [rad]);
* ``e_p = p - p_ref`` [m], NED world frame (north, east, down), from the measured position;
* ``e_v = v - v_ref`` [m/s], NED world frame, with v = R_nb(phi, theta, psi) [U V W] the measured
  body velocity turned into NED (:func:`quadsim.frames.euler_to_rotation_ned`) and v_ref the
  reference's velocity.

**Reward** per step, in (0, 1], from the true state after the step and the step's action u [V^2]::

    cost = ||e_p|| + velocity_weight ||e_v|| + effort_weight * mean_i ((u_i - u_hover,i) / u_max)^2   [m]
    r    = exp(-cost / 1 m)

with u clipped to the ctrlrange (what MuJoCo applies), ``u_hover`` the hover keyframe's trim and
``u_max`` the ctrlrange's upper bound; ``velocity_weight`` [s] (default 0.1) and
``effort_weight`` [m] (default 0.1). The reward is positive so that losing the vehicle never
pays: with ``-cost`` per step an episode cut short by a crash sums fewer negative terms than
one flown to the end, and an agent learns to crash. A lost step (non-finite state) earns 0.
``terminated`` and ``truncated`` are Hover-v0's (the divergence test measures the position error
from the reference).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from quadsim import frames
from quadsim.errors import ConfigError
from quadsim.rl.env import _number
from quadsim.rl.gym import QuadsimEnv, QuadsimVectorEnv

#: Track-v0's default references, one drawn per episode: a 1 m circle at 0.5 m/s each way round,
#: and a figure-eight 2 m by 1 m with a 20 s period (about 0.3 m/s), all level and starting where
#: the vehicle is (the X-pro: 2 m up), after a 2 s smooth start.
TRACK_REFERENCES = ("circle:radius=1,speed=0.5", "circle:radius=1,speed=-0.5",
                    "lissajous:amplitudes=[1,0.5],frequencies=[0.05,0.1]")
_NOBS = 22


def _specs(reference: Any) -> tuple[str, ...]:
    from quadsim.rl.env import _reference_spec
    from quadsim import references

    specs = (reference,) if isinstance(reference, str) else reference
    if isinstance(specs, str) or not isinstance(specs, Sequence) or not specs:
        raise ConfigError(f"reference must be a reference spec KIND[:key=value,...] or a list of them, "
                          f"got {reference!r}")
    for spec in specs:
        kind, keys = _reference_spec(spec)
        references.make(kind, keys)  # one ConfigError line for a bad kind or key, before any episode
    return tuple(specs)


class TrackEnv(QuadsimEnv):
    """Track a reference path (module docstring: observation, reward).

    Args:
        reference: a reference spec, or a sequence of them (one drawn per episode); default
            :data:`TRACK_REFERENCES`.
        velocity_weight: weight [s] of the velocity error in the reward.
        effort_weight: weight [m] of the normalised squared command in the reward.
        **kwargs: :class:`quadsim.rl.gym.QuadsimEnv`'s (faults, onset, plant, sensors, the
            distributions, ...); not ``climb``, which is Hover's reference.
    """

    def __init__(self, reference: str | Sequence[str] = TRACK_REFERENCES, *, velocity_weight: float = 0.1,
                 effort_weight: float = 0.1, **kwargs: Any):
        if kwargs.get("climb", 0.0) != 0.0:
            raise ConfigError("climb is Hover-v0's reference; Track-v0 tracks reference= (a climb is e.g. "
                              "'waypoints:points=[[0,0,-2],[0,0,-3]],times=[1,6]')")
        self.references = _specs(reference)
        weights = []
        for name, value in (("velocity_weight", velocity_weight), ("effort_weight", effort_weight)):
            w = _number(name, value)
            if not math.isfinite(w) or w < 0:
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
            weights.append(w)
        self.velocity_weight, self.effort_weight = weights
        super().__init__(**kwargs)
        from quadsim.rl.env import _reference_spec, check_track
        from quadsim import references

        for spec in self.references:  # each reachable over an episode, or one ConfigError line now
            check_track(references.make(*_reference_spec(spec)), self._physics, self.time_limit)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(_NOBS,), dtype=np.float64)
        self._u_max = float(self.action_space.high.max())
        self._effort = 0.0
        self._episode_reference = self.references[0]

    def _episode_options(self, rng: np.random.Generator) -> dict[str, Any]:
        if len(self.references) > 1:
            self._episode_reference = self.references[int(rng.integers(len(self.references)))]
        return {"reference": self._episode_reference}

    def _on_action(self, action) -> None:
        # The action's effort, on what MuJoCo applies (the step checks the action itself).
        try:
            u = np.clip(np.asarray(action, dtype=float), self.action_space.low, self.action_space.high)
            du = (u - self.hover_command) / self._u_max if u.shape == (4,) else np.zeros(4)
            self._effort = float(np.mean(du**2))
        except (TypeError, ValueError):
            self._effort = 0.0  # the step's own check names what is wrong

    def _errors(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(e_p, e_v) NED [m], [m/s] of the paper-frame state x (12,) now."""
        r, v = self._task.track_point(self._physics.data.time)
        r_nb = frames.euler_to_rotation_ned(*x[frames.EULER])
        return x[frames.POSITION] - r[:3], r_nb @ x[frames.VELOCITY] - v

    def _observation(self) -> np.ndarray:
        base = super()._observation()
        e_p, e_v = self._errors(base[:12])
        return np.concatenate([base, e_p, e_v])

    def _reward(self) -> float:
        e_p, e_v = self._errors(self._physics.paper_state())
        cost = (float(np.linalg.norm(e_p)) + self.velocity_weight * float(np.linalg.norm(e_v))
                + self.effort_weight * self._effort)
        return math.exp(-cost) if math.isfinite(cost) else 0.0

    def _info(self) -> dict[str, Any]:
        info = super()._info()
        info["reference"] = self._episode_reference
        info["velocity_error"] = float(np.linalg.norm(self._errors(self._physics.paper_state())[1]))
        return info


def make_track(**kwargs: Any) -> TrackEnv:
    """``quadsim/Track-v0``: track :data:`TRACK_REFERENCES` (one per episode) or ``reference``."""
    return TrackEnv(**kwargs)


def make_track_vec(num_envs: int = 1, **kwargs: Any) -> QuadsimVectorEnv:
    return QuadsimVectorEnv(num_envs, make_track, **kwargs)
