"""The vehicle in rerun's 3D view: its geoms, rotor frames and thrust arrows, the thrust gains over
a flight, the static scene and the wind arrow; the ``time`` timeline's column and colour helpers
shared by saved recordings and live streams.

Frames and entities are described in :mod:`quadsim.viz.log`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr

from quadsim import frames
from quadsim.vehicle.model import Vehicle, is_descendant

APPLICATION_ID = "quadsim"
TIMELINE = "time"
#: MuJoCo's viewers show geom groups 0-2 by default; group 3 and up (collision) are not drawn.
VISIBLE_GEOM_GROUPS = 3

_GREEN = np.array([40, 190, 70, 255], dtype=np.uint8)
_RED = np.array([230, 40, 40, 255], dtype=np.uint8)
_GREY = np.array([150, 150, 150, 255], dtype=np.uint8)
#: Thrusts smaller than this [N] draw a grey arrow (no thrust to speak of).
_ZERO_THRUST = 1e-9


# --------------------------------------------------------------------------------------------
# The vehicle as rerun sees it: geoms and rotors in the body frame (MuJoCo FLU).


@dataclass(frozen=True)
class Geom:
    """One MJCF geom of the vehicle, in the vehicle body's frame (FLU).

    Attributes:
        name: the geom's name, or ``geomID`` if unnamed.
        type: a ``mujoco.mjtGeom`` value.
        pos: (3,) centre [m], body FLU.
        quat: (4,) orientation (w, x, y, z), geom -> body.
        size: (3,) MuJoCo size parameters (meaning depends on type).
        rgba: (4,) colour in [0, 1] (the material's if the geom uses its default rgba).
    """

    name: str
    type: int
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class VehicleDrawing:
    """What the 3D view needs of a vehicle, read once from its MjModel.

    Attributes:
        geoms: visible geoms of the vehicle's subtree, body frame.
        rotor_positions: (4, 3) rotor site positions [m], body FLU.
        site_rot: (4, 3, 3) rotor site frame -> body FLU rotations.
        nominal_gear: (4, 6) nominal actuator gears (force part rebuilt from ``params``; the
            torque part is not drawn and is left zero).
        nominal_thrust: (4, 3) nominal thrust per unit command [N/V^2], body FLU.
        thrust_scale: arrow length per newton [m/N]: half an arm at hover thrust.
    """

    geoms: tuple[Geom, ...]
    rotor_positions: np.ndarray
    site_rot: np.ndarray
    nominal_gear: np.ndarray
    nominal_thrust: np.ndarray
    thrust_scale: float


def vehicle_drawing(vehicle: Vehicle) -> VehicleDrawing:
    """Read the vehicle's geoms and rotor frames from its model (ids looked up, not assumed).

    Kinematics is evaluated in a scratch MjData with the free body at the origin, unrotated,
    so world poses are body poses; geoms of child bodies are included.
    """
    model = vehicle.model
    data = mujoco.MjData(model)
    data.qpos[vehicle.qpos_adr : vehicle.qpos_adr + 7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(model, data)
    body_pos = data.xpos[vehicle.body_id].copy()
    body_rot = data.xmat[vehicle.body_id].reshape(3, 3).copy()

    subtree = {b for b in range(model.nbody) if is_descendant(model, b, vehicle.body_id)}
    default_rgba = np.array([0.5, 0.5, 0.5, 1.0])
    geoms = []
    for g in range(model.ngeom):
        if int(model.geom_bodyid[g]) not in subtree or int(model.geom_group[g]) >= VISIBLE_GEOM_GROUPS:
            continue
        rot = body_rot.T @ data.geom_xmat[g].reshape(3, 3)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        rgba = model.geom_rgba[g].astype(float)
        mat = int(model.geom_matid[g])
        if mat >= 0 and np.allclose(rgba, default_rgba):
            rgba = model.mat_rgba[mat].astype(float)
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        geoms.append(Geom(name, int(model.geom_type[g]), body_rot.T @ (data.geom_xpos[g] - body_pos),
                          quat, model.geom_size[g].astype(float).copy(), rgba))

    sites = vehicle.site_ids
    rotor_positions = np.array([body_rot.T @ (data.site_xpos[s] - body_pos) for s in sites])
    site_rot = np.array([body_rot.T @ data.site_xmat[s].reshape(3, 3) for s in sites])
    # params.wrench[0:3] is each rotor's force per unit command in body FRD at the nominal gear.
    nominal_thrust = (frames.T_FLIP @ np.asarray(vehicle.params.wrench[0:3])).T  # (4, 3) FLU
    nominal_gear = np.zeros((len(sites), 6))
    nominal_gear[:, 0:3] = np.einsum("iba,ib->ia", site_rot, nominal_thrust)  # site frame
    p = vehicle.params
    hover_thrust = p.weight / len(sites)
    scale = 0.5 * float(np.mean(p.arm_lengths)) / hover_thrust if hover_thrust > 0 else 0.05
    return VehicleDrawing(tuple(geoms), rotor_positions, site_rot, nominal_gear, nominal_thrust, scale)


def _time_column(t) -> rr.TimeColumn:
    """The ``time`` timeline for times t [s], rounded to whole nanoseconds (rerun would
    truncate float seconds, turning 1.025 s into 1.024999999 s)."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """rerun order (x, y, z, w) from MuJoCo's (w, x, y, z); works on (4,) and (N, 4)."""
    return np.roll(np.asarray(quat_wxyz, dtype=float), -1, axis=-1)


def _rgba8(rgba: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(rgba) * 255.0), 0, 255).astype(np.uint8)


