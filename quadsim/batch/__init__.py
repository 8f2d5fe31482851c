"""Batched flights: N vehicles flown together, each flight the same bytes as flown alone.

::

    from quadsim.batch import fly, fly_scenarios
    from quadsim.loop.rollout import Rollout

    results = fly([Rollout(sc) for sc in scenarios])     # RolloutResult, in the given order
    results = fly_scenarios(scenarios, batch=16)          # the same, built and flown 16 at a time

Each vehicle keeps its own :class:`~quadsim.loop.rollout.Rollout`: its MuJoCo model (which its
fault schedule edits) and data, its plant components and settings, its sensing generator
(``seed``), its reference and its controller. Vehicles whose fused steps are one generated
module (the same controller kernel and the same kinds of sensing, command, environment and
actuator kernels, whatever their parameters: :mod:`quadsim.loop.stepgen`) form a group. A
group's flights take one of three paths (:data:`PATHS`), all the same bytes as ``quadsim run``
(``tests/test_batch.py``), but ``wall_time``, which in a shared call is the flight's share of
the call's wall time:

* ``"compiled"`` (:data:`DEFAULT_PATH`): every flight's stretch up to its next stop (an event,
  a loss, a step that starts with a contact, the end) in one compiled call for the whole group
  (:func:`quadsim.loop.lockstep.build_fly_group`: each flight's own fused ``fly``, flight after
  flight), Python taking each flight's stops as :meth:`Rollout.run` takes them; a group of one
  flight flies by :meth:`Rollout.run` (nothing to share);
* ``"sequential"``: one :meth:`Rollout.run` after another, each on the fused loop (one compiled
  call from event to event);
* ``"per-step"``: lockstep at every control step: at step k every vehicle still flying takes its
  compiled step k exactly as :meth:`Rollout.run`'s per-step loop takes it (observe, events if
  one of its components has one due, control), then its ``mujoco.mj_step``, its ``on_step``
  observer and its contact count. Flights with an observer take this path whatever is asked.

A vehicle that is lost stops where it is lost and the others fly on; flights of different
durations batch together. Flights that cannot take the compiled path (a controller or
component without a compiled form) are flown alone by :meth:`Rollout.run`, in their place in
the results.

What was measured on the 2-core machine (loaded; docs/speed.md):

* ``mujoco.batch.Batch`` (MuJoCo 4.2): ``Batch.step`` of 16 X-pros on one thread costs what a
  loop of ``mj_step`` over 16 MjData costs, and on two threads more (the cores are shared). It
  also keeps no per-simulation warning counters or contact list (the loop's divergence test
  reads both), and per-simulation models only as copies (``expand``/``set_models``) to refresh
  whenever a fault edits one. ``mujoco.rollout`` copies the state in and out at every call.
* Stepping vehicles in turn at every step costs MuJoCo itself: ``mj_step`` over 64 MjData in
  turn took 1.4-1.5x what it takes on one MjData again and again (16: 1.05-1.2x), because each
  vehicle's data leaves the cache before its next step; and the per-step path returns to
  Python at every step.
* The compiled group against one flight after another (2 s flights with an inversion at 1 s,
  5 alternating rounds each, medians, x the floor, load 2.6-3.7). In one process each: mm-l1
  N = 16: 1.28x against 1.38x, N = 64: 1.24x against 1.18x; lqr N = 16: 1.00x against 1.08x,
  N = 64: 1.05x against 1.14x. In three more processes each (a process's machine code can be
  faster or slower as a whole, docs/speed.md), N = 64: mm-l1 1.36, 1.14, 1.20x against 1.28,
  1.43, 1.35x; lqr 1.03, 1.03x against 1.12, 1.15x. The compiled group won 7 of 9, by 5-15 %,
  though single rounds spread +-0.15x or more. It costs one more compile of the step per group
  module (3-10 s the first time in a cache, then loaded) and sets all N flights' buffers up
  before the first flies.

So lockstep at every step is for what needs it: N vehicles per agent step
(:mod:`quadsim.rl.vector`, whose physics steps run in one compiled call,
:mod:`quadsim.loop.lockstep`), or observers of every step. A campaign's rows need no lockstep,
and by default fly one after another in each worker (:data:`CAMPAIGN_BATCH`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from quadsim.errors import ConfigError

if TYPE_CHECKING:
    from quadsim.loop.result import RolloutResult

__all__ = ["CAMPAIGN_BATCH", "DEFAULT_BATCH", "DEFAULT_PATH", "MAX_BATCH", "PATHS", "check_batch", "fly", "fly_scenarios",
           "groups"]

#: The batch size of :func:`fly_scenarios`: past about 16 vehicles, each one's MuJoCo data
#: no longer stays in cache between two of its steps (docs/speed.md).
DEFAULT_BATCH = 16
#: ``quadsim campaign``'s default ``--batch``: 1, since on the 2-core machine batches of 8 and 16
#: were measured no faster than flights one after another in a worker (docs/speed.md): a
#: campaign's rows need no lockstep, and a vehicle flown alone keeps its data in cache.
CAMPAIGN_BATCH = 1
#: How :func:`fly` flies a group's unobserved flights on the fused loop: ``"compiled"``, every
#: flight's stretch to its next stop in one compiled call (:func:`_fly_compiled`);
#: ``"sequential"``, one :meth:`Rollout.run` after another; ``"per-step"``, the lockstep that
#: returns to Python at every control step (:func:`_fly_group`, which observed flights take).
PATHS = ("compiled", "sequential", "per-step")
#: :func:`fly`'s path, chosen by measurement (docs/speed.md, "Batched flights").
DEFAULT_PATH = "compiled"
#: The largest batch accepted (a bound on the memory of one call: N flights' records at once).
MAX_BATCH = 4096


def check_batch(value, where: str = "batch") -> int:
    """``value`` as a batch size: a whole number in [1, :data:`MAX_BATCH`]; ConfigError (one
    line, naming ``where``) otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_BATCH:
        raise ConfigError(f"{where} must be a whole number of flights in [1, {MAX_BATCH}], got {value!r}")
    return int(value)


