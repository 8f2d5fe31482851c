"""The coarse robustness grid the first ``ftc`` design was tuned on: flies it and prints the verdicts.

    python examples/ftc_grid.py [CONTROLLER] [--jobs N]

99 flights (onset + 6 s each, seed 0, the default climb): the motor axis (tau_up 30/60/90 ms x
tau_down/tau_up 1/2/4 x delay 0/5/10 ms, each without a fault and with rotor 1 inverted at factor
0.5 at 3.7 s), the fault axis (every rotor, factors 0.3/0.5/1, onsets 3.7 s in the climb and 6 s in
hover), rotor inertia x0.5 and x1.5, and sensing (ideal, mocap, gnss) x air (still, 3 m/s wind with
moderate Dryden turbulence). The pass criteria are stated in :func:`verdict`. The design is now
scored on issue 24's standard grid (``quadsim robustness --controller ftc``; docs/controllers.md,
docs/robustness.md); this quicker, coarser grid stays for exploring a change.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

#: The realistic preset's rotor inertia [kg m^2] and speed constant [rad/s per V] (docs/plant.md).
J_R, K_OMEGA = 6e-4, 22.4
WIND = ("wind:vx=-3,vy=0,vz=0@0", "gust:intensity=15.4@0")
AIR = (("density", 1.204), ("rotor_drag", 0.138))


def cells(controller: str) -> list[tuple[str, dict]]:
    out = []

    def add(axis, tau=0.06, ratio=2.0, delay=0.002, inertia=1.0, fault=None, onset=3.7, sensing="ideal", wind=False):
        out.append((axis, dict(controller=controller, tau=tau, ratio=ratio, delay=delay, inertia=inertia,
                               fault=fault, onset=onset, sensing=sensing, wind=wind)))

    for tau in (0.03, 0.06, 0.09):
        for ratio in (1.0, 2.0, 4.0):
            for delay in (0.0, 0.005, 0.01):
                for fault in (None, (1, 0.5)):
                    add("motor", tau=tau, ratio=ratio, delay=delay, fault=fault)
    for onset in (3.7, 6.0):
        add("fault", onset=onset)
        for rotor in (1, 2, 3, 4):
            for factor in (0.3, 0.5, 1.0):
                add("fault", fault=(rotor, factor), onset=onset)
    for inertia in (0.5, 1.5):
        for fault in (None, (1, 0.5)):
            add("inertia", inertia=inertia, fault=fault)
    for sensing in ("ideal", "mocap", "gnss"):
        for wind in (False, True):
            if sensing != "ideal" or wind:
                for fault in (None, (1, 0.5), (2, 1.0)):
                    add("sensing", sensing=sensing, wind=wind, fault=fault)
    return out


def fly(cell: dict) -> dict:
    """One flight's metrics: worst position error after the onset [m], final error (mean of the
    last 2 s) [m], chatter (largest per-rotor RMS step-to-step command change over the last 2 s)
    [V^2/step], the estimate's own position error (worst after the onset, mean of the last 2 s) [m],
    switches and the final model."""
    from quadsim.analysis.metrics import summarise
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    plant = [("motor_tau_up", cell["tau"]), ("motor_tau_down", cell["tau"] * cell["ratio"]), ("delay", cell["delay"]),
             ("rotor_inertia", J_R * cell["inertia"]), ("rotor_speed_constant", K_OMEGA)]
    faults = [f"invert:rotor={cell['fault'][0]},factor={cell['fault'][1]}@{cell['onset']}"] if cell["fault"] else []
    if cell["wind"]:
        plant += list(AIR)
        faults += list(WIND)
    sc = Scenario(controller=cell["controller"], faults=tuple(faults), duration=cell["onset"] + 6.0,
                  plant_params=tuple(sorted(plant)), sensors=cell["sensing"])
    res = Rollout(sc).run()
    s = summarise(res)
    after, late = res.t >= cell["onset"], res.t >= res.t[-1] - 2.0
    est = np.linalg.norm(res.measured[:, 6:9] - res.x[:, 6:9], axis=1)
    out = {"diverged": res.diverged, "switch_count": s["switch_count"], "final_model": s["final_model"],
           "first_switch_delay": s["first_switch_delay"], "final": s["final_position_error"],
           "est_worst": float(est[after].max()), "est_final": float(est[late].mean())}
    if not res.diverged:
        out["worst"] = float(res.position_error[after].max())
        du = np.diff(res.u[late], axis=0)
        out["chatter"] = float(np.sqrt((du ** 2).mean(axis=0)).max())
    return out


def verdict(cell: dict, m: dict) -> str:
    """Pass ("ok"): not lost; worst error after the onset <= 0.5 m and final error <= 0.1 m, both
    raised by the estimate's own error (0 on ideal sensing); chatter <= 0.5 V^2/step; no switch
    without a fault, the inverted rotor's model at the end with one."""
    if m["diverged"]:
        return "lost"
    if m["worst"] > 0.5 + m["est_worst"]:
        return f"worst {m['worst']:.2f} m"
    if m["final"] > 0.1 + m["est_final"]:
        return f"final {m['final']:.2f} m"
    if m["chatter"] > 0.5:
        return f"chatter {m['chatter']:.2f}"
    if cell["fault"] is None and m["switch_count"]:
        return "false switch"
    if cell["fault"] is not None and m["final_model"] != cell["fault"][0]:
        return f"model {m['final_model']}"
    return "ok"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controller", nargs="?", default="ftc")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    todo = cells(args.controller)
    passed = 0
    with ProcessPoolExecutor(args.jobs) as pool:
        for (axis, cell), m in zip(todo, pool.map(fly, [c for _, c in todo])):
            v = verdict(cell, m)
            passed += v == "ok"
            print(axis, {k: cell[k] for k in ("tau", "ratio", "delay", "inertia", "fault", "onset", "sensing", "wind")},
                  v, {k: round(val, 3) if isinstance(val, float) else val for k, val in m.items()}, flush=True)
    print(f"{args.controller}: {passed} of {len(todo)} passed ({100 * passed / len(todo):.0f} %)")


if __name__ == "__main__":
    main()
