"""The air around the vehicle: body drag, rotor drag and wind, as loop components.

**Settings** (scenario ``[plant]`` table; :data:`KEYS`; the air is on as soon as one is given)::

    [plant]
    density = 1.204      # [kg/m^3] air density of MuJoCo's fluid model (body drag); default the file's
    rotor_drag = 0.138   # [N per m/s] H-force coefficient of each rotor at hover speed; default 0

Each is a finite number >= 0 and at most :data:`LIMITS` says (100 kg/m^3; 100 N per m/s).

Air is an environment, not a property of the motors, so it has its own keys instead of a place
in the ``paper`` / ``realistic`` presets (:mod:`quadsim.plant.settings`): a preset says what
kind of actuator the vehicle has; whether it flies in still air, in a steady wind or in
turbulence is the scenario's choice, and a preset that switched drag on would change every
flight of that preset whether or not the study is about air. With no air key, nothing here is
built and every flight is what it was, bit for bit.

**Body drag** is MuJoCo's own fluid model at ``density`` (``opt.density``), on the geoms the
vehicle file names in ``<custom><text name="air_ellipsoid_geoms" data="geom ..."/>`` as its
ellipsoid fit (the X-pro: the hub and the four arms, not the rotor discs, which are not plates,
nor the landing box, a collision proxy overlapping the hub). Their ``fluidshape="ellipsoid"``
is set at load time, only when the air is on (:func:`configure_fluid`: the coefficients come
from MuJoCo compiling the same file with the attribute set), so flights without air, including
wind faults on the plain plant (inertia-box drag), are unchanged. A model that sets
``fluidshape`` itself keeps it; one with neither gets MuJoCo's inertia-box model.

**Rotor drag** (the H-force; rotorpy's ``Multirotor.compute_body_wrench``, spencerfolk/rotorpy
``rotorpy/vehicles/multirotor.py``: ``H = -rotor_speed * (rotor_drag_matrix @ local_airspeed)``
at each hub, with diag(k_d, k_d, k_z)), in-plane part only::

    F_i = -k_d (Omega_i / Omega_hover) P_i v_rel,i       at rotor i's hub, P_i = I - n_i n_i^T
    v_rel,i = v + omega x r_i - w                        hub velocity relative to the air

with n_i the rotor axis, r_i the hub relative to the body origin, w the wind, and the rotor
speed ratio Omega_i / Omega_hover = sqrt(|ctrl_i| / u_hover,i) (the motor state after the motor
model; a gear fault scales thrust, not speed). ``rotor_drag`` is k_d Omega_hover [N/(m/s)]; for
the X-pro 0.138 (:data:`XPRO_ROTOR_DRAG`, derivation in docs/air.md). The axial (induced
inflow, k_z) term of rotorpy is left out. The force goes into the free joint's applied forces
(world force at the body origin, body torque r_i x F_i) by an actuator-hook kernel.

**Wind** is the sum of the steady ``wind`` faults and the Dryden ``gust`` faults
(:mod:`quadsim.faults.environment`, :mod:`quadsim.plant.dryden`), written to ``opt.wind`` (z-up world) every
control step by :class:`AirWind`, which also records it (:meth:`AirWind.wind_ned`).

**Interface workarounds** (what :mod:`quadsim.loop.hooks` does not give an actuator kernel): it sees
neither the vehicle's orientation (needed to project onto the rotor planes) nor the wind. So a
sensing-hook kernel (:class:`AirProbe`, registered to run before every other sensing
component, so it sees the true state) copies the paper-frame state into a buffer shared with
the actuator kernel, and :class:`AirWind`'s kernel writes the wind there too. The actuator
component also re-asserts the density after the fault schedule's air events (the schedule gives
wind faults their own density).

Frames: MuJoCo's world is z-up (x north, y west), body FLU; the paper's NED, body FRD
(:mod:`quadsim.frames`). Fault specs and records are NED; MuJoCo's ``opt.wind`` z-up.

The fluid-model setup and the analytic drag terms live in :mod:`quadsim.plant.air_terms` (importable from here).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit

# MIN_GUST_SPEED [m/s]: least convection speed of a gust (Dryden's time scales grow as 1/V), the
# gust spec's floor; MAX_DENSITY [kg/m^3]: the densest air, the wind faults' bound and [plant]'s.
from quadsim.faults.environment import MAX_DENSITY, MIN_GUST_SPEED  # noqa: F401  (MIN_GUST_SPEED: importable here)
from quadsim.plant import actuators  # noqa: F401  (its builder, the motor's, must be registered before ours)
from quadsim.loop import components
from quadsim.plant import dryden
from quadsim.plant.air_terms import (  # noqa: F401  (the drag terms, importable from here)
    FIT_TEXT,
    AnalyticAir,
    BodyFluid,
    RotorGeometry,
    _box_local,
    _cross,
    _ellipsoid_coefficients,
    _ellipsoid_local,
    _rotation_ned,
    _semiaxes,
    _vehicle_geoms,
    air_wrench,
    body_drag,
    configure_fluid,
    fit_geoms,
    rotor_drag,
)
from quadsim.loop.components import BuildContext, builder, checker, plant_keys
from quadsim.errors import ConfigError, as_float
from quadsim.frames import T_FLIP
from quadsim.loop.hooks import Component, FlightContext, Kernel

#: The air's ``[plant]`` keys and their units.
KEYS = ("density", "rotor_drag")
UNITS = {"density": "kg/m^3", "rotor_drag": "N per m/s"}
#: [kg/m^3] ISA sea-level density at 20 C (the wind fault's default, and compare's --air).
AIR_DENSITY = 1.204
#: [N/(m/s)] the X-pro's rotor-drag coefficient at hover speed (docs/air.md: rotorpy's Crazyflie
#: k_d scaled at equal H/T per advance ratio).
XPRO_ROTOR_DRAG = 0.138
#: [N/(m/s)] the largest rotor-drag coefficient: 700 times the X-pro's, so that at 1 m/s one
#: rotor's H-force (100 N) would be 17 times its hover thrust (5.8 N). Beyond it the drag is stiff
#: for the physics step (MuJoCo reports instability at 1e3) and ``quadsim compare --air``'s
#: adaptive integration of it ran for minutes (1e3: 200 s; 1e6: no end in sight).
MAX_ROTOR_DRAG = 100.0
#: Control steps of wind computed at a time (one Python event per block).
BLOCK = 1024

# Shared buffer layout (float64): rotor-drag parameters, the probe's state, the wind now, and
# the wind block.
_KD, _LO, _HI, _SQRT_HOVER, _POS, _AXIS = 0, 1, 5, 9, 13, 25
_X, _WIND, _ROWS = 37, 49, 52
BUFFER_SIZE = _ROWS + 3 * BLOCK


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AirSettings:
    """The air of a flight.

    Attributes:
        density: air density [kg/m^3] (None: the model file's).
        rotor_drag: k_d Omega_hover of each rotor [N/(m/s)] (0: none).
    """

    density: float | None = None
    rotor_drag: float = 0.0

    def density_of(self, model: mujoco.MjModel) -> float:
        return float(model.opt.density) if self.density is None else self.density


def _value(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"plant setting {key} must be a number [{UNITS[key]}], got {value!r}")
    value = as_float(value, f"plant setting {key}")
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"plant setting {key} must be a finite number >= 0 [{UNITS[key]}], got {value!r}")
    check_limit(key, value, f"plant setting {key}")
    return value


#: The largest value of each air key (:data:`MAX_DENSITY`, :data:`MAX_ROTOR_DRAG`) and why.
LIMITS = {"density": (MAX_DENSITY, "~80 times sea level's air, more than at Venus's surface"),
          "rotor_drag": (MAX_ROTOR_DRAG, "700 times the X-pro's; beyond it the drag is too stiff for the "
                                         "physics step")}


def check_limit(key: str, value: float, what: str) -> None:
    """ConfigError naming ``what`` if ``value`` of the air key ``key`` is above its :data:`LIMITS`."""
    limit, why = LIMITS[key]
    if value > limit:
        raise ConfigError(f"{what} must be <= {limit:g} {UNITS[key]} ({why}), got {value!r}")


def air_settings(plant_params: Sequence[tuple[str, object]]) -> AirSettings | None:
    """The air a scenario's ``[plant]`` pairs ask for (None: no air key, the air model is off).
    Only the air's keys are read (the registry, :func:`quadsim.loop.components.check_settings`,
    refuses keys no component claims); ConfigError (one line naming key and value) for a value
    that is not a finite number >= 0."""
    own = {key: _value(key, value) for key, value in plant_params if key in KEYS}  # others: their owners' keys
    if not own:
        return None
    return AirSettings(own.get("density"), own.get("rotor_drag", 0.0))


plant_keys(*KEYS)


@checker
def _check(scenario) -> None:
    air_settings(scenario.plant_params)


# --------------------------------------------------------------------------------------------
# Kernels (one buffer shared by the probe, the wind and the rotor drag)
# --------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def probe(k, x, sd, p):
    """Sensing kernel: copy the (true) paper-frame state x (12,) into the shared buffer; the
    measurement passes unchanged."""
    for j in range(12):
        p[_X + j] = x[j]
    return x


@njit(cache=True, nogil=True)
def wind_step(k, t, wind, p):
    """Environment kernel: the air's velocity (3,) [m/s, z-up world] of step k from the wind block
    into MuJoCo's opt.wind and the shared buffer."""
    i = _ROWS + 3 * (k % BLOCK)
    for j in range(3):
        wind[j] = p[i + j]
        p[_WIND + j] = p[i + j]


