"""``quadsim bench``: speed figures as ratios to a bare plant step, measured in one run.

The floor is MuJoCo itself: the same MjModel stepped by ``mujoco.mj_step`` in a Python loop with
constant commands (the hover keyframe), nothing else. In rounds, floor and entries are timed
alternately (floor, entry, floor, entry, ...) and each entry's cost per control step is divided
by the mean of the floors just before and after it, so a change in machine load hits both sides
of the ratio alike; the report gives the median over rounds:

=====================  ========================================================================
entry                  what is flown (recorder on: ``Rollout.run`` as ``quadsim run`` does)
=====================  ========================================================================
``lqr`` ... ``mm-mrac``  each registered controller (a plugin's too), no fault
``NAME+fault``         the same with the paper's inversion ``invert:rotor=1,factor=0.5`` at
                       min(13 s, half the flight) (lqr and l1 lose the vehicle: timed until then)
``mm-l1-11models``     mm-l1 with the 11-model set (paper's 5 + the six two-rotor inversions)
``l1-generic-loop``    l1 on the generic Python loop (what a user's own controller runs on)
``mm-l1+realistic``    mm-l1 at the ``realistic`` plant preset: the command delay and the motor law
                       with rotor inertia, compiled kernels at the command and actuator hooks; the
                       same MjModel as the others (the motor is loop components, not a model
                       edit), so its ratio is to the same bare-step floor
``mm-l1+realistic+mocap``
                       mm-l1 at the ``realistic`` preset with ``mocap`` sensing (issue 25's
                       1.25x target), with the switching warm-up of docs/sensing.md
                       (:data:`MOCAP_SWITCHING`): the paper's rule loses this flight at take-off
``mm-l1-motor+realistic+mocap``
                       mm-l1-motor (which models the motor) at the ``realistic`` preset with
                       ``mocap`` sensing: every plant and sensing kernel of a realistic flight
``mm-l1+per-step-loop``
                       mm-l1 on the compiled step's per-step loop (one numba call and one Python
                       ``mj_step`` a step: what a flight with an ``on_step`` observer flies) beside
                       ``mm-l1`` on the fused loop (one numba call from event to event); ``loops``
                       in the output says which loop each entry flew
``batched``            N mm-l1 flights with mixed inversions and seeds flown together
                       (:mod:`quadsim.batch`, its default path; and its ``compiled`` path)
                       and one after another, N in :data:`BATCH_SIZES`:
                       drone-steps/s and the ratio of a drone-step to the floor
                       (:func:`batched_throughput`)
``vector_env``         ``gymnasium.make_vec("quadsim/Hover-v0", num_envs=64, ...)`` stepped on the
                       compiled lockstep and with it off: drone-steps/s and the ratio of a
                       drone-step to the floor (:func:`vector_env_throughput`)
``light``              the light plant (Euler, contacts off while airborne): drone-steps/s with lqr,
                       mm-l1 and bare, in one process and in two at once, beside the issue's 0.7 M
                       target and crazyflow's figure; and bare ``mj_step`` RK4 vs Euler, contacts
                       on vs off, which bound it (:func:`light_throughput`)
``mm-l1+rerun``        a 30 s mm-l1 flight plus saving it to an .rrd file (every control step),
                       in 5 rounds after the others (3 with ``--quick``), each between two floors;
                       ``rerun.save_overhead`` is the median of save time / flight time
=====================  ========================================================================

``first_flight`` (``quadsim bench``; :func:`first_flight`) is the first flight of a fresh process,
timed in three subprocesses one after another on a temporary, empty cache: *cold* (every kernel
and the fused step compiled), *second* (another ``PYTHONHASHSEED``: the cache must be hit), and
*warm* (the second's seed again: certainly hit), as seconds and as ratios to the warm one.

``lost`` names the entries (``+fault`` ones aside: lqr, l1 and mrac lose the vehicle there by
design) whose first flight ended before its duration, with the time it ended: such an entry times
a crash, and its target counts as not met.

Also the campaign's parallel efficiency (``quadsim.analysis.bench.parallel_efficiency``), steps per
second and the real-time factor (simulated seconds per wall second) of every entry, and the
machine. Absolute times are noisy on a shared machine; the ratios are the figures to compare.

:func:`measure` returns all of it as a dict; the command line (flags, the table) is
:mod:`quadsim.cli.bench`.
"""

from __future__ import annotations

import os
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from quadsim.errors import ConfigError

#: The issue's targets: entry -> largest acceptable ratio to the floor.
TARGETS = {"lqr": 1.5, "l1": 1.5, "mm-l1": 2.0, "mm-l1+realistic": 2.0, "mm-l1+mocap+air": 2.0}
#: Issue 25's targets for one flight on the fused loop (reported beside :data:`TARGETS`).
FUSED_TARGETS = {"mm-l1": 1.15, "mm-l1+realistic": 1.25, "mm-l1+realistic+mocap": 1.25,
                 "mm-l1-motor+realistic+mocap": 1.25}
