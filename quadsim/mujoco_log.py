"""MuJoCo's own log, routed through quadsim: it never opens ``MUJOCO_LOG.TXT``.

By default MuJoCo prints each warning and error and also appends it to ``MUJOCO_LOG.TXT`` in
the working directory, following a symlink of that name: a user's file of that name, or the
file a symlink names, would be written to. :func:`install` switches MuJoCo's log file off
(``mju_setLogConfig``, MuJoCo >= 3.4; older versions write the file only from their default
handlers, which are replaced here) and hands every warning to :func:`_warning`, which logs it
as one line on the ``quadsim.mujoco`` logger (stderr by default). ``MjData.warning`` still
counts every warning: the divergence check reads it.

It is installed as soon as ``mujoco`` is imported by anyone in a process that imported
``quadsim`` (:func:`watch`, called by ``quadsim/__init__.py``, costs no import of MuJoCo), so
every path that loads or steps a model has it, workers of a pool included.

:func:`held` keeps MuJoCo's warnings back while a model is loaded: if loading fails with a
quadsim error, they are added to its one line (a "NaN in the XML" warning is often the cause)
instead of being printed before it.
"""

from __future__ import annotations

import _thread
import contextlib
import sys

#: The logger MuJoCo's warnings go to (imported lazily: ``import quadsim`` stays cheap).
LOGGER_NAME = "quadsim.mujoco"
_local = _thread._local()  # .held: the list of warnings a held() block collects, per thread
_installed = False


def _warning(message: object) -> None:
    """MuJoCo's warning handler: one line on the ``quadsim.mujoco`` logger, or kept by :func:`held`."""
    text = " ".join(str(message).split())
    held_here = getattr(_local, "held", None)
    if held_here is not None:
        held_here.append(text)
    else:
        _log(text)


def _log(text: str) -> None:
    import logging

    logging.getLogger(LOGGER_NAME).warning("MuJoCo warning: %s", text)


def install(mujoco: object = None) -> None:
    """Route MuJoCo's log through quadsim in this process: no log file, warnings to
    :func:`_warning`. Idempotent; ``mujoco`` is the module (imported if not given)."""
    global _installed
    if mujoco is None:
        import mujoco
    config_type = getattr(mujoco, "MjLogConfig", None)
    if config_type is not None:  # MuJoCo >= 3.4: the default handler's file, switched off
        config = config_type.get()
        config.logto_file = False
        config.set()
    mujoco.set_mju_user_warning(_warning)
    _installed = True


@contextlib.contextmanager
def held():  # -> Iterator[list[str]]
    """MuJoCo's warnings during the block are kept back (the list yielded); at its end they are
    logged, after what the block did. A :class:`~quadsim.errors.QuadsimError` leaving the block
    carries them at the end of its message instead, so the user reads quadsim's one line first
    and MuJoCo's reason in it. Nested blocks collect into the outermost one."""
    from quadsim.errors import QuadsimError, one_line

    outer = getattr(_local, "held", None)
    if outer is not None:
        yield outer
        return
    install()  # again: a library imported since (dm_control) may have set its own warning handler
    notes: list[str] = []
    _local.held = notes
    try:
        yield notes
    except QuadsimError as exc:
        if notes:
            exc.args = (f"{one_line(exc)} (MuJoCo warned: {'; '.join(dict.fromkeys(notes))})",)
        notes.clear()
        raise
    finally:
        _local.held = None
        for text in notes:
            _log(text)


def _install_quietly(module: object) -> None:
    if _installed:
        return
    with contextlib.suppress(Exception):  # never break the import (plant.py installs it loudly)
        install(module)


def watch() -> None:
    """Install the handlers now if ``mujoco`` is imported already, else as soon as it is."""
    from quadsim.import_hooks import after_import

    if "mujoco" in sys.modules:
        install(sys.modules["mujoco"])
    else:
        after_import("mujoco", _install_quietly)
