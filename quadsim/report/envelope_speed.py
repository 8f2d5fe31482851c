"""The speed axis of ``quadsim paper``'s envelope: how fast each design tracks a circle, without a
fault and with the inversion, on the ideal and the realistic plant.

The controllers are designed on the hover linearisation; a circle flown faster tilts the vehicle
further from hover (its centripetal acceleration v^2 / R needs a tilt atan(v^2 / (R g))). This
axis measures where each design stops following it.

**Flights.** The reference is a circle of radius :data:`RADIUS` = 2 m, centred 2 m south of the
start, at :data:`ALTITUDE` = 3 m (the altitude the paper's climb ends at, so a fault strikes
with the same height below the vehicle as in Section 5's flights; the 1 m from the start fades
in over the ramp), whose speed ramps up from :data:`CIRCLE_START` = 2 s over :data:`RAMP` = 2 s,
at one speed of :data:`SPEEDS` [m/s]. Flights
are :data:`DURATION` = 15 s, as the motor envelope's, with case (b) ``invert:rotor=1,factor=0.5@8``
at :data:`ONSET` = 8 s for the cases ``"b"``; ``"none"`` is fault-free. Designs and cases are
:data:`CONTROLLER_CASES` (LQR has no fault-tolerance claim: fault-free only), plants
:data:`PLANTS` (the paper's ideal actuator and the ``realistic`` preset); MM-L1 and M-MRAC fly
the paper's switching rule (:data:`PAPER_RULE`), not the settling their default adds on a
moving reference.

**Tracks.** A flight *tracks* the circle when it is not lost and its path error -- the mean,
over the last :data:`WINDOW` = 2 s, of the distance from the flown position to the nearest
point of the reference's path (sampled every 10 ms over the flight) -- is below
:data:`PATH_BOUND` = 0.15 m (7.5 % of the radius; the bound was first 0.2 m, where the
fault-free flights' path error is at 2.5 m/s, so that speed's verdict flipped on the third
decimal). The path error, not the distance to the
moving reference point, because the paper's design has no feed-forward: it follows a moving
reference with a lag (about 0.8 s on this circle at 1 m/s, docs/references.md), which a
distance to the reference point counts as error at every speed. The mean distance to the
reference point (``final_error``) is reported too.

**Where.** :func:`quadsim.report.envelope.fly` calls :func:`fly` after the envelope's own flights
when it flies the paper's claims (``quadsim paper``), and adds :func:`summary_keys` and
:func:`render_section` to the envelope's.

**Search.** Tracking is taken to fail beyond the speed where it first fails (the tilt and the
lag grow with speed), so the largest tracked speed of each (design, case, plant) is found by
bisection over the indices of :data:`SPEEDS`: 3 rounds of flights for its 7 speeds, every track
of a round flown together on ``quadsim paper``'s pool. A speed the vehicle cannot fly at all
(:mod:`quadsim.references.reach`: the thrust-to-weight) is not flown and counts as not tracked.

**Entries** (``summary.json`` key ``envelope_speed``): per (plant, controller, case)
``{plant, controller, case, max_speed, peak_tilt, flown}``: the largest speed of
:data:`SPEEDS` tracked [m/s] (None: not even the slowest), the reference's peak tilt at that
speed [rad] (the tilt its peak acceleration needs, :func:`quadsim.references.reach.needs`, the ramp
included; at cruise atan(v^2 / (R g))), and each speed flown with ``reachable``, ``tracks``, ``lost``,
``path_error`` [m], ``final_error`` [m], ``max_tilt`` [rad] (the plant's) and
``reference_tilt`` [rad].
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadsim import frames
from quadsim.references.reach import needs
from quadsim.scenario import Scenario

RADIUS = 2.0  # [m]
ALTITUDE = 3.0  # [m, up]
CIRCLE_START = 2.0  # [s]
RAMP = 2.0  # [s]
SPEEDS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)  # [m/s]
DURATION = 15.0  # [s]
ONSET = 8.0  # [s]
WINDOW = 2.0  # [s] the steady window at the end of a flight
PATH_BOUND = 0.15  # [m]
#: Sampling of the reference's path for the path error [s].
PATH_SAMPLE = 0.01
CASE_FAULTS = {"none": (), "b": (f"invert:rotor=1,factor=0.5@{ONSET:g}",)}
CONTROLLER_CASES = (("l1", ("none", "b")), ("mrac", ("none", "b")), ("mm-l1", ("none", "b")),
                    ("mm-mrac", ("none", "b")), ("lqr", ("none",)))
PLANTS = (("ideal", "paper"), ("realistic", "realistic"))
ENTRY_KEYS = ("plant", "controller", "case", "max_speed", "peak_tilt", "flown")


def reference_params(speed: float) -> tuple[tuple[str, Any], ...]:
    """The circle's keys at ``speed`` [m/s], as a Scenario's ``reference_params``."""
    return (("altitude", ALTITUDE), ("radius", RADIUS), ("ramp", RAMP), ("speed", float(speed)),
            ("start", CIRCLE_START))


#: The multiple-model designs fly the paper's switching rule here (``settle = false``), as this
#: axis was first measured and published; their default on a circle would settle
#: (SwitchingRule.settle "auto", docs/controllers.md).
PAPER_RULE = (("switching", (("settle", False),)),)


def scenario(controller: str, case: str, plant: str, speed: float) -> Scenario:
    params = PAPER_RULE if controller in ("mm-l1", "mm-mrac") else ()
    return Scenario(controller=controller, faults=CASE_FAULTS[case], duration=DURATION, plant=plant,
                    reference="circle", reference_params=reference_params(speed), controller_params=params)


def path_error(result, window: float = WINDOW) -> float:
    """Mean over the last ``window`` [s] of the distance [m] from the flown position to the
    nearest point of the reference's path (its positions every :data:`PATH_SAMPLE` s)."""
    t = result.t
    every = max(1, int(round(PATH_SAMPLE / (t[1] - t[0])))) if len(t) > 1 else 1
    path = result.reference_flat.position[::every]
    flown = result.x[t >= t[-1] - window + 1e-9][:, frames.POSITION][::every]  # NED [m]
    d = np.linalg.norm(flown[:, None, :] - path[None, :, :], axis=2).min(axis=1)
    return float(d.mean())


