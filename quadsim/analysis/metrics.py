"""Numbers that summarise a rollout: the keys of ``quadsim run --json`` (design.md).

All distances are ||p - r|| between the NED position and the reference position [m]; times [s].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadsim import frames
from quadsim.loop.result import RolloutResult

FINAL_WINDOW = 2.0  # [s] final_position_error averages over the last 2 s
RMS_SKIP = 5.0  # [s] rms_position_error ignores the first 5 s
CHATTER_WINDOW = 5.0  # [s] command_chatter is measured over the last 5 s


def _f(value: float | None) -> float | None:
    """JSON-safe float: None for None/NaN, inf kept out of JSON as None too."""
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def switches(result: RolloutResult) -> list[list[float]]:
    """[[time, model index], ...] starting [0.0, 0], one entry per change of active model."""
    if result.active_model is None:
        return []
    am = result.active_model
    out = [[0.0, int(am[0])]]
    for k in np.flatnonzero(np.diff(am)) + 1:
        out.append([float(result.t[k]), int(am[k])])
    return out


def command_chatter(result: RolloutResult, window: float = CHATTER_WINDOW) -> float | None:
    """Largest RMS over rotors of the step-to-step change of the applied command [V^2 per
    control step], over the last ``window`` seconds. A settled, smooth loop gives ~0; a
    chattering one gives tens of V^2."""
    if result.diverged or len(result.t) < 3:
        return None
    mask = result.t >= result.t[-1] - window
    du = np.diff(result.u[mask][:-1], axis=0)  # the last row repeats the previous command
    if len(du) == 0:
        return None
    return float(np.max(np.sqrt(np.mean(du * du, axis=0))))


def fault_onset(result: RolloutResult) -> float | None:
    """The time [s] "after the fault" is measured from: the first start of a fault of the
    vehicle (model, command or sensing hooks: a rotor loss, an inversion, a CoM shift, a noisy
    sensor). Environment faults (``wind``, ``gust``) are disturbances the vehicle flies in: they
    set the onset only in a flight that has nothing else (a 3 m/s wind from take-off and an
    inversion at 13 s measure from 13 s). None without faults. Falls back to the specs' start
    times when no start event was reached."""
    from quadsim.faults import parse_fault

    starts = [(e["time"], e["hook"] if "hook" in e else parse_fault(e["spec"]).hook)
              for e in result.fault_events if e["event"] == "start"]
    faults = result.faults if result.faults is not None else result.scenario.parsed_faults()
    parsed = [(f.start, f.hook) for f in faults]
    for pairs in (starts, parsed):
        vehicle = [t for t, hook in pairs if hook != "environment"]
        if vehicle:
            return min(vehicle)
    for pairs in (starts, parsed):
        if pairs:
            return min(t for t, _ in pairs)
    return None


def summarise(result: RolloutResult) -> dict[str, Any]:
    """The JSON object of ``quadsim run --json`` (all keys of the design contract, plus more)."""
    sc = result.scenario
    t = result.t
    err = result.position_error
    onset = fault_onset(result)
    after = t >= onset if onset is not None else None
    max_after = _f(float(err[after].max())) if after is not None and after.any() else None
    final = _f(float(err[t >= t[-1] - FINAL_WINDOW].mean()))
    rms_mask = t >= RMS_SKIP
    rms = _f(float(np.sqrt(np.mean(err[rms_mask] ** 2)))) if rms_mask.any() else None
    alt_loss = None
    if after is not None and after.any():
        below = result.x[after, frames.Z] - result.ref[after, 2]  # NED: positive = below
        alt_loss = float(max(0.0, below.max()))
    sw = switches(result)
    out: dict[str, Any] = {
        "controller": sc.controller,
        "faults": list(sc.faults),
        "duration": sc.duration,
        "rotor_direction": result.rotor_direction or sc.rotor_direction,  # as flown
        "climb": sc.climb,
        "seed": sc.seed,
        # The rate the controller ran at and the physics step (quadsim.loop.rates), not only the request.
        "control_rate": result.rates.control_rate if result.rates is not None else sc.control_rate,
        "timestep": result.rates.timestep if result.rates is not None else None,
        "rate_note": result.rates.note if result.rates is not None else None,
        "diverged": result.diverged,
        "diverged_at": result.diverged_at,
        "diverged_reason": result.diverged_reason,
        "flight_time": float(t[-1]),
        "max_position_error_after_fault": max_after,
        "final_position_error": final,
        "rms_position_error": rms,
        "max_altitude_loss": _f(alt_loss),
        "command_chatter": _f(command_chatter(result)),
        "active_model": sw,
        "final_model": None if result.active_model is None else int(result.active_model[-1]),
        "switch_count": max(0, len(sw) - 1),
        "first_switch_delay": _first_switch_delay(sw, onset),
        "hover_feasible": bool(result.hover.feasible),
        "hover_margin": _f(result.hover.margin),
        "design_warnings": list(result.design_warnings),
        "vehicle_warnings": list(result.vehicle_warnings),
        "wall_time": result.wall_time,
    }
    return out


def _first_switch_delay(sw: list[list[float]], onset: float | None) -> float | None:
    """Seconds from the first fault to the first switch after it (None if none)."""
    if onset is None:
        return None
    later = [t for t, _ in sw[1:] if t >= onset]
    return float(later[0] - onset) if later else None


def flight_summary(rollout, result: RolloutResult) -> dict[str, Any]:
    """The JSON object of ``quadsim run --json`` and of a campaign row (the rows are that JSON):
    :func:`summarise`, the unit of ``hover_margin`` (``command_unit``) and the switching rule a
    multiple-model controller flew (``switching``: its fields with ``settle`` resolved for the
    reference, :class:`quadsim.controllers.adaptive.SwitchingRule`; null for any other controller)."""
    summary = summarise(result)
    summary["command_unit"] = rollout.vehicle.params.command_unit_label()
    summary["switching"] = switching_flown(rollout.controller)
    return summary


def switching_flown(controller) -> dict[str, Any] | None:
    """The switching rule a multiple-model controller flew, as a dict; None for any other."""
    from dataclasses import asdict

    from quadsim.controllers.adaptive import SwitchingRule

    rule = getattr(controller, "switching", None)
    if not isinstance(rule, SwitchingRule) or not getattr(controller, "n_models", 0):
        return None
    return asdict(rule)
