"""What one flight leaves behind: the rollout result, and the reference it tracked.

The reference is the paper's altitude change (Section 5): X, Y and psi held at their initial
values, Z (NED, so up is negative) moving by ``-climb`` along a quintic (minimum-jerk) path
from ``climb_start`` over ``climb_time``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsim import frames
from quadsim.analysis.feasibility import HoverFeasibility
from quadsim.loop.rates import RatePlan
from quadsim.references.base import Flat
from quadsim.scenario import Scenario


@dataclass
class RolloutResult:
    """Everything recorded in one flight, one row per control step.

    Attributes:
        scenario: the settings flown.
        t: (N,) times [s].
        x: (N, 12) paper-frame plant states (body FRD, NED, ZYX Euler).
        ref: (N, 4) reference [X, Y, Z, psi] (NED [m], [rad]) as the controller was given it.
        reference_flat: the reference's flat outputs at the N times
            (:class:`quadsim.references.Flat`: position..snap NED, yaw and its rate and
            acceleration); ``ref`` is its :meth:`~quadsim.references.Flat.table`.
        u: (N, 4) rotor commands as applied to the plant [V^2] (after saturation and stuck
            faults); the last row repeats the previous one (no command after the final state).
        thrust: (N, 4) rotor thrusts [N] along each rotor's axis as MuJoCo applied them from t_k
            to t_k+1 (gear_z x actuator force: after faults and the actuator hook); the last
            row repeats the previous one.
        measured: (N, 12) the paper-frame state the controller was given at each step (after
            the sensing hook: the true state with ideal sensing, else a measurement or an
            estimate); the last row repeats the previous one.
        position_samples: (M, 4) the position sensor's samples the estimator received (a
            sensing preset), in order: the time each was taken [s] (a step's t_j; it arrived its
            latency later), then its NED position [m] (noise and bias included); None with ideal
            sensing or when not recorded (:func:`quadsim.sensing.sensors.position_samples` reads them
            from the rollout).
        faults: the flight's parsed faults (the schedule's), in spec order.
        model_edits: the model as each fault event left it
            (:class:`quadsim.faults.schedule.ModelEdits`: times, gears, the faults' wind).
        air_wind: the air component's wind [m/s, NED] per step, when the flight had one (read
            :attr:`wind_ned`, which also covers steady winds without it).
        motor_state: (N, 4) with a motor model, the motor state s_i [V] that set rotor i's thrust
            over [t_k, t_k+1) (s_i(t_k + h), thrust g_z,i s_i|s_i|), recorded by the motor
            component as it flew; the last row repeats the previous one; None without a motor.
        active_model: (N,) active model index of a multiple-model controller, else None.
        costs: (N, M) switching costs J_i of Eq. (27), else None.
        signals: name -> (N, k) internal controller signals (estimates, prediction error).
        fault_events: [{"time", "event": "start"|"end", "spec", "hook"}] in time order.
        diverged: whether the flight was lost; diverged_at [s] and diverged_reason if so.
        hover: hover feasibility for the faults in force at the end of the flight.
        wall_time: wall-clock duration of the loop [s] (the only non-deterministic field).
    """

    scenario: Scenario
    t: np.ndarray
    x: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    active_model: np.ndarray | None
    costs: np.ndarray | None
    signals: dict[str, np.ndarray]
    fault_events: list[dict]
    diverged: bool
    diverged_at: float | None
    diverged_reason: str | None
    hover: HoverFeasibility
    wall_time: float
    model_names: list[str] = field(default_factory=list)
    thrust: np.ndarray | None = None
    measured: np.ndarray | None = None
    rates: RatePlan | None = None
    design_warnings: list[str] = field(default_factory=list)
    vehicle_warnings: list[str] = field(default_factory=list)
    rotor_direction: str | None = None  # as flown (the scenario's may be None: the file's)
    position_samples: np.ndarray | None = None
    motor_state: np.ndarray | None = None
    faults: list | None = None
    model_edits: Any = None
    air_wind: np.ndarray | None = None
    reference_flat: Flat | None = None

    @property
    def wind_ned(self) -> np.ndarray | None:
        """(N, 3) the wind [m/s, NED] of each step as the flight recorded it: the air component's
        (gusts and the model file's own air included) when the flight had one, else the wind
        faults' steady wind from the schedule's edits (exact: the schedule changes the air only
        at its events); None without a wind fault."""
        n = len(self.t)
        if self.air_wind is not None and len(self.air_wind) >= n:
            return np.asarray(self.air_wind[:n], dtype=float)
        edits = self.model_edits
        if edits is None or not edits.air:
            return None
        wind = edits.wind_ned[edits.index_at(self.t)]
        return np.where(np.isnan(wind), 0.0, wind)  # no wind fault blowing: still air (the faults' wind)

    @property
    def position_error(self) -> np.ndarray:
        """(N,) ||p - r|| [m]."""
        return np.linalg.norm(self.x[:, frames.POSITION] - self.ref[:, 0:3], axis=1)

    def mujoco_positions(self) -> np.ndarray:
        """(N, 3) positions in MuJoCo's z-up world [m] (for viewers)."""
        return frames.ned_to_zup(self.x[:, frames.POSITION])

    def mujoco_quaternions(self) -> np.ndarray:
        """(N, 4) body->world quaternions (w, x, y, z) in MuJoCo's z-up world."""
        return frames.euler_rows_to_quat_mujoco(self.x[:, frames.EULER])


def _climb_z(z0, dz, s):
    """Z of the reference at climb fraction s in [0, 1] (scalar or array): quintic minimum jerk."""
    return z0 + dz * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def climb_reference(scenario: Scenario, x0: np.ndarray):
    """The reference r(t) (4,) of the paper's altitude change, as a function of t [s]."""
    r0 = np.array([x0[frames.X], x0[frames.Y], x0[frames.Z], x0[frames.PSI]])
    dz = -scenario.climb
    t0, tc = scenario.climb_start, scenario.climb_time
    out = r0.copy()

    def ref(t: float) -> np.ndarray:
        s = min(max((t - t0) / tc, 0.0), 1.0)
        out[2] = _climb_z(r0[2], dz, s)
        return out

    return ref


def climb_reference_table(scenario: Scenario, x0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 4) the reference of :func:`climb_reference` at the times t (N,), bit for bit: the
    ``climb`` reference kind's table (:class:`quadsim.references.climb.Climb`)."""
    from quadsim.references.climb import Climb

    ref = Climb(scenario.climb, scenario.climb_start, scenario.climb_time)
    ref.begin(x0[frames.POSITION], x0[frames.PSI])
    return ref.at(np.asarray(t, dtype=float)).table()
