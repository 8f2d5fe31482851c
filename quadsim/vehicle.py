"""Loading a quadrotor MJCF model and reading its physical parameters from it.

The analytic model and the controllers take their numbers (mass, inertia, rotor positions,
k_f, k_tau, spin signs, command limits) from :class:`VehicleParams`, which is computed from the
compiled MuJoCo model, never typed a second time. Any MJCF quadrotor with one free body and
four site actuators works; the actuators are taken as rotors 1-4 in declaration order.

Variants (rotor kind, payload) are built from the one asset with MuJoCo's spec API
(:class:`mujoco.MjSpec`), not by copying XML.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from quadsim.errors import ConfigError, ModelError, one_line
from quadsim.frames import T_FLIP

#: The Draganfly X-pro scene (vehicle + floor + light).
ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
DEFAULT_MODEL = ASSETS_DIR / "draganfly_xpro" / "scene.xml"

RotorDirection = Literal["bidirectional", "unidirectional"]
ROTOR_DIRECTIONS: tuple[str, ...] = ("bidirectional", "unidirectional")
N_ROTORS = 4


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of a four-rotor vehicle, all in the paper's body FRD frame.

    Attributes:
        mass: total mass of the vehicle's subtree [kg].
        gravity: magnitude of gravity [m/s^2].
        inertia: (3, 3) inertia about the centre of mass, body FRD axes [kg m^2].
        com: (3,) centre of mass relative to the body origin, body FRD [m].
        rotor_positions: (4, 3) rotor site positions relative to the body origin, FRD [m].
        wrench: (6, 4) body force [N] and moment about the CoM [N m] per unit command [V^2],
            FRD; column i is rotor i's ``[Fx Fy Fz L M N]``.
        ctrl_range: (4, 2) command limits [V^2] (squared voltage with sign, u = v|v|).
        rotor_direction: "bidirectional" (reversible ESCs) or "unidirectional" (u >= 0).
    """

    mass: float
    gravity: float
    inertia: np.ndarray
    com: np.ndarray
    rotor_positions: np.ndarray
    wrench: np.ndarray
    ctrl_range: np.ndarray
    rotor_direction: str

    @property
    def mixing(self) -> np.ndarray:
        """(4, 4) map from commands u [V^2] to ``[T, L, M, N]``, the paper's Eq. (6) times k_f.

        T = -Fz_FRD is the total thrust [N]; L, M, N the FRD moments about the CoM [N m].
        """
        return np.vstack([-self.wrench[2], self.wrench[3:6]])

    @property
    def thrust_coefficients(self) -> np.ndarray:
        """(4,) k_f of each rotor [N/V^2]: thrust along -z_FRD per unit command."""
        return -self.wrench[2].copy()

    @property
    def torque_coefficients(self) -> np.ndarray:
        """(4,) signed reaction-torque coefficients about +z_FRD [N m/V^2] (lever arm excluded)."""
        lever = np.cross(self.rotor_positions - self.com, self.wrench[0:3].T).T
        return self.wrench[5] - lever[2]

    @property
    def spin_signs(self) -> np.ndarray:
        """(4,) sign of each rotor's reaction torque about +z_FRD: -1, +1, -1, +1 for the X-pro."""
        return np.sign(self.torque_coefficients)

    @property
    def arm_lengths(self) -> np.ndarray:
        """(4,) horizontal distance of each rotor axis from the CoM [m] (the paper's l)."""
        return np.linalg.norm((self.rotor_positions - self.com)[:, 0:2], axis=1)

    @property
    def weight(self) -> float:
        """m g [N]."""
        return self.mass * self.gravity

    def hover_command(self) -> np.ndarray:
        """(4,) minimum-norm commands [V^2] with thrust = weight and zero moments (the trim)."""
        target = np.array([self.weight, 0.0, 0.0, 0.0])
        u, *_ = np.linalg.lstsq(self.mixing, target, rcond=None)
        return u