def log_static_scene(rec: rr.RecordingStream, drawing: VehicleDrawing) -> None:
    """World axes, the vehicle's geoms and the thrust arrows' origins (static)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for g in drawing.geoms:
        path = f"world/vehicle/geometry/{g.name}"
        q = _xyzw(g.quat)
        color = _rgba8(g.rgba)
        if g.type == mujoco.mjtGeom.mjGEOM_BOX:
            arch = rr.Boxes3D(half_sizes=[g.size], centers=[g.pos], quaternions=[q], colors=[color],
                              fill_mode="solid")
        elif g.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
            # MuJoCo: centred, half-length size[1] along the geom z; rerun: from its translation
            # along +z for `length`.
            half = g.size[1]
            axis = _quat_rotate(g.quat, np.array([0.0, 0.0, 1.0]))
            arch = rr.Capsules3D(lengths=[2 * half], radii=[g.size[0]], translations=[g.pos - half * axis],
                                 quaternions=[q], colors=[color], fill_mode="solid")
        elif g.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            arch = rr.Cylinders3D(lengths=[2 * g.size[1]], radii=[g.size[0]], centers=[g.pos],
                                  quaternions=[q], colors=[color], fill_mode="solid")
        elif g.type in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
            half = [g.size[0]] * 3 if g.type == mujoco.mjtGeom.mjGEOM_SPHERE else g.size
            arch = rr.Ellipsoids3D(half_sizes=[half], centers=[g.pos], quaternions=[q], colors=[color],
                                   fill_mode="solid")
        else:  # meshes, planes, height fields: not drawn
            continue
        rec.log(path, arch, static=True)
    rec.log("world/vehicle/thrust",
            rr.Arrows3D.from_fields(origins=drawing.rotor_positions,
                                    labels=[str(i + 1) for i in range(len(drawing.rotor_positions))],
                                    show_labels=False),
            static=True)


def _quat_rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, v, q_wxyz)
    return out


def _packed(rgba8: np.ndarray) -> np.uint32:
    """A uint8 RGBA colour as rerun's packed 0xRRGGBBAA."""
    return np.asarray(rgba8, dtype=np.uint8).view(">u4")[0].astype(np.uint32)


def _thrust_arrows(drawing: VehicleDrawing, u: np.ndarray, gains: np.ndarray, actual: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arrow vectors (N, 4, 3) [m], packed 0xRRGGBBAA colours (N, 4), commanded thrusts (N, 4) [N]
    and the thrusts drawn (N, 4) [N], each signed along the rotor's nominal thrust direction.

    Args:
        u: (N, 4) applied commands [V^2].
        gains: (N, 4, 3) thrust per unit command [N/V^2] in body FLU, faults included.
        actual: (N, 4) thrusts MuJoCo applied along each rotor's axis [N], drawn if given;
            else the commanded thrusts are drawn.
    """
    force = u[:, :, None] * gains  # (N, 4, 3) [N], body FLU
    direction = drawing.nominal_thrust / np.maximum(
        np.linalg.norm(drawing.nominal_thrust, axis=1, keepdims=True), 1e-300)
    commanded = np.einsum("nij,ij->ni", force, direction)
    if actual is None:
        drawn = commanded
    else:
        axes = drawing.site_rot[:, :, 2]  # (4, 3) rotor axes (site z), body FLU
        force = actual[:, :, None] * axes
        drawn = actual * np.sign(np.einsum("ij,ij->i", axes, direction))
    colors = np.where(drawn > 0, _packed(_GREEN), _packed(_RED))
    colors[~(np.abs(drawn) >= _ZERO_THRUST)] = _packed(_GREY)
    force *= drawing.thrust_scale
    return force, colors, commanded, drawn


def _gains_over_time(result, drawing: VehicleDrawing) -> np.ndarray:
    """(N, 4, 3) thrust per unit command [N/V^2], body FLU, at each step of the flight: the rotors'
    gears as the fault schedule left them at each event (the flight's record,
    :attr:`quadsim.loop.result.RolloutResult.model_edits`), turned into each site's frame."""
    n = len(result.t)
    nominal = np.einsum("iab,ib->ia", drawing.site_rot, drawing.nominal_gear[:, 0:3])
    edits = getattr(result, "model_edits", None)
    if edits is None or len(edits.t) <= 1:
        return np.broadcast_to(nominal, (n, *nominal.shape))
    table = np.einsum("eiab,eib->eia", np.broadcast_to(drawing.site_rot, (len(edits.t), *drawing.site_rot.shape)),
                      edits.gear[:, :, 0:3])
    return table[edits.index_at(result.t)]


#: [m per m/s] length of the wind arrow.
WIND_SCALE = 0.2
_WIND_COLOR = (60, 140, 230)


def _send_wind(rec: rr.RecordingStream, t: np.ndarray, pos_zup: np.ndarray, wind_zup: np.ndarray) -> None:
    """The wind arrows: at the positions (N, 3) [m, z-up] the wind (N, 3) [m/s, z-up], times t (N,)."""
    if len(t) == 0:
        return
    rec.send_columns("world/wind", indexes=[_time_column(t)],
                     columns=rr.Arrows3D.columns(origins=pos_zup, vectors=WIND_SCALE * wind_zup,
                                                 colors=np.tile(_WIND_COLOR, (len(t), 1))))
