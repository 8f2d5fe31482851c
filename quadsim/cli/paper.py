"""``quadsim paper``: the flags, the progress lines and the closing line; the work is
:func:`quadsim.report.paper.reproduce`."""

from __future__ import annotations

import argparse
import os
import sys

from quadsim.cli.progress import ProgressDisplay

#: The names of reproduce()'s stages on the progress display.
STAGES = {"runs": "paper runs", "sweep": "paper sweep", "envelope": "paper envelope",
          "manoeuvre": "paper manoeuvre", "robustness": "paper robustness"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="paper_out", help="output directory (default paper_out/)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes (default 2)")
    parser.add_argument("--save-rrd", action="store_true", help="also save a rerun recording of every run")
    parser.add_argument("--model", help="MJCF file of the vehicle (default the Draganfly X-pro)")
    parser.add_argument("--rotor-direction", choices=("bidirectional", "unidirectional"),
                        help="fly every run (but the one-way inversion) with reversible motors or u >= 0 only "
                             "(default: as the model file's limits); recorded in summary.json and REPORT.md")
    parser.add_argument("--reference", metavar="KIND[:key=value,...]",
                        help="fly Section 5's runs and the sweep on this reference instead of the paper's climb "
                             "(as quadsim run --reference; the claims are evaluated on it, the envelope and the "
                             "manoeuvre section are not flown; default or climb: the paper's)")
    parser.add_argument("--plugin", action="append", metavar="FILE.py",
                        help="load a plugin file (a reference kind for --reference); repeatable")
    parser.add_argument("--robustness", action=argparse.BooleanOptionalAction, default=True,
                        help="score ftc, mm-l1 and mm-l1-motor on the quick robustness grid (on by default, "
                             "about a minute in all with warm kernels; --no-robustness skips it; docs/robustness.md)")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (by default a bar per stage on a terminal, otherwise a "
                             "line every 10%% of a stage or 30 s, and a line per paper run)")


def main(args: argparse.Namespace) -> int:
    from quadsim.report.paper import _m, reproduce

    def warn(text: str) -> None:
        print(f"quadsim paper: warning: {text}", file=sys.stderr)

    display = ProgressDisplay(quiet=args.quiet)

    def landed(key: str, summary: dict) -> None:
        if display.stage is not None:
            display.stage.write(f"  {key:26s} {'DIVERGED' if summary['diverged'] else 'ok':8s} "
                                f"max err after fault {_m(summary['max_position_error_after_fault'])} m")

    def progress(stage: str, done: int, total: int) -> None:
        name = STAGES.get(stage, stage)
        if display.stage is None or display.stage.name != name:
            display.start(name, total, unit="flight")
        display.stage.update(done)

    try:
        outcome = reproduce(args.out, workers=args.workers, save_rrd=args.save_rrd,
                            model=getattr(args, "model", None),
                            rotor_direction=getattr(args, "rotor_direction", None),
                            reference=getattr(args, "reference", None), plugins=tuple(getattr(args, "plugin", None) or ()),
                            on_run=landed, on_warning=warn,
                            on_progress=progress, robustness=getattr(args, "robustness", True))
    except BaseException:
        display.close(stopped=True)
        raise
    display.close()
    n_ok = sum(c["reproduced"] for c in outcome.claims)
    out = os.path.join(args.out, "REPORT.md")
    print(f"{n_ok}/{len(outcome.claims)} claims reproduced; report in {out} ({outcome.elapsed:.0f} s; "
          f"envelope {outcome.envelope_flights} flights, {outcome.envelope_wall_time:.0f} s"
          + (f"; manoeuvre {outcome.manoeuvre_flights} flights, {outcome.manoeuvre_wall_time:.0f} s"
             if outcome.manoeuvre_flights else "") + ")")
    return 0
