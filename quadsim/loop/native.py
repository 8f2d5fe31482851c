"""MuJoCo's C step called from compiled code, for the fused whole-period loop.

The fused loop (:func:`quadsim.loop.stepgen.build_step`'s ``fly``) runs many control steps in
one numba call: the fused step, then MuJoCo's ``mj_step`` called from numba, then the next
step. Two things make that possible without giving up numba's on-disk cache:

* ``mj_step`` is declared as an external C symbol (:data:`mj_step`, ``void mj_step(const
  mjModel*, mjData*)`` with the two pointers passed as integers, ``MjModel._address`` and
  ``MjData._address``). The cached machine code then names the symbol, not an address of this
  process: the symbol is resolved when the code is loaded, which needs the MuJoCo library that
  the Python bindings loaded in the process's symbol table (this module puts it there when it is
  imported, with ``llvmlite.binding.load_library_permanently``; the generated step modules
  import it). A ctypes function object would be
  baked in as a process-specific address, which numba refuses to cache.
* The divergence test needs the number of contacts, ``mjData.ncon``, which the bindings expose
  as a property, not as memory compiled code can read. :func:`ncon_offset` finds where the
  field lies in the ``mjData`` struct by a *verified* search, never by a hard-coded offset: in a
  small test scene, in states whose ``ncon``, ``ne`` and ``nefc`` all differ, the one 32-bit
  word of the struct that equals ``ncon`` in every state (and likewise ``ne`` and ``nefc``, each
  unique) is taken; any doubt (no unique word, a word outside what the bindings show of the
  struct) means no fused loop. :func:`ncon_view` is then a live (1,) int32 view of a flight's
  ``ncon``, checked against ``data.ncon`` once more.

The fused loop does not read the contacts themselves: when ``ncon > 0`` it returns to Python,
which counts the vehicle's contacts (:meth:`quadsim.plant.physics.Plant.vehicle_contacts`) for
that step as the per-step loop does. In flight the X-pro's scene has no contact at all.

Errors: a MuJoCo *error* inside ``mj_step`` (not a warning: warnings are counted in
``mjData.warning`` as always, and logged) cannot be turned into a Python exception from compiled
code. For the plants quadsim flies, ``mj_step`` raises none (the arena overflow is a warning).
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys

import mujoco
import numpy as np
from numba import njit, types

#: ``void mj_step(const mjModel* m, mjData* d)``, pointers as integers: callable from numba.
mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))


@njit(cache=True, nogil=True)
def native_steps(m, d, n):
    """n physics steps of the model and data at addresses m, d (``_address``) by :data:`mj_step`."""
    for _ in range(n):
        mj_step(m, d)

#: A scene where ncon, ne and nefc can be set independently: three free spheres over a plane
#: (condim 3, pyramidal: 4 constraint rows per contact) and a ``connect`` equality (3 rows) that
#: states switch on and off.
_PROBE_XML = """
<mujoco>
  <option gravity="0 0 0"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 .1"/>
    <body name="a" pos="0 0 1"><freejoint/><geom size=".1"/></body>
    <body name="b" pos="1 0 1"><freejoint/><geom size=".1"/></body>
    <body name="c" pos="2 0 1"><freejoint/><geom size=".1"/></body>
  </worldbody>
  <equality><connect body1="a" anchor="0 0 1"/></equality>
