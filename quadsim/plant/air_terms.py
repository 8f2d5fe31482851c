"""The air's drag terms (:mod:`quadsim.plant.air`): MuJoCo's fluid model set up on the vehicle's
ellipsoid fit (:func:`configure_fluid`), and the closed forms the analytic model carries --
body drag (:func:`body_drag`, MuJoCo's ellipsoid and inertia-box models), rotor drag
(:func:`rotor_drag`, the H-force) and their sum (:func:`air_wrench`, :class:`AnalyticAir`).
The formulas and frames are described in :mod:`quadsim.plant.air`'s docstring; the names are
importable from there too.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from quadsim.errors import ConfigError
from quadsim.frames import T_FLIP

if TYPE_CHECKING:
    from quadsim.plant.air import AirSettings

#: Name of the custom text element listing the geoms of a vehicle's ellipsoid fit.
FIT_TEXT = "air_ellipsoid_geoms"


# --------------------------------------------------------------------------------------------
# Body drag: MuJoCo's fluid model on the vehicle's ellipsoid fit
# --------------------------------------------------------------------------------------------


def fit_geoms(model: mujoco.MjModel) -> tuple[str, ...]:
    """The geom names of the model's ellipsoid fit (custom text :data:`FIT_TEXT`), or ()."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, FIT_TEXT)
    if i < 0:
        return ()
    adr, size = int(model.text_adr[i]), int(model.text_size[i])
    text = bytes(model.text_data[adr : adr + size]).split(b"\0", 1)[0].decode()
    return tuple(text.split())


