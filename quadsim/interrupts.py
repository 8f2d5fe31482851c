"""The signals that end a command: SIGINT (Ctrl-C), SIGTERM (``kill``, a job scheduler's stop)
and SIGHUP (the terminal went away). One mechanism for every command:

* while a command runs, :func:`ending_signals_raise` (installed by ``quadsim.cli.app.main``) turns
  each of them into :class:`Interrupted`, a ``KeyboardInterrupt`` that carries the signal, so
  the code that already unwinds on Ctrl-C (temporary files removed, a pool's workers ended,
  the rows flown kept) does the same for the other two;
* the command then ends with one line on stderr (:func:`message`) and the exit status
  ``128 + signal number`` (:func:`exit_status`): 130 for SIGINT, 143 for SIGTERM, 129 for
  SIGHUP, the status a shell shows for a process ended by that signal;
* a short step that must not be cut in two holds them (:class:`Hold`, used by
  :func:`quadsim.outputs.interrupts_held` and while output files are published): a signal
  then is noted and delivered once the step is done.

A signal that is ignored when the command starts (SIGHUP under ``nohup``, SIGINT in a
background job of a non-interactive shell) stays ignored. Only the main thread installs
handlers (Python runs signal handlers there only).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

#: The signals that end a command, each with its one-line message.
ENDING_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """A command ended by a signal (a ``KeyboardInterrupt``, so every ``except
    KeyboardInterrupt`` cleanup runs for it). ``signum``: the signal."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)


def signal_of(exc: BaseException) -> int:
    """The signal an interrupt came from: its ``signum``, SIGINT for a plain KeyboardInterrupt."""
    return int(getattr(exc, "signum", signal.SIGINT))


def exit_status(exc: BaseException) -> int:
    """The exit status of a command ended by ``exc``: 128 + the signal's number (130 for Ctrl-C)."""
    return 128 + signal_of(exc)


def message(exc: BaseException) -> str:
    """How the one line says it: "interrupted" for Ctrl-C, "interrupted by SIGTERM" otherwise."""
    signum = signal_of(exc)
    return "interrupted" if signum == signal.SIGINT else f"interrupted by {signal.Signals(signum).name}"


class _Raise:
    """The handler of a running command: raises :class:`Interrupted` for the first ending signal;
    any further one while the command unwinds is dropped (cleanup such as ending a pool's
    workers must not be cut short, and the command says one line), until :meth:`rearm`."""

    def __init__(self) -> None:
        self.raised = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if self.raised:
            return
        self.raised = True
        raise Interrupted(signum)

    def rearm(self) -> None:
        """The interrupt raised did not reach the command (a C callback or ``__del__`` swallowed
        it): the next signal raises again."""
        self.raised = False


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def ending_signals_raise(ignore_sigint_after: bool = False) -> Iterator[_Raise | None]:
    """While the block runs, each ending signal not ignored raises :class:`Interrupted` (once);
    from the block's end on, one is dropped until the previous handlers are back (with
    ``ignore_sigint_after``, SIGINT is left ignored instead: a program about to exit). Yields
    the handler (None outside the main thread, where nothing is installed)."""
    if not _main_thread():
        yield None
        return
    handler = _Raise()
    saved = {}
    for sig in ENDING_SIGNALS:
        previous = signal.getsignal(sig)
        if previous is not signal.SIG_IGN:
            saved[sig] = signal.signal(sig, handler)
    try:
        yield handler
    finally:
        handler.raised = True  # too late now: dropped
        for sig, previous in saved.items():
            if sig == signal.SIGINT and ignore_sigint_after:
                previous = signal.SIG_IGN
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)


def set_ending_signals(disposition: Callable[[int, FrameType | None], Any] | int) -> None:
    """Give every ending signal that is not ignored ``disposition`` (main thread only)."""
    if not _main_thread():
        return
    for sig in ENDING_SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, disposition)


class Hold:
    """From :meth:`start` to :meth:`stop`, an ending signal whose handler is Python code only sets
    :attr:`noted` (the first such signal); :meth:`deliver` then hands it to that handler. A
    signal with no Python handler (SIGTERM's SIG_DFL outside the ``quadsim`` program) is left
    as it is. Only the main thread can hold (elsewhere nothing is held: a signal's Python
    handler runs in the main thread anyway)."""

    def __init__(self) -> None:
        self.noted: int | None = None
        self._saved: dict[int, Callable[[int, FrameType | None], Any]] = {}
        self._delivered = False

    def start(self) -> None:
        if self._saved or not _main_thread():
            return
        for sig in ENDING_SIGNALS:
            handler = signal.getsignal(sig)
            if callable(handler):
                self._saved[sig] = handler
                signal.signal(sig, self._note)

    def _note(self, signum: int, frame: FrameType | None) -> None:
        if self.noted is None:
            self.noted = signum

    def deliver(self) -> None:
        """Hand the noted signal, if any, to its own handler now, at most once: a command's
        handler raises :class:`Interrupted` (unless the command is ending already), Python's
        default SIGINT handler KeyboardInterrupt."""
        if self.noted is None or self._delivered:
            return
        self._delivered = True
        handler = self._saved.get(self.noted)
        if handler is not None:
            handler(self.noted, None)

    def stop(self, ignore: bool = False) -> None:
        """Give each signal its handler back (or, with ``ignore``, leave it ignored: a command
        that has finished its work)."""
        for sig, handler in self._saved.items():
            signal.signal(sig, signal.SIG_IGN if ignore else handler)
        self._saved = {}


@contextlib.contextmanager
def held() -> Iterator[Hold]:
    """Run a short step that must not be cut in two: an ending signal during it is delivered
    (raised) once it is done."""
    hold = Hold()
    hold.start()
    try:
        yield hold
    finally:
        hold.stop()
    hold.deliver()