def fly_one(sc: Scenario) -> dict[str, Any]:
    """One flight in a pool worker: what the entry keeps of it (module docstring); a speed the
    vehicle cannot reach is ``{"reachable": False, ...}`` without flying."""
    from quadsim.errors import ConfigError
    from quadsim.loop.rollout import Rollout

    try:
        rollout = Rollout(sc)
    except ConfigError as exc:
        if "cannot be flown" not in str(exc):
            raise
        return {"reachable": False, "tracks": False, "lost": None, "path_error": None, "final_error": None,
                "max_tilt": None, "reference_tilt": None}
    result = rollout.run()
    lost = bool(result.diverged)
    x = result.x
    tilt = np.arccos(np.clip(np.cos(x[:, frames.PHI]) * np.cos(x[:, frames.THETA]), -1.0, 1.0))
    _, needed = needs(result.reference_flat.acceleration, rollout.vehicle.params.gravity)
    err = None if lost else path_error(result)
    final = None if lost else float(result.position_error[result.t >= result.t[-1] - WINDOW + 1e-9].mean())
    return {"reachable": True, "tracks": bool(not lost and err < PATH_BOUND), "lost": lost, "path_error": err,
            "final_error": final, "max_tilt": float(tilt.max()), "reference_tilt": float(needed.max())}


@dataclass
class SpeedResults:
    """What :func:`fly` measured: the entries (module docstring), the flights and wall time [s]."""

    entries: list[dict] = field(default_factory=list)
    flights: int = 0
    wall_time: float = 0.0
    skipped: str | None = None


def tracks_list(controller_cases=CONTROLLER_CASES, plants=PLANTS) -> list[tuple[str, str, str, str]]:
    """Every (plant label, plant preset, controller, case) searched."""
    return [(label, preset, ctrl, case) for label, preset in plants for ctrl, cases in controller_cases
            for case in cases]


def most_flights(speeds: tuple[float, ...] = SPEEDS, controller_cases=CONTROLLER_CASES, plants=PLANTS) -> int:
    """The most flights :func:`fly` takes: ceil(log2(len(speeds) + 1)) per track (exactly that
    for 7 speeds)."""
    return len(tracks_list(controller_cases, plants)) * math.ceil(math.log2(len(speeds) + 1))


