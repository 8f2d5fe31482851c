"""``quadsim replay FILE.rrd [--summary] [--export FILE.csv|FILE.parquet]``: open a saved flight in the
rerun viewer, say what it holds, or write its per-step table (both, given both flags).

The flags and what is printed; reading the recording, its summary and its table are
:mod:`quadsim.viz.replay` (:func:`~quadsim.viz.replay.read_recording`,
:func:`~quadsim.viz.replay.format_summary`, :func:`~quadsim.viz.replay.recording_table`).
rerun is imported only when the command runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from quadsim.errors import RecordingError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.rrd", help="a recording saved by `quadsim run --save`")
    parser.add_argument("--summary", action="store_true",
                        help="print what the recording holds instead of opening the viewer (with --export: "
                             "as well as writing the table)")
    parser.add_argument("--export", metavar="FILE.csv|FILE.parquet",
                        help="write the flight's per-step table (as `quadsim run --export`) instead of "
                             "opening the viewer")


def main(args: argparse.Namespace) -> int:
    from quadsim.viz import replay
    from quadsim.viz.log import display_available

    path = Path(args.file)
    if args.export is not None:
        from quadsim.report.export import SUFFIXES, check_path, write_table
        from quadsim.outputs import command_outputs

        if Path(args.export).resolve() == path.resolve():
            raise RecordingError(f"--export {args.export} would overwrite the recording it reads")
        outputs = command_outputs(args)
        out = check_path(outputs.claim(args.export, SUFFIXES, "--export"))
        info = replay.read_recording(path)
        cols = replay.recording_table(info)
        with outputs:
            write_table(cols, out, outputs=outputs)
            outputs.publish()
            if args.summary:
                print(replay.format_summary(info))
            print(f"wrote {len(cols['t'])} rows x {len(cols)} columns to {out}")
            if replay.missing_wind(info):
                print("note: the flight had wind but the recording holds no per-step wind (gusts saved "
                      "without it): the table has no wind_x wind_y wind_z columns")
        return 0
    if args.summary or not display_available():
        info = replay.read_recording(path)
        if not args.summary:
            print("no display: printing what the recording holds "
                  "(open it with `rerun FILE` where there is a display)")
        print(replay.format_summary(info))
        return 0
    replay.check_recording(path)  # a bad file is an error here, not in a viewer window
    return replay.open_viewer(path)
