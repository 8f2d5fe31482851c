"""How long commands show their progress on stderr (``campaign``, ``paper``): the display is the
command line's; library code only calls back (:func:`quadsim.campaign.run_campaign`'s
``on_progress``, :func:`quadsim.report.paper.reproduce`'s ``on_progress``).

- On a terminal: a tqdm bar per stage (items done / total, rate, elapsed and ETA), redrawn at most
  10 times a second, left on screen when the stage ends.
- Not on a terminal (a log file, CI, a pipe): a plain line now and then, at every
  :data:`LINE_FRACTION` of the stage or every :data:`LINE_SECONDS` seconds, whichever comes first,
  and one when the stage ends (not when an error or an interrupt ends it: the command's one-line
  message says that), e.g. ``campaign: 40/128 rows (31%), 2.5/s, ETA 35 s``. A log gets
  a few dozen lines, not a bar's carriage returns.
- ``--quiet``: nothing.
- No stderr to write to (the process started with it closed, so ``sys.stderr`` is None) or one
  that fails (a closed pipe, a full disk): nothing from then on. Progress is a courtesy; it never
  ends the command, and never goes to stdout instead (``print(file=None)`` would), where the
  command's result is.

tqdm (a well-kept library, already installed with the stack) draws the bar; the plain lines are
ours because tqdm's own non-terminal output is the bar's text with carriage returns.

**Using it from a command** (``campaign``, ``paper`` and any new long command, e.g. a robustness
benchmark): the library function takes a callback and knows nothing of the display; the
command's ``main`` makes one :class:`ProgressDisplay` and gives the library its callback::

    from quadsim.cli.progress import ProgressDisplay, add_quiet_flag

    def configure(parser):
        add_quiet_flag(parser)                       # --quiet, with the standard help

    def main(args):
        with ProgressDisplay(quiet=args.quiet) as display:      # stderr; closed on the way out
            result = fly_many(..., on_progress=display.callback("robustness", unit="flight"))
        print(summary(result))                       # stdout: the result, never the progress

- ``display.callback(name, unit)`` is an ``on_progress(done, total)`` (counts, not increments:
  :func:`quadsim.report.envelope.fly`'s signature); its first call opens the stage ``name`` of
  ``total`` items, a call with another total opens it again (a stage per pass).
- For several stages or a postfix: ``stage = display.start(name, total, unit)``, then
  ``stage.update(done, postfix="diverged 3")``, ``stage.write(line)`` for a line of its own
  (a run's result) that does not break the bar, and ``display.close()`` (``stopped=True`` when
  an error or an interrupt ends it: no final line, the command's one-line message says why).
- The ``with`` block closes the open stage, as stopped if an exception leaves it.
- Progress goes to stderr only; stdout, files and exit status are the same with ``--quiet``.
"""

from __future__ import annotations

import io
import math
import os
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

