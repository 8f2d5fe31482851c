"""The compiled loop's own pieces: divergence test, observation and command application.

These are numba functions inlined (``inline="always"``) into the loop step that
:mod:`quadsim.loop.stepgen` generates for each combination of controller and plugin kernels; none
is compiled or cached on its own, so none can keep stale machine code.

The flight's arrays live in one packed buffer ``f`` (:func:`flight_shapes`); the step gets it
whole and rebuilds the views with :func:`flight_views`.
"""

from __future__ import annotations

import math

from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from quadsim.controllers.kernels import PackedArrays, clip, field_mat, field_rows, field_vec
from quadsim import frames
from quadsim.plant.physics import INSTABILITY_WARNING_IDS

POSITION_LIMIT = 10.0  # [m] position error beyond which a flight is lost
#: Why a flight was lost, by the code :func:`divergence` returns (0: not lost).
DIVERGENCE_REASONS = (None, "non-finite state", "MuJoCo instability warning",
                      f"position error > {POSITION_LIMIT:g} m", "tilt > 90 deg", "ground contact")

#: ``phase`` of a compiled step: observe and control, observe only, control only.
BOTH, OBSERVE, CONTROL = 0, 1, 2
#: What the fused loop (``fly`` of :mod:`quadsim.loop.stepgen`) returns for a step that starts
#: with a contact in the scene: Python counts the vehicle's contacts and takes that step.
CONTACTS = -1

#: Fields of the compiled loop's per-flight buffer (see :func:`flight_shapes`).
FLIGHT_FIELDS = ("t", "ref", "x", "u", "record", "ctrlrange", "warnings_at_reset", "cmd", "thrust", "measured",
                 "gear_z")
F_T, F_REF, F_X, F_U, F_RECORD, F_CTRLRANGE, F_WARN0, F_CMD, F_THRUST, F_MEASURED, F_GEAR_Z = range(len(FLIGHT_FIELDS))


def flight_shapes(n: int, width: int, n_warnings: int, ref_width: int = 4) -> dict[str, tuple[int, ...]]:
    """One flight of n steps in one buffer: times t (n+1,) [s], reference (n+1, ref_width) (the
    controllers' r = [X, Y, Z, psi], then the extra columns of a controller that takes a
    feed-forward, :meth:`quadsim.controllers.base.Controller.reference_inputs`), paper-frame
    states x (n+1, 12), applied commands u (n+1, 4) [V^2], the controller's record (n+1, width),
    the rotors' ctrlrange (4, 2), MuJoCo's warning counters at reset, the command (4,) as it
    passes through the command filters, the rotor thrusts (n+1, 4) [N] MuJoCo applied, the
    state the controller was given (n+1, 12) (after the sensing hook), and the rotors' thrust gears
    (4,) (copied from the model whenever it may have changed: at events)."""
    shapes = [(n + 1,), (n + 1, ref_width), (n + 1, 12), (n + 1, 4), (n + 1, width), (4, 2), (n_warnings,),
              (4,),
              (n + 1, 4), (n + 1, 12), (4,)]
    return dict(zip(FLIGHT_FIELDS, shapes))


def flight_buffer(n: int, width: int, n_warnings: int, ref_width: int = 4) -> PackedArrays:
    """The packed buffer of one flight (:func:`flight_shapes`), zeroed."""
    return PackedArrays(flight_shapes(n, width, n_warnings, ref_width))


@intrinsic
def borrowed(typingctx, arr):
    """The array ``arr`` itself (same data, shape, strides and type) without its reference to
    the memory's owner: a *borrowed* view, for compiled code that runs while its caller holds
    ``arr``. numba counts references to every array view it makes (each view of a packed buffer
    and each row of it), with an atomic add on the owner's counter: a locked instruction, which
    on x86 also waits for every pending store. A step of the fused loop made about 130 of them
    (``mm-l1``); every view made from a borrowed array is borrowed too, and numba's counting
    skips an array without an owner (a null test). Never return a borrowed array to Python nor
    keep it past the call that borrowed it: it does not keep its memory alive."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        view = context.make_array(arr)(context, builder, value=args[0])
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()

    return arr(arr), codegen


@njit(inline="always", nogil=True)
def divergence(x, r, warnings_now, warnings_at_reset, ncon):
    """0 if the flight goes on, else the index of its reason in :data:`DIVERGENCE_REASONS`:
    non-finite state, MuJoCo instability warning, position error > POSITION_LIMIT, tilt > 90 deg,
    ground contact (checked in that order). x is the paper-frame state (12,), r the reference."""
    for v in x:
        if not math.isfinite(v):
            return 1
    for w in INSTABILITY_WARNING_IDS:
        if warnings_now[w] > warnings_at_reset[w]:
            return 2
    dx, dy, dz = x[6] - r[0], x[7] - r[1], x[8] - r[2]
    if dx * dx + dy * dy + dz * dz > POSITION_LIMIT * POSITION_LIMIT:
        return 3
    if math.cos(x[9]) * math.cos(x[10]) < 0.0:  # cos(phi) cos(theta)
        return 4
    if ncon > 0:
        return 5
    return 0


@njit(inline="always", nogil=True)
def flight_views(f):
    """The flight buffer's fields as arrays, in :data:`FLIGHT_FIELDS` order."""
    t = field_vec(f, F_T)
    return (t, field_rows(f, F_REF, t.shape[0]), field_mat(f, F_X, 12), field_mat(f, F_U, 4),
            field_rows(f, F_RECORD, t.shape[0]), field_mat(f, F_CTRLRANGE, 2), field_vec(f, F_WARN0),
            field_vec(f, F_CMD), field_mat(f, F_THRUST, 4), field_mat(f, F_MEASURED, 12), field_vec(f, F_GEAR_Z))


@njit(inline="always", nogil=True)
def observe(k, ncon, qpos, qvel, warn, xs, refs, warn0):
    """The paper-frame state x_k from MuJoCo's qpos/qvel (z-up world, quaternion w, x, y, z) into
    the record; returns the divergence code."""
    x = frames.paper_state(qpos, qvel, xs[k])
    return divergence(x, refs[k], warn, warn0, ncon)


@njit(inline="always", nogil=True)
def apply(k, cmd, ctrl, ctrlrange, us):
    """The command (4,) [V^2] into MuJoCo's controls, recorded as MuJoCo applies it (clipped to
    the ctrlrange, as :meth:`quadsim.plant.physics.Plant.command`)."""
    for j in range(4):
        ctrl[j] = cmd[j]
        us[k, j] = clip(cmd[j], ctrlrange[j, 0], ctrlrange[j, 1])


@njit(inline="always", nogil=True)
def record_thrust(k, force, gear_z, thrust):
    """Row k of the thrusts [N]: each rotor's thrust along its axis as MuJoCo applied it over
    step k, gear_z x actuator force (after faults, which edit the gear, and the actuator hook)."""
    for j in range(4):
        thrust[k, j] = gear_z[j] * force[j]


@njit(cache=True, nogil=True)
def hold_trim(t, x, r, b, c):
    """A command kernel that commands b (4,) at every step: the step of a loop that only needs
    the divergence test (:func:`quadsim.loop.stepgen.divergence_code`)."""
    return b
