"""A/B of the adaptive controller's step in one process: another tree's ``controllers/kernels.py``
(loaded as a second module, with a bank buffer in its own layout filled from this tree's) against
this tree's ``adaptive_command``, alternating, on borrowed buffers after a 2 s flight: hot (called
in a loop) and with an ``mj_step`` of the X-pro between calls (own MjData; the cache effect of a
flight; the bare ``mj_step`` loop timed before and after is subtracted). One process, so the
per-process placement of memory (docs/speed.md) hits both sides alike. Prints us per call and
the median over the rounds of old - new. The two must give the same command (checked).

Usage: PYTHONPATH=. python tools/kernab.py OTHER_TREE/controllers/kernels.py [rounds]
(the other file's bank must have the same field names; scratch fields are not copied)
"""
import importlib.util, os, sys, time, statistics
import numpy as np
import mujoco
from numba import njit
from quadsim.controllers import kernels as K
from quadsim.loop.kernels import borrowed
from quadsim.loop.native import mj_step
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario

BASE = sys.argv[1]
spec = importlib.util.spec_from_file_location("kernels_base", BASE)
KB = importlib.util.module_from_spec(spec); sys.modules["kernels_base"] = KB; spec.loader.exec_module(KB)

name = "mm-l1"
ro = Rollout(Scenario(controller=name, duration=2.0))
res = ro.run()
ctrl = ro.controller
form = ctrl.compiled()
b_new, c = form.b, form.c
bank = ctrl.bank
m = bank.m
pb = KB.PackedArrays(KB.bank_shapes(m))
views = KB.bank_arrays(pb.views, m) if hasattr(KB, "bank_arrays") else pb.views
for k, v in views.items():
    if k in ("rate", "xnew", "drive", "g"):
        continue
    v[...] = bank.packed.views[k]
b_old = pb.buf
c_old = c.copy(); c_new = c
x = res.x[-2].copy(); r = np.array([0., 0., -1., 0.])
# the two must compute the same command
o1 = KB.adaptive_command(2.0, x, r, b_old.copy(), c_old.copy()); o2 = K.adaptive_command(2.0, x, r, b_new.copy(), c_new.copy())
assert o1.tobytes() == o2.tobytes(), (o1, o2)
model = ro.plant.model
data = mujoco.MjData(model)
mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover"))
ma, da = model._address, data._address
kb, kn = KB.adaptive_command, K.adaptive_command

def runner(kernel):
    """n calls of ``kernel`` on borrowed buffers, each after an mj_step if ``phys`` (compiled)."""
    @njit(cache=False)
    def run(n, phys, t, x, r, b, c, ma, da):
        x_, r_, b_, c_ = borrowed(x), borrowed(r), borrowed(b), borrowed(c)
        for i in range(n):
            if phys:
                mj_step(ma, da)
            kernel(t, x_, r_, b_, c_)
    return run


run_old, run_new = runner(kb), runner(kn)

@njit(cache=False)
def run_floor(n, phys, t, x, r, b, c, ma, da):
    for i in range(n):
        if phys:
            mj_step(ma, da)

N = 1000
args = {"old": (run_old, b_old, c_old), "new": (run_new, b_new, c_new), "floor": (run_floor, b_new, c_new)}
for f, b, cc in args.values():
    f(5, True, 2.0, x, r, b, cc, ma, da)
rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 21
hot = {"old": [], "new": []}
fly = {"old": [], "new": []}
def timed(f, phys, b, cc):
    t0 = time.thread_time(); f(N, phys, 2.0, x, r, b, cc, ma, da)
    return (time.thread_time() - t0) / N * 1e6
floors = []
for rep in range(rounds):
    order = ("old", "new") if rep % 2 == 0 else ("new", "old")
    for k in order:
        f, b, cc = args[k]
        hot[k].append(timed(f, False, b, cc))
    for k in order:
        f, b, cc = args[k]
        a = timed(run_floor, True, b, cc)
        u = timed(f, True, b, cc)
        z = timed(run_floor, True, b, cc)
        fly[k].append(u - 0.5 * (a + z))
        floors.append(a)
med = statistics.median
for k in ("old", "new"):
    print(f"{k}: hot min {min(hot[k]):.3f} median {med(hot[k]):.3f}   in flight over floor: q1 {sorted(fly[k])[len(fly[k])//4]:.3f} median {med(fly[k]):.3f}")
d = [a - b for a, b in zip(fly["old"], fly["new"])]
dh = [a - b for a, b in zip(hot["old"], hot["new"])]
print(f"old - new: hot median {med(dh):.3f}, in flight median {med(d):.3f} (rounds {rounds}, floor {med(floors):.2f} us)")
