"""Micro-benchmark of the fused step with the physics off (``fly`` with zero substeps): the
kernels' own cost, microseconds a step (thread time, so time the process was descheduled does not
count; min and median of the rounds; each round restarts from the same state).

Usage: PYTHONPATH=. python tools/kernbench.py [case ...]   (cases: lqr, mm-l1, mm-l1-real, motor)
"""
import sys, time
import numpy as np
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario
from quadsim.loop.native import flight_ncon

CASES = {
    "lqr": dict(controller="lqr", duration=4.0),
    "mm-l1": dict(controller="mm-l1", duration=4.0),
    "mm-l1-real": dict(controller="mm-l1", plant="realistic", duration=4.0),
    "motor": dict(controller="mm-l1-motor", plant="realistic", sensors="mocap", duration=4.0),
    "mm-l1-mocap": dict(controller="mm-l1", sensors="mocap", duration=4.0),
    "motor-only": dict(controller="mm-l1-motor", plant="realistic", duration=4.0),
}


def bench(name, rounds=21):
    ro = Rollout(Scenario(**CASES[name]))
    fl = ro._begin(None, None, None)
    cf = ro.compiled_flight(fl.n, fl.t_arr, fl.refs_ctrl)
    m, d = ro.plant.model._address, ro.plant.data._address
    ncon = flight_ncon(ro.plant.data)
    n = fl.n
    snap = [a.copy() if isinstance(a, np.ndarray) else a for a in cf.args]
    best = []
    for r in range(rounds):
        for a, s in zip(cf.args, snap):
            if isinstance(a, np.ndarray):
                a[...] = s
        t0 = time.thread_time()
        k, code = cf.module.fly(0, n, 0, m, d, ncon, *cf.args)
        dt = time.thread_time() - t0
        assert code == 0 and k == n, (k, code)
        best.append(dt / n * 1e6)

    best.sort()
    return best[0], best[len(best) // 2]


if __name__ == "__main__":
    for name in sys.argv[1:] or ["mm-l1", "motor"]:
        lo, med = bench(name)
        print(f"{name:12s} min {lo:.3f} us  median {med:.3f} us per step")