#: Air for the ``mm-l1+mocap+air`` entry: a 3 m/s wind from the north with moderate Dryden gusts,
#: MuJoCo's fluid model at sea-level density and rotor drag (its floor is the same model, fluid on).
AIR_FAULTS = ("wind:vx=-3,vy=0,vz=0@0", "gust:intensity=15.4@0")
AIR_PLANT = (("density", 1.204), ("rotor_drag", 0.138))
#: Controller parameters of the ``mm-l1+realistic+mocap`` entry: the switching warm-up of
#: docs/sensing.md, without which the paper's rule switches on sensor noise at take-off.
MOCAP_SWITCHING = (("switching", {"warmup": 0.5}),)
#: Growing mm-l1 from 5 to 11 models may cost at most this much more per step.
MODELS_GROWTH_TARGET = 1.5
#: Saving a flight to an .rrd file may add at most this fraction to the flight's wall time.
SAVE_OVERHEAD_TARGET = 0.20
#: A second process's first flight (the cache filled by another process, with another hash seed)
#: may take at most this multiple of a warm-cache process's first flight.
FIRST_FLIGHT_TARGET = 2.0

#: Run in a fresh interpreter by :func:`first_flight`: times setting up and flying one flight and
#: reports what the generated step's numba cache did; prints one JSON line.
_FIRST_FLIGHT_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
from quadsim.loop.numba_cache import ensure_cache_dir
ensure_cache_dir()
from quadsim.plugins import load_plugins
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout
load_plugins(json.loads(sys.argv[3]))
rollout = Rollout(Scenario(controller=sys.argv[1], duration=float(sys.argv[2])))
t1 = time.perf_counter()
rollout.run()
t2 = time.perf_counter()
steps = {n: m for n, m in sys.modules.items() if n.startswith("quadsim_step_")}
stats = [f.stats for m in steps.values() for f in (getattr(m, "step", None), getattr(m, "fly", None)) if f is not None]
print(json.dumps({"setup_s": t1 - t0, "first_flight_s": t2 - t1, "step_modules": sorted(steps),
                  "step_cache_hits": sum(sum(s.cache_hits.values()) for s in stats),
                  "step_cache_misses": sum(sum(s.cache_misses.values()) for s in stats)}))
