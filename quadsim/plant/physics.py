"""The true plant: a thin object over MuJoCo's MjModel/MjData.

It takes rotor commands u [V^2] (rotor order 1-4), steps the physics, and returns the state in
the paper's frame (:mod:`quadsim.frames`). Physics runs at the model's timestep (default
1 kHz) with MuJoCo's RK4 integrator, set in the asset: the vehicle has no joint damping or
contacts in flight, so an explicit fourth-order scheme is both exact enough (it matches the
analytic model to ~1e-11 m over 5 s, see ``quadsim compare``) and cheaper than implicit ones.
"""

from __future__ import annotations

import mujoco
import numpy as np

from quadsim import mujoco_log
from quadsim.errors import ConfigError
from quadsim.frames import mujoco_to_paper, paper_to_mujoco
from quadsim.vehicle.model import Vehicle, is_descendant

INTEGRATORS = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

# Warnings that mean the simulation can no longer be trusted.
_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
#: Their indices into ``MjData.warning``, for compiled code.
INSTABILITY_WARNING_IDS = tuple(int(w) for w in _INSTABILITY_WARNINGS)


# MuJoCo's warnings as one line each on the ``quadsim.mujoco`` logger, and no MUJOCO_LOG.TXT
# (quadsim/__init__.py installs this on MuJoCo's import already; here it is explicit).
mujoco_log.install(mujoco)