</mujoco>
"""

_state: dict = {}


def library_path() -> str | None:
    """The MuJoCo shared library shipped in the ``mujoco`` package (the one its bindings load),
    or None if there is none there."""
    folder = os.path.dirname(mujoco.__file__)
    patterns = {"win32": ("mujoco*.dll",), "darwin": ("libmujoco*.dylib",)}.get(sys.platform,
                                                                                 ("libmujoco.so*",))
    for pattern in patterns:
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return found[-1]
    return None


def _words(data: mujoco.MjData) -> np.ndarray | None:
    """The int32 words of ``data``'s struct from its start up to the end of ``energy`` (a field
    the bindings expose as a view into the struct, after the size counters); None if that view
    does not lie in the struct."""
    start = data._address
    end = data.energy.ctypes.data + data.energy.nbytes
    if not 0 < end - start < (1 << 24):
        return None
    return np.ctypeslib.as_array((ctypes.c_int32 * ((end - start) // 4)).from_address(start))


def _probe_states():
    """(model, data, states): the probe scene and a list of states, each the spheres' centres
    (3, 3) [m] (MuJoCo z-up world) and whether the connect equality is on, whose (ncon, ne, nefc)
    vary independently. Some states put spheres near each other without touching, so
    that a counter of candidate pairs (MuJoCo's collision timers) differs from ncon."""
    model = mujoco.MjModel.from_xml_string(_PROBE_XML)
    data = mujoco.MjData(model)
    up, floor = 1.0, 0.09  # a sphere's centre far above the plane, and just into it (radius 0.1)
    states = [
        (((0, 0, floor), (1, 0, floor), (2, 0, floor)), 0),
        (((0, 0, up), (1, 0, floor), (2, 0, up)), 1),
        (((0, 0, up), (1, 0, up), (2, 0, up)), 0),
        (((0, 0, floor), (1, 0, floor), (2, 0, up)), 1),
        (((0, 0, up), (0.15, 0.15, up), (2, 0, up)), 1),  # a and b near, not touching
        (((0, 0, floor), (0.15, 0.15, floor + 0.01), (0.3, 0.3, up)), 0),  # b and c near a, one touches
        (((0, 0, up), (0.15, 0.15, up), (0.1, 0, up)), 0),  # a-b near, a-c and b-c touch
    ]
    return model, data, states


def _set(model, data, centres, connect) -> tuple[int, int, int]:
    """Put the probe in a state (no reset between states: high-water marks such as
    ``maxuse_con`` then keep the first state's counts and cannot pass for the counts)."""
    data.qvel[:] = 0.0
    for i, centre in enumerate(centres):
        data.qpos[7 * i: 7 * i + 3] = centre
    data.eq_active[0] = connect
    mujoco.mj_forward(model, data)
    return int(data.ncon), int(data.ne), int(data.nefc)


def find_ncon_offset() -> int | None:
    """Byte offset of ``ncon`` in ``mjData``, found by the verified search of the module
    docstring, or None if it is not certain."""
    model, data, states = _probe_states()
    words = _words(data)
    if words is None:
        return None
    match = {key: np.ones(words.size, bool) for key in ("ncon", "ne", "nefc")}
    seen = []
    for centres, connect in states:
        counts = _set(model, data, centres, connect)
        seen.append(counts)
        for key, value in zip(match, counts):
            match[key] &= words == value
    if any(len(set(column)) < 2 for column in zip(*seen)):
        return None  # the probe did not vary a count: nothing can be concluded
    found = {key: np.flatnonzero(m) for key, m in match.items()}
    if any(len(v) != 1 for v in found.values()):
        return None
    offset = int(found["ncon"][0]) * 4
    return offset if verify_ncon_offset(offset) else None


def verify_ncon_offset(offset: int) -> bool:
    """Whether the int32 at byte ``offset`` of ``mjData`` reads ``data.ncon`` in every state of
    the probe scene (and lies inside the part of the struct the search reads)."""
    model, data, states = _probe_states()
    words = _words(data)
    if words is None or offset < 0 or offset % 4 or offset // 4 >= words.size:
        return False
    for centres, connect in states:
        ncon = _set(model, data, centres, connect)[0]
        if int(words[offset // 4]) != ncon:
            return False
    return True


def ncon_view(data: mujoco.MjData, offset: int) -> np.ndarray | None:
    """A live (1,) int32 view of ``data``'s ``ncon`` at byte ``offset`` (:func:`find_ncon_offset`),
    or None if it does not read ``data.ncon`` now. Valid while ``data`` lives."""
    words = _words(data)
    if words is None or offset // 4 >= words.size:
        return None
    view = words[offset // 4: offset // 4 + 1]
    return view if int(view[0]) == data.ncon else None


def _load_library() -> str | None:
    """Put the bindings' MuJoCo library in the process's symbol table, so that compiled code
    naming :data:`mj_step` links (done when this module is imported: a compiled function that
    names an unresolved symbol must never be loaded). None if done, else why not."""
    path = library_path()
    if path is None:
        return "no MuJoCo shared library found in the mujoco package"
    nolload = getattr(os, "RTLD_NOLOAD", None)
    if nolload is not None:
        try:  # the bindings' own copy: already loaded, so a NOLOAD open succeeds
            ctypes.CDLL(path, mode=nolload | getattr(os, "RTLD_LOCAL", 0))
        except OSError:
            return f"{os.path.basename(path)} is not the library the MuJoCo bindings loaded"
    import llvmlite.binding as llvm

    try:
        llvm.load_library_permanently(path)
    except RuntimeError as exc:
        return f"MuJoCo's library cannot be loaded for compiled code ({exc})"
    if not llvm.address_of_symbol("mj_step"):
        return "mj_step is not in MuJoCo's library"
    return None


#: Why MuJoCo's library could not be loaded for compiled code (None: it is loaded).
try:
    LOAD_FAILURE = _load_library()
except (AttributeError, OSError, ValueError) as _exc:  # an unusual install: the per-step loop, said why
    LOAD_FAILURE = f"MuJoCo's library could not be loaded for compiled code ({type(_exc).__name__}: {_exc})"


def _native_step_unavailable() -> str | None:
    """None if :data:`mj_step` resolves to the bindings' own MuJoCo and steps like it, else why not."""
    if LOAD_FAILURE is not None:
        return LOAD_FAILURE
    model, data, states = _probe_states()
    centres, connect = states[3]
    _set(model, data, centres, connect)
    twin = mujoco.MjData(model)
    _set(model, twin, centres, connect)
    model.opt.gravity[:] = (0.0, 0.0, -9.81)
    native_steps(model._address, data._address, 20)
    mujoco.mj_step(model, twin, 20)
    if not (np.array_equal(data.qpos, twin.qpos) and np.array_equal(data.qvel, twin.qvel)
            and data.time == twin.time):
        return "MuJoCo's step called from compiled code differs from the bindings' step"
    return None


def fused_unavailable() -> str | None:
    """None if the fused loop can run in this process, else why not (one phrase, for
    :meth:`quadsim.loop.rollout.Rollout.loop_path`). Checked once per process."""
    if "why" not in _state:
        offset = None
        try:
            why = _native_step_unavailable()
            if why is None:
                offset = find_ncon_offset()
                if offset is None:
                    why = "the place of mjData.ncon could not be verified"
        except (AttributeError, TypeError, ValueError, OSError) as exc:  # bindings without _address, ...
            why, offset = f"MuJoCo's bindings could not be checked for compiled code ({type(exc).__name__}: {exc})", None
        _state["why"], _state["offset"] = why, offset
    return _state["why"]


def flight_ncon(data: mujoco.MjData) -> np.ndarray | None:
    """The live ncon view of a flight's data, or None if the fused loop is unavailable."""
    if fused_unavailable() is not None:
        return None
    return ncon_view(data, _state["offset"])