@njit(cache=True, nogil=True)
def rotor_drag_kernel(k, t, ctrl, qvel, qfrc, p):
    """Actuator kernel: the rotors' H-forces (module docstring) from the probe's state and the
    wind in the buffer, added to the free joint's applied forces (world force z-up, body FLU
    torque about the origin). ctrl (4,) is the rotors' control after the motor [V^2]."""
    kd = p[_KD]
    if kd == 0.0:
        return
    phi, th, psi = p[_X + 9], p[_X + 10], p[_X + 11]
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    # Body FRD -> NED.
    r00, r01, r02 = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
    r10, r11, r12 = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
    r20, r21, r22 = -st, sf * ct, cf * ct
    wn0, wn1, wn2 = p[_WIND], -p[_WIND + 1], -p[_WIND + 2]  # z-up -> NED
    wb0 = r00 * wn0 + r10 * wn1 + r20 * wn2  # R^T w: wind in body FRD
    wb1 = r01 * wn0 + r11 * wn1 + r21 * wn2
    wb2 = r02 * wn0 + r12 * wn1 + r22 * wn2
    u0, u1, u2 = p[_X], p[_X + 1], p[_X + 2]
    w0, w1, w2 = p[_X + 3], p[_X + 4], p[_X + 5]
    f0 = f1 = f2 = 0.0
    m0 = m1 = m2 = 0.0
    for i in range(4):
        c = ctrl[i]
        lo, hi = p[_LO + i], p[_HI + i]
        c = lo if c < lo else (hi if c > hi else c)
        gain = -kd * math.sqrt(abs(c)) / p[_SQRT_HOVER + i]
        x0, x1, x2 = p[_POS + 3 * i], p[_POS + 3 * i + 1], p[_POS + 3 * i + 2]
        n0, n1, n2 = p[_AXIS + 3 * i], p[_AXIS + 3 * i + 1], p[_AXIS + 3 * i + 2]
        v0 = u0 + (w1 * x2 - w2 * x1) - wb0
        v1 = u1 + (w2 * x0 - w0 * x2) - wb1
        v2 = u2 + (w0 * x1 - w1 * x0) - wb2
        vn = v0 * n0 + v1 * n1 + v2 * n2
        g0, g1, g2 = gain * (v0 - vn * n0), gain * (v1 - vn * n1), gain * (v2 - vn * n2)
        f0 += g0
        f1 += g1
        f2 += g2
        m0 += x1 * g2 - x2 * g1
        m1 += x2 * g0 - x0 * g2
        m2 += x0 * g1 - x1 * g0
    # Force: FRD -> NED -> z-up world; torque: FRD -> FLU.
    qfrc[0] += r00 * f0 + r01 * f1 + r02 * f2
    qfrc[1] -= r10 * f0 + r11 * f1 + r12 * f2
    qfrc[2] -= r20 * f0 + r21 * f1 + r22 * f2
    qfrc[3] += m0
    qfrc[4] -= m1
    qfrc[5] -= m2


