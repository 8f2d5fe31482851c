"""``quadsim campaign``'s command line: checks every option, then runs or summarises."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from quadsim.batch import CAMPAIGN_BATCH, check_batch
from quadsim.campaign.db import ResultsDB, check_database
from quadsim.campaign.executors import _Executor, check_workers, run_campaign
from quadsim.campaign.spec import load_campaign
from quadsim.campaign.summary import format_summary, plot_heatmap, summary_table
from quadsim.campaign.worker import RECORD_CHOICES
from quadsim.cli.progress import ProgressDisplay
from quadsim.errors import ConfigError
from quadsim.interrupts import exit_status
from quadsim.interrupts import message as interrupt_message
from quadsim.outputs import NO_OVERWRITE, check_writable_file, command_outputs, new_file, output_dir


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", nargs="?", metavar="SPEC.toml", help="campaign spec (see quadsim.campaign)")
    parser.add_argument("--out", metavar="RESULTS.sqlite", help="results database (created, or resumed)")
    parser.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    parser.add_argument("--batch", type=int, metavar="N",
                        help="fly up to N rollouts of one model and controller together in a worker "
                             "(quadsim.batch; the same rows as flown alone); default: the spec's 'batch', "
                             "else 1 (measured fastest on 2 cores, docs/speed.md)")
    parser.add_argument("--executor", metavar="ADDR", help="Dask scheduler address, e.g. tcp://host:8786")
    parser.add_argument("--plugin", action="append", metavar="FILE.py",
                        help="load a plugin file first, here and in every worker (repeatable)")
    parser.add_argument("--reference", metavar="KIND[:key=value,...]",
                        help="what every row tracks, as quadsim run --reference (replaces the spec's [reference]; "
                             "docs/campaigns.md)")
    parser.add_argument("--export", metavar="FILE.csv", help="write every row of the database as CSV")
    parser.add_argument("--summary", metavar="RESULTS.sqlite",
                        help="only summarise an existing database (no spec, no rollouts)")
    parser.add_argument("--heatmap", metavar="FILE.png", help="recovery heatmap per template x controller")
    parser.add_argument("--heatmap-axes", metavar="X,Y", help="the two axes of each heatmap panel")
    parser.add_argument("--save-rrd", metavar="DIR",
                        help="save a rerun recording of each rollout flown, as DIR/KEY.rrd (KEY: its row's "
                             "key); DIR is created if missing")
    parser.add_argument("--save-rrd-for", choices=RECORD_CHOICES, default=None,
                        help="which rollouts --save-rrd records (default all)")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (by default a bar on a terminal, otherwise a line every "
                             "10%% of the rows or 30 s)")
    parser.add_argument("--allow-other-tables", action="store_true",
                        help="accept an --out database that holds other applications' tables (the "
                             "campaign adds its table 'rollouts' beside them)")


def _record_dir(path: str) -> Path:
    """The --save-rrd directory, checked before anything is flown or written (created later)."""
    return output_dir(path, "--save-rrd")


def _check_recordings(record_dir: Path, given: str, keys: list[str]) -> None:
    """Before flying: no recording the campaign will write (``KEY.rrd`` of each configuration
    still to fly) exists already in the --save-rrd directory."""
    taken = [k for k in keys if (record_dir / f"{k}.rrd").exists() or (record_dir / f"{k}.rrd").is_symlink()]
    if taken:
        more = f" (and {len(taken) - 1} more)" if len(taken) > 1 else ""
        raise ConfigError(f"--save-rrd {given}: {taken[0]}.rrd{more} exists; {NO_OVERWRITE}")


def _heatmap_pair(text: str | None) -> tuple[str, str] | None:
    if text is None:
        return None
    pair = tuple(a.strip() for a in text.split(","))
    if len(pair) != 2 or not all(pair):
        raise ConfigError(f"--heatmap-axes takes two axis names X,Y, got {text!r}")
    if pair[0] == pair[1]:
        raise ConfigError(f"--heatmap-axes names axis {pair[0]!r} twice")
    return pair  # type: ignore[return-value]


def _check_pair(pair: tuple[str, str] | None, axes: list[str], where: str) -> None:
    """Each heatmap axis must be an axis of the campaign (a panel whose template lacks one of
    them falls back to its own two axes)."""
    if pair is None:
        return
    for a in pair:
        if a not in axes:
            known = ", ".join(axes) or "none"
            raise ConfigError(f"--heatmap-axes: {where} has no axis {a!r} (axes: {known})")


def _axes_of(axis_dicts) -> list[str]:
    return list(dict.fromkeys(name for axes in axis_dicts for name in axes))


def main(args: argparse.Namespace) -> int:
    outputs = command_outputs(args)  # checked before any work; published together after the summary
    export = outputs.claim(args.export, ".csv", "--export")
    heatmap = outputs.claim(args.heatmap, ".png", "--heatmap")
    pair = _heatmap_pair(args.heatmap_axes)
    record_dir = None
    if args.save_rrd is not None:
        if args.summary is not None:
            raise ConfigError("--save-rrd records rollouts as they fly; --summary flies none")
        record_dir = _record_dir(args.save_rrd)
        try:
            import quadsim.viz.log  # noqa: F401 - the workers need it; fail before flying
        except ImportError as exc:
            raise ConfigError(f"--save-rrd needs rerun-sdk, which does not import: {exc}") from None
    elif args.save_rrd_for is not None:
        raise ConfigError("--save-rrd-for needs --save-rrd DIR")
    if args.reference is not None and args.summary is not None:
        raise ConfigError("--reference sets what the rows fly; --summary flies none")
    report = None
    if args.summary is not None:
        if args.spec is not None or args.out is not None:
            raise ConfigError("--summary reads an existing database; give it without SPEC.toml and --out")
        if args.allow_other_tables:
            raise ConfigError("--allow-other-tables is for --out (--summary only reads)")
        if args.batch is not None:
            raise ConfigError("--batch is for flying (--summary flies none)")
        db = ResultsDB(args.summary, create=False)
        try:
            _check_pair(pair, _axes_of(r["axes"] or {} for r in db.rows()), args.summary)
        except BaseException:
            db.close()
            raise
    else:
        if args.spec is None or args.out is None:
            raise ConfigError("give SPEC.toml --out RESULTS.sqlite (or --summary RESULTS.sqlite)")
        if args.workers is not None:
            check_workers(args.workers)
        if args.batch is not None:
            check_batch(args.batch, "--batch")
        if args.workers is not None and args.executor is not None:
            raise ConfigError("--workers is for the local pool; a Dask cluster has its own workers")
        if args.executor is not None and (not args.executor.strip() or any(c.isspace() for c in args.executor)):
            # Dask reads an empty address as "start a local cluster here", which is not what was asked
            raise ConfigError(f"--executor must be a Dask scheduler address such as tcp://host:8786, "
                              f"got {args.executor!r}")
        check_writable_file(Path(args.out), f"--out {args.out}")  # may exist: a campaign resumes
        if outputs.claimed_by(Path(args.out)) is not None:
            raise ConfigError(f"--out {args.out} and {outputs.claimed_by(Path(args.out))} name the same file")
        if args.executor is None:  # the workers' server imports quadsim while the spec is checked
            from quadsim.campaign.executors import start_forkserver

            start_forkserver()
        spec = load_campaign(args.spec, plugins=args.plugin or (), reference=args.reference)  # everything is validated before the database or a pool exists
        _check_pair(pair, _axes_of(c.axes for c in spec.configurations), args.spec)
        done = check_database(args.out, args.allow_other_tables)  # a file that is not a campaign's is refused
        if record_dir is not None:
            to_fly = [c.key for c in spec.configurations if c.key not in done]
            _check_recordings(record_dir, args.save_rrd, to_fly)
        when = args.save_rrd_for or "all"
        record = None if record_dir is None else {"dir": str(record_dir.resolve()), "when": when}
        db = None
        # Ctrl-C, SIGTERM and SIGHUP (quadsim.interrupts) stop the campaign: rows flown so far are
        # kept, the workers end.
        try:
            pool = _Executor(args.workers, args.executor)
            with pool as (executor, in_flight, where):
                # Made once the executor is up: a cluster that cannot be reached leaves nothing behind.
                # Locked before anything is written: a second campaign on this file is refused.
                db = ResultsDB(args.out, allow_other_tables=args.allow_other_tables, lock=True)
                if record_dir is not None:
                    record_dir.mkdir(exist_ok=True)
                done = db.keys()
                display = ProgressDisplay(quiet=args.quiet)
                stage = display.start("campaign", sum(1 for c in spec.configurations if c.key not in done))

                def row_done(r) -> None:
                    stage.update(r.ran, f"diverged {r.diverged}, errors {r.error}")

                try:
                    batch = args.batch or spec.batch or CAMPAIGN_BATCH
                    report = run_campaign(spec, db, executor, in_flight, row_done, record, restart=pool.restart,
                                          batch=batch)
                except BaseException:
                    display.close(stopped=True)
                    raise
                display.close()
        except KeyboardInterrupt as exc:
            keys = {c.key for c in spec.configurations}
            saved = len(db.keys() & keys) if db is not None else 0
            if db is not None:
                db.close()
            print(f"quadsim campaign: {interrupt_message(exc)}; {saved} of {len(keys)} rollouts are saved in "
                  f"{args.out}; rerun the same command to resume", file=sys.stderr)
            return exit_status(exc)
        except BaseException:
            if db is not None:
                db.close()
            raise
        print(f"campaign {args.spec}: {report.total} configurations ({spec.grid_size} in the grid), "
              f"{report.skipped} already in {args.out}; ran {report.ran} ({report.ok} ok, {report.diverged} "
              f"diverged, {report.error} error) in {report.elapsed:.1f} s on {where}")
        if record is not None:
            which = "" if when == "all" else " (not recovered)"
            print(f"saved {report.recorded} rerun recordings{which} in {record_dir} as KEY.rrd "
                  "(open one with `quadsim replay`)")
    with db, outputs:
        rows = db.rows()
        if export is not None:
            count = db.export_csv(export, outputs=outputs)
        if heatmap is not None and rows:
            with new_file(heatmap, outputs) as tmp:
                plot_heatmap(rows, tmp, axes=pair)
        outputs.publish()
        if rows:
            print(format_summary(summary_table(rows)), end="")
        else:
            print(f"{db.path}: no rollouts recorded yet")
        if export is not None:
            print(f"exported {count} rows to {export}")
        if heatmap is not None and rows:
            print(f"heatmap written to {heatmap}")
    status = 0
    if report is not None and report.recording_failures:
        print(f"quadsim campaign: {len(report.recording_failures)} recordings not written "
              f"({report.recording_failures[0]}); their rows are in the database", file=sys.stderr)
        status = 1
    if report is not None and report.not_run:
        print(f"quadsim campaign: {report.not_run} rollouts not run ({report.failures[0]}); "
              "rerun the same command to resume", file=sys.stderr)
        status = 1
    return status
