"""``quadsim run``: fly one scenario on the MuJoCo plant and report what happened.

Flags and scenario-TOML keys are the same settings; a flag overrides the file. Exit 0 for any
flight, diverged or not (a lost vehicle is a result); exit 2 for bad input.
"""

from __future__ import annotations

import argparse
import math
import sys

from quadsim.cli.app import print_json
from quadsim.errors import ConfigError
from quadsim.scenario import Scenario, fault_warnings, load_scenario


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags shared by commands that fly a scenario, one per flagged Scenario field
    (:func:`quadsim.scenario.flag_fields`: name, type, help with units; all default to the
    scenario's value), plus --fault, --plugin and the plant shortcuts --motor-tau and --delay."""
    from quadsim.scenario import flag_fields

    parser.add_argument("--fault", action="append", metavar="SPEC",
                        help="KIND[:key=value,...]@START[-END], repeatable; e.g. invert:rotor=1,factor=0.5@13")
    for f in flag_fields():
        kind = _flag_type(f)
        default = "" if f.default in (None, "") else f" (default {f.default})"
        parser.add_argument("--" + f.name.replace("_", "-"), dest=f.name, type=kind, choices=f.metadata["choices"],
                            metavar=f.metadata["metavar"], help=f.metadata["help"] + default)
    parser.add_argument("--reference", metavar="KIND[:key=value,...]",
                        help="what to track: climb (default, the paper's), hover, circle, lissajous, waypoints, csv or a "
                             "plugin's, e.g. circle:radius=2,speed=1 (replaces a file's [reference]; docs/references.md)")
    parser.add_argument("--motor-tau", type=float, metavar="S", dest="motor_tau",
                        help="motor time constant [s], spin-up and spin-down ([plant] motor_tau)")
    parser.add_argument("--delay", type=float, metavar="S",
                        help="command transport delay [s], whole physics steps, at most 10 ([plant] delay)")
    parser.add_argument("--plugin", action="append", metavar="FILE.py",
                        help="load a plugin file (controllers, fault kinds) first; repeatable")


def _flag_type(f):
    """The argparse type of a Scenario field, from its annotation (``float | None`` -> float)."""
    text = str(f.type)
    for name, kind in (("float", float), ("int", int)):
        if text.split("|")[0].strip() == name:
            return kind
    return str


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario file (if any) with the flags applied on top; ``--plugin`` files are loaded
    first and added to the scenario's ``plugins``."""
    from dataclasses import replace

    from quadsim.plugins import load_plugins, resolve_paths
    from quadsim.scenario import flag_fields

    flag_plugins = resolve_paths(getattr(args, "plugin", None) or (), None)
    load_plugins(flag_plugins)
    overrides = {}
    for f in flag_fields():
        value = getattr(args, f.name, None)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"--{f.name.replace('_', '-')} must be a finite number, got {value}")
        overrides[f.name] = value
    controller_keys: tuple = ()
    if isinstance(overrides.get("controller"), str) and ":" in overrides["controller"]:
        # --controller NAME:key=value,... : the controller's options, as a [controller] table's
        # keys (values are TOML values), each replacing the file's key of that name.
        from quadsim.references import parse_reference

        overrides["controller"], controller_keys = parse_reference(overrides["controller"], "controller")
    if getattr(args, "reference", None) is not None:
        from quadsim.references import parse_reference

        overrides["reference"], overrides["reference_params"] = parse_reference(args.reference)
    # The flags go into the file's settings before they are checked: a flag may complete a file.
    base = load_scenario(args.scenario, overrides) if getattr(args, "scenario", None) else Scenario()
    if controller_keys:
        base = base.with_overrides(controller_params=tuple(sorted({**dict(base.controller_params),
                                                                   **dict(controller_keys)}.items())))
    if flag_plugins:
        base = base.with_overrides(plugins=tuple(dict.fromkeys(base.plugins + flag_plugins)))
    plant = {k: getattr(args, k, None) for k in ("motor_tau", "delay")}
    for key, value in plant.items():
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"--{key.replace('_', '-')} must be a finite number, got {value}")
    sc = base.with_overrides(faults=tuple(args.fault) if getattr(args, "fault", None) else None, **overrides)
    if any(v is not None for v in plant.values()):
        params = dict(sc.plant_params)
        params.update({k: v for k, v in plant.items() if v is not None})
        sc = replace(sc, plant_params=tuple(sorted(params.items())))
    from quadsim import controllers

    if sc.controller not in controllers.registered():
        raise ConfigError(f"unknown controller {sc.controller!r}; choose one of {', '.join(controllers.registered())}")
    sc.parsed_faults()
    return sc


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", help="scenario TOML file (optional)")
    add_scenario_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    parser.add_argument("--save", metavar="FILE.rrd", help="save a rerun recording of the flight")
    parser.add_argument("--connect", nargs="?", const="", metavar="ADDR",
                        help="stream live to a running rerun viewer (default address if none given)")
    parser.add_argument("--spawn", action="store_true", help="start a rerun viewer and stream to it")
    parser.add_argument("--live-rate", type=float, default=30.0, metavar="HZ",
                        help="frames per simulated second sent to a live viewer (default 30)")
    parser.add_argument("--plot", metavar="FILE.png", help="plot position, attitude, commands, estimates")
    parser.add_argument("--export", metavar="FILE.csv|FILE.parquet",
                        help="write the per-step table (t, states, reference, commands, thrusts, "
                             "active model)")