def rotor_buffer(rotors: RotorGeometry, k_d: float) -> np.ndarray:
    """A shared buffer (:data:`BUFFER_SIZE`,) holding the rotor-drag parameters."""
    p = np.zeros(BUFFER_SIZE)
    p[_KD] = k_d
    p[_LO:_LO + 4], p[_HI:_HI + 4] = rotors.ctrl_range[:, 0], rotors.ctrl_range[:, 1]
    p[_SQRT_HOVER:_SQRT_HOVER + 4] = rotors.sqrt_hover
    p[_POS:_POS + 12] = rotors.positions.ravel()
    p[_AXIS:_AXIS + 12] = rotors.axes.ravel()
    return p


def set_state(p: np.ndarray, x: np.ndarray, wind_zup: np.ndarray) -> None:
    """Fill the buffer's state and wind as the probe and the wind kernel do (for callers that
    step a plant themselves, such as ``quadsim compare``)."""
    p[_X:_X + 12] = x
    p[_WIND:_WIND + 3] = wind_zup


# --------------------------------------------------------------------------------------------
# Wind: steady faults plus Dryden gusts
# --------------------------------------------------------------------------------------------


def steady_wind_ned(faults: Sequence, t: np.ndarray) -> np.ndarray:
    """(N, 3) the steady wind [m/s, NED] of the ``wind`` faults among ``faults`` at the times t
    (N,) [s]: the sum of level(t) x velocity (the schedule's composition)."""
    from quadsim.faults.environment import Wind

    t = np.asarray(t, dtype=float)
    out = np.zeros((t.size, 3))
    for f in faults:
        if isinstance(f, Wind):
            out += f.levels(t)[:, None] * f.velocity_ned
    return out