def fly(pool, model: str | None = None, speeds: tuple[float, ...] = SPEEDS, controller_cases=CONTROLLER_CASES,
        plants=PLANTS, on_progress=None) -> SpeedResults:
    """Bisect the largest tracked speed of every track on ``pool`` (a concurrent.futures
    executor): each round flies the middle untried speed of every track still open, together.
    ``on_progress(done, total)`` after each flight, ``total`` the most flights the search can take."""
    if model is not None:
        return SpeedResults(skipped="the speed axis is flown for the Draganfly X-pro only, as the envelope")
    started = time.perf_counter()
    tracks = tracks_list(controller_cases, plants)
    most = most_flights(speeds, controller_cases, plants)
    if on_progress is not None:
        on_progress(0, most)
    lo = {t: -1 for t in tracks}  # the largest index known to track
    hi = {t: len(speeds) for t in tracks}  # the smallest index known not to
    flown: dict[tuple, dict[int, dict]] = {t: {} for t in tracks}
    count = 0
    while True:
        todo = [(t, (lo[t] + hi[t]) // 2) for t in tracks if hi[t] - lo[t] > 1]
        if not todo:
            break
        scenarios = [scenario(t[2], t[3], t[1], speeds[i]) for t, i in todo]
        for (t, i), out in zip(todo, pool.map(fly_one, scenarios), strict=True):
            flown[t][i] = out
            if out["tracks"]:
                lo[t] = i
            else:
                hi[t] = i
            count += 1
            if on_progress is not None:
                on_progress(count, most)
    entries = []
    for t in tracks:
        best = lo[t]
        entries.append({
            "plant": t[0], "controller": t[2], "case": t[3],
            "max_speed": None if best < 0 else speeds[best],
            "peak_tilt": None if best < 0 else flown[t][best]["reference_tilt"],
            "flown": [{"speed": speeds[i], **flown[t][i]} for i in sorted(flown[t])],
        })
    return SpeedResults(entries, count, time.perf_counter() - started)


def summary_keys(res: SpeedResults) -> dict[str, Any]:
    """The keys ``quadsim paper`` adds to summary.json: ``envelope_speed`` (the entries) and
    ``envelope_speed_wall_time_s`` (or ``envelope_speed_skipped``)."""
    if res.skipped:
        return {"envelope_speed": [], "envelope_speed_skipped": res.skipped}  # (a direct call's --model)
    return {"envelope_speed": res.entries, "envelope_speed_wall_time_s": res.wall_time}


def render_section(res: SpeedResults) -> str:
    """The REPORT.md section of the speed axis."""
    lines = ["", "## Where the hover design ends: circle speed", ""]
    if res.skipped:
        return "\n".join(lines + [res.skipped, ""]) + "\n"
    lines += [
        f"The largest speed of {', '.join(f'{v:g}' for v in SPEEDS)} m/s at which each design tracks a circle of "
        f"radius {RADIUS:g} m at {ALTITUDE:g} m (speed ramped up from {CIRCLE_START:g} s over {RAMP:g} s, "
        f"{DURATION:g} s flights; case "
        f"(b) `{CASE_FAULTS['b'][0]}`). *Tracks*: not lost, and the mean distance from the flown position to the "
        f"reference's path over the last {WINDOW:g} s is below {PATH_BOUND:g} m. Found by bisection over the speeds "
        f"({res.flights} flights, {res.wall_time:.0f} s). Peak tilt: the largest the reference needs at that "
        "speed, its ramp included (at cruise, atan(v^2 / (R g))). A speed beyond the vehicle's thrust is not flown.",
        "",
        "| plant | controller | case | largest speed tracked [m/s] | peak tilt [deg] | path error there [m] |"
        " first speed not tracked [m/s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in res.entries:
        by_speed = {f["speed"]: f for f in e["flown"]}
        there = by_speed.get(e["max_speed"])
        fails = [f for f in e["flown"] if not f["tracks"]]
        first = min(fails, key=lambda f: f["speed"]) if fails else None
        why = "" if first is None else (" (beyond the thrust)" if not first["reachable"] else
                                        " (lost)" if first["lost"] else f" (path error {first['path_error']:.2f} m)")
        lines.append(
            f"| {e['plant']} | {e['controller']} | {e['case']} | "
            f"{'< %g' % SPEEDS[0] if e['max_speed'] is None else '%g' % e['max_speed']} | "
            f"{'-' if e['peak_tilt'] is None else '%.1f' % math.degrees(e['peak_tilt'])} | "
            f"{'-' if there is None or there['path_error'] is None else '%.3f' % there['path_error']} | "
            f"{'none up to %g' % SPEEDS[-1] if first is None else '%g' % first['speed']}{why} |")
    return "\n".join(lines) + "\n"
