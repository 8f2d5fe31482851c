"""The step cycle, written once: the hooks of :mod:`quadsim.loop.hooks` in their order, run on a
MuJoCo model and data for one control step.

Every flight in quadsim goes through :class:`Cycle`: ``quadsim run`` and campaigns
(:class:`quadsim.loop.rollout.Rollout`, whose compiled path fuses the same order into one numba
step, :mod:`quadsim.loop.stepgen`, and flies the steps between two events in one numba call), ``quadsim compare``'s open-loop flights
(:mod:`quadsim.analysis.open_loop`) and the reinforcement-learning environments
(:mod:`quadsim.rl.env`, and :mod:`quadsim.rl.gym` over it). What differs between them is only
what fills the controller slot between :meth:`Cycle.observe` and :meth:`Cycle.act`: a
controller, an open-loop command sequence, or an agent's action.

One control step k at t_k:

1. :meth:`Cycle.observe` — **events** (every component whose next change is due at t_k acts:
   the fault schedule edits the model, winds start), **environment** (components with a kernel
   write the air's velocity), **sensing** (the true paper-frame state x_k becomes the
   measurement);
2. the controller slot: rotor commands u_k [V^2] from the measurement;
3. :meth:`Cycle.act` — **command** filters (stuck rotors, the delay line) edit u_k in place, the
   result goes to MuJoCo's controls (MuJoCo clamps them to the ctrlrange), **actuator**
   components edit those controls and add to the free joint's applied forces (motor, rotor
   inertia, rotor drag), and the plant advances ``substeps`` physics steps.

Environment components without a kernel act at their events only (a steady wind sets
``opt.wind`` when it starts); every sensing, command and actuator component acts every step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from quadsim.loop import usercode
from quadsim.loop.hooks import HOOKS, Component, FlightContext, check_kernel

_STATE = usercode.STATE_SHAPE
_F64 = np.dtype(float)


class Cycle:
    """The hooks of one flight, bound to its MuJoCo model and data.

    Args:
        components: the flight's components, any order (sorted into hook order, stable within a
            hook).
        model, data: the MuJoCo model and data the flight steps (raw ``mujoco.MjModel`` /
            ``mujoco.MjData``).
        vehicle: the flown :class:`~quadsim.vehicle.model.Vehicle` (rotor actuator ids, free
            joint addresses, looked up by name when it was loaded).
        substeps: physics steps per control step.
    """

    def __init__(self, components: Sequence[Component], model: mujoco.MjModel, data: mujoco.MjData,
                 vehicle, substeps: int = 1):
        self.components: list[Component] = sorted(components, key=lambda c: HOOKS.index(c.hook))
        for c in self.components:
            check_kernel(c)  # a wrong signature is one line now, not a numba error mid-flight
        by_hook = {h: [c for c in self.components if c.hook == h] for h in HOOKS}
        self.environment = [c for c in by_hook["environment"] if c.kernel() is not None]
        self.sensing = by_hook["sensing"]
        self.command = by_hook["command"]
        self.actuator = by_hook["actuator"]
        self.recorders = by_hook["recorder"]
        self.model, self.data, self.vehicle = model, data, vehicle
        self.substeps = int(substeps)
        self._acts = vehicle.actuator_ids
        v = vehicle.qvel_adr
        #: Live views of the free joint: velocity (6,) and applied generalised force (6,).
        self.qvel = data.qvel[v : v + 6]
        self.qfrc = data.qfrc_applied[v : v + 6]

    def stepped(self) -> list[Component]:
        """The components that act every step through a kernel, in hook order (what the compiled
        path fuses): environment components with a kernel, and every sensing, command and
        actuator component."""
        return [c for c in self.components
                if c.hook in ("sensing", "command", "actuator") or (c.hook == "environment" and c.kernel() is not None)]

    def reset(self, ctx: FlightContext) -> None:
        """Bind every component to the flight and reset it (hook order)."""
        for c in self.components:
            c.bind(ctx)
            usercode.call(c, "reset", 0.0, ctx)

    def events(self, t: float) -> None:
        """Every component whose next change is due at t [s] acts (hook order)."""
        for c in self.components:
            try:
                if t >= c.next_change():
                    c.update(t)
            except BaseException as exc:  # a plugin's: one line naming it (quadsim.loop.usercode)
                usercode.raised(c, "next_change/update", t, exc)
                raise

    def next_change(self) -> float:
        """The earliest time [s] at which some component's event is due (inf if none)."""
        return min((c.next_change() for c in self.components), default=math.inf)

    def observe(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        """Hooks 1-3 of step k at t [s]: events, environment, sensing. ``x`` is the true
        paper-frame state (12,); returns the measurement (12,), paper frame (``x`` itself when
        there is no sensing component)."""
        self.events(t)
        wind = self.model.opt.wind
        # A plugin's exception or wrong return is one line naming it (quadsim.loop.usercode);
        # built-in components pass the checks untouched.
        for c in self.environment:
            try:
                out = c.environment(k, t, wind)
            except BaseException as exc:
                usercode.raised(c, "environment", t, exc)
                raise
            if out is not None and out is not wind:
                usercode.in_place(c, "environment", t, out, "the air's velocity wind (3,) [m/s]")
        for c in self.sensing:
            try:
                x = c.sense(k, t, x)
            except BaseException as exc:
                usercode.raised(c, "sense", t, exc)
                raise
            if type(x) is not np.ndarray or x.shape != _STATE or x.dtype != _F64:
                x = usercode.sensed(c, t, x)
        return x

    def act(self, k: int, t: float, u: np.ndarray, applied: np.ndarray | None = None) -> None:
        """Hooks 5-6 of step k at t [s]: the command filters edit ``u`` (4,) [V^2] in place, it
        becomes MuJoCo's rotor controls, the actuator components act, and the plant advances
        :attr:`substeps` physics steps. ``applied`` (4,), if given, receives the command as
        MuJoCo applies it (clamped to the ctrlrange) before the actuator components."""
        for c in self.command:
            try:
                out = c.filter(k, t, u)
            except BaseException as exc:  # a plugin's: one line naming it (quadsim.loop.usercode)
                usercode.raised(c, "filter", t, exc)
                raise
            if out is not None and out is not u:
                usercode.in_place(c, "filter", t, out, "the rotor commands u (4,) [V^2]")
        data, acts = self.data, self._acts
        data.ctrl[acts] = u
        if applied is not None:
            rng = self.model.actuator_ctrlrange[acts]
            np.clip(data.ctrl[acts], rng[:, 0], rng[:, 1], out=applied)
        if self.actuator:
            self.qfrc[:] = 0.0  # actuator components add to the free joint's applied forces
            ctrl4 = data.ctrl[acts]
            for c in self.actuator:
                try:
                    out = c.actuate(k, t, ctrl4, self.qvel, self.qfrc)
                except BaseException as exc:
                    usercode.raised(c, "actuate", t, exc)
                    raise
                if out is not None and out is not ctrl4:
                    usercode.in_place(c, "actuate", t, out, "the rotor controls ctrl (4,) and forces qfrc (6,)")
            data.ctrl[acts] = ctrl4
        mujoco.mj_step(self.model, data, self.substeps)

    def thrust(self, out: np.ndarray | None = None) -> np.ndarray:
        """(4,) rotor thrusts [N] MuJoCo applied over the last physics step: gear x actuator force
        (after gear faults and the motor), rotor order 1-4."""
        acts = self._acts
        value = self.model.actuator_gear[acts, 2] * self.data.actuator_force[acts]
        if out is None:
            return value
        out[:] = value
        return out