def main(args: argparse.Namespace) -> int:
    from quadsim.report.export import SUFFIXES, check_path, export_table
    from quadsim.analysis.metrics import flight_summary
    from quadsim.outputs import command_outputs
    from quadsim.loop.rollout import Rollout

    scenario = scenario_from_args(args)
    if not (math.isfinite(args.live_rate) and args.live_rate > 0):
        raise ConfigError(f"--live-rate must be a finite number of frames per simulated second > 0, got {args.live_rate}")
    outputs = command_outputs(args)  # every output checked before flying; published together at the end
    save = outputs.claim(args.save, ".rrd", "--save")
    plot = outputs.claim(args.plot, ".png", "--plot")
    export = outputs.claim(args.export, SUFFIXES, "--export")
    if export is not None:
        check_path(export)  # .parquet needs pyarrow: known before flying
    rollout = Rollout(scenario)
    report_setup("run", rollout)
    streamer = None
    if args.connect is not None or args.spawn:
        from quadsim.viz.log import LiveStreamer

        streamer = LiveStreamer(rollout.vehicle, connect=args.connect or None, spawn=args.spawn,
                                rate_hz=args.live_rate, rollout=rollout)
    try:
        result = rollout.run(on_step=streamer)
    finally:
        if streamer is not None:
            streamer.close()
    summary = flight_summary(rollout, result)
    wind = result.wind_ned  # as the flight recorded it, gusts included
    with outputs:  # an error or Ctrl-C before publish() leaves none of the files
        if save is not None:
            from quadsim.viz.log import save_rrd

            save_rrd(result, rollout.vehicle, save, wind, outputs=outputs)
        if export is not None:
            export_table(result, export, wind, outputs=outputs)
        if plot is not None:
            from quadsim.report.plotting import plot_rollout

            plot_rollout(result, plot, outputs=outputs)
        outputs.publish()
        if args.json:
            print_json(summary)
        else:
            sys.stdout.write(format_summary(summary))
    return 0


def report_setup(command: str, rollout) -> None:
    """What a command says on stderr before flying (one line each): the vehicle's warnings, the
    rate plan's note, and the design's warnings at the rate it is flown."""
    from quadsim.cli.vehicle import print_warnings

    print_warnings(command, rollout.vehicle.warnings)
    print_warnings(command, fault_warnings(rollout.scenario))
    if rollout.rates.note:
        print_warnings(command, [rollout.rates.note], kind="note")
    print_warnings(command, rollout.design_warnings)
    print_warnings(command, plant_notes(rollout), kind="note")


def plant_notes(rollout) -> list[str]:
    """Notes of a per-vehicle plant preset for the vehicle flown (a delay rounded to whole
    physics steps, :func:`quadsim.vehicle.motor_estimate.resolve_preset`)."""
    from quadsim.vehicle.motor_estimate import VEHICLE_PRESETS, resolve_preset

    name = rollout.scenario.plant
    if name not in VEHICLE_PRESETS:
        return []
    return resolve_preset(rollout.vehicle, name, rollout.rates.timestep).notes


def format_summary(s: dict) -> str:
    """Human-readable lines for a run summary."""

    def m(v: float | None) -> str:
        return "-" if v is None else f"{v:.4g}"

    lines = [
        f"controller {s['controller']}, faults {', '.join(s['faults']) or 'none'}, "
        f"{s['duration']:g} s, {s['rotor_direction']} rotors",
        ("DIVERGED at {:.3f} s ({})".format(s["diverged_at"], s["diverged_reason"]) if s["diverged"]
         else "flight completed"),
        f"max position error after fault {m(s['max_position_error_after_fault'])} m, "
        f"final error {m(s['final_position_error'])} m, rms {m(s['rms_position_error'])} m, "
        f"max altitude loss {m(s['max_altitude_loss'])} m",
        f"hover feasible at the end: {s['hover_feasible']} (margin {m(s['hover_margin'])} {s.get('command_unit', 'V^2')})",
    ]
    lines += [f"design warning: {w}" for w in s.get("design_warnings", [])]
    rule = s.get("switching")
    if rule:
        lines.append(f"switching: dwell {rule['dwell']:g} s, hysteresis {rule['hysteresis']:g}, settle "
                     f"{'on' if rule['settle'] is True else 'off'}, floor {rule['floor']:g}, warmup {rule['warmup']:g} s")
    if s["active_model"]:
        lines.append("active model: " + ", ".join(f"{i} from {t:.3f} s" for t, i in s["active_model"]))
    return "\n".join(lines) + "\n"
