"""The ``quadsim`` command line.

Each subcommand lives in its own module exposing ``configure(parser)`` (add its arguments)
and ``main(args) -> int`` (run it, return the exit status). A command that writes files claims
and publishes them with ``args.outputs`` (:class:`quadsim.outputs.Outputs`). User errors raise
:class:`~quadsim.errors.QuadsimError` and become one line on stderr with exit status 2 (a
plugin's failure, :class:`quadsim.loop.usercode.UserCodeError`, adds the frames of the user's
own files after the line); a diverged flight is a result (exit 0). Heavy imports (rerun, matplotlib, dask) happen inside
the commands that need them.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from quadsim.errors import QuadsimError, one_line

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("quadsim.cli.run", "fly one scenario on the MuJoCo plant"),
    "paper": ("quadsim.report.paper", "reproduce Section 5 of the paper: figures, summary.json, REPORT.md"),
    "compare": ("quadsim.analysis.compare", "analytic model vs MuJoCo plant on the same inputs"),
    "design-check": ("quadsim.analysis.design_check", "A_m poles, Lyapunov P and the L1-norm condition (18)"),
    "campaign": ("quadsim.cli.campaign", "sweep controllers x faults headless into SQLite"),
    "replay": ("quadsim.viz.replay", "open or summarise a saved rerun recording (.rrd)"),
    "bench": ("quadsim.analysis.bench", "speed figures as ratios to a bare plant step"),
    "vehicle": ("quadsim.cli.vehicle", "what quadsim reads from a model, and what it refuses or warns about"),
}


def print_json(obj: Any) -> None:
    """One JSON object on one line of stdout (the --json contract of every command)."""
    json.dump(obj, sys.stdout)
    sys.stdout.write("\n")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported to add its arguments, so one
    command's imports (rerun, dask, ...) never slow down or break another."""
    parser = _Parser(prog="quadsim", description="quadsim: a MuJoCo flight testbed for fault-tolerant quadrotor control")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == command:
            importlib.import_module(module).configure(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit status (130 after a Ctrl-C, with one line on stderr). Without
    ``argv`` this is the program itself (the ``quadsim`` entry point): once the command has
    finished, a late Ctrl-C is ignored, so it cannot interrupt the interpreter's exit (which
    would end the process by SIGINT instead of with the command's status); and a Ctrl-C that a
    library's C callback could not raise (llvmlite's, while numba compiles) still counts."""
    program = argv is None and threading.current_thread() is threading.main_thread()
    lost = _LostInterrupts(sys.unraisablehook) if program else None
    if lost is not None:
        sys.unraisablehook = lost
    command = "quadsim"
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        first = next((a for a in argv if not a.startswith("-")), None)
        command = f"quadsim {first}" if first in COMMANDS else "quadsim"
        status = _main(argv, program)
    except (KeyboardInterrupt, Exception) as exc:  # outside the command, or turned into an error
        if not isinstance(exc, KeyboardInterrupt) and not (lost is not None and lost.seen):
            raise
        if program:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"{command}: interrupted", file=sys.stderr)
        status = 130
    finally:
        if program:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    if status == 130:
        # CPython (3.11-3.13) marks a KeyboardInterrupt that left a string exec() as unhandled
        # even when it is caught (dataclasses build methods that way, so a Ctrl-C during an
        # import often does), and under `python -m` then ends the process by SIGINT instead of
        # exiting 130. Each string exec() clears that mark when it starts.
        exec("pass", {})
        if lost is not None:
            lost.quiet = True
    return status


class _LostInterrupts:
    """``sys.unraisablehook`` of the program: notes a KeyboardInterrupt raised where Python
    cannot propagate it (a C callback, a ``__del__``) instead of printing it, and after an
    interrupt stays quiet, since objects the Ctrl-C left half-built complain when collected."""

    def __init__(self, fallback) -> None:
        self.fallback = fallback
        self.seen = False
        self.quiet = False

    def __call__(self, unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            self.seen = True
        elif not self.quiet:
            self.fallback(unraisable)


def _main(argv: list[str], program: bool) -> int:
    if "numba" not in sys.modules:  # a read-only install still gets a cache for the kernels
        from quadsim.loop.numba_cache import ensure_cache_dir

        ensure_cache_dir()
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    try:
        for arg in argv:  # a shell cannot pass one; an in-process caller can, and os calls raise ValueError
            if "\0" in arg:
                parser.error(f"argument {arg!r} contains a NUL character")
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, one line already printed)
        return int(exc.code or 0)
    from quadsim.outputs import Outputs

    args.outputs = Outputs(ignore_late_interrupts=program)  # the command's output files
    try:
        from quadsim.plugins import load_entry_points

        load_entry_points()
        return int(importlib.import_module(args._module).main(args) or 0)
    except QuadsimError as exc:
        print(f"quadsim {args.command}: error: {one_line(exc)}", file=sys.stderr)
        # A plugin's failure (quadsim.loop.usercode.UserCodeError): the frames of the user's own
        # files follow the line, theirs to debug; quadsim's internals are not shown.
        frames = getattr(exc, "frames", "")
        if isinstance(frames, str) and frames:
            sys.stderr.write(frames)
        return 2
    except OSError as exc:  # the machine refused (disk full, permissions): one line, not a traceback
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"quadsim {args.command}: error: {exc.strerror or one_line(exc) or type(exc).__name__}{where}",
              file=sys.stderr)
        return 2
    except MemoryError:
        print(f"quadsim {args.command}: error: out of memory", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"quadsim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
