"""A user's own code in the loop: when it raises or returns the wrong thing, one clear error.

A plugin's controller, fault kind or component (:mod:`quadsim.plugins`) runs inside the flight
loop. When one of its methods raises, or returns what the loop cannot use (a command of the
wrong shape, strings, None, non-finite commands), the flight stops with a
:class:`UserCodeError`: one line naming the plugin (its registered name and its file), the
method, the flight time t and what was expected, and, for an exception, the traceback frames of
the user's own files only (:func:`is_user_file`): their code is theirs to debug, quadsim's and
numpy's internals are noise to them. The CLI prints the line, then those frames, exit status 2;
a campaign records the line as the row's error.

The values are checked once, where they enter the loop: the controller's output and signals in
the generic loop (:class:`ControllerGuard`, used by
:meth:`quadsim.loop.rollout.Rollout._fly_generic`), the components' methods in
:class:`quadsim.loop.cycle.Cycle`, a fault's model edit in the fault schedule
(:func:`apply_edit`). Built-in code is not checked and not wrapped (its results stay bit for bit
what they were, and a bug in quadsim stays a full traceback): the checks apply to objects whose
class is defined in a user's file (:func:`is_user_code`). The compiled loop runs no user Python
per step, so it has nothing to check but the events (a plugin fault's edit).
"""

from __future__ import annotations

import os
import sys
import sysconfig
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np

from quadsim.errors import QuadsimError, one_line

#: The controller's output: the rotor commands u (4,) [V^2].
COMMAND_SHAPE = (4,)
#: A sensing component's output: the measured paper-frame state (12,).
STATE_SHAPE = (12,)
_NUMERIC = "iuf"  # numpy dtype kinds of real numbers (no bool, complex, str, object)


class UserCodeError(QuadsimError):
    """A plugin's method raised or returned what the loop cannot use.

    Attributes:
        line: the one-line message (plugin, file, method, time, what was expected).
        frames: the traceback frames of the user's own files, formatted as Python prints them
            (``  File "...", line N, in name`` and the source line); "" if none (a wrong
            return value has no traceback).
    """

    def __init__(self, line: str, frames: str = ""):
        super().__init__(line)
        self.line = line
        self.frames = frames

    def __reduce__(self):  # a campaign worker's error crosses processes whole
        return type(self), (self.line, self.frames)


# ---------------------------------------------------------------------------------- whose code