@dataclass(frozen=True)
class Vehicle:
    """A compiled vehicle: the MuJoCo model, the ids quadsim needs, and its parameters.

    Attributes:
        model: the compiled MjModel (the plant; faults edit it in place).
        body_id: id of the free body.
        qpos_adr, qvel_adr: start of the free joint in qpos (7 entries) and qvel (6 entries).
        actuator_ids: (4,) actuator ids in rotor order 1-4.
        site_ids: (4,) rotor site ids in rotor order.
        params: the parameters read from ``model`` when it was loaded.
        source: the file it was loaded from.
    """

    model: mujoco.MjModel
    body_id: int
    qpos_adr: int
    qvel_adr: int
    actuator_ids: np.ndarray
    site_ids: np.ndarray
    params: VehicleParams
    source: Path

    @property
    def rotor_direction(self) -> str:
        return self.params.rotor_direction


def _site_actuators(model: mujoco.MjModel) -> list[int]:
    return [i for i in range(model.nu) if model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_SITE]


def load_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """Parse an MJCF file into an editable spec; ModelError with one line if it cannot be read."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line parser message
        first = one_line(exc) or type(exc).__name__
        raise ModelError(f"cannot parse model {path}: {first}") from None


def load_vehicle(
    path: str | Path | None = None,
    rotor_direction: str = "bidirectional",
    payload: float = 0.0,
) -> Vehicle:
    """Load an MJCF quadrotor (see :func:`_load_vehicle`); every call returns its own copy of
    the MjModel (faults edit it in place), but a file already compiled in this process, unchanged
    on disk, is not parsed and compiled again (~40 ms saved per rollout in a campaign)."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = (str(path), 0, 0)  # _load_vehicle raises the one-line ModelError
    cached = _load_cached(key, rotor_direction, float(payload))
    return replace(cached, model=copy.copy(cached.model))


@functools.lru_cache(maxsize=32)
def _load_cached(key: tuple[str, int, int], rotor_direction: str, payload: float) -> Vehicle:
    return _load_vehicle(key[0], rotor_direction, payload)


def _load_vehicle(
    path: str | Path | None = None,
    rotor_direction: str = "bidirectional",
    payload: float = 0.0,
) -> Vehicle:
    """Load an MJCF quadrotor, set its rotor kind and optional payload, and read its parameters.

    Args:
        path: MJCF file; default the Draganfly X-pro scene.
        rotor_direction: "bidirectional" keeps symmetric limits [-u_max, u_max] (u_max from the
            model's ctrlrange); "unidirectional" narrows them to [0, u_max].
        payload: extra point mass at the centre of mass [kg] (inertia unchanged).

    Raises:
        ModelError: missing/malformed file, no single free body, not four site actuators.
        ConfigError: unknown rotor direction or negative payload.
    """
    if rotor_direction not in ROTOR_DIRECTIONS:
        raise ConfigError(
            f"unknown rotor direction {rotor_direction!r}; choose one of {', '.join(ROTOR_DIRECTIONS)}"
        )
    if not np.isfinite(payload) or payload < 0:
        raise ConfigError(f"payload must be a finite mass >= 0 kg, got {payload}")
    path = Path(path) if path is not None else DEFAULT_MODEL
    spec = load_spec(path)
    try:
        model = spec.compile()
    except Exception as exc:
        first = one_line(exc) or type(exc).__name__
        raise ModelError(f"cannot compile model {path}: {first}") from None

    free_joints = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free_joints) != 1:
        raise ModelError(f"model {path} has {len(free_joints)} free joints; a vehicle needs exactly 1")
    acts = _site_actuators(model)
    if len(acts) != N_ROTORS:
        raise ModelError(f"model {path} has {len(acts)} site actuators; a quadrotor needs {N_ROTORS}")

    # Rotor kind and payload are edits of the spec, then one recompilation.
    body_id = int(model.jnt_bodyid[free_joints[0]])
    body_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id)
    for a in acts:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        if name is None:
            raise ModelError(f"model {path}: rotor actuators must be named")
        u_max = float(np.max(np.abs(model.actuator_ctrlrange[a])))
        if not model.actuator_ctrllimited[a] or u_max <= 0:
            raise ModelError(f"model {path}: actuator {name!r} needs a ctrlrange (the motor limits)")
        act_spec = spec.actuator(name)
        act_spec.ctrlrange = [-u_max, u_max] if rotor_direction == "bidirectional" else [0.0, u_max]
    if payload:
        if body_name is None:
            raise ModelError(f"model {path}: the free body must be named to add a payload")
        spec.body(body_name).mass = spec.body(body_name).mass + payload
    model = spec.compile()

    site_ids = np.array([model.actuator_trnid[a, 0] for a in acts], dtype=int)
    params = read_params(model, body_id, np.array(acts), site_ids, rotor_direction)
    jnt = free_joints[0]
    return Vehicle(
        model=model,
        body_id=body_id,
        qpos_adr=int(model.jnt_qposadr[jnt]),
        qvel_adr=int(model.jnt_dofadr[jnt]),
        actuator_ids=np.array(acts, dtype=int),
        site_ids=site_ids,
        params=params,
        source=path,
    )


