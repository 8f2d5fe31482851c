"""The timed fault schedule: the loop's model (and environment) component for a flight's faults.

At construction it keeps pristine copies of every model field a fault may touch (the rotors'
gears, the vehicle body's ipos, mass and inertia, the air's wind and density). Whenever a
fault's level changes (onset, ramp, end), it rebuilds those fields from the pristine copies and
the edits of all active model and environment faults, in schedule order, and calls
``mj_setConst`` if the body changed. Faults on one rotor therefore compose by multiplication,
and with no fault active the fields are the pristine values again, bit for bit. Command and
sensing faults are told their new level (:meth:`quadsim.faults.base.Fault.set_level`) at the same
events; the loop runs them as components of their own hooks (:meth:`FaultSchedule.components`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from quadsim.faults.base import FAULT_HOOKS, Fault, ModelEdit
from quadsim.errors import SpecError
from quadsim.frames import T_FLIP
from quadsim.loop import usercode
from quadsim.loop.hooks import Component
from quadsim.vehicle.model import Vehicle

#: Hooks whose faults the schedule composes into one edit of the model.
EDIT_HOOKS = ("environment", "model")


def compose(faults: Iterable[Fault], levels: Iterable[float], gear0: np.ndarray,
            apply: Callable[[Fault, ModelEdit, float], None] | None = None) -> ModelEdit:
    """The one composition of fault edits: the edits of the model and environment faults at
    their levels in [0, 1] (in schedule order; a fault at level 0 adds nothing), applied to the
    pristine gear ``gear0`` (4, 6). ``apply(fault, edit, level)`` makes each edit (default
    ``fault.edit(edit, level)``; the schedule's checks a plugin's). Used by the schedule in
    flight and by the checks before it."""
    edit = ModelEdit(np.array(gear0, dtype=float, copy=True), np.zeros(3))
    for f, lv in zip(faults, levels):
        if lv > 0.0 and f.hook in EDIT_HOOKS:
            if apply is None:
                f.edit(edit, lv)
            else:
                apply(f, edit, lv)
    return edit


@dataclass(frozen=True)
class ModelEdits:
    """The model as each of a flight's fault events left it (the schedule's record).

    Attributes:
        t: (E,) event times [s], the first 0 (the pristine model).
        gear: (E, 4, 6) the rotors' actuator gears after each event (thrust along gear[:, 2],
            reaction torque gear[:, 5], MuJoCo's site frame).
        wind_ned: (E, 3) the environment faults' air velocity [m/s, NED] after each event; NaN
            rows where no environment fault was blowing (the file's own air).
        air: whether the flight had an environment fault at all.
    """

    t: np.ndarray
    gear: np.ndarray
    wind_ned: np.ndarray
    air: bool

    def index_at(self, t: np.ndarray) -> np.ndarray:
        """(N,) the row in force at each time of ``t`` [s]: the last event at or before it."""
        return np.searchsorted(self.t, np.asarray(t, dtype=float), side="right") - 1


class FaultSchedule(Component):
    """Faults of one flight, applied at their times to ``vehicle.model``.

    Args:
        faults: the faults, in the order their edits compose.
        vehicle: the vehicle whose model is edited.
    """

    hook = "model"

    def __init__(self, faults: Iterable[Fault], vehicle: Vehicle):
        self.faults = list(faults)
        for f in self.faults:
            if f.hook not in FAULT_HOOKS:  # what register() accepts
                raise SpecError(f"fault {f.spec()!r}: unknown hook {f.hook!r}")
        self.vehicle = vehicle
        model = vehicle.model
        n_rotors = len(vehicle.actuator_ids)
        for f in self.faults:
            if "rotor" in f.values and f.rotor_index >= n_rotors:
                raise SpecError(f"fault {f.spec()!r}: the vehicle has {n_rotors} rotors")
        self._model = model
        self._acts = vehicle.actuator_ids
        self._body = vehicle.body_id
        self._gear0 = model.actuator_gear[self._acts].copy()
        self._ipos0 = model.body_ipos[self._body].copy()
        self._mass0 = float(model.body_mass[self._body])
        self._inertia0 = model.body_inertia[self._body].copy()
        self._wind0 = model.opt.wind.copy()
        self._density0 = float(model.opt.density)
        self._air = any(f.hook == "environment" for f in self.faults)
        self._levels = np.zeros(len(self.faults))
        self._body_edited = False
        # mj_setConst's workspace, made at the first body edit: most flights edit no body, and an
        # MjData (its arena) costs about a millisecond to make.
        self._scratch: mujoco.MjData | None = None
        self._edits: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._next_change = self._first_change_time()

    def _first_change_time(self) -> float:
        return min((f.start for f in self.faults), default=np.inf)

    def next_change(self) -> float:
        """Earliest time [s] at which :meth:`update` may change the model (inf if never again)."""
        return self._next_change

    def components(self) -> list[Fault]:
        """The faults that act at the sensing and command hooks, for the loop to run."""
        return [f for f in self.faults if f.hook not in EDIT_HOOKS]

    @property
    def stuck_commands(self) -> dict[int, float]:
        """Rotor index (0-based) -> the command [V^2] a fault in force holds it at (stuck rotors)."""
        out: dict[int, float] = {}
        for f in self.faults:
            out.update(f.fixed_commands())
        return out

    def reset(self, ctx: object = None) -> None:
        """Restore the pristine model and release every fault."""
        self._levels[:] = 0.0
        for f in self.faults:
            usercode.call(f, "set_level", 0.0, 0.0)
        pristine = ModelEdit(self._gear0.copy(), np.zeros(3))
        self._write(pristine)
        self._edits = []
        self._log(0.0, pristine)
        self._next_change = self._first_change_time()

    def update(self, t: float) -> bool:
        """Bring the model up to date for time t [s]; True if it changed."""
        if t < self._next_change:
            return False
        levels = np.array([usercode.level(f, t) for f in self.faults])
        # Next time anything can change: a pending start or end, or every step while ramping.
        pending = [f.start for f in self.faults if f.start > t]
        pending += [f.end for f in self.faults if f.end is not None and f.end > t]
        ramping = any(f.ramp > 0 and f.start <= t < f.start + f.ramp and (f.end is None or t < f.end)
                      for f in self.faults)
        self._next_change = t if ramping else min(pending, default=np.inf)
        if np.array_equal(levels, self._levels):
            return False
        for f, lv, before in zip(self.faults, levels, self._levels):
            if f.hook not in EDIT_HOOKS and lv != before:
                usercode.call(f, "set_level", t, float(lv))
        self._levels = levels
        n_rotors = len(self._acts)
        edit = compose(self.faults, levels, self._gear0,  # a plugin's edit is checked as it enters
                       apply=lambda f, e, lv: usercode.apply_edit(f, e, lv, t, n_rotors))
        self._write(edit)
        self._log(t, edit)
        return True

    def _log(self, t: float, edit: ModelEdit) -> None:
        """Keep the model as this event left it: the flight's record of its edits."""
        wind = np.full(3, np.nan) if edit.density is None else np.asarray(edit.wind_ned, dtype=float).copy()
        self._edits.append((float(t), edit.gear.copy(), wind))

    def records(self) -> dict:
        """What the flight's result keeps of its faults: ``faults``, the parsed faults of the
        schedule, and ``model_edits``, the model as each event left it (:class:`ModelEdits`:
        times [s], the rotors' gears (E, 4, 6), and the faults' air velocity (E, 3) [m/s, NED], NaN
        where no environment fault blew), from the pristine model at t = 0 on."""
        t = np.array([e[0] for e in self._edits])
        gear = np.array([e[1] for e in self._edits]).reshape(len(self._edits), *self._gear0.shape)
        wind = np.array([e[2] for e in self._edits]).reshape(len(self._edits), 3)
        return {"faults": list(self.faults), "model_edits": ModelEdits(t, gear, wind, self._air)}

    def _write(self, edit: ModelEdit) -> None:
        m = self._model
        m.actuator_gear[self._acts] = edit.gear
        if self._air:
            blowing = edit.density is not None
            m.opt.wind[:] = T_FLIP @ edit.wind_ned if blowing else self._wind0  # NED -> z-up world
            m.opt.density = edit.density if blowing else self._density0
        body_edited = bool(np.any(edit.com_shift_flu != 0.0) or edit.mass_factor != 1.0)
        if body_edited or self._body_edited:
            m.body_ipos[self._body] = self._ipos0 + edit.com_shift_flu
            m.body_mass[self._body] = self._mass0 * edit.mass_factor
            m.body_inertia[self._body] = self._inertia0 * edit.mass_factor
            # Derived constants (subtree masses and CoMs, ...) follow only after mj_setConst.
            # A scratch MjData keeps the flight's own data untouched.
            if self._scratch is None:
                self._scratch = mujoco.MjData(m)
            mujoco.mj_setConst(m, self._scratch)
            self._body_edited = body_edited

    def apply_command(self, t: float, u: np.ndarray) -> np.ndarray:
        """Rotor commands (4,) [V^2] as the command-hook faults pass them at time t [s] (stuck
        rotors frozen): the faults' levels at t, then their filters, in schedule order. For
        callers that step a plant themselves (the RL environment); the loop runs the same
        filters as components."""
        for f in self.faults:
            if f.hook == "command":
                usercode.call(f, "set_level", t, usercode.level(f, t))
                usercode.call(f, "filter", t, 0, t, u)
        return u