def _under(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def _quadsim_roots() -> list[str]:
    """The folders of quadsim and of every imported subpackage of it (an editable install maps
    ``quadsim.controllers`` and ``quadsim.faults`` to the checkout's ``controllers/`` and
    ``faults/``, outside ``quadsim/``)."""
    roots = []
    for name, module in list(sys.modules.items()):
        if name == "quadsim" or name.startswith("quadsim."):
            roots.extend(os.path.realpath(p) for p in (getattr(module, "__path__", None) or []))
    return roots


def _entry_point_roots() -> list[str]:
    """The folders (or files) of the installed plugin packages the entry points loaded."""
    from quadsim import plugins

    roots = []
    for name in plugins.entry_point_modules():
        module = sys.modules.get(name.partition(".")[0])
        paths = list(getattr(module, "__path__", None) or [])
        if not paths and getattr(module, "__file__", None):
            paths = [module.__file__]
        roots.extend(os.path.realpath(p) for p in paths)
    return roots


def _shared_roots() -> list[str]:
    """The interpreter's and the installed distributions' folders (the standard library,
    site-packages): not the user's, unless an entry point names a package there."""
    return [os.path.realpath(p) for key, p in sysconfig.get_paths().items()
            if key in ("stdlib", "platstdlib", "purelib", "platlib") and p]


def is_user_file(filename: str) -> bool:
    """True for a file of the user's: a plugin file (``--plugin``, a scenario's ``plugins``), a
    module of an installed plugin package (an entry point's), or any Python file outside
    quadsim's package folders, the standard library and site-packages (a user's script, a helper
    module their plugin imports). False for quadsim's own files, numpy's, MuJoCo's, and code
    without a file (``<string>``, ``<frozen ...>``)."""
    from quadsim import plugins

    if not filename or filename.startswith("<"):
        return False
    path = os.path.realpath(filename)
    if path in plugins.loaded_files():
        return True
    if any(_under(path, r) for r in _quadsim_roots()):
        return False
    if any(_under(path, r) for r in _entry_point_roots()):
        return True
    return not any(_under(path, r) for r in _shared_roots())


def source_file(obj: Any) -> str | None:
    """The file that defines ``obj``'s class: its module's, if that is a user's file, else the
    file of the first function defined in the class or its bases (a class made by ``type()``
    under a metaclass names the metaclass's module); None if neither is known."""
    cls = type(obj)
    module_file = getattr(sys.modules.get(cls.__module__), "__file__", None)
    if module_file is not None and is_user_file(module_file):
        return module_file
    for klass in cls.__mro__:
        for value in vars(klass).values():
            code = getattr(getattr(value, "fget", value), "__code__", None)
            if code is not None and code.co_filename and not code.co_filename.startswith("<"):
                return code.co_filename
    return module_file


_user_classes: dict[type, bool] = {}


def is_user_code(obj: Any) -> bool:
    """True if ``obj``'s class is defined in a user's file (:func:`is_user_file`); cached per
    class."""
    cls = type(obj)
    known = _user_classes.get(cls)
    if known is None:
        f = source_file(obj)
        known = _user_classes[cls] = f is not None and is_user_file(f)
    return known


# ------------------------------------------------------------------------------- the messages

def describe(obj: Any, name: str | None = None) -> str:
    """``plugin controller 'NAME' (FILE)``, ``plugin fault 'KIND' (FILE)`` or ``plugin component
    ClassName at the HOOK hook (FILE)``: how the error line names the plugin."""
    from quadsim.controllers.base import Controller
    from quadsim.faults.base import Fault

    where = source_file(obj) or "?"
    if isinstance(obj, Controller):
        label = f"controller {name or getattr(obj, 'name', '') or type(obj).__name__!r}"
    elif isinstance(obj, Fault):
        label = f"fault {name or obj.kind!r}"
    else:
        label = f"component {name or type(obj).__name__} at the {getattr(obj, 'hook', '?')} hook"
    return f"plugin {label} ({where})"


def _when(t: float) -> str:
    return f"at t = {float(t):.9g} s"


def shown(value: Any) -> str:
    """A returned value in a few words: its type, and its shape or a short repr."""
    if value is None:
        return "None"
    shape = getattr(value, "shape", None)
    dtype = getattr(value, "dtype", None)
    kind = type(value).__name__
    article = "an" if kind[:1].lower() in "aeiou" else "a"
    if isinstance(shape, tuple) and dtype is not None:
        size = getattr(value, "size", None)
        values = ""
        if isinstance(size, int) and 0 < size <= 12:
            flat = np.asarray(value).ravel()
            items = [f"{v:.6g}" for v in flat] if flat.dtype.kind in "iuf" else [repr(v) for v in flat.tolist()]
            values = " ([" + ", ".join(items) + "])"
        what = "an array" if isinstance(value, np.ndarray) else f"{article} {kind}"
        return f"{what} of shape {shape} and dtype {dtype}{values}"
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{article} {kind} {text}"


def user_frames(exc: BaseException) -> str:
    """The frames of ``exc``'s traceback that lie in the user's files, formatted as Python
    prints a traceback's frames ("" if none)."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if is_user_file(f.filename)]
    return "".join(traceback.format_list(frames))


def raised(obj: Any, method: str, t: float, exc: BaseException, name: str | None = None) -> None:
    """Raise the :class:`UserCodeError` for ``exc``, raised by ``obj.method`` at flight time t
    [s], if ``obj`` is user code; otherwise return (the caller re-raises ``exc`` as it is: a
    built-in's exception is quadsim's, and a Ctrl-C or an error already described passes)."""
    if isinstance(exc, (KeyboardInterrupt, UserCodeError)) or not is_user_code(obj):
        return
    message = one_line(exc)
    what = f"{type(exc).__name__}: {message}" if message else type(exc).__name__
    raise UserCodeError(f"{describe(obj, name)}: {method}() {_when(t)} raised {what}",
                        user_frames(exc)) from None


def returned(obj: Any, method: str, t: float, value: Any, expected: str, name: str | None = None,
             why: str = "returned") -> UserCodeError:
    """The error for ``obj.method`` returning ``value`` where ``expected`` was due."""
    return UserCodeError(f"{describe(obj, name)}: {method}() {_when(t)} {why} {shown(value)}; expected {expected}")


def _real_array(value: Any) -> np.ndarray | None:
    """``value`` as a float64 array if it is real numbers (not strings, bools, None or objects);
    None if it is not."""
    try:
        a = np.asarray(value)
    except Exception:  # noqa: BLE001 - a user's object may refuse to be an array any way it likes
        return None
    if a.dtype.kind not in _NUMERIC:
        return None
    return a.astype(float, copy=False)


# ------------------------------------------------------------------------- the entry points

class ControllerGuard:
    """A user's controller as the generic loop calls it: every call's exception becomes a
    :class:`UserCodeError`, and what it returns is checked once, as it enters the loop.

    Args:
        ctrl: the controller (a class of a user's file; built-in ones are called directly).
        name: its registered name (the scenario's ``controller``).
        n_models: its number of models M (a multiple-model controller's signals hold the
            switching costs ``J``, M numbers); 0 for others.
    """

    def __init__(self, ctrl: Any, name: str, n_models: int = 0):
        self.ctrl = ctrl
        self.name = name
        self.n_models = n_models
        self._sizes: dict[str, int] = {"J": n_models} if n_models else {}

    def reset(self, x0: np.ndarray) -> None:
        try:
            out = self.ctrl.reset(x0)
        except BaseException as exc:
            raised(self.ctrl, "reset", 0.0, exc, self.name)
            raise
        if out is not None:
            raise returned(self.ctrl, "reset", 0.0, out, "None (reset prepares the controller's state)",
                           self.name)

    def compute(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The controller's rotor commands (4,) [V^2] as a float64 array; UserCodeError unless it
        returned 4 finite real numbers."""
        try:
            u = self.ctrl.compute(t, x, r)
        except BaseException as exc:
            raised(self.ctrl, "compute", t, exc, self.name)
            raise
        a = _real_array(u)
        if a is None or a.shape != COMMAND_SHAPE or not np.isfinite(a).all():
            why = "returned non-finite values in" if a is not None and a.shape == COMMAND_SHAPE else "returned"
            raise returned(self.ctrl, "compute", t, u, "the rotor commands u: 4 finite numbers [V^2], "
                           "shape (4,), rotor order 1-4", self.name, why)
        return a

    def signals(self, t: float) -> dict[str, np.ndarray]:
        """The controller's signals as flat float64 arrays, each of the size it had when first
        recorded; UserCodeError for anything else."""
        try:
            sig = self.ctrl.signals()
        except BaseException as exc:
            raised(self.ctrl, "signals", t, exc, self.name)
            raise
        expected = "a dict of signal name (a string) -> real numbers, each name the same size every step"
        if not isinstance(sig, Mapping):
            raise returned(self.ctrl, "signals", t, sig, expected, self.name)
        out = {}
        for key, value in sig.items():
            a = _real_array(value)
            if not isinstance(key, str) or a is None:
                raise returned(self.ctrl, "signals", t, {key: value}, expected, self.name,
                               "returned, among its signals,")
            size = self._sizes.setdefault(key, a.size)
            if a.size != size:
                raise returned(self.ctrl, "signals", t, value, f"{size} numbers for signal {key!r} "
                               "(its size at the first step)", self.name, f"returned for {key!r}")
            out[key] = a.ravel()
        if self.n_models and "J" not in out:
            raise returned(self.ctrl, "signals", t, sig, f"a signal 'J': the {self.n_models} models' switching "
                           f"costs (n_models = {self.n_models})", self.name)
        return out

    def active_model(self, t: float, m: int) -> int:
        """The controller's active model, an integer in [0, m)."""
        try:
            value = self.ctrl.active_model
        except BaseException as exc:
            raised(self.ctrl, "active_model", t, exc, self.name)
            raise
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 0 <= value < m:
            raise returned(self.ctrl, "active_model", t, value,
                           f"the index of the active model, an integer in [0, {m}) (n_models = {m})", self.name)
        return int(value)


def sensed(component: Any, t: float, value: Any) -> Any:
    """A sensing component's measurement that is not a float64 array (12,): from user code, as
    one if it converts (real numbers, shape (12,)), else UserCodeError; from built-in code, as it
    is."""
    if not is_user_code(component):
        return value
    a = _real_array(value)
    if a is None or a.shape != STATE_SHAPE:
        raise returned(component, "sense", t, value,
                       "the measured paper-frame state: 12 real numbers, shape (12,)")
    return a


def in_place(component: Any, method: str, t: float, value: Any, what: str) -> None:
    """A method that edits its argument ``what`` in place returned ``value``: UserCodeError from
    user code (the loop would ignore it), nothing from built-in code."""
    if is_user_code(component):
        raise returned(component, method, t, value, f"None: {method}() edits {what} in place (a returned "
                       "value is not used)")


def apply_edit(fault: Any, edit: Any, level: float, t: float, n_rotors: int) -> None:
    """``fault.edit(edit, level)`` at flight time t [s]; for a user's fault, its exception or a
    working copy it left in a shape the model cannot take (gear (n_rotors, 6), com_shift_flu
    (3,), wind_ned (3,), a real mass_factor, a density that is None or a real number) is a
    :class:`UserCodeError`, checked here, where the edit enters the schedule."""
    if not is_user_code(fault):
        fault.edit(edit, level)
        return
    try:
        out = fault.edit(edit, level)
    except BaseException as exc:
        raised(fault, "edit", t, exc)
        raise
    if out is not None:
        in_place(fault, "edit", t, out, "the ModelEdit")
    for field, shape in (("gear", (n_rotors, 6)), ("com_shift_flu", (3,)), ("wind_ned", (3,))):
        value = getattr(edit, field)
        a = _real_array(value)
        if a is None or a.shape != shape:
            raise returned(fault, "edit", t, value, f"ModelEdit.{field} of real numbers, shape {shape}",
                           why=f"left ModelEdit.{field} as")
        setattr(edit, field, a)
    for field, optional in (("mass_factor", False), ("density", True)):
        value = getattr(edit, field)
        if value is None and optional:
            continue
        a = _real_array(value)
        if a is None or a.shape != ():
            expected = "None or a real number" if optional else "a real number"
            raise returned(fault, "edit", t, value, f"ModelEdit.{field} {expected}", why=f"left ModelEdit.{field} as")
        setattr(edit, field, float(a))


def level(fault: Any, t: float) -> float:
    """``fault.level(t)``; for a user's fault, an exception or a value that is not a real number
    in [0, 1] is a :class:`UserCodeError`."""
    if not is_user_code(fault):
        return fault.level(t)
    value = call(fault, "level", t, t)
    a = _real_array(value)
    if a is None or a.shape != () or not 0.0 <= float(a) <= 1.0:
        raise returned(fault, "level", t, value, "the fault's level, a real number in [0, 1]")
    return float(a)


def call(obj: Any, method: str, t: float, *args: Any) -> Any:
    """``obj.method(*args)`` with its exception, from user code, as a :class:`UserCodeError`
    (for calls made once per event or flight, not every step)."""
    try:
        return getattr(obj, method)(*args)
    except BaseException as exc:
        raised(obj, method, t, exc)
        raise
