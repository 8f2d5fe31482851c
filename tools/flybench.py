"""In-flight cost of the fused loop over MuJoCo's own step, thread time (time the process was
descheduled does not count). Each round flies one flight's ``fly`` (every step with its
``mj_step``, from a fresh ``_begin``) in chunks of CHUNK steps, each chunk timed just after as
many steps of the bare floor ``mj_step(m, d, n)`` (MuJoCo's C alone, the same model from the
hover keyframe on its own MjData), so both sides of a chunk see the same machine. Prints per
case the median over all chunks of (flight - floor) a step [us] (robust to a chunk that was
preempted), its quartiles, the whole flights' ratio to the floor and the floor.

Usage: PYTHONPATH=. python tools/flybench.py [--rounds N] [--duration S] [--chunk K] case ...
(cases as tools/kernbench.py: lqr, mm-l1, mm-l1-real, motor, ...)
"""
import statistics, sys, time

import mujoco
import numpy as np

from quadsim.loop.native import flight_ncon
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from kernbench import CASES  # noqa: E402


def flight_us(ro, chunk):
    """(flight, floor, per-chunk differences): [us a step]."""
    fl = ro._begin(None, None, None)
    cf = ro.compiled_flight(fl.n, fl.t_arr, fl.refs_ctrl)
    m, d = ro.plant.model._address, ro.plant.data._address
    ncon = flight_ncon(ro.plant.data)
    model = ro.plant.model
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    k, t_fly, t_floor, diffs = 0, 0.0, 0.0, []
    while k < fl.n:
        start, stop = k, min(fl.n, k + chunk)
        t0 = time.thread_time()
        mujoco.mj_step(model, data, stop - start)
        t1 = time.thread_time()
        k, code = cf.module.fly(start, stop, ro.substeps, m, d, ncon, *cf.args)
        t2 = time.thread_time()
        assert code == 0 and k == stop, (k, code)
        t_floor += t1 - t0
        t_fly += t2 - t1
        diffs.append(((t2 - t1) - (t1 - t0)) / (stop - start) * 1e6)
    return t_fly / fl.n * 1e6, t_floor / fl.n * 1e6, diffs


if __name__ == "__main__":
    args = sys.argv[1:]
    rounds, duration, chunk = 5, 10.0, 250
    while args and args[0].startswith("--"):
        opt, val, *args = args
        rounds = int(val) if opt == "--rounds" else rounds
        duration = float(val) if opt == "--duration" else duration
        chunk = int(val) if opt == "--chunk" else chunk
    names = args or ["lqr", "mm-l1"]
    ros = {n: Rollout(Scenario(**{**CASES[n], "duration": duration})) for n in names}
    for ro in ros.values():
        flight_us(ro, chunk)  # warm: loads the step
    diffs = {n: [] for n in names}
    ratio = {n: [] for n in names}
    floor = []
    for r in range(rounds):
        for n, ro in ros.items():
            u, fl, dd = flight_us(ro, chunk)
            diffs[n].extend(dd)
            ratio[n].append(u / fl)
            floor.append(fl)
    for n in names:
        q = statistics.quantiles(diffs[n], n=4)
        print(f"{n:12s} over floor {q[1]:.3f} us/step (quartiles {q[0]:.3f} {q[2]:.3f})  "
              f"ratio {statistics.median(ratio[n]):.3f}  floor {statistics.median(floor):.2f} us")
