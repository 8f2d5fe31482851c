"""``quadsim compare --light``: the lighter plant (:mod:`quadsim.plant.light`) against the plant it
stands in for, on the same commands and under the same controller.

* **Open loop**: the compare check's seeded command sequence (:func:`quadsim.analysis.compare.excitation`)
  through the compared plant (the model file's integrator, RK4 for the X-pro) and through the same
  plant with MuJoCo's Euler integrator, both with contacts off (the compared plant's own setting,
  :func:`quadsim.analysis.open_loop._compared_vehicle`: the sequence flies in free space). The
  difference is the Euler integrator's error alone, growing without bound as open-loop errors do.
* **Closed loop**: one controller (default mm-l1) flies the paper's Section 5 climb with its case
  (b) fault (rotor 1 inverted at half effectiveness) at 60 % of the same duration, on the file's
  plant and on ``plant = "light"`` (Euler, contacts off while airborne); the controller corrects
  the integration error, so this is the error a user of the light plant sees in flight.

Both report the position [m] and attitude (geodesic angle [rad]) difference at ten evenly spaced
times and their maxima, states of the centre of mass (paper frame: NED position, ZYX Euler
angles turned into the rotation between the two attitudes).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from quadsim.analysis.open_loop import _fly_plant, integrator_name, residuals
from quadsim.vehicle.model import Vehicle

#: The controller of the closed-loop comparison unless one is given (the paper's).
CONTROLLER = "mm-l1"
#: The closed-loop flight's fault, at FAULT_AT of its duration: the paper's case (b), so the
#: comparison includes a recovery transient (attitude excursion, model switch), not only a climb.
FAULT = "invert:rotor=1,factor=0.5"
FAULT_AT = 0.6
#: How many sample times the report lists.
SAMPLES = 10


def _series(t: np.ndarray, res: dict[str, np.ndarray]) -> dict[str, Any]:
    """Maxima and the difference at :data:`SAMPLES` evenly spaced times of two flights' residuals."""
    n = len(t)
    rows = sorted({int(round(j * (n - 1) / SAMPLES)) for j in range(1, SAMPLES + 1)})
    return {
        "max_position_difference": float(res["position"].max()),
        "max_attitude_difference": float(res["attitude"].max()),
        "final_position_difference": float(res["position"][-1]),
        "over_time": [{"t": float(t[i]), "position": float(res["position"][i]),
                       "attitude": float(res["attitude"][i])} for i in rows],
    }


def open_loop(vehicle: Vehicle, u: np.ndarray, x_reference: np.ndarray, timestep: float | None,
              seed: int = 0) -> dict[str, Any]:
    """The command sequence u (N, 4) [V^2] through the plant with MuJoCo's Euler integrator,
    against ``x_reference`` (N+1, 12), the same sequence through the compared plant."""
    flown = _fly_plant(vehicle, u, None, timestep, "euler", seed)
    t = np.arange(u.shape[0] + 1) * flown["dt"]
    return {"integrator": "euler", "against": integrator_name(vehicle.model), "contacts": "disabled in both",
            "unstable": bool(flown["unstable"]), **_series(t, residuals(x_reference, flown["x"]))}


def closed_loop(vehicle: Vehicle, duration: float, controller: str = CONTROLLER,
                timestep: float | None = None) -> dict[str, Any]:
    """``controller`` flies the paper's climb with :data:`FAULT` at :data:`FAULT_AT` of ``duration``
    [s] on the file's plant and on the light plant (each on its own copy of the vehicle's model);
    their state differences."""
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    onset = round(FAULT_AT * float(duration), 3)
    fault = f"{FAULT}@{onset:g}"
    flights = {}
    for name, plant in (("file", None), ("light", "light")):
        own = dataclasses.replace(vehicle, model=copy.copy(vehicle.model))
        sc = Scenario(controller=controller, duration=float(duration), model=str(vehicle.source), plant=plant,
                      faults=(fault,),
                      rotor_direction=vehicle.rotor_direction, timestep=timestep)
        flights[name] = Rollout(sc, vehicle=own).run()
    a, b = flights["file"], flights["light"]
    rows = min(len(a.t), len(b.t))
    out = {"controller": controller, "manoeuvre": f"the paper's climb, {duration:g} s, fault {fault}",
           "against": integrator_name(vehicle.model),
           "diverged": {"file": a.diverged_reason, "light": b.diverged_reason},
           **_series(a.t[:rows], residuals(a.x[:rows], b.x[:rows]))}
    out["max_tracking_error"] = {name: float(np.linalg.norm(r.x[:, 6:9] - r.ref[:, :3], axis=1).max())
                                 for name, r in flights.items()}
    return out


def light_lines(r: dict[str, Any]) -> list[str]:
    """The text of the ``light`` section of a compare result."""
    lines = []
    for key, title in (("open_loop", "open loop, the same commands"), ("closed_loop", "closed loop")):
        e = r[key]
        what = (f"{e['integrator']} vs {e['against']}, contacts {e['contacts']}" if key == "open_loop" else
                f"{e['controller']} on light vs {e['against']}, {e['manoeuvre']}")
        lines.append(f"light plant {title} ({what}): max position {e['max_position_difference']:.3e} m, "
                     f"attitude {e['max_attitude_difference']:.3e} rad")
        lines.append("  " + ", ".join(f"{s['t']:g} s {s['position']:.1e} m / {s['attitude']:.1e} rad"
                                      for s in e["over_time"]))
    return lines