def groups(rollouts: Sequence) -> tuple[dict[str, list[int]], list[int]]:
    """Which rollouts batch together: ``(groups, alone)`` with groups mapping a fused step's
    module name to the indices of the rollouts that fly it, and ``alone`` the indices of those
    on the generic path (flown by :meth:`Rollout.run`)."""
    out: dict[str, list[int]] = {}
    alone = []
    for i, r in enumerate(rollouts):
        if r.loop_path()[0] != "compiled":
            alone.append(i)
            continue
        out.setdefault(r._step_module().__name__, []).append(i)  # noqa: SLF001 - the loop's own module
    return out, alone


def fly(rollouts: Sequence, on_steps: Sequence | None = None, path: str | None = None) -> list[RolloutResult]:
    """Fly prepared rollouts together; their results in the given order, each the one
    :meth:`Rollout.run` gives (module docstring).

    Args:
        rollouts: :class:`~quadsim.loop.rollout.Rollout` objects, each its own (a rollout may not
            appear twice: it is one vehicle).
        on_steps: optional, one observer per rollout (or None), called as :meth:`Rollout.run`'s
            ``on_step`` after each of that vehicle's control steps.
        path: how a group's unobserved flights on the fused loop fly, one of :data:`PATHS`;
            None: :data:`DEFAULT_PATH` (chosen by measurement, docs/speed.md). Observed flights
            (and flights the fused loop cannot take) fly in the per-step lockstep whatever it is.
    """
    path = DEFAULT_PATH if path is None else path
    if path not in PATHS:
        raise ConfigError(f"path must be one of {', '.join(PATHS)}, got {path!r}")
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    rollouts = list(rollouts)
    for i, r in enumerate(rollouts):
        if not isinstance(r, Rollout):
            hint = " (fly_scenarios builds them from scenarios)" if isinstance(r, Scenario) else ""
            raise ConfigError(f"fly takes quadsim.loop.rollout.Rollout objects; rollout {i} is a "
                              f"{type(r).__name__}{hint}")
    if len({id(r) for r in rollouts}) != len(rollouts):
        raise ConfigError("a batch holds each rollout once (one Rollout is one vehicle)")
    observers = list(on_steps) if on_steps is not None else [None] * len(rollouts)
    if len(observers) != len(rollouts):
        raise ConfigError(f"on_steps must give one observer (or None) per rollout: {len(observers)} for "
                          f"{len(rollouts)}")
    for i, o in enumerate(observers):
        if o is not None and not callable(o):
            raise ConfigError(f"on_steps[{i}] must be a function (or None), got {o!r}")
    results: list[RolloutResult | None] = [None] * len(rollouts)
    by_step, alone = groups(rollouts)
    for i in alone:
        results[i] = rollouts[i].run(on_step=observers[i])
    for members in by_step.values():
        fused = [i for i in members if path != "per-step" and observers[i] is None and _fused_ok(rollouts[i])]
        stepped = [i for i in members if i not in fused]
        if len(fused) > 1 and path == "compiled":  # one flight has nothing to share: Rollout.run
            flown = _fly_compiled([rollouts[i] for i in fused])
        else:
            flown = [rollouts[i].run() for i in fused]
        if stepped:
            flown += _fly_group([rollouts[i] for i in stepped], [observers[i] for i in stepped])
        for i, res in zip(fused + stepped, flown, strict=True):
            results[i] = res
    return results  # type: ignore[return-value]