"""


def parallel_efficiency(workers: int = 2, n: int = 24, duration: float = 2.0, controller: str = "l1"
                        ) -> dict[str, Any]:
    """Throughput of the campaign machinery with 1 and with ``workers`` processes on the same
    ``n`` short rollouts (``controller``, loss-of-effectiveness faults), pools warmed first.

    Returns:
        {"workers", "rollouts", "serial_s", "parallel_s", "speedup", "efficiency",
        "machine_efficiency"} where efficiency = serial_s / (workers * parallel_s), and
        machine_efficiency is the same ratio for a pure-Python busy loop on the same pools: the
        ceiling this machine offers at the moment (other load on a shared machine lowers both).
    """
    from quadsim.campaign import (IN_FLIGHT_PER_WORKER, CampaignSpec, ResultsDB, local_pool, run_campaign,
                                  run_config)

    factors = [round(0.2 + 0.7 * i / max(1, (n + 3) // 4 - 1), 6) for i in range((n + 3) // 4)]
    data = {"duration": duration, "controllers": [controller],
            "faults": ["loe:rotor={rotor},factor={factor}@1.0"],
            "axes": {"rotor": [1, 2, 3, 4], "factor": factors}, "sample": {"size": n, "seed": 0}}
    spec = CampaignSpec.from_dict(data, source="parallel_efficiency")
    times, busy = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, workers):
            with local_pool(w) as ex:
                warm = spec.configurations[:w]
                list(ex.map(run_config, [c.config for c in warm] * 2))
                with ResultsDB(Path(tmp) / f"bench{w}.sqlite") as db:
                    t0 = time.perf_counter()
                    run_campaign(spec, db, ex, IN_FLIGHT_PER_WORKER * w)
                    times[w] = time.perf_counter() - t0
                t0 = time.perf_counter()
                list(ex.map(_busy, [2_000_000] * (2 * workers)))
                busy[w] = time.perf_counter() - t0
    serial, parallel = times[1], times[workers]
    return {"workers": workers, "rollouts": len(spec.configurations), "serial_s": serial,
            "parallel_s": parallel, "speedup": serial / parallel, "efficiency": serial / (workers * parallel),
            "machine_efficiency": busy[1] / (workers * busy[workers])}


def _busy(n: int) -> int:
    """A pure-Python CPU load (the machine's parallel ceiling in :func:`parallel_efficiency`)."""
    s = 0
    for i in range(n):
        s += i * i
    return s


def _files(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


def _fresh_process(env: dict[str, str], controller: str, duration: float, plugins: list[str]) -> dict[str, Any]:
    """One fresh interpreter flying one flight (:data:`_FIRST_FLIGHT_SCRIPT`); adds ``process_s``,
    the whole process's wall time from the parent's side."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _FIRST_FLIGHT_SCRIPT, controller, repr(duration),
                           json.dumps(plugins)], env=env, capture_output=True, text=True, timeout=3600, check=False)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"exit {proc.returncode}: {(proc.stderr.strip().splitlines() or ['no output'])[-1]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_s"] = elapsed
    return out


def first_flight(controller: str = "mm-l1", duration: float = 1.0, plugins: tuple[str, ...] = ()) -> dict[str, Any]:
    """The first flight of a fresh process, cold and from the cache.

    Three subprocesses, one after another, share a temporary, empty cache (``NUMBA_CACHE_DIR``
    for the kernels and ``QUADSIM_CACHE_DIR`` for the generated steps): ``cold`` compiles
    everything, ``second`` runs under another ``PYTHONHASHSEED`` (the cache must not depend on
    it), ``warm`` under the second's seed again. Each flies ``controller`` for ``duration`` s.

    Returns {"controller", "duration_s", "cold", "second", "warm"} (each: "first_flight_s",
    "setup_s" (imports, design, vehicle), "process_s" (the whole process), "step_modules",
    "step_cache_hits", "step_cache_misses"), "cold_vs_warm" and "second_vs_warm" (ratios of
    first_flight_s), and "second_from_cache": the second process compiled no step and added
    no file to the cache.
    """
    roots = {str(Path(sys.modules[name].__file__).resolve().parent.parent)
             for name in ("quadsim", "controllers", "faults") if getattr(sys.modules.get(name), "__file__", None)}
    out: dict[str, Any] = {"controller": controller, "duration_s": duration}
    with tempfile.TemporaryDirectory(prefix="quadsim-bench-cache-") as tmp:
        env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "QUADSIM_CACHE_DIR", "PYTHONHASHSEED")}
        env.update(NUMBA_CACHE_DIR=str(Path(tmp) / "numba"), QUADSIM_CACHE_DIR=str(Path(tmp) / "quadsim"),
                   PYTHONPATH=os.pathsep.join([*sorted(roots), *filter(None, [os.environ.get("PYTHONPATH")])]))
        for name, seed in (("cold", "1"), ("second", "2"), ("warm", "2")):
            before = _files(Path(tmp))
            out[name] = _fresh_process({**env, "PYTHONHASHSEED": seed}, controller, duration, list(plugins))
            if name == "second":
                out["second_from_cache"] = out[name]["step_cache_misses"] == 0 and _files(Path(tmp)) == before
    warm = out["warm"]["first_flight_s"]
    out["cold_vs_warm"] = out["cold"]["first_flight_s"] / warm
    out["second_vs_warm"] = out["second"]["first_flight_s"] / warm
    return out


def _machine() -> dict[str, Any]:
    import numba

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": model, "platform": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__, "mujoco": mujoco.__version__,
            "numba": numba.__version__}


def _floor_us(model: mujoco.MjModel, steps: int) -> float:
    """Bare plant loop: the same model from the hover keyframe, constant commands."""
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    step = mujoco.mj_step
    started = time.perf_counter()
    for _ in range(steps):
        step(model, data)
    return (time.perf_counter() - started) / steps * 1e6


def lost_entries(results: dict[str, Any], duration: float, dt: float) -> dict[str, float]:
    """Entry name -> the time [s] its flight ended, for the flights (RolloutResult: ``t`` [s])
    that ended more than half a control period ``dt`` [s] before ``duration`` [s]: lost
    vehicles, whose cost per step is no figure for a target."""
    return {name: float(r.t[-1]) for name, r in results.items() if r.t[-1] < duration - 0.5 * dt}


def _flight_us(rollout, compiled: bool | None = None, fused: bool | None = None) -> float:
    result = rollout.run(compiled=compiled, fused=fused)
    return result.wall_time / max(1, len(result.t) - 1) * 1e6


#: Batch sizes of the ``batched`` figures: one vehicle, the size past which the vehicles' data
#: leave the cache (:data:`quadsim.batch.DEFAULT_BATCH`), and the issue's 64.
BATCH_SIZES = (1, 16, 64)


def batched_throughput(sizes=BATCH_SIZES, steps: int = 2000, rounds: int = 3, controller: str = "mm-l1",
                       floor_model: mujoco.MjModel | None = None) -> dict[str, Any]:
    """Drone-steps per second of N flights flown together (:func:`quadsim.batch.fly`), for each
    N in ``sizes``, beside the same N flights flown one after another (``Rollout.run`` each).

    The flights: ``controller`` for ``steps`` control steps, vehicle i with the paper's
    inversion on rotor 1 + i mod 4 at half the flight and sensing seed i. Each round times,
    per N, the batch and the sequence, each between two bare ``mj_step`` floors; a drone-step
    is one vehicle's control step (one physics step on the X-pro), and the ``ratio`` is the
    cost of one over the mean floor around it. Medians over the rounds. Rollouts are built
    before the clock starts (as a campaign worker builds them before flying); ``_begin`` (the
    resets, the reference table) is timed."""
    from quadsim.batch import fly
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    duration = steps / 1000.0
    onset = duration / 2

    def build(n: int) -> list:
        return [Rollout(Scenario(controller=controller, duration=duration, seed=i,
                                 faults=(f"invert:rotor={1 + i % 4},factor=0.5@{onset:g}",))) for i in range(n)]

    flights = {n: build(n) for n in sizes}
    fly(flights[sizes[0]])  # kernels loaded before the clock starts
    model = floor_model if floor_model is not None else flights[sizes[0]][0].plant.model
    fly(flights[sizes[0]], path="compiled")
    per: dict[str, dict[str, list[float]]] = {str(n): {h: [] for h in ("batched", "sequential", "compiled")}
                                              for n in sizes}
    ratios: dict[str, dict[str, list[float]]] = {str(n): {h: [] for h in per[str(n)]} for n in sizes}
    for _ in range(rounds):
        for n in sizes:
            for how in ("batched", "sequential", "compiled"):
                before = _floor_us(model, steps)
                t0 = time.perf_counter()
                if how == "batched":
                    results = fly(flights[n])
                elif how == "compiled":
                    results = fly(flights[n], path="compiled")
                else:
                    results = [r.run() for r in flights[n]]
                wall = time.perf_counter() - t0
                after = _floor_us(model, steps)
                drone_steps = sum(len(r.t) - 1 for r in results)
                per[str(n)][how].append(drone_steps / wall)
                ratios[str(n)][how].append(wall / drone_steps * 1e6 / (0.5 * (before + after)))
    med = {n: {k: statistics.median(v) for k, v in rec.items()} for n, rec in per.items()}
    rat = {n: {k: statistics.median(v) for k, v in rec.items()} for n, rec in ratios.items()}
    from quadsim.batch import DEFAULT_PATH

    return {
        "controller": controller, "steps": steps, "rounds": rounds, "sizes": list(sizes),
        "path": DEFAULT_PATH,
        "drone_steps_per_second": {n: m["batched"] for n, m in med.items()},
        "ratio": {n: m["batched"] for n, m in rat.items()},
        "sequential_drone_steps_per_second": {n: m["sequential"] for n, m in med.items()},
        "sequential_ratio": {n: m["sequential"] for n, m in rat.items()},
        "compiled_drone_steps_per_second": {n: m["compiled"] for n, m in med.items()},
        "compiled_ratio": {n: m["compiled"] for n, m in rat.items()},
    }


#: The vector environment timed by :func:`vector_env_throughput`, and its number of vehicles.
VECTOR_ENV = "quadsim/Hover-v0"
VECTOR_ENVS = 64


def vector_env_throughput(num_envs: int = VECTOR_ENVS, physics_steps: int = 2000, rounds: int = 3,
                          env_id: str = VECTOR_ENV, floor_model: mujoco.MjModel | None = None,
                          **env_kwargs) -> dict[str, Any]:
    """Drone-steps per second of ``gymnasium.make_vec(env_id, num_envs=N,
    vectorization_mode="vector_entry_point")`` stepped with the hover trim (each vehicle
    ``physics_steps`` physics steps a round, in agent steps of ``physics_steps_per_step``),
    on the compiled lockstep (:mod:`quadsim.loop.lockstep`) and, beside it, with the lockstep
    off (each vehicle's own ``step``: the Python cycle, or one ``mj_step(m, d, n)`` call where
    nothing acts per physics step). A drone-step is one physics step of one vehicle (one
    control step of a flight on the X-pro); ``ratio`` its cost over the mean bare ``mj_step``
    floor timed just before and after. Medians over interleaved rounds; episodes long enough
    that no autoreset falls in a round."""
    import gymnasium

    import quadsim  # noqa: F401 - registers the ids

    out: dict[str, Any] = {"env": env_id, "num_envs": num_envs, "physics_steps": physics_steps, "rounds": rounds}
    rates: dict[str, list[float]] = {"lockstep": [], "python": []}
    ratios: dict[str, list[float]] = {"lockstep": [], "python": []}
    envs = {}
    for how in rates:
        v = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                               time_limit=max(10.0, 4 * rounds * physics_steps * 1e-3), **env_kwargs)
        if how == "python":
            v._lockstep_slot = lambda i, n: None  # noqa: SLF001 - each vehicle's own step
        v.reset(seed=0)
        v.step(np.tile(v.envs[0].hover_command, (num_envs, 1)))  # kernels loaded before the clock
        envs[how] = v
    first = envs["lockstep"]
    per_step = first.physics_steps_per_step
    agent_steps = max(1, physics_steps // per_step)
    action = np.tile(first.envs[0].hover_command, (num_envs, 1))
    model = floor_model if floor_model is not None else first.envs[0]._physics.model.ptr  # noqa: SLF001
    for _ in range(rounds):
        for how, v in envs.items():
            before = _floor_us(model, physics_steps)
            t0 = time.perf_counter()
            for _ in range(agent_steps):
                v.step(action)
            wall = time.perf_counter() - t0
            after = _floor_us(model, physics_steps)
            drone_steps = num_envs * agent_steps * per_step
            rates[how].append(drone_steps / wall)
            ratios[how].append(wall / drone_steps * 1e6 / (0.5 * (before + after)))
    for v in envs.values():
        v.close()
    out.update(physics_steps_per_step=per_step,
               drone_steps_per_second=statistics.median(rates["lockstep"]),
               ratio=statistics.median(ratios["lockstep"]),
               python_drone_steps_per_second=statistics.median(rates["python"]),
               python_ratio=statistics.median(ratios["python"]))
    return out


#: The issue's target for the light plant [drone-steps/s on this machine's cores], and
#: crazyflow's figure beside it (JAX, its own analytic dynamics, 1024 worlds on 2 cores).
LIGHT_TARGET = 7.0e5
CRAZYFLOW_DRONE_STEPS = (7.0e5, 1.1e6)
#: The bare steps of :func:`light_throughput`: integrator and whether contacts are disabled.
LIGHT_FLOORS = {"rk4": ("rk4", False), "rk4_no_contacts": ("rk4", True), "euler": ("euler", False),
                "euler_no_contacts": ("euler", True)}
#: ... and the last one again with every step in one ``mj_step(m, d, n)`` call: MuJoCo's C alone.
LIGHT_C_FLOOR = "euler_no_contacts_in_c"


def _bare_us(model: mujoco.MjModel, integrator: str, no_contacts: bool, steps: int, in_c: bool = False) -> float:
    """:func:`_floor_us` on a copy of ``model`` with the given integrator and contact flag;
    ``in_c``: all steps in one ``mj_step(model, data, steps)`` call (no Python between steps)."""
    import copy

    from quadsim.plant.physics import INTEGRATORS

    m = copy.copy(model)
    m.opt.integrator = INTEGRATORS[integrator]
    if no_contacts:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    if not in_c:
        return _floor_us(m, steps)
    data = mujoco.MjData(m)
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "hover")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(m, data, key)
    started = time.perf_counter()
    mujoco.mj_step(m, data, steps)
    return (time.perf_counter() - started) / steps * 1e6


def _light_flights(controllers: Sequence[str], steps: int, rounds: int) -> dict[str, Any]:
    """In this process: each controller on the light plant, one warm flight then ``rounds``
    timed ones of ``steps`` control steps, and the light plant's bare step; drone-steps/s
    (medians) and the wall-clock window [start, end] (time.time()) the timed part took."""
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    rollouts = {c: Rollout(Scenario(controller=c, duration=steps / 1000.0, plant="light")) for c in controllers}
    for r in rollouts.values():
        r.run()
    model = next(iter(rollouts.values())).plant.model
    rates: dict[str, list[float]] = {c: [] for c in (*controllers, "bare")}
    start = time.time()
    for _ in range(rounds):
        for c, r in rollouts.items():
            rates[c].append(1e6 / _flight_us(r))
        rates["bare"].append(1e6 / _bare_us(model, "euler", True, steps))
    return {"drone_steps_per_second": {c: statistics.median(v) for c, v in rates.items()},
            "window": [start, time.time()]}


def light_throughput(steps: int = 10000, rounds: int = 3, workers: int = 2,
                     controllers: Sequence[str] = ("lqr", "mm-l1"), floor_model: mujoco.MjModel | None = None
                     ) -> dict[str, Any]:
    """Drone-steps per second of the light plant (``plant = "light"``: Euler, contacts off while
    airborne; :mod:`quadsim.plant.light`) with each of ``controllers`` and bare (``mj_step`` in a
    Python loop on the light model, nothing else), in this process and in ``workers`` processes
    at once (:func:`quadsim.campaign.local_pool`; the aggregate is the sum of the workers'
    rates, and ``overlap`` the fraction of the timed windows they shared), beside the issue's
    target :data:`LIGHT_TARGET` and crazyflow's figure; and what bounds it: the bare ``mj_step``
    of the X-pro with RK4 or Euler, contacts on or disabled (:data:`LIGHT_FLOORS`, interleaved
    rounds, medians, [us/step] and as a fraction of RK4's; the last also as one ``mj_step(m, d,
    n)`` call, MuJoCo's C alone), and the ceilings they give ``workers`` cores. A drone-step is one
    control step of one vehicle (one physics step of the X-pro)."""
    from quadsim.campaign import local_pool

    model = floor_model
    if model is None:
        from quadsim.vehicle.model import load_vehicle

        model = load_vehicle().model
    bare: dict[str, list[float]] = {k: [] for k in (*LIGHT_FLOORS, LIGHT_C_FLOOR)}
    for _ in range(rounds):
        for name, (integrator, off) in LIGHT_FLOORS.items():
            bare[name].append(_bare_us(model, integrator, off, steps))
        bare[LIGHT_C_FLOOR].append(_bare_us(model, "euler", True, steps, in_c=True))
    floors = {k: statistics.median(v) for k, v in bare.items()}
    single = _light_flights(controllers, steps, rounds)
    with local_pool(workers) as ex:
        parts = list(ex.map(_light_flights, [tuple(controllers)] * workers, [steps] * workers, [rounds] * workers))
    starts, ends = [p["window"][0] for p in parts], [p["window"][1] for p in parts]
    shared = max(0.0, min(ends) - max(starts)) / max(1e-9, max(ends) - min(starts))
    names = [*controllers, "bare"]
    together = {c: sum(p["drone_steps_per_second"][c] for p in parts) for c in names}
    best = max(together.values())
    return {
        "plant": "light", "steps": steps, "rounds": rounds, "workers": workers,
        "single_process": single["drone_steps_per_second"],
        "processes": together, "overlap": shared,
        "mj_step_us": floors,
        "mj_step_vs_rk4": {k: v / floors["rk4"] for k, v in floors.items()},
        "target_drone_steps_per_second": LIGHT_TARGET,
        "crazyflow_drone_steps_per_second": list(CRAZYFLOW_DRONE_STEPS),
        "target_met": bool(best >= LIGHT_TARGET),
        "ceiling_drone_steps_per_second": workers * 1e6 / floors["euler_no_contacts"],
        "ceiling_in_c_drone_steps_per_second": workers * 1e6 / floors[LIGHT_C_FLOOR],
    }


#: The most control steps per timed flight and interleaved rounds: each of some twenty entries
#: flies steps x rounds steps (plus its floor), so 10^6 x 100 is already days of one core.
MAX_STEPS = 10**6
MAX_ROUNDS = 100


def measure(steps: int = 10000, rounds: int = 5, rerun: bool = True, campaign: bool = True,
            campaign_n: int = 24, rerun_duration: float = 30.0, rerun_rounds: int = 5,
            fresh_processes: bool = False, batched: bool = True, light: bool = False, vector_env: bool = True,
            batch_sizes: tuple[int, ...] = BATCH_SIZES,
            controller_names: Sequence[str] | None = None) -> dict[str, Any]:
    """All figures of the bench as a dict (see the module docstring); ``fresh_processes`` adds
    :func:`first_flight` (three fresh processes, one of them compiling everything: minutes on a
    slow machine, so the command line asks for it and a library caller chooses); ``batched``
    adds :func:`batched_throughput` for ``batch_sizes`` (flights of min(steps, 2000) steps);
    ``vector_env`` adds :func:`vector_env_throughput` (64 vehicles, min(steps, 2000) physics steps);
    ``light`` adds :func:`light_throughput` (a pool of two processes: the command line asks
    for it).
    ``controller_names``: the controllers benched alone and with a fault (default every
    registered one: the built-ins and any plugin's)."""
    from quadsim import controllers
    from quadsim.controllers.models import pairs_set
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    if steps < 100 or rounds < 1:
        raise ConfigError("bench needs --steps >= 100 and --rounds >= 1")
    if steps > MAX_STEPS or rounds > MAX_ROUNDS:
        raise ConfigError(f"bench takes --steps <= {MAX_STEPS:.0e} and --rounds <= {MAX_ROUNDS} (each entry is "
                          f"flown steps x rounds times: the default 10^4 x 5 already gives steady figures, and "
                          f"more is hours), got --steps {steps} --rounds {rounds}")
    duration = steps / 1000.0
    onset = min(13.0, duration / 2)
    fault = (f"invert:rotor=1,factor=0.5@{onset:g}",)
    started = time.perf_counter()
    # name -> (rollout, run's keywords): compiled=False forces the generic loop, fused=False the
    # compiled step's per-step loop; none: what Rollout.run() takes (the fused loop when it can).
    entries: dict[str, tuple[Any, dict]] = {}
    for name in (controllers.registered() if controller_names is None else controller_names):
        entries[name] = (Rollout(Scenario(controller=name, duration=duration)), {})
        entries[name + "+fault"] = (Rollout(Scenario(controller=name, duration=duration, faults=fault)), {})
    eleven = Rollout(Scenario(controller="mm-l1", duration=duration), models=pairs_set())
    entries["mm-l1-11models"] = (eleven, {})
    entries["l1-generic-loop"] = (Rollout(Scenario(controller="l1", duration=duration)), {"compiled": False})
    entries["mm-l1+per-step-loop"] = (Rollout(Scenario(controller="mm-l1", duration=duration)), {"fused": False})
    realistic = Rollout(Scenario(controller="mm-l1", duration=duration, plant="realistic"))
    entries["mm-l1+realistic"] = (realistic, {})
    windy = Rollout(Scenario(controller="mm-l1", duration=duration, sensors="mocap", faults=AIR_FAULTS,
                             plant_params=AIR_PLANT))
    entries["mm-l1+mocap+air"] = (windy, {})
    # The "<= 1.25x with the realistic motor and mocap", for the paper's mm-l1 itself. With
    # the paper's switching rule this flight (seed 0) switches on gyro noise at take-off and is lost
    # at 0.56 s (docs/sensing.md), which would time a crash; the warm-up that docs/sensing.md gives
    # as the fix holds it, and costs nothing in the kernels (one comparison a step either way).
    measured = Rollout(Scenario(controller="mm-l1", duration=duration, plant="realistic", sensors="mocap",
                                controller_params=MOCAP_SWITCHING))
    entries["mm-l1+realistic+mocap"] = (measured, {})
    sensed = Rollout(Scenario(controller="mm-l1-motor", duration=duration, plant="realistic", sensors="mocap"))
    entries["mm-l1-motor+realistic+mocap"] = (sensed, {})
    notes = []
    for name, ro in (("mm-l1+realistic", realistic), ("mm-l1+mocap+air", windy),
                     ("mm-l1+realistic+mocap", measured), ("mm-l1-motor+realistic+mocap", sensed)):
        if ro.loop_path()[0] != "compiled":
            notes.append(f"{name} is not on the compiled path: {ro.loop_path()[1]}")
    #: Which loop each entry flies: "fused", "per-step" or "generic" (Rollout.loop_path).
    loops = {}
    for name, (ro, kw) in entries.items():
        path, what = ro.loop_path()
        loops[name] = ("generic" if path != "compiled" or kw.get("compiled") is False
                       else "per-step" if kw.get("fused") is False or not what.endswith(", fused loop") else "fused")
    for name in FUSED_TARGETS:
        if name in loops and loops[name] != "fused":
            notes.append(f"{name} is not on the fused loop: {entries[name][0].loop_path()[1]}")
    dt = entries["lqr"][0].dt
    # First flights load (or, in a fresh checkout, compile) the numba kernels; not timed below.
    warm = time.perf_counter()
    first = {name: rollout.run(**kw) for name, (rollout, kw) in entries.items()}
    first_flights_s = time.perf_counter() - warm
    # An entry meant to fly its whole duration that loses the vehicle times a crash (the flight's
    # fixed cost spread over few steps, and the loss's own): its ratio is no figure for a target.
    # "+fault" entries of lqr/l1/mrac are lost by design.
    lost = lost_entries({name: r for name, r in first.items() if not name.endswith("+fault")}, duration, dt)
    notes += [f"{name} lost the vehicle at {t:.3f} s of {duration:g} s: its ratio times a crash, so its "
              f"target counts as not met" for name, t in lost.items()]
    floor_model = entries["lqr"][0].plant.model  # never edited by a fault
    #: Entries whose floor is their own model (one the plain X-pro's floor would flatter).
    own_floor = {"mm-l1+mocap+air": windy.plant.model}

    # floor, entry, floor, entry, ...: each entry is divided by the mean of the floors timed just
    # before and just after it, so a change in machine load hits both sides of the ratio alike.
    floors: list[float] = [_floor_us(floor_model, steps)]
    costs: dict[str, list[float]] = {name: [] for name in entries}
    ratios: dict[str, list[float]] = {name: [] for name in entries}
    names = list(entries)
    for r in range(rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:  # rotate the order each round
            rollout, kw = entries[name]
            if name in own_floor:  # its own floor before and after, so the ratio compares like with like
                before = _floor_us(own_floor[name], steps)
                us = _flight_us(rollout, **kw)
                after = _floor_us(own_floor[name], steps)
                floors.append(_floor_us(floor_model, steps))
                costs[name].append(us)
                ratios[name].append(us / (0.5 * (before + after)))
                continue
            us = _flight_us(rollout, **kw)
            floors.append(_floor_us(floor_model, steps))
            costs[name].append(us)
            ratios[name].append(us / (0.5 * (floors[-2] + floors[-1])))

    floor_us = statistics.median(floors)
    out: dict[str, Any] = {
        "floor_us_per_step": floor_us,
        "ratios": {name: statistics.median(v) for name, v in ratios.items()},
        "us_per_step": {name: statistics.median(v) for name, v in costs.items()},
        "ratios_by_round": ratios,
        "loops": loops,
        "notes": notes,
    }
    if rerun:
        try:
            from quadsim.viz.log import save_rrd
        except ImportError as exc:  # another part of quadsim; the bench reports what it can
            out["notes"].append(f"mm-l1+rerun left out: quadsim.viz.log.save_rrd is not importable ({exc})")
        else:
            ro = Rollout(Scenario(controller="mm-l1", duration=rerun_duration))
            flights, saves, per_step, overheads = [], [], [], []
            with tempfile.TemporaryDirectory() as tmp:
                save_rrd(ro.run(), ro.vehicle, Path(tmp) / "warm.rrd")  # first use: rerun's lazy setup
                for r in range(rerun_rounds):
                    before = _floor_us(floor_model, steps)
                    t0 = time.perf_counter()
                    result = ro.run()
                    t1 = time.perf_counter()
                    save_rrd(result, ro.vehicle, Path(tmp) / f"bench{r}.rrd")
                    t2 = time.perf_counter()
                    after = _floor_us(floor_model, steps)
                    flown = max(1, len(result.t) - 1)
                    flights.append(t1 - t0)
                    saves.append(t2 - t1)
                    overheads.append((t2 - t1) / (t1 - t0))
                    per_step.append(((t2 - t0) / flown * 1e6, (t2 - t0) / flown * 1e6 / (0.5 * (before + after))))
            out["us_per_step"]["mm-l1+rerun"] = statistics.median(u for u, _ in per_step)
            out["ratios"]["mm-l1+rerun"] = statistics.median(q for _, q in per_step)
            out["rerun"] = {"flight_s": statistics.median(flights), "save_s": statistics.median(saves),
                            "steps": flown, "rounds": rerun_rounds,
                            "save_overhead": statistics.median(overheads),
                            "save_overhead_by_round": overheads}
    out["steps_per_second"] = {name: 1e6 / us for name, us in out["us_per_step"].items()}
    out["steps_per_second"]["floor"] = 1e6 / floor_us
    out["real_time_factor"] = {name: sps * dt for name, sps in out["steps_per_second"].items()}
    if batched:
        out["batched"] = batched_throughput(batch_sizes, steps=min(steps, 2000), rounds=min(rounds, 3),
                                            floor_model=floor_model)
    if vector_env:
        out["vector_env"] = vector_env_throughput(physics_steps=min(steps, 2000), rounds=min(rounds, 3),
                                                  floor_model=floor_model)
    if light:
        out["light"] = light_throughput(steps, rounds=min(rounds, 3), workers=min(2, os.cpu_count() or 1),
                                        floor_model=floor_model)
    if campaign:
        # 6 s flights: each rollout is ~75 ms of work, so the figure measures the pool and
        # not the fixed cost of starting and collecting a 25 ms one.
        out["campaign"] = parallel_efficiency(workers=min(2, os.cpu_count() or 1), n=campaign_n,
                                              duration=6.0)
    if fresh_processes:
        try:
            out["first_flight"] = first_flight()
        except (RuntimeError, OSError, ValueError, subprocess.TimeoutExpired) as exc:
            out["notes"].append(f"first_flight left out: a fresh process failed ({exc})")
    rat = out["ratios"]
    out["lost"] = lost
    out["targets"] = {f"{name} <= {limit:g}x floor": rat[name] <= limit and name not in lost
                      for name, limit in TARGETS.items()}
    out["targets"].update({f"{name} <= {limit:g}x floor (fused loop)": rat[name] <= limit and name not in lost
                           for name, limit in FUSED_TARGETS.items() if name in rat})
    if "rerun" in out:
        out["targets"][f"saving a flight to .rrd <= +{SAVE_OVERHEAD_TARGET:.0%} wall time"] = (
            out["rerun"]["save_overhead"] <= SAVE_OVERHEAD_TARGET)
    if "first_flight" in out:
        out["targets"][f"second process's first flight <= {FIRST_FLIGHT_TARGET:g}x warm cache's"] = (
            out["first_flight"]["second_vs_warm"] <= FIRST_FLIGHT_TARGET)
    growth = rat["mm-l1-11models"] / rat["mm-l1"]
    out["mm_l1_11_vs_5_models"] = growth
    out["targets"][f"mm-l1 11 vs 5 models <= {MODELS_GROWTH_TARGET:g}x"] = growth <= MODELS_GROWTH_TARGET
    out.update(steps=steps, rounds=rounds, control_period_s=dt, first_flights_s=first_flights_s,
               bench_s=time.perf_counter() - started, machine=_machine())
    return out
