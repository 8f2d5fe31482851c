"""Loading a quadrotor MJCF model and reading its physical parameters from it.

The analytic model and the controllers take their numbers (mass, inertia, rotor positions,
k_f, k_tau, spin signs, command limits) from :class:`VehicleParams`, which is computed from the
compiled MuJoCo model, never typed a second time. Any MJCF quadrotor with one free body and
four site actuators works; the actuators are taken as rotors 1-4 in declaration order.

Loading also *checks* the model (:func:`check_vehicle`): what cannot be flown (not four rotor
actuators, a rotor without a thrust axis, at the centre of mass or sharing a point with another,
a zero or non-finite gear, a mixing matrix that has lost an axis, no hover within the command
limits) raises :class:`~quadsim.errors.ModelError` with one line naming the rotor or axis; what
is odd but flyable becomes one-line warnings in :attr:`Vehicle.warnings`, which the commands print
on stderr. The command limits are honoured as the file writes them unless a rotor direction is
asked for (:func:`load_vehicle`). :func:`describe` returns everything as a JSON-ready dict
(``quadsim vehicle``).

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

from quadsim.errors import ConfigError, ModelError, no_nul, one_line
from quadsim.frames import T_FLIP
from quadsim.params import ROTOR_DIRECTIONS, VehicleParams  # noqa: F401 (re-exported)

#: The Draganfly X-pro scene (vehicle + floor + light).
ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
DEFAULT_MODEL = ASSETS_DIR / "draganfly_xpro" / "scene.xml"

RotorDirection = Literal["bidirectional", "unidirectional"]
N_ROTORS = 4

#: Condition number of the row-normalised mixing matrix above which a model is warned about
#: (1 for the X-pro's plus layout and for any symmetric X layout: its rows are orthogonal).
CONDITION_WARNING = 50.0
#: Hover margin (distance of the hover command to the nearest limit, as a fraction of the
#: command range) below which a model is warned about.
HOVER_MARGIN_WARNING = 0.10
#: Horizontal distance of the CoM from the rotors' centre, as a fraction of the mean arm
#: length, above which a model is warned about.
COM_OFFSET_WARNING = 0.01
#: Distances [m] below which a rotor counts as "at the centre of mass" / two rotors as "at one point".
MIN_ARM = 1e-3
MIN_SEPARATION = 1e-3
#: Relative singular-value tolerance of the mixing matrix's rank.
RANK_TOL = 1e-8
AXES = ("thrust", "roll", "pitch", "yaw")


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
        file_ctrl_range: (4, 2) the command limits as the file writes them [ctrl units].
        file_rotor_direction: "unidirectional" if the file's limits are one-way (lower limit
            >= 0 on every rotor), else "bidirectional".
        warnings: one-line warnings about what is odd but flyable (see :func:`check_vehicle`).
    """

    model: mujoco.MjModel
    body_id: int
    qpos_adr: int
    qvel_adr: int
    actuator_ids: np.ndarray
    site_ids: np.ndarray
    params: VehicleParams
    source: Path
    file_ctrl_range: np.ndarray | None = None
    file_rotor_direction: str = "bidirectional"
    warnings: tuple[str, ...] = ()

    @property
    def rotor_direction(self) -> str:
        return self.params.rotor_direction


def load_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """Parse an MJCF file into an editable spec; ModelError with one line if it cannot be read."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    no_nul(path, "model file", ModelError)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line parser message
        first = one_line(exc) or type(exc).__name__
        raise ModelError(f"cannot parse model {path}: {first}") from None


def load_vehicle(
    path: str | Path | None = None,
    rotor_direction: str | None = None,
    payload: float = 0.0,
) -> Vehicle:
    """Load an MJCF quadrotor (see :func:`_load_vehicle`); every call returns its own copy of
    the MjModel (faults edit it in place), but a file already compiled in this process, unchanged
    on disk, is not parsed and compiled again (~40 ms saved per rollout in a campaign)."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    no_nul(path, "model file", ModelError)
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = (str(path), 0, 0)  # _load_vehicle raises the one-line ModelError
    cached = _load_cached(key, rotor_direction, float(payload))
    return replace(cached, model=copy.copy(cached.model))