#: Not on a terminal: a line every this fraction of a stage's items...
LINE_FRACTION = 0.1
#: ... or every this many seconds, whichever comes first.
LINE_SECONDS = 30.0


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _columns(stream: TextIO) -> int:
    """The width of the terminal ``stream`` is on (0 if unknown)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return 0


class Stage:
    """The progress of one stage of ``total`` items (rows, flights), shown on ``stream``.

    ``mode``: "bar" (tqdm), "lines" (plain periodic lines) or "off". ``clock`` is the time source
    of the lines' rate and period (monotonic seconds)."""

    def __init__(self, name: str, total: int, unit: str, stream: TextIO, mode: str,
                 clock: Callable[[], float] = time.monotonic):
        self.name, self.total, self.unit, self.stream, self.mode = name, int(total), unit, stream, mode
        self.done = 0
        self._clock = clock
        self._started = clock()
        self._last_line_time = self._started
        self._last_line_done = 0
        self._closed = False
        self._bar: Any = None
        self._postfix: str | None = None
        if mode == "bar":
            from tqdm import tqdm

            # A terminal that reports no width (a pty without a size, e.g. under `script`) gets
            # 80 x 24: tqdm draws nothing at width 0, and hides a bar below the last of 0 rows.
            sized = _columns(stream) > 0
            self._guarded(lambda: setattr(self, "_bar", tqdm(
                total=self.total, desc=name, unit=unit, file=stream, dynamic_ncols=sized,
                ncols=None if sized else 80, nrows=None if sized else 24, mininterval=0.1, leave=True)))

    def _guarded(self, write: Callable[[], Any]) -> None:
        """Run ``write`` (anything that writes to the stream); if the stream fails (a closed pipe,
        a closed file, a full disk), the stage falls silent instead of ending the command."""
        try:
            write()
        except (OSError, ValueError):
            self.mode = "off"
            if self._bar is not None:
                self._bar.disable = True  # tqdm's close (and its __del__) would write again

    def update(self, done: int, postfix: str | None = None) -> None:
        """``done`` items of the stage are finished (a count, not an increment)."""
        done = min(int(done), self.total) if self.total else int(done)
        if postfix is not None:
            self._postfix = postfix
        if self.mode == "bar":
            if postfix is not None:
                self._bar.set_postfix_str(postfix, refresh=False)
            self._guarded(lambda: self._bar.update(done - self.done))
            self.done = done
            return
        self.done = done
        if self.mode != "lines":
            return
        now = self._clock()
        step = max(1, math.ceil(LINE_FRACTION * self.total))
        if done - self._last_line_done >= step or now - self._last_line_time >= LINE_SECONDS:
            self._line(now, postfix)

    def _line(self, now: float, postfix: str | None, final: str | None = None) -> None:
        elapsed = now - self._started
        rate = self.done / elapsed if elapsed > 0 else math.inf
        pct = f" ({100 * self.done / self.total:.0f}%)" if self.total else ""
        if final:
            timing = f"{final} {_duration(elapsed)}"
        else:
            left = (self.total - self.done) / rate if rate > 0 and math.isfinite(rate) else math.inf
            timing = f"ETA {_duration(left)}"
        shown_rate = f"{rate:.2f}/s" if math.isfinite(rate) else "-/s"
        postfix = postfix if postfix is not None else self._postfix
        extra = f", {postfix}" if postfix else ""
        text = f"{self.name}: {self.done}/{self.total} {self.unit}s{pct}, {shown_rate}, {timing}{extra}"
        self._guarded(lambda: print(text, file=self.stream, flush=True))
        self._last_line_time, self._last_line_done = now, self.done

    def write(self, text: str) -> None:
        """A line of its own (e.g. a run's result) that does not break the bar."""
        if self.mode == "off":
            return
        if self.mode == "bar":
            self._guarded(lambda: self._bar.write(text, file=self.stream))
        else:
            self._guarded(lambda: print(text, file=self.stream, flush=True))

    def close(self, postfix: str | None = None, stopped: bool = False) -> None:
        """The stage ended: the bar's last state, or the final line (``... done in 12 s``).
        ``stopped`` (an error or an interrupt ended it): the bar as it was, and no final line,
        since the command's own one-line message says what happened and what was kept."""
        if self._closed:
            return
        self._closed = True
        if self.mode == "bar":
            if postfix is not None:
                self._bar.set_postfix_str(postfix, refresh=False)
            self._guarded(self._bar.close)
        elif self.mode == "lines" and not stopped and self.total > 0:  # nothing to do, nothing said
            self._line(self._clock(), postfix, final="done in")


class ProgressDisplay:
    """The stages of one command's progress on ``stream`` (default stderr): tqdm bars on a
    terminal, plain periodic lines otherwise, nothing when ``quiet``."""

    def __init__(self, quiet: bool = False, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.stream = stream if stream is not None else sys.stderr
        if quiet or self.stream is None:  # None: the process has no stderr (started with it closed)
            self.mode = "off"
        else:
            isatty = getattr(self.stream, "isatty", None)
            self.mode = "bar" if isatty is not None and isatty() else "lines"
        self._clock = clock
        self.stage: Stage | None = None

    def start(self, name: str, total: int, unit: str = "row") -> Stage:
        """A new stage (the previous one, if still open, is closed)."""
        if self.stage is not None:
            self.stage.close()
        self.stage = Stage(name, total, unit, self.stream, self.mode, self._clock)
        return self.stage

    def close(self, stopped: bool = False) -> None:
        """Close the open stage (``stopped``: by an error or an interrupt)."""
        if self.stage is not None:
            self.stage.close(stopped=stopped)
            self.stage = None

    def callback(self, name: str, unit: str = "row") -> Callable[[int, int], None]:
        """An ``on_progress(done, total)`` for a library function that reports counts: the
        first call opens the stage ``name`` of ``total`` items of ``unit``, a later call with another
        total (or after another stage) opens it again; each call updates it to ``done``."""

        def on_progress(done: int, total: int) -> None:
            stage = self.stage
            if stage is None or stage.name != name or stage.total != int(total):
                stage = self.start(name, total, unit)
            stage.update(done)

        return on_progress

    def __enter__(self) -> ProgressDisplay:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close(stopped=exc_type is not None)


def add_quiet_flag(parser: Any, what: str = "progress") -> None:
    """``--quiet`` on a command's argparse parser, with the standard help text."""
    parser.add_argument("--quiet", action="store_true",
                        help=f"no {what} on stderr (by default a bar on a terminal, otherwise a line every "
                             f"{100 * LINE_FRACTION:g}%% of a stage or {LINE_SECONDS:g} s)")
