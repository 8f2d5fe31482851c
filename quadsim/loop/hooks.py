"""The flight loop's hooks, and the interface of everything that plugs into them.

Each control step k, at t_k = k dt, the loop (:mod:`quadsim.loop.rollout`) runs, in this order:

1. **environment**: the air around the vehicle (wind, gusts);
2. **model**: edits of the MuJoCo model (gear, centre-of-mass and mass faults);
3. **sensing**: the measurement the controller sees, from the plant's state x_k;
4. **controller**: the rotor commands u_k [V^2] from the measurement and the reference r_k;
5. **command**: filters between the controller and the actuators (stuck rotor, delay); then
   the command is saturated to MuJoCo's ctrlrange and recorded as applied;
6. **actuator**: the plant side of the rotors, acting on MuJoCo's controls and applied forces
   (motor dynamics, rotor inertia);
7. **plant step**: MuJoCo advances one control period;
8. **recorder**: observers of the step (live viewers).

A :class:`Component` sits at one hook. Every component may act at *events*: the loop calls
:meth:`Component.update` at the first step at or after :meth:`Component.next_change`, never in
between, so an event costs nothing on the other steps (model edits and steady wind need no
more). Components that act every step do so through a kernel, or the Python method of their
hook: :meth:`Component.environment`, :meth:`Component.sense`, :meth:`Component.filter`,
:meth:`Component.actuate`. One that offers a compiled :meth:`Component.kernel` keeps the loop on
its compiled path (the kernel is fused into the step, and the Python methods call the same
kernel, so both paths give the same bytes); a sensing, command or actuator component without
one sends the loop down the generic path, which :meth:`quadsim.loop.rollout.Rollout.loop_path` reports.
Within a step, events run before the per-step kernels of every hook. Faults (:mod:`faults`) are components too,
timed by their start, end and ramp; the fault schedule applies the model and environment
faults together.

Frames: x is the paper-frame state (body FRD velocities and rates, NED position, ZYX Euler;
:mod:`quadsim.frames`); u is in rotor order 1-4, [V^2].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

#: The hooks in the order the loop runs them each control step.
HOOKS = ("environment", "model", "sensing", "command", "actuator", "recorder")
#: Hooks whose kernels run every step: each kernel's parameters, in the order the loop passes them.
KERNEL_PARAMETERS = {
    "environment": ("k", "t", "wind", "p"),
    "sensing": ("k", "x", "sd", "p"),
    "command": ("k", "t", "cmd", "p"),
    "actuator": ("k", "t", "ctrl", "qvel", "qfrc", "p"),
}
#: What each hook's kernel does with its parameters (k: the control step, t [s], p: the
#: component's float64 buffer).
KERNEL_EFFECTS = {
    "environment": "edit the air's velocity wind (3,) [m/s], MuJoCo's z-up world",
    "sensing": "-> x_measured (12,): from the true state x and MuJoCo's sensordata sd",
    "command": "edit the rotor commands cmd (4,) [V^2] in place",
    "actuator": "edit MuJoCo's rotor controls ctrl (4,) (the command, before MuJoCo clamps it to the ctrlrange) and the free "
                "joint's applied forces qfrc (6,) (world force [N], body torque [N m]) from its qvel (6,)",
}
#: The signature of each hook's kernel, as docs/plugins.md states it (tested against these).
KERNEL_SIGNATURES = {
    hook: f"({', '.join(KERNEL_PARAMETERS[hook])})" + (" " if KERNEL_EFFECTS[hook].startswith("->") else ": ")
    + KERNEL_EFFECTS[hook]
    for hook in KERNEL_PARAMETERS
}


def check_kernel(component: Component) -> None:
    """ConfigError (one line naming the component, its kernel and the signature its hook needs)
    if ``component``'s kernel is not a numba ``@njit`` function taking its hook's parameters
    (:data:`KERNEL_PARAMETERS`). Called when a flight's cycle is built, before anything flies."""
    import inspect

    from quadsim.errors import ConfigError
    from quadsim.loop.stepgen import resolve

    kern = component.kernel()
    if kern is None:
        return
    name = type(component).__name__
    expected = KERNEL_PARAMETERS.get(component.hook)
    if expected is None:
        raise ConfigError(f"{name} at the {component.hook} hook has a kernel, but only the "
                          f"{', '.join(KERNEL_PARAMETERS)} hooks run kernels")
    func = resolve(kern.path)
    py_func = getattr(func, "py_func", None)
    if py_func is None or not hasattr(func, "targetoptions"):
        raise ConfigError(f"{name}: compiled kernel {kern.path!r} is not a numba @njit function")
    try:
        params = list(inspect.signature(py_func).parameters.values())
    except (TypeError, ValueError):
        params = None
    positional = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    ok = params is not None and len(params) == len(expected) and all(p.kind in positional for p in params)
    if not ok:
        found = "(" + ", ".join(p.name for p in params) + ")" if params is not None else "an unreadable signature"
        raise ConfigError(f"{name}: kernel {kern.path!r} takes {found}; a {component.hook} kernel's signature is "
                          f"{KERNEL_SIGNATURES[component.hook]}")
    if not isinstance(kern.params, np.ndarray) or kern.params.dtype != np.float64 or kern.params.ndim != 1:
        raise ConfigError(f"{name}: kernel {kern.path!r}'s parameter buffer must be a 1-d float64 numpy array, "
                          f"got {type(kern.params).__name__}")


