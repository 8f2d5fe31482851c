"""The lighter plant for bulk learning: MuJoCo's Euler integrator, and contacts off while airborne.

Two ``[plant]`` keys (and the preset ``light`` for both together), opt-in; unset, nothing is
built and a flight is the model file's plant bit for bit:

* ``integrator = "rk4" | "euler" | "implicit" | "implicitfast"``: MuJoCo's integrator for the
  flight (``model.opt.integrator``, set by name from :data:`quadsim.plant.physics.INTEGRATORS`);
  default the model file's (the X-pro's: RK4). MuJoCo's Euler is semi-implicit (velocity first,
  then position with the new velocity) and first order; one Euler step costs about a quarter of an
  RK4 step (RK4 evaluates the dynamics four times). Its trajectory error against RK4 is what
  ``quadsim compare --light`` reports.
* ``contacts = "on" | "off-airborne"``: with ``off-airborne`` MuJoCo's collision detection is
  switched off (``opt.disableflags`` with ``mjtDisableBit.mjDSBL_CONTACT``) whenever the vehicle
  is *provably airborne*, and back on before it can touch anything. "Airborne" means: no point
  of the vehicle's bounding sphere (centred on its body origin, radius the farthest collision
  geom's bounding sphere plus margins) can reach any collidable geom of the scene before the
  next check, given the vehicle's velocity now and a bound on its acceleration,
  ``a_max = 2 (|g| + F_max / m)`` with F_max the rotors' thrust at their command limits and m the
  vehicle's mass now (the factor 2 covers air loads, a CoM offset and mass faults between checks).
  The check runs at loop events (:meth:`AirborneContacts.next_change`), not every step: from the
  X-pro's 2 m hover about every 0.2 s. So a flight that would touch the ground has its contacts
  on by then, MuJoCo finds the contact itself and the loop reports the flight lost with the reason
  ``ground contact`` exactly as with contacts on; while contacts are off no contact could have
  existed, and the flight equals the one with contacts on bit for bit (MuJoCo's constraint solver
  has nothing to solve either way). A scene geom that moves (another body, a mocap body) or a
  vehicle with jointed parts keeps contacts on (the bound is not made for them); a model file
  that disables contacts itself keeps them off.

Both are model-hook components without a kernel: the compiled loop stays compiled, and the
settings reach every loop that builds the scenario's components (``quadsim run``, campaigns,
:mod:`quadsim.batch`, ``quadsim compare``, the RL environments' ``plant``/``plant_params``).
The component sets the options on the flight's own model at each reset (each :class:`Rollout`
loads its vehicle; a vehicle passed to several flights keeps the options of the last one).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from quadsim.errors import ConfigError
from quadsim.loop.components import BuildContext, builder, checker, plant_keys
from quadsim.loop.hooks import Component, FlightContext
from quadsim.plant.physics import INTEGRATORS, vehicle_geom_mask
from quadsim.vehicle.model import is_descendant

#: The ``[plant]`` keys of this module.
KEYS = ("integrator", "contacts")
#: Values of ``contacts``: MuJoCo's collision every step, or off while the vehicle is airborne.
CONTACT_MODES = ("on", "off-airborne")
#: The preset that asks for both (the paper's ideal actuator, Euler, contacts off while airborne).
LIGHT_PRESET = "light"
LIGHT = {"integrator": "euler", "contacts": "off-airborne"}
#: Safety factor on the acceleration bound (see the module docstring).
ACCEL_SAFETY = 2.0
#: [s] longest time between two checks (the velocity is read again at least this often).
MAX_INTERVAL = 1.0
#: [s] how often the check runs while contacts are on (near the ground).
ON_INTERVAL = 0.05
_CONTACT_BIT = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


def light_settings(scenario) -> dict[str, str]:
    """The integrator and contact mode a scenario asks for (``light`` preset first, then its
    ``[plant]`` keys), only the keys that are set; ConfigError (one line) on a bad value."""
    out: dict[str, str] = dict(LIGHT) if scenario.plant == LIGHT_PRESET else {}
    for key, value in scenario.plant_params:
        if key in KEYS:
            out[key] = value
    for key, value in out.items():
        choices = tuple(INTEGRATORS) if key == "integrator" else CONTACT_MODES
        if not isinstance(value, str) or value not in choices:
            raise ConfigError(f"plant setting {key} must be one of {', '.join(choices)}, got {value!r}")
    return out


plant_keys(*KEYS)


@checker
def _check(scenario) -> None:
    light_settings(scenario)


class Integrator(Component):
    """Sets MuJoCo's integrator of the flight's model at reset (by name)."""

    hook = "model"

    def __init__(self, name: str):
        self.name = name

    def reset(self, ctx: FlightContext) -> None:
        ctx.model.opt.integrator = INTEGRATORS[self.name]


class AirborneContacts(Component):
    """MuJoCo's collision detection off while the vehicle cannot touch anything (module docstring)."""

    hook = "model"

    def __init__(self) -> None:
        self._next = math.inf
        self.contacts_on = True
        #: (time [s], on) at each switch of the last flight, for tests and reports.
        self.switches: list[tuple[float, bool]] = []

    def reset(self, ctx: FlightContext) -> None:
        model, data, v = ctx.model, ctx.data, ctx.vehicle
        self._model, self._data, self._body = model, data, v.body_id
        self._dt = float(ctx.dt)
        self._q, self._v = v.qpos_adr, v.qvel_adr
        self._acts = v.actuator_ids
        self.switches = []
        if not hasattr(self, "_file_off"):  # the model file's own setting, before this component's edits
            self._file_off = bool(model.opt.disableflags & _CONTACT_BIT)
        if self._file_off:  # contacts are off throughout already: nothing to switch
            self.contacts_on, self._possible, self._next = False, False, math.inf
            return
        self._possible = self._prepare(model, data, v.body_id)
        self._set(0.0, True)
        self._next = 0.0
        self.update(0.0)

    def _prepare(self, model, data, body: int) -> bool:
        """Bounding radius and the scene's static obstacles; False if the bound does not apply."""
        mine = vehicle_geom_mask(model, body)
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        own = np.flatnonzero(mine & collides)
        if own.size == 0:
            return False
        for b in range(model.nbody):
            if b != body and is_descendant(model, b, body) and model.body_jntnum[b] > 0:
                return False  # jointed parts: their geoms move relative to the body origin
        # A geom pair collides if contype of one and conaffinity of the other share a bit.
        ct, ca = model.geom_contype, model.geom_conaffinity
        others = [g for g in np.flatnonzero(~mine & collides)
                  if any((ct[g] & ca[o]) or (ct[o] & ca[g]) for o in own)]
        origin = data.xpos[body]
        offsets = np.linalg.norm(data.geom_xpos[own] - origin, axis=1)
        self._radius = float(np.max(offsets + model.geom_rbound[own] + model.geom_margin[own]))
        planes, spheres = [], []
        for g in others:
            b = int(model.geom_bodyid[g])
            if model.body_weldid[b] != 0 or any(model.body_mocapid[a] >= 0 for a in _chain(model, b)):
                return False  # a moving obstacle
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                n = data.geom_xmat[g].reshape(3, 3)[:, 2].copy()
                planes.append((*n, float(n @ data.geom_xpos[g]) + float(model.geom_margin[g])))
            else:
                spheres.append((*data.geom_xpos[g], float(model.geom_rbound[g] + model.geom_margin[g])))
        self._planes = np.array(planes, dtype=float).reshape(-1, 4)
        self._spheres = np.array(spheres, dtype=float).reshape(-1, 4)
        return True

    def clearance(self) -> float:
        """[m] the least distance from the vehicle's bounding sphere to any obstacle now (inf: none)."""
        p = self._data.qpos[self._q:self._q + 3]
        d = math.inf
        if len(self._planes):
            d = min(d, float(np.min(self._planes[:, :3] @ p - self._planes[:, 3])))
        if len(self._spheres):
            d = min(d, float(np.min(np.linalg.norm(self._spheres[:, :3] - p, axis=1) - self._spheres[:, 3])))
        return d - self._radius

    def accel_bound(self) -> float:
        """[m/s^2] the bound on the body origin's acceleration (module docstring)."""
        m = self._model
        mass = float(m.body_subtreemass[self._body])
        gear = np.linalg.norm(m.actuator_gear[self._acts, :3], axis=1)
        limit = np.max(np.abs(m.actuator_ctrlrange[self._acts]), axis=1)
        g = float(np.linalg.norm(m.opt.gravity))
        return ACCEL_SAFETY * (g + float(gear @ limit) / max(mass, 1e-9))

    def next_change(self) -> float:
        return self._next

    def update(self, t: float) -> None:
        if not self._possible:
            self._next = math.inf
            return
        d = self.clearance()
        speed = float(np.linalg.norm(self._data.qvel[self._v:self._v + 3]))
        a = self.accel_bound()
        # Earliest time the sphere can touch: speed tau + a tau^2 / 2 = d. The check may run up to
        # one control period after it is due, so two periods are kept in hand.
        reach = (-speed + math.sqrt(speed * speed + 2.0 * a * d)) / a if d > 0 else 0.0
        lead = 2.0 * self._dt
        if reach <= 2.0 * lead:
            self._set(t, True)
            self._next = t + ON_INTERVAL
        else:
            self._set(t, False)
            self._next = t + min(reach - lead, MAX_INTERVAL)

    def _set(self, t: float, on: bool) -> None:
        if on == self.contacts_on and self.switches:
            return
        opt = self._model.opt
        opt.disableflags = (opt.disableflags & ~_CONTACT_BIT) if on else (opt.disableflags | _CONTACT_BIT)
        self.contacts_on = on
        self.switches.append((float(t), on))


def _chain(model, b: int):
    """Body b and its ancestors up to (not including) the world body."""
    while b > 0:
        yield b
        b = int(model.body_parentid[b])


@builder
def _build(ctx: BuildContext) -> list[Component]:
    settings = light_settings(ctx.scenario)
    out: list[Component] = []
    if "integrator" in settings:
        out.append(Integrator(settings["integrator"]))
    if settings.get("contacts") == "off-airborne":
        out.append(AirborneContacts())
    return out