def _fused_ok(rollout) -> bool:
    """Whether ``rollout`` (on the compiled path, no observer) can fly the fused loop."""
    from quadsim.loop.native import flight_ncon

    return rollout._per_step_reason(False) is None and flight_ncon(rollout.plant.data) is not None  # noqa: SLF001


def fly_scenarios(scenarios: Iterable, batch: int = DEFAULT_BATCH) -> list[RolloutResult]:
    """Build a :class:`~quadsim.loop.rollout.Rollout` for each scenario and fly them ``batch`` at
    a time (:func:`fly`); results in the scenarios' order."""
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    batch = check_batch(batch)
    scenarios = list(scenarios)
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise ConfigError(f"fly_scenarios takes quadsim.scenario.Scenario objects; scenario {i} is a "
                              f"{type(sc).__name__}")
    out: list[RolloutResult] = []
    for start in range(0, len(scenarios), batch):
        out.extend(fly([Rollout(sc) for sc in scenarios[start : start + batch]]))
    return out


def _fly_group(rollouts: list, observers: list[Callable | None]) -> list[RolloutResult]:
    """Fly rollouts whose fused steps are one module, in lockstep (module docstring): at each
    control step k, each vehicle still flying takes its step k as :meth:`Rollout.run` takes it
    (with its events, if one is due), then its ``mj_step``, its observer and its contact count."""
    import mujoco

    from quadsim.loop.kernels import BOTH, CONTROL, OBSERVE

    flights = [r._begin(o, None) for r, o in zip(rollouts, observers, strict=True)]  # noqa: SLF001
    started = time.perf_counter()
    cfs = [r.compiled_flight(f.n, f.t_arr, f.refs_ctrl) for r, f in zip(rollouts, flights, strict=True)]
    step = cfs[0].module.step
    nveh = len(rollouts)
    stop_k = [0] * nveh
    stop_code = [0] * nveh
    ncon = [r.plant.vehicle_contacts() for r in rollouts]
    # Pending events: step index -> the vehicles whose next event is due then.
    events: dict[int, set[int]] = {}
    for i, (r, f) in enumerate(zip(rollouts, flights, strict=True)):
        events.setdefault(r._next_event(-1, f.t_arr), set()).add(i)  # noqa: SLF001
    vehicles = [(i, cfs[i].args, r.plant.model, r.plant.data, r.substeps, r.plant.vehicle_contacts, flights[i].n,
                 flights[i].observer) for i, r in enumerate(rollouts)]
    flying = []
    for v in vehicles:
        i, args, n = v[0], v[1], v[6]
        if n == 0:  # no step: the last observation only (as Rollout.run's loop)
            stop_code[i] = step(0, OBSERVE, ncon[i], *args)
        else:
            flying.append(v)
    mj_step = mujoco.mj_step
    k = 0
    while flying:
        due = events.pop(k, ())
        still = []
        for v in flying:
            i, args, model, data, substeps, contacts, n, observer = v
            if i in due:
                # A component's event is due: observe, let the components act, then control.
                code = step(k, OBSERVE, ncon[i], *args)
                if not code:
                    r, cf = rollouts[i], cfs[i]
                    r._events(flights[i].t_arr[k])  # noqa: SLF001
                    cf.fv["gear_z"][:] = cf.gear[:, 2]  # faults edit the gears at events only
                    step(k, CONTROL, 0, *args)
                    events.setdefault(r._next_event(k, flights[i].t_arr), set()).add(i)  # noqa: SLF001
            else:
                code = step(k, BOTH, ncon[i], *args)
            if code:
                stop_k[i], stop_code[i] = k, code
                continue
            mj_step(model, data, substeps)
            if observer is not None:
                fv, cf = cfs[i].fv, cfs[i]
                observer(k, flights[i].t_arr[k], fv["x"][k], fv["ref"][k], fv["u"][k], rollouts[i].controller)
                fv["ctrlrange"][:] = cf.ctrlrange  # in case the observer edited the model
                fv["gear_z"][:] = cf.gear[:, 2]
            ncon[i] = contacts()
            if k + 1 == n:  # the last observation (as after Rollout.run's loop)
                stop_k[i], stop_code[i] = n, step(n, OBSERVE, ncon[i], *args)
                continue
            still.append(v)
        flying = still
        k += 1
    wall = (time.perf_counter() - started) / nveh
    return [r._finish(f, r.compiled_flown(cf, stop_k[i], stop_code[i]), wall)  # noqa: SLF001
            for i, (r, f, cf) in enumerate(zip(rollouts, flights, cfs, strict=True))]