@functools.lru_cache(maxsize=32)
def _load_cached(key: tuple[str, int, int], rotor_direction: str | None, payload: float) -> Vehicle:
    return _load_vehicle(key[0], rotor_direction, payload)


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def _rotor(model: mujoco.MjModel, acts: list[int], i: int) -> str:
    """``rotor 2 ('rotor2')``: a rotor by its number (1-4) and its actuator's name."""
    return f"rotor {i + 1} ({_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, acts[i])!r})"


def file_rotor_direction(ctrl_range: np.ndarray) -> str:
    """"unidirectional" if every rotor's lower command limit is >= 0 (one-way ESCs), else
    "bidirectional". ModelError if the rotors disagree (quadsim flies one kind at a time)."""
    one_way = np.asarray(ctrl_range)[:, 0] >= 0
    if one_way.all():
        return "unidirectional"
    if not one_way.any():
        return "bidirectional"
    ones = ", ".join(str(i + 1) for i in np.flatnonzero(one_way))
    raise ModelError(f"rotors {ones} have one-way command limits and the others two-way; "
                     "quadsim needs one kind for all four")


def _check_actuators(model: mujoco.MjModel) -> list[int]:
    """The four rotor actuators (site actuators with a finite, non-zero gear that has a force
    part), or ModelError naming what is wrong (message without the file name)."""
    site_trn = mujoco.mjtTrn.mjTRN_SITE
    others = [a for a in range(model.nu) if model.actuator_trntype[a] != site_trn]
    acts = [a for a in range(model.nu) if model.actuator_trntype[a] == site_trn]
    if others:
        a = others[0]
        kind = mujoco.mjtTrn(int(model.actuator_trntype[a])).name.removeprefix("mjTRN_").lower()
        raise ModelError(f"actuator {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r} acts on a {kind}, "
                         "not a rotor site; each rotor must be one site actuator with a thrust axis")
    if len(acts) != N_ROTORS:
        raise ModelError(f"{len(acts)} site actuators; a quadrotor needs {N_ROTORS}")
    gears = model.actuator_gear[acts]
    sites = [int(model.actuator_trnid[a, 0]) for a in acts]
    for i in range(N_ROTORS):
        if not np.all(np.isfinite(gears[i])):
            raise ModelError(f"{_rotor(model, acts, i)} has a non-finite gear {gears[i].tolist()}")
        if not np.any(gears[i]):
            raise ModelError(f"{_rotor(model, acts, i)} has a zero gear: it gives no thrust and no torque")
    no_force = [i for i in range(N_ROTORS) if not np.any(gears[i, 0:3])]
    if no_force and len(set(sites)) < N_ROTORS:
        site = _name(model, mujoco.mjtObj.mjOBJ_SITE, sites[no_force[0]])
        raise ModelError(f"the actuators are a body wrench, not four rotors: {_rotor(model, acts, no_force[0])} "
                         f"is a pure moment on site {site!r}, shared with another actuator; "
                         "quadsim needs one site actuator per rotor, each with a thrust axis")
    if no_force:
        raise ModelError(f"{_rotor(model, acts, no_force[0])} has no thrust axis: its gear has no force part")
    for i in range(N_ROTORS):
        for j in range(i + 1, N_ROTORS):
            if sites[i] == sites[j]:
                site = _name(model, mujoco.mjtObj.mjOBJ_SITE, sites[i])
                raise ModelError(f"rotors {i + 1} and {j + 1} act on one site {site!r}: two rotors at one point")
    for i in range(N_ROTORS):
        if not model.actuator_ctrllimited[acts[i]] or not np.all(np.isfinite(model.actuator_ctrlrange[acts[i]])):
            raise ModelError(f"{_rotor(model, acts, i)} needs a finite ctrlrange (the motor limits)")
        lo, hi = model.actuator_ctrlrange[acts[i]]
        if hi <= 0 or hi <= lo:
            raise ModelError(f"{_rotor(model, acts, i)} has ctrlrange [{lo:g}, {hi:g}]: "
                             "it needs an upper limit > 0 (the motor limits)")
    return acts