class Plant:
    """MuJoCo plant of one vehicle.

    Args:
        vehicle: the loaded vehicle; its ``model`` is stepped (and edited by faults).
        timestep: physics step [s]; default the model's (0.001 for the X-pro).
        integrator: "rk4", "euler", "implicit" or "implicitfast"; default the model's.
    """

    def __init__(self, vehicle: Vehicle, timestep: float | None = None, integrator: str | None = None):
        self.vehicle = vehicle
        self.model = vehicle.model
        if timestep is not None:
            if not np.isfinite(timestep) or timestep <= 0:
                raise ConfigError(f"physics timestep must be a positive number of seconds, got {timestep}")
            self.model.opt.timestep = timestep
        if integrator is not None:
            if integrator not in INTEGRATORS:
                raise ConfigError(f"unknown integrator {integrator!r}; choose one of {', '.join(INTEGRATORS)}")
            self.model.opt.integrator = INTEGRATORS[integrator]
        self.data = mujoco.MjData(self.model)
        q, v = vehicle.qpos_adr, vehicle.qvel_adr
        # Views into MjData (no copies): qpos/qvel of the free joint and the rotor controls.
        self._qpos = self.data.qpos[q : q + 7]
        self._qvel = self.data.qvel[v : v + 6]
        self._acts = vehicle.actuator_ids
        self._contiguous_acts = bool(np.all(np.diff(self._acts) == 1))
        self._ctrl = self.data.ctrl[self._acts[0] : self._acts[-1] + 1] if self._contiguous_acts else None
        self._x = np.zeros(12)
        self._vehicle_geom = vehicle_geom_mask(self.model, vehicle.body_id)
        #: Live view of every MuJoCo warning's counter (MjData.warning[i].number), and a copy of
        #: the counters at the last reset; indexed by mjtWarning.
        self.warning_numbers = self.data.warning.number
        self.warnings_at_reset = np.zeros(len(self.warning_numbers), dtype=self.warning_numbers.dtype)

    @property
    def dt(self) -> float:
        """Physics timestep [s]."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, x0: np.ndarray | None = None, keyframe: str | None = "hover") -> np.ndarray:
        """Reset the simulation.

        Args:
            x0: paper-frame initial state (12,); if given it overrides the keyframe's pose.
            keyframe: name of a keyframe to start from (its qpos and ctrl), or None for qpos0.

        Returns:
            The paper-frame state after the reset.
        """
        mujoco.mj_resetData(self.model, self.data)
        if keyframe is not None:
            key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
            if key >= 0:
                mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        if x0 is not None:
            qpos, qvel = paper_to_mujoco(x0)
            self._qpos[:] = qpos
            self._qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)
        self.warnings_at_reset[:] = self.warning_numbers
        return self.state()

    def set_command(self, u: np.ndarray) -> None:
        """Write rotor commands u (4,) [V^2]; MuJoCo clamps them to the ctrlrange when stepping."""
        if self._ctrl is not None:
            self._ctrl[:] = u
        else:
            self.data.ctrl[self._acts] = u

    def command(self) -> np.ndarray:
        """The rotor commands as MuJoCo applies them: clipped to the ctrlrange [V^2]."""
        rng = self.model.actuator_ctrlrange[self._acts]
        return np.clip(self.data.ctrl[self._acts], rng[:, 0], rng[:, 1])

    def step(self, u: np.ndarray | None = None, n: int = 1) -> None:
        """Optionally set commands u [V^2], then advance the physics by n timesteps."""
        if u is not None:
            self.set_command(u)
        mujoco.mj_step(self.model, self.data, n)

    def state(self, out: np.ndarray | None = None) -> np.ndarray:
        """Paper-frame state x (12,), see :func:`quadsim.frames.mujoco_to_paper`."""
        return mujoco_to_paper(self._qpos, self._qvel, self._x if out is None else out)

    def unstable(self) -> bool:
        """True if MuJoCo raised an instability warning (bad qacc/qpos/qvel/ctrl) since reset."""
        now, then = self.warning_numbers, self.warnings_at_reset
        return any(now[w] > then[w] for w in INSTABILITY_WARNING_IDS)

    def loop_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Live views into MjData/MjModel for a compiled control loop:
        ``(qpos (7,), qvel (6,), ctrl (4,), ctrlrange (4, 2))`` of the free joint and the rotors.

        None if the rotor actuators are not contiguous in MuJoCo's actuator order (then no single
        view covers their controls and the loop takes the generic path)."""
        if not self._contiguous_acts:
            return None
        a0, a1 = self._acts[0], self._acts[-1] + 1
        return self._qpos, self._qvel, self._ctrl, self.model.actuator_ctrlrange[a0:a1]

    def free_joint_views(self) -> tuple[np.ndarray, np.ndarray]:
        """Live views of the vehicle's free joint: qvel (6,) (world linear velocity [m/s], body
        angular velocity [rad/s], MuJoCo z-up) and qfrc_applied (6,) (world force [N], body
        torque [N m]) for actuator-hook components."""
        v = self.vehicle.qvel_adr
        return self._qvel, self.data.qfrc_applied[v : v + 6]

    def vehicle_contacts(self) -> int:
        """Number of active contacts that involve a geom of the vehicle (e.g. it hit the floor).

        Cheap in flight: with no contact at all in the scene it returns at once."""
        if self.data.ncon == 0:
            return 0
        return vehicle_contacts(self.data, self._vehicle_geom)

    def in_contact(self) -> bool:
        """True if any geom of the vehicle touches something."""
        return self.vehicle_contacts() > 0


def vehicle_geom_mask(model: mujoco.MjModel, body_id: int) -> np.ndarray:
    """(ngeom,) bool: the geom belongs to the vehicle body or one of its descendants."""
    in_vehicle = np.array([is_descendant(model, b, body_id) for b in range(model.nbody)])
    return in_vehicle[model.geom_bodyid]


def vehicle_contacts(data: mujoco.MjData, vehicle_geom: np.ndarray) -> int:
    """Active contacts of ``data`` that involve a geom of the vehicle (mask from
    :func:`vehicle_geom_mask`)."""
    if data.ncon == 0:
        return 0
    geoms = data.contact.geom[: data.ncon]
    return int(np.count_nonzero(vehicle_geom[geoms[:, 0]] | vehicle_geom[geoms[:, 1]]))