@functools.lru_cache(maxsize=8)
def _ellipsoid_coefficients(path: str, mtime: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """MuJoCo's geom_fluid rows (12,) for ``names`` with fluidshape="ellipsoid", from compiling
    the file at ``path`` with the attribute set (the virtual mass and inertia are compile-time)."""
    spec = mujoco.MjSpec.from_file(path)
    for name in names:
        geom = spec.geom(name)
        if geom is None:
            raise ConfigError(f"{FIT_TEXT}: the model has no geom {name!r}")
        geom.fluid_ellipsoid = 1
    twin = spec.compile()
    return {n: twin.geom_fluid[mujoco.mj_name2id(twin, mujoco.mjtObj.mjOBJ_GEOM, n)].copy() for n in names}


def _vehicle_geoms(model: mujoco.MjModel, body_id: int) -> np.ndarray:
    from quadsim.vehicle.model import is_descendant

    ids = [g for g in range(model.ngeom) if is_descendant(model, int(model.geom_bodyid[g]), body_id)]
    return np.array(ids, dtype=int)


def configure_fluid(model: mujoco.MjModel, vehicle) -> str:
    """Give the vehicle's geoms their fluid shape for the air model (idempotent) and say which
    model MuJoCo will use: ``"file"`` (the file sets fluidshape), ``"ellipsoid fit"`` (set here
    from :data:`FIT_TEXT`) or ``"inertia box"`` (MuJoCo's default)."""
    geoms = _vehicle_geoms(model, vehicle.body_id)
    names = fit_geoms(model)
    if names:
        path = Path(vehicle.source)
        rows = _ellipsoid_coefficients(str(path.resolve()), path.stat().st_mtime_ns, names)
        for name, row in rows.items():
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if g < 0 or g not in geoms:
                raise ConfigError(f"{FIT_TEXT}: {name!r} is not a geom of the vehicle")
            model.geom_fluid[g] = row
        return "ellipsoid fit"
    if np.any(model.geom_fluid[geoms, 0] > 0):
        return "file"
    return "inertia box"


@dataclass(frozen=True)
class BodyFluid:
    """What the analytic body-drag term needs: MuJoCo's fluid model of the vehicle body, in the
    body frame (FLU, relative to the body origin).

    Attributes:
        kind: "ellipsoid" or "inertia box".
        pos: (n, 3) geom (ellipsoid) or CoM (inertia box) positions [m].
        rot: (n, 3, 3) their frames (columns: local axes in body FLU).
        semiaxes: (n, 3) ellipsoid semi-axes, or the inertia box's full sides [m].
        coef: (n, 12) MuJoCo's geom_fluid rows (ellipsoid; zeros for the box).
        viscosity: [Pa s].
    """

    kind: str
    pos: np.ndarray
    rot: np.ndarray
    semiaxes: np.ndarray
    coef: np.ndarray
    viscosity: float

    @classmethod
    def of(cls, model: mujoco.MjModel, body_id: int) -> BodyFluid:
        """Read from a model whose fluid shapes are set (:func:`configure_fluid`). Only the
        vehicle body's own geoms (MuJoCo's fluid model acts per body)."""
        data = mujoco.MjData(model)
        jnt = int(model.body_jntadr[body_id])
        adr = int(model.jnt_qposadr[jnt])
        data.qpos[adr : adr + 7] = [0, 0, 0, 1, 0, 0, 0]
        mujoco.mj_kinematics(model, data)
        origin = data.xpos[body_id].copy()
        body_rot = data.xmat[body_id].reshape(3, 3)
        first, count = int(model.body_geomadr[body_id]), int(model.body_geomnum[body_id])
        ids = [g for g in range(first, first + count) if model.geom_fluid[g, 0] > 0]
        if ids:
            semi = np.array([_semiaxes(int(model.geom_type[g]), model.geom_size[g]) for g in ids])
            pos = np.array([body_rot.T @ (data.geom_xpos[g] - origin) for g in ids])
            rot = np.array([body_rot.T @ data.geom_xmat[g].reshape(3, 3) for g in ids])
            return cls("ellipsoid", pos, rot, semi, model.geom_fluid[ids].copy(), float(model.opt.viscosity))
        mass, inertia = float(model.body_mass[body_id]), model.body_inertia[body_id]
        box = np.sqrt(np.maximum(1e-15, np.array([inertia[1] + inertia[2] - inertia[0],
                                                  inertia[0] + inertia[2] - inertia[1],
                                                  inertia[0] + inertia[1] - inertia[2]])) / mass * 6.0)
        pos = (body_rot.T @ (data.xipos[body_id] - origin))[None]
        rot = (body_rot.T @ data.ximat[body_id].reshape(3, 3))[None]
        return cls("inertia box", pos, rot, box[None], np.zeros((1, 12)), float(model.opt.viscosity))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (np.cross's axis handling costs ten times the arithmetic here)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _semiaxes(geom_type: int, size: np.ndarray) -> np.ndarray:
    """MuJoCo's mju_geomSemiAxes: the equivalent ellipsoid of a primitive geom [m]."""
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.array([size[0], size[0], size[0]])
    if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return np.array([size[0], size[0], size[1] + size[0]])
    if geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return np.array([size[0], size[0], size[1]])
    return np.array(size[:3], dtype=float)


def _ellipsoid_local(w: np.ndarray, v: np.ndarray, rho: float, beta: float, s: np.ndarray,
                     coef: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's ellipsoid fluid model (engine_passive.c: added-mass gyroscopic terms, Magnus and
    Kutta lift, blunt/slender and angular drag, Stokes viscosity) on one ellipsoid of semi-axes
    s, in its own frame: angular velocity w, velocity relative to the air v -> (torque, force)."""
    _, blunt, slender, ang, kutta, magnus = coef[:6]
    vmass, vinertia = coef[6:9], coef[9:12]
    # Added mass (acceleration term omitted, as MuJoCo does).
    lin_mom, ang_mom = rho * vmass * v, rho * vinertia * w
    torque = _cross(lin_mom, v) + _cross(ang_mom, w)
    force = _cross(lin_mom, w)
    volume = 4.0 / 3.0 * math.pi * s[0] * s[1] * s[2]
    d_max, d_min = s.max(), s.min()
    d_mid = s.sum() - d_max - d_min
    a_max = math.pi * d_max * d_mid
    magnus_force = magnus * rho * volume * _cross(w, v)
    p = np.array([s[1] * s[2], s[2] * s[0], s[0] * s[1]])
    proj_denom = float(np.sum(p**4 * v**2))
    proj_num = float(np.sum((p * v) ** 2))
    speed = float(np.linalg.norm(v))
    # MuJoCo 4.0.1 divides by these without the mjMINVAL floor of older sources (measured: its
    # Kutta lift follows the unfloored quotients down to 1e-7 m/s); at v = 0 both terms vanish.
    a_proj = math.pi * math.sqrt(proj_denom / proj_num) if proj_num > 0 else 0.0
    norm = p**2 * v
    cos_alpha = proj_num / (speed * proj_denom) if proj_denom > 0 else 0.0
    kutta_circ = _cross(norm, v) * (kutta * rho * cos_alpha * a_proj)
    kutta_force = _cross(kutta_circ, v)
    eq_d = 2.0 / 3.0 * s.sum()
    i_max = 8.0 / 15.0 * math.pi * d_mid * d_max**4
    ii = np.array([8.0 / 15.0 * math.pi * s[i] * max(s[(i + 1) % 3], s[(i + 2) % 3]) ** 4 for i in range(3)])
    mom_visc = w * (ang * ii + slender * (i_max - ii))
    drag_lin = beta * 3.0 * math.pi * eq_d + rho * speed * (a_proj * blunt + slender * (a_max - a_proj))
    drag_ang = beta * math.pi * eq_d**3 + rho * float(np.linalg.norm(mom_visc))
    torque = torque - drag_ang * w
    force = force + magnus_force + kutta_force - drag_lin * v
    return torque, force


def _box_local(w: np.ndarray, v: np.ndarray, rho: float, beta: float,
               box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's inertia-box fluid model (engine_passive.c) in the box frame -> (torque, force)."""
    diam = box.sum() / 3.0
    torque = -math.pi * diam**3 * beta * w
    force = -3.0 * math.pi * diam * beta * v
    force = force - 0.5 * rho * np.array([box[1] * box[2], box[0] * box[2], box[0] * box[1]]) * np.abs(v) * v
    b4 = box**4
    torque = torque - rho * np.array([box[0] * (b4[1] + b4[2]), box[1] * (b4[0] + b4[2]),
                                      box[2] * (b4[0] + b4[1])]) * np.abs(w) * w / 64.0
    return torque, force


def body_drag(x: np.ndarray, wind_ned: np.ndarray, fluid: BodyFluid, density: float) -> np.ndarray:
    """The fluid wrench on the body (6,) [F (N), torque about the body origin (N m)], body FRD,
    from the paper state x (12,) and the wind (3,) [m/s, NED]: the closed form of MuJoCo's model
    (the analytic model's body-drag term)."""
    r_ned = _rotation_ned(x)
    v_b = T_FLIP @ x[0:3]  # body velocity of the origin, FLU
    w_b = T_FLIP @ x[3:6]
    wind_b = T_FLIP @ (r_ned.T @ np.asarray(wind_ned, dtype=float))  # wind in body FLU
    force, torque = np.zeros(3), np.zeros(3)
    for i in range(len(fluid.pos)):
        rot, pos = fluid.rot[i], fluid.pos[i]
        w_l = rot.T @ w_b
        v_l = rot.T @ (v_b + _cross(w_b, pos) - wind_b)
        if fluid.kind == "ellipsoid":
            tq, f = _ellipsoid_local(w_l, v_l, density, fluid.viscosity, fluid.semiaxes[i], fluid.coef[i])
        else:
            tq, f = _box_local(w_l, v_l, density, fluid.viscosity, fluid.semiaxes[i])
        f_b, tq_b = rot @ f, rot @ tq
        force += f_b
        torque += tq_b + _cross(pos, f_b)
    return np.concatenate([T_FLIP @ force, T_FLIP @ torque])


def _rotation_ned(x: np.ndarray) -> np.ndarray:
    from quadsim.frames import euler_to_rotation_ned

    return euler_to_rotation_ned(float(x[9]), float(x[10]), float(x[11]))


# --------------------------------------------------------------------------------------------
# Rotor drag
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RotorGeometry:
    """What rotor drag needs of the vehicle, body FRD.

    Attributes:
        positions: (4, 3) hubs relative to the body origin [m].
        axes: (4, 3) unit rotor axes (thrust direction).
        sqrt_hover: (4,) sqrt of the hover commands [V] (speed reference).
        ctrl_range: (4, 2) command limits [V^2].
    """

    positions: np.ndarray
    axes: np.ndarray
    sqrt_hover: np.ndarray
    ctrl_range: np.ndarray

    @classmethod
    def of(cls, vehicle, model: mujoco.MjModel | None = None) -> RotorGeometry:
        from quadsim.plant import motor

        model = vehicle.model if model is None else model
        p = vehicle.params
        _, axes_flu = motor.rotor_spin_axes(model, vehicle.body_id, vehicle.actuator_ids, vehicle.site_ids)
        hover = np.abs(p.hover_command())
        hover = np.where(hover > 0, hover, max(float(np.mean(hover)), 1e-12))
        rng = model.actuator_ctrlrange[vehicle.actuator_ids].copy()
        return cls(np.asarray(p.rotor_positions, dtype=float).copy(), axes_flu @ T_FLIP, np.sqrt(hover), rng)


def rotor_drag(x: np.ndarray, u: np.ndarray, wind_ned: np.ndarray, rotors: RotorGeometry,
               k_d: float) -> np.ndarray:
    """The rotors' H-forces as a wrench (6,) [F (N), torque about the body origin (N m)], body FRD,
    from the paper state x (12,), the rotor commands u (4,) [V^2] and the wind (3,) [m/s, NED]
    (the analytic model's rotor-drag term; see :mod:`quadsim.plant.air`'s docstring)."""
    if k_d == 0.0:
        return np.zeros(6)
    wind_b = _rotation_ned(x).T @ np.asarray(wind_ned, dtype=float)
    u = np.clip(np.asarray(u, dtype=float), rotors.ctrl_range[:, 0], rotors.ctrl_range[:, 1])
    force, torque = np.zeros(3), np.zeros(3)
    for i in range(len(u)):
        r, n = rotors.positions[i], rotors.axes[i]
        v_rel = x[0:3] + _cross(x[3:6], r) - wind_b
        v_plane = v_rel - (v_rel @ n) * n
        f = -k_d * math.sqrt(abs(u[i])) / rotors.sqrt_hover[i] * v_plane
        force += f
        torque += _cross(r, f)
    return np.concatenate([force, torque])


def air_wrench(x: np.ndarray, u: np.ndarray, wind_ned: np.ndarray, model: AnalyticAir) -> np.ndarray:
    """Body plus rotor drag (6,), body FRD [N, N m about the body origin] (:func:`body_drag`,
    :func:`rotor_drag`)."""
    out = rotor_drag(x, u, wind_ned, model.rotors, model.rotor_drag)
    if model.density > 0 or model.fluid.viscosity > 0:
        out = out + body_drag(x, wind_ned, model.fluid, model.density)
    return out


@dataclass(frozen=True)
class AnalyticAir:
    """The drag terms of the analytic model for one vehicle and air: density [kg/m^3],
    rotor_drag [N/(m/s)], the body's fluid model and the rotor geometry."""

    density: float
    rotor_drag: float
    fluid: BodyFluid
    rotors: RotorGeometry

    @classmethod
    def of(cls, vehicle, settings: AirSettings, model: mujoco.MjModel | None = None) -> AnalyticAir:
        """For ``vehicle`` with ``settings``; ``model`` (default the vehicle's) is given its fluid
        shapes (:func:`configure_fluid`)."""
        model = vehicle.model if model is None else model
        configure_fluid(model, vehicle)
        return cls(settings.density_of(model), settings.rotor_drag, BodyFluid.of(model, vehicle.body_id),
                   RotorGeometry.of(vehicle, model))