@dataclass(frozen=True)
class Kernel:
    """A component's compiled form.

    Attributes:
        path: import path ``"package.module:function"`` of a numba ``@njit`` function with the
            signature of its component's hook (:data:`KERNEL_SIGNATURES`).
        params: the float64 buffer p the kernel reads and writes (the component owns it and
            may change it in :meth:`Component.update`).
    """

    path: str
    params: np.ndarray


@dataclass
class FlightContext:
    """What a component may use, handed to :meth:`Component.reset` before each flight.

    Attributes:
        model, data: the plant's MuJoCo MjModel and MjData (z-up world).
        vehicle: the :class:`quadsim.vehicle.model.Vehicle` (ids of the body, rotors and sites).
        dt: control period [s]; physics_dt: MuJoCo's timestep [s].
        rng: the flight's random generator (seeded by the scenario; the only source of chance).
    """

    model: Any
    data: Any
    vehicle: Any
    dt: float
    physics_dt: float
    rng: np.random.Generator


class Component:
    """A plugin at one of :data:`HOOKS`. Subclasses set ``hook`` and override what they use."""

    hook: ClassVar[str] = ""
    _ctx: FlightContext | None = None

    def bind(self, ctx: FlightContext) -> None:
        """Called by the loop before :meth:`reset` (do not override): keeps the context for the
        default Python methods, which hand MuJoCo's arrays to the kernel."""
        self._ctx = ctx

    def reset(self, ctx: FlightContext) -> None:
        """Prepare for a flight (called once before the first step)."""

    def next_change(self) -> float:
        """Earliest time [s] at which :meth:`update` must run again (inf: never)."""
        return math.inf

    def update(self, t: float) -> None:
        """Act at an event at time t [s] (the first step at or after :meth:`next_change`)."""

    def kernel(self) -> Kernel | None:
        """The compiled form of :meth:`sense` / :meth:`filter`, or None (Python only)."""
        return None

    def environment(self, k: int, t: float, wind: np.ndarray) -> None:
        """Environment hook, every step (components with a kernel): edit the air's velocity wind
        (3,) [m/s] in MuJoCo's z-up world (``model.opt.wind``)."""
        kern = self.kernel()
        if kern is not None:
            from quadsim.loop.stepgen import resolve

            resolve(kern.path)(k, t, wind, kern.params)

    def sense(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        """Sensing hook: the measurement (12,) the controller sees at step k, time t [s], from the
        plant state x (12,) (do not modify x; return a new or owned array). MuJoCo's sensor
        readings are in the flight context's ``data.sensordata``."""
        kern = self.kernel()
        if kern is None:
            return x
        from quadsim.loop.stepgen import resolve

        sd = self._ctx.data.sensordata if self._ctx is not None else np.zeros(0)
        return resolve(kern.path)(k, x, sd, kern.params)

    def filter(self, k: int, t: float, u: np.ndarray) -> None:
        """Command hook: edit the rotor commands u (4,) [V^2] in place at step k, time t [s]."""
        kern = self.kernel()
        if kern is not None:
            from quadsim.loop.stepgen import resolve

            resolve(kern.path)(k, t, u, kern.params)

    def actuate(self, k: int, t: float, ctrl: np.ndarray, qvel: np.ndarray, qfrc: np.ndarray) -> None:
        """Actuator hook: edit MuJoCo's rotor controls ctrl (4,) (the saturated command on entry)
        and the free joint's applied forces qfrc (6,) from its velocities qvel (6,)."""
        kern = self.kernel()
        if kern is not None:
            from quadsim.loop.stepgen import resolve

            resolve(kern.path)(k, t, ctrl, qvel, qfrc, kern.params)

    def record(self, k: int, t: float, x: np.ndarray, r: np.ndarray, u: np.ndarray, controller: Any) -> None:
        """Recorder hook: observe step k (state x at t, reference r, applied command u)."""

    def records(self) -> dict[str, Any]:
        """What this component recorded in the flight just flown, as fields of
        :class:`quadsim.loop.result.RolloutResult` (name -> value); called once after the flight."""
        return {}

    def per_step_python(self) -> str | None:
        """Why this component needs Python at every step (None if it does not): sensing, command
        and actuator components without a kernel."""
        if self.hook in ("sensing", "command", "actuator") and self.kernel() is None:
            return f"{type(self).__name__} at the {self.hook} hook has no compiled kernel"
        return None