class _Fused:
    """One flight of a compiled group (:func:`_fly_compiled`): where it is and what is next."""

    def __init__(self, rollout, flight, cf, ncon):
        self.r, self.f, self.cf, self.ncon = rollout, flight, cf, ncon
        self.k = 0
        self.next_event = rollout._next_event(-1, flight.t_arr)  # noqa: SLF001
        self.stop: tuple[int, int] | None = None  # (k, code) once the flight has ended

    def after(self, k: int, code: int) -> None:
        """What :meth:`Rollout._fly_fused` does when ``fly`` returns (k, code)
        (:meth:`Rollout._after_fly`, the same method): the flight's next step, or its stop."""
        self.k, ended, self.next_event = self.r._after_fly(  # noqa: SLF001
            self.cf, k, code, self.f.n, self.f.t_arr, self.next_event)
        if ended is not None:
            self.stop = (self.k, ended)


def _fly_compiled(rollouts: list) -> list[RolloutResult]:
    """Fly rollouts whose fused steps are one module, none observed, with every stretch between
    two stops (an event, a step starting with a contact, the end, a loss, at most
    :data:`quadsim.loop.rollout.FUSED_CHUNK` steps over all the flights of a call, so that Python
    still sees Ctrl-C as often as in one fused flight) of every flight in one compiled call
    (:func:`quadsim.loop.lockstep.build_fly_group`: each flight's own fused ``fly``, flight after
    flight); Python takes the stops as :meth:`Rollout._fly_fused` takes them."""
    from quadsim.loop import lockstep
    from quadsim.loop.native import flight_ncon
    from quadsim.loop.rollout import FUSED_CHUNK

    flights = [r._begin(None, None) for r in rollouts]  # noqa: SLF001
    started = time.perf_counter()
    cfs = [r.compiled_flight(f.n, f.t_arr, f.refs_ctrl) for r, f in zip(rollouts, flights, strict=True)]
    vehicles = [_Fused(r, f, cf, flight_ncon(r.plant.data)) for r, f, cf in zip(rollouts, flights, cfs, strict=True)]
    n_args = len(cfs[0].args)
    group = lockstep.build_fly_group(cfs[0].module, n_args)
    nveh = len(rollouts)
    floats = [j for j in range(n_args) if j != lockstep.WARN_ARG]
    ptrs = np.array([[cf.args[j].ctypes.data for j in floats] for cf in cfs], dtype=np.int64)
    lens = np.array([[cf.args[j].shape[0] for j in floats] for cf in cfs], dtype=np.int64)
    warns = np.array([[w.ctypes.data, w.shape[0], w.strides[0] // w.itemsize]
                      for w in (cf.args[lockstep.WARN_ARG] for cf in cfs)], dtype=np.int64)
    ncons = np.array([v.ncon.ctypes.data for v in vehicles], dtype=np.int64)
    ms = np.array([r.plant.model._address for r in rollouts], dtype=np.int64)
    ds = np.array([r.plant.data._address for r in rollouts], dtype=np.int64)
    subs = np.array([r.substeps for r in rollouts], dtype=np.int64)
    k0s, k1s = np.zeros(nveh, dtype=np.int64), np.zeros(nveh, dtype=np.int64)
    out = np.zeros((nveh, 2), dtype=np.int64)
    flying = list(range(nveh))
    while flying:
        chunk = max(1, FUSED_CHUNK // len(flying))  # a call stays as short as one fused chunk (Ctrl-C)
        for i in flying:
            v = vehicles[i]
            k0s[i] = v.k
            k1s[i] = max(v.k, min(v.next_event, v.f.n, v.k + chunk))
        rows = np.array(flying, dtype=np.int64)
        group.fly_group(rows, k0s, k1s, subs, ms, ds, ncons, warns, ptrs, lens, out)
        for i in flying:
            vehicles[i].after(int(out[i, 0]), int(out[i, 1]))
        flying = [i for i in flying if vehicles[i].stop is None]
    wall = (time.perf_counter() - started) / nveh
    return [v.r._finish(v.f, v.r.compiled_flown(v.cf, *v.stop), wall)  # noqa: SLF001
            for v in vehicles]