def _load_vehicle(
    path: str | Path | None = None,
    rotor_direction: str | None = None,
    payload: float = 0.0,
) -> Vehicle:
    """Load an MJCF quadrotor, set its rotor kind and optional payload, read its parameters
    and check them (:func:`check_vehicle`).

    Args:
        path: MJCF file; default the Draganfly X-pro scene.
        rotor_direction: None (default) keeps the command limits as the file writes them;
            "bidirectional" makes them symmetric [-u_max, u_max] (u_max the file's upper limit;
            on a file with one-way limits this changes the vehicle's physics and is warned
            about); "unidirectional" narrows them to [0, u_max].
        payload: extra point mass at the centre of mass [kg] (inertia unchanged).

    Raises:
        ModelError: missing/malformed file, or a model that cannot be flown (one line naming
            the rotor or axis).
        ConfigError: unknown rotor direction or negative payload.
    """
    if rotor_direction is not None and rotor_direction not in ROTOR_DIRECTIONS:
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
    try:
        acts = _check_actuators(model)
        file_range = model.actuator_ctrlrange[acts].copy()
        file_direction = file_rotor_direction(file_range)
    except ModelError as exc:
        raise ModelError(f"model {path}: {exc}") from None
    direction = file_direction if rotor_direction is None else rotor_direction

    # Rotor kind and payload are edits of the spec, then one recompilation.
    body_id = int(model.jnt_bodyid[free_joints[0]])
    body_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id)
    for i, a in enumerate(acts):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        if name is None:
            raise ModelError(f"model {path}: rotor actuators must be named")
        lo, hi = (float(v) for v in file_range[i])
        if rotor_direction is None:
            new = [lo, hi]  # as written
        elif rotor_direction == "bidirectional":
            new = [-max(abs(lo), hi), max(abs(lo), hi)]
        else:
            new = [0.0, hi]
        spec.actuator(name).ctrlrange = new
    if payload:
        if body_name is None:
            raise ModelError(f"model {path}: the free body must be named to add a payload")
        spec.body(body_name).mass = spec.body(body_name).mass + payload
    model = spec.compile()

    site_ids = np.array([model.actuator_trnid[a, 0] for a in acts], dtype=int)
    params = read_params(model, body_id, np.array(acts), site_ids, direction)
    file_range.flags.writeable = False
    jnt = free_joints[0]
    vehicle = Vehicle(
        model=model,
        body_id=body_id,
        qpos_adr=int(model.jnt_qposadr[jnt]),
        qvel_adr=int(model.jnt_dofadr[jnt]),
        actuator_ids=np.array(acts, dtype=int),
        site_ids=site_ids,
        params=params,
        source=path,
        file_ctrl_range=file_range,
        file_rotor_direction=file_direction,
    )
    try:
        from quadsim.vehicle_checks import check_vehicle

        warnings = check_vehicle(vehicle)
    except ModelError as exc:
        raise ModelError(f"model {path}: {exc}") from None
    return replace(vehicle, warnings=tuple(warnings))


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


# ------------------------------------------------------------------------------------ checks


#: The checks and the description, in :mod:`quadsim.vehicle_checks`, importable from here too.
_CHECKS = ("authority", "check_vehicle", "describe", "hover_margin", "lost_axis", "mixing_rank", "normalised_mixing")


def __getattr__(name: str):
    if name in _CHECKS:
        from quadsim import vehicle_checks

        return getattr(vehicle_checks, name)
    raise AttributeError(f"module 'quadsim.vehicle' has no attribute {name!r}")
