"""What a flight will need, checked before it flies: at least one step, and memory for its results.

A rollout keeps its results in memory (one row per control step: time, reference, state,
command, the controller's record and signals), and ``quadsim compare`` keeps both series of
its flight. Both are allocated up front, so a duration whose rows do not fit would fail with
``MemoryError`` (or be killed) before the first step, and a duration shorter than half a
step would "fly" zero steps. :func:`check_flight` and :func:`check_memory` turn both into a
one-line :class:`~quadsim.errors.ConfigError` naming the duration, what it needs and what the
machine has.
"""

from __future__ import annotations

import os

import numpy as np

from quadsim.errors import ConfigError

#: [bytes] per control step of a rollout with M models: the flight buffer (t, ref, x, u, the
#: controller's record of 10 + M, the thrusts, the measured state), the reference and time
#: tables, the commands' copy, the active model, costs (M) and signals (9), and the metrics'
#: temporaries; rounded up.
ROLLOUT_BYTES_PER_STEP = 8 * 96
ROLLOUT_BYTES_PER_MODEL = 8 * 3
#: [bytes] per physics step of ``quadsim compare``: commands (4), both state series (2 x 12),
#: times, the excitation's and the residuals' temporaries; rounded up.
COMPARE_BYTES_PER_STEP = 8 * 64


def available_memory() -> tuple[int, int] | None:
    """(available, total) memory [bytes] of this machine now, or None if it cannot be read.

    Linux: ``MemAvailable`` and ``MemTotal`` of /proc/meminfo; elsewhere the physical memory
    (``os.sysconf``) for both."""
    try:
        with open("/proc/meminfo") as fh:
            info = {}
            for line in fh:
                name, _, rest = line.partition(":")
                parts = rest.split()
                if parts and parts[0].isdigit():
                    info[name] = int(parts[0]) * 1024
        if "MemAvailable" in info and "MemTotal" in info:
            return info["MemAvailable"], info["MemTotal"]
    except OSError:
        pass
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None
    return (total, total) if total > 0 else None


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human figure (binary units): 512 B, 3.2 MiB, 7.3 TiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def check_memory(nbytes: int, what: str, memory: tuple[int, int] | None = None) -> None:
    """ConfigError ``"{what} needs N of memory ...; this machine has A available (of T)"`` if
    ``nbytes`` exceeds the available memory. ``memory`` = (available, total) [bytes] for tests;
    default :func:`available_memory` (no check if it cannot be read)."""
    memory = available_memory() if memory is None else memory
    if memory is None:
        return
    available, total = memory
    if nbytes > available:
        raise ConfigError(f"{what} would need {format_bytes(nbytes)} of memory for its results; this machine "
                          f"has {format_bytes(available)} available (of {format_bytes(total)})")


def flight_steps(duration: float, dt: float, control_rate: float) -> int:
    """The number of control steps a rollout of ``duration`` [s] flies at period ``dt`` [s]
    (as :meth:`quadsim.loop.rollout.Rollout.run` counts them); ConfigError if it is 0."""
    n = round(duration / dt)
    if n < 1:
        raise ConfigError(f"duration {duration:g} s is 0 control steps of {dt:g} s (control_rate {control_rate:g} Hz): "
                          "nothing would be flown; give a duration of at least one control period")
    return n


def check_flight(duration: float, dt: float, control_rate: float, n_models: int = 0,
                 memory: tuple[int, int] | None = None) -> int:
    """Steps of a rollout (:func:`flight_steps`), after checking its results fit in memory
    (:func:`check_memory`); ``n_models`` is the controller's model count (0: single-model)."""
    n = flight_steps(duration, dt, control_rate)
    need = (n + 1) * (ROLLOUT_BYTES_PER_STEP + ROLLOUT_BYTES_PER_MODEL * max(int(n_models), 0))
    check_memory(need, f"duration {duration:g} s ({n} control steps)", memory)
    return n


#: Largest size a fault-edited model quantity may reach (gear entry [N/V^2], [N m/V^2]; mass
#: [kg]; inertia [kg m^2]; CoM offset [m]): far beyond any vehicle, and small enough that the
#: hover check's products and squares of them stay finite floats.
MAX_EDITED = 1e100


def check_fault_edits(faults, vehicle) -> None:
    """ConfigError if the faults, composed as the schedule composes them, would take the model
    beyond :data:`MAX_EDITED` (or to non-finite values) at any moment of the flight: several
    large factors on one rotor multiply (``invert:factor=1e308`` with ``kf:factor=1e308``
    overflows to inf, and the hover check at the end of the flight fails on it).

    Every set of levels the flight can see is checked: the levels at each start, end and ramp
    end (each edit's size is largest at its full level)."""
    from quadsim.faults.schedule import EDIT_HOOKS, compose
    from quadsim.loop import usercode

    faults = [f for f in faults if f.hook in EDIT_HOOKS]
    if not faults:
        return
    model = vehicle.model
    gear0 = model.actuator_gear[vehicle.actuator_ids].copy()
    mass0 = float(model.body_mass[vehicle.body_id])
    inertia0 = float(np.max(np.abs(model.body_inertia[vehicle.body_id])))
    ipos0 = model.body_ipos[vehicle.body_id]
    times = sorted({t for f in faults for t in (f.start, f.start + f.ramp, f.end) if t is not None})
    n_rotors = len(vehicle.actuator_ids)
    for t in times:
        with np.errstate(over="ignore", invalid="ignore"):
            levels = [usercode.level(f, t) for f in faults]
            edit = compose(faults, levels, gear0,  # the schedule's own composition; a plugin's edit checked
                           apply=lambda f, e, lv, t=t: usercode.apply_edit(f, e, lv, t, n_rotors))
            sizes = {"gear": float(np.max(np.abs(edit.gear))), "mass": mass0 * abs(edit.mass_factor),
                     "inertia": inertia0 * abs(edit.mass_factor),
                     "centre of mass": float(np.max(np.abs(ipos0 + edit.com_shift_flu)))}
        for what, size in sizes.items():
            if not size <= MAX_EDITED:  # nan fails too
                active = ", ".join(_brief(f) for f in faults if f.level(t) > 0.0)
                raise ConfigError(f"fault {active}: takes the vehicle's {what} to {size:.3g} at t = {t:g} s, "
                                  f"beyond {MAX_EDITED:g} (the factors of faults in force together multiply)")


def _brief(fault) -> str:
    """A fault in the spec grammar with short numbers (1e+308, not 309 digits)."""
    keys = ",".join(f"{k}={v:g}" for k, v in fault.values.items())
    when = f"{fault.start:g}" + ("" if fault.end is None else f"-{fault.end:g}")
    return f"{fault.kind}{':' + keys if keys else ''}@{when}"