def read_params(
    model: mujoco.MjModel,
    body_id: int,
    actuator_ids: np.ndarray,
    site_ids: np.ndarray,
    rotor_direction: str,
) -> VehicleParams:
    """Read mass, inertia, rotor geometry and gears from a compiled model (at the model's
    current constants, so it also reads a model a fault has edited).

    Kinematics is evaluated with the free body at the world origin and unrotated, so world
    positions equal body-frame positions (FLU); results are converted to FRD.
    """
    data = mujoco.MjData(model)
    jnt = int(model.body_jntadr[body_id])
    adr = int(model.jnt_qposadr[jnt])
    data.qpos[adr : adr + 7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)

    origin = data.xpos[body_id].copy()
    # All bodies in the vehicle's subtree (rotor bodies of a user's model included).
    subtree = [b for b in range(model.nbody) if is_descendant(model, b, body_id)]
    masses = model.body_mass[subtree]
    mass = float(masses.sum())
    if mass <= 0:
        raise ModelError("vehicle has no mass")
    com_flu = (masses[:, None] * data.xipos[subtree]).sum(axis=0) / mass - origin
    inertia_flu = np.zeros((3, 3))
    for b, m_b in zip(subtree, masses):
        rot = data.ximat[b].reshape(3, 3)
        r = data.xipos[b] - origin - com_flu
        inertia_flu += rot @ np.diag(model.body_inertia[b]) @ rot.T
        inertia_flu += m_b * (r @ r * np.eye(3) - np.outer(r, r))

    wrench_flu = np.zeros((6, len(actuator_ids)))
    positions_flu = np.zeros((len(actuator_ids), 3))
    for i, (a, s) in enumerate(zip(actuator_ids, site_ids)):
        rot = data.site_xmat[s].reshape(3, 3)
        pos = data.site_xpos[s] - origin
        force = rot @ model.actuator_gear[a, 0:3]
        torque = rot @ model.actuator_gear[a, 3:6] + np.cross(pos - com_flu, force)
        wrench_flu[0:3, i] = force
        wrench_flu[3:6, i] = torque
        positions_flu[i] = pos

    wrench = np.vstack([T_FLIP @ wrench_flu[0:3], T_FLIP @ wrench_flu[3:6]])
    params = VehicleParams(
        mass=mass,
        gravity=float(np.linalg.norm(model.opt.gravity)),
        inertia=T_FLIP @ inertia_flu @ T_FLIP,
        com=T_FLIP @ com_flu,
        rotor_positions=positions_flu @ T_FLIP,
        wrench=wrench,
        ctrl_range=model.actuator_ctrlrange[actuator_ids].copy(),
        rotor_direction=rotor_direction,
    )
    for arr in (params.inertia, params.com, params.rotor_positions, params.wrench, params.ctrl_range):
        arr.flags.writeable = False
    return params


def is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or lies in its subtree (every body does when root is the world, 0)."""
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0 and body == 0