class _GustStream:
    """One gust fault's sampled Dryden filters, rotated into NED."""

    def __init__(self, fault, steady_at_start: np.ndarray, dt: float):
        v = fault.values
        horizontal = np.array([steady_at_start[0], steady_at_start[1]])
        speed = v["speed"] if v["speed"] > 0 else max(float(np.linalg.norm(steady_at_start)), MIN_GUST_SPEED)
        self.fault = fault
        self.params = dryden.low_altitude(v["intensity"], v["altitude"], speed)
        self.filter = dryden.DiscreteDryden.of(self.params, dt)
        heading = math.atan2(horizontal[1], horizontal[0]) if np.any(horizontal) else 0.0
        c, s = math.cos(heading), math.sin(heading)
        #: (3, 3) columns: the u (downwind), v (right of it) and w (down) axes in NED.
        self.axes = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.state: np.ndarray | None = None

    def block(self, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
        """(n, 3) the gust [m/s, NED] at the block's times t (n,), level applied; draws only while
        the gust is (or is about to be) active."""
        f = self.fault
        if t[-1] < f.start or (f.end is not None and t[0] >= f.end):
            return np.zeros((t.size, 3))
        if self.state is None:
            self.state = self.filter.stationary @ rng.standard_normal(dryden.N_STATES)
        eps = rng.standard_normal((t.size, dryden.N_STATES))
        out = np.empty((t.size, 3))
        dryden.propagate(self.filter.phi, self.filter.noise, self.filter.c, self.state, eps, out)
        return (out @ self.axes.T) * f.levels(t)[:, None]


class AirWind(Component):
    """Environment component: the air's velocity every control step, the steady ``wind`` faults
    plus the ``gust`` faults' turbulence, computed a block of :data:`BLOCK` steps at a time at an
    event (random numbers from the flight's generator, drawn per block) and written by a kernel.

    Args:
        faults: the scenario's faults (wind and gust kinds are used).
        buffer: the shared buffer (:data:`BUFFER_SIZE`,).
        dt: control period [s].
        file_wind: (3,) the model file's own ``opt.wind`` [m/s, z-up], added to the faults'.
    """

    hook = "environment"

    def __init__(self, faults: Sequence, buffer: np.ndarray, dt: float, file_wind: np.ndarray):
        from quadsim.faults.environment import Gust

        self.faults = list(faults)
        self.gusts = [f for f in self.faults if isinstance(f, Gust)]
        self._p = buffer
        self._dt = float(dt)
        self._rng: np.random.Generator | None = None
        self._next = 0
        self._wind0 = T_FLIP @ np.asarray(file_wind, dtype=float)  # the file's own air, NED
        self._streams: list[_GustStream] = []
        self._blocks: list[np.ndarray] = []

    def reset(self, ctx: FlightContext) -> None:
        self._rng, self._next = ctx.rng, 0
        self._streams = [_GustStream(g, steady_wind_ned(self.faults, np.array([g.start]))[0], self._dt)
                         for g in self.gusts]
        self._blocks = []

    def next_change(self) -> float:
        return self._next * self._dt

    def update(self, t: float) -> None:
        k = int(round(t / self._dt))
        if k % BLOCK == 0:
            times = (k + np.arange(BLOCK)) * self._dt
            wind = self._wind0 + steady_wind_ned(self.faults, times)
            for s in self._streams:
                wind += s.block(self._rng, times)
            self._blocks.append(wind)
            self._p[_ROWS:].reshape(BLOCK, 3)[:] = wind @ T_FLIP  # NED -> z-up rows
        self._next = (k // BLOCK + 1) * BLOCK

    def kernel(self) -> Kernel:
        return Kernel("quadsim.plant.air:wind_step", self._p)

    def records(self) -> dict:
        """``air_wind``: the wind [m/s, NED] this component wrote at each control step of the
        flight (gusts included), for :attr:`quadsim.loop.result.RolloutResult.wind_ned`."""
        return {"air_wind": self.wind_ned()}

    def wind_ned(self, rows: int | None = None) -> np.ndarray:
        """(rows, 3) the wind [m/s, NED] written at each control step of the last flight (all
        computed rows if rows is None)."""
        out = np.concatenate(self._blocks) if self._blocks else np.zeros((0, 3))
        return out if rows is None else out[:rows]


class AirProbe(Component):
    """Sensing component (first of its hook): the true state into the shared buffer, for the
    rotor-drag kernel (an actuator kernel sees no orientation)."""

    hook = "sensing"

    def __init__(self, buffer: np.ndarray):
        self._p = buffer

    def kernel(self) -> Kernel:
        return Kernel("quadsim.plant.air:probe", self._p)


class AirLoads(Component):
    """Actuator component: the air density (and the vehicle's fluid shapes) for the whole flight,
    and the rotor drag kernel.

    Args:
        settings: the air.
        faults: the scenario's faults (the density is re-asserted after every change of the
            environment faults, which the schedule writes with their own density).
        buffer: the shared buffer.
        rotors: the rotor geometry (filled into the buffer).
        file_density, file_wind: the model file's own ``opt.density`` [kg/m^3] and ``opt.wind``
            [m/s, z-up] (read before any flight: a flight leaves the model as it ended).
    """

    hook = "actuator"

    def __init__(self, settings: AirSettings, faults: Sequence, buffer: np.ndarray, rotors: RotorGeometry,
                 file_density: float, file_wind: np.ndarray):
        self.settings = settings
        self._density = float(file_density) if settings.density is None else settings.density
        self._wind0 = np.array(file_wind, dtype=float)
        self._env = [f for f in faults if f.hook == "environment"]
        self._p = buffer
        self._p[:_X] = rotor_buffer(rotors, settings.rotor_drag)[:_X]
        self._model: mujoco.MjModel | None = None
        self._next = math.inf
        #: Which fluid model MuJoCo applies to the body ("ellipsoid fit", "file", "inertia box").
        self.fluid_model = ""

    def reset(self, ctx: FlightContext) -> None:
        self._model = ctx.model
        self.fluid_model = configure_fluid(ctx.model, ctx.vehicle)
        ctx.model.opt.density = self._density
        self._p[_WIND:_WIND + 3] = self._wind0
        self._next = min((f.start for f in self._env), default=math.inf)

    def next_change(self) -> float:
        return self._next

    def update(self, t: float) -> None:
        # After the schedule (an earlier hook) has written its air for t: the density is ours.
        self._model.opt.density = self._density
        pending = [f.start for f in self._env if f.start > t]
        pending += [f.end for f in self._env if f.end is not None and f.end > t]
        ramping = any(f.ramp > 0 and f.start <= t < f.start + f.ramp for f in self._env)
        self._next = t if ramping else min(pending, default=math.inf)

    def kernel(self) -> Kernel:
        return Kernel("quadsim.plant.air:rotor_drag_kernel", self._p)


# --------------------------------------------------------------------------------------------
# Building from a scenario
# --------------------------------------------------------------------------------------------


@dataclass
class _Air:
    """The air components of one build (shared between the two builders below)."""

    probe: AirProbe | None
    wind: AirWind | None
    loads: AirLoads | None


def _air_of(ctx: BuildContext) -> _Air:
    """The air of this build, made once per BuildContext: the probe must be built first of the
    sensing components and the loads after the motor, by two builders that share one buffer.
    (The builders' interface has no other way to share; the attribute lives as long as ctx.)"""
    made = ctx.__dict__.get("_quadsim_air")
    if made is not None:
        return made
    from quadsim.faults.environment import Gust, Wind

    sc = ctx.scenario
    settings = air_settings(sc.plant_params)
    faults = sc.parsed_faults()
    gusts = any(isinstance(f, Gust) for f in faults)
    winds = any(isinstance(f, Wind) for f in faults)
    buffer = np.zeros(BUFFER_SIZE)
    model = ctx.vehicle.model  # as loaded: no flight has edited it yet
    wind0, density0 = model.opt.wind.copy(), float(model.opt.density)
    made = _Air(None, None, None)
    if settings is not None:
        made.probe = AirProbe(buffer)
        made.loads = AirLoads(settings, faults, buffer, RotorGeometry.of(ctx.vehicle), density0, wind0)
    if gusts or (settings is not None and winds):
        made.wind = AirWind(faults, buffer, ctx.dt, wind0)
    ctx.__dict__["_quadsim_air"] = made
    return made


def _build_probe(ctx: BuildContext) -> list[Component]:
    made = _air_of(ctx)
    return [c for c in (made.probe, made.wind) if c is not None]


@builder
def _build_loads(ctx: BuildContext) -> list[Component]:
    made = _air_of(ctx)
    return [made.loads] if made.loads is not None else []


# The probe reads the true state: its builder runs before every other builder, so it is the
# first sensing component (the loop chains sensing components in build order).
components.BUILDERS.insert(0, _build_probe)


def flight_wind(rollout, result=None) -> np.ndarray | None:
    """(N, 3) the wind [m/s, NED] a rollout's last flight had at each recorded step, as the flight
    recorded it (:attr:`quadsim.loop.result.RolloutResult.wind_ned`); None without a wind."""
    return None if result is None else result.wind_ned
