"""``quadsim compare``: the MuJoCo plant against the paper's analytic model on the same inputs.

The flags, the checks of their values and the text report; the comparison itself (what is
flown, what is reported) is :func:`quadsim.analysis.compare.compare`, which returns the dict that
``--json`` prints.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from quadsim.cli.app import print_json
from quadsim.cli.vehicle import print_warnings
from quadsim.errors import ConfigError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="FILE.png", help="plot the residuals vs time")
    parser.add_argument("--seed", type=int, default=0, help="seed of the input sequence (default 0)")
    parser.add_argument("--duration", type=float, default=5.0, help="flight time [s] (default 5)")
    parser.add_argument("--model", help="MJCF file of the vehicle (default the Draganfly X-pro)")
    parser.add_argument("--timestep", type=float, metavar="S", help="physics step [s] (default the model file's)")
    parser.add_argument("--integrator", choices=("rk4", "euler", "implicit", "implicitfast"),
                        help="MuJoCo integrator (default the model file's)")
    parser.add_argument("--plant", metavar="PRESET",
                        help="plant preset of the motor: paper (the ideal actuator) | realistic (default the "
                             "model file's own)")
    parser.add_argument("--motor-tau", type=float, metavar="S", dest="motor_tau",
                        help="motor time constant [s], spin-up and spin-down")
    parser.add_argument("--delay", type=float, metavar="S",
                        help="command transport delay [s] (whole physics steps)")
    parser.add_argument("--air", action="store_true",
                        help="also compare in air, per effect (body drag, rotor drag, wind); defaults: "
                             "density 1.204 kg/m^3, the X-pro's rotor drag, 3 m/s wind from the north")
    parser.add_argument("--light", action="store_true",
                        help="also compare the light plant (Euler, contacts off while airborne) with this one: "
                             "open loop on the same commands and closed loop under --controller (default mm-l1, the "
                             "paper's case (b) fault at 60 %% of --duration)")
    parser.add_argument("--density", type=float, metavar="RHO", help="air density [kg/m^3] of the air check")
    parser.add_argument("--rotor-drag", type=float, metavar="KD", dest="rotor_drag",
                        help="rotor-drag coefficient at hover speed [N per m/s] of the air check")
    parser.add_argument("--wind", metavar="VX,VY,VZ", help="steady wind of the air check [m/s, NED]")
    parser.add_argument("--reference", metavar="KIND[:key=value,...]",
                        help="also fly this reference closed loop on MuJoCo (--duration s) and replay its commands "
                             "open loop through the analytic model and the hover linearisation, per speed and tilt "
                             "(e.g. circle:radius=2,speed=2; docs/references.md)")
    parser.add_argument("--controller", default=None,
                        help="controller flying --reference (default lqr) and the --light closed loop (default mm-l1)")
    parser.add_argument("--horizon", type=float, metavar="S",
                        help="open-loop window of the --reference check [s] (default 0.5)")
    parser.add_argument("--window-step", type=float, metavar="S", dest="window_step",
                        help="a --reference window starts every S seconds (default 0.25)")
    parser.add_argument("--plugin", action="append", metavar="FILE.py",
                        help="load a plugin file first (a reference kind or a controller for --reference); repeatable")
    parser.add_argument("--bins", type=int, help="speed and tilt bins of the --reference check (default 4)")


def air_case(args: argparse.Namespace):
    """The air check the flags ask for (a :class:`quadsim.analysis.compare_air.AirCase`, or None:
    none); ConfigError (one line) on a bad value."""
    from quadsim.analysis.compare_air import AirCase
    from quadsim.plant import air

    given = [args.density, args.rotor_drag, args.wind]
    if not args.air and all(v is None for v in given):
        return None
    for flag, key, value in (("--density", "density", args.density),
                             ("--rotor-drag", "rotor_drag", args.rotor_drag)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{flag} must be a finite number >= 0, got {value}")
        if value is not None:
            air.check_limit(key, value, flag)
    if args.wind is not None:
        try:
            wind = tuple(float(v) for v in args.wind.split(","))
        except ValueError:
            raise ConfigError(f"--wind must be three numbers VX,VY,VZ [m/s, NED], got {args.wind!r}"
                              ) from None
        if len(wind) != 3 or not all(math.isfinite(v) and abs(v) <= 100.0 for v in wind):
            raise ConfigError(f"--wind must be three finite numbers VX,VY,VZ within +-100 m/s, "
                              f"got {args.wind!r}")
    else:
        wind = (-3.0, 0.0, 0.0) if args.air else (0.0, 0.0, 0.0)
    density = args.density if args.density is not None else (air.AIR_DENSITY if args.air else 0.0)
    rotor_drag = args.rotor_drag if args.rotor_drag is not None else (
        air.XPRO_ROTOR_DRAG if args.air else 0.0)
    if density == 0 and rotor_drag == 0:
        raise ConfigError("the air check needs --density or --rotor-drag > 0 (or --air)")
    return AirCase(density, rotor_drag, wind)


def format_text(r: dict[str, Any]) -> str:
    """The text report of a :func:`quadsim.analysis.compare.compare` result."""
    lin = r["linearisation"]
    ex = r["excitation"]
    lines = [
        f"model      {r['model']}",
        f"flight     {r['duration']:g} s, seed {r['seed']}, MuJoCo {r['integrator']} at "
        f"{1 / r['timestep']:g} Hz vs {r['analytic_integrator']}",
        f"excitation max tilt {math.degrees(ex['max_tilt']):.1f} deg, max rate {ex['max_rate']:.2f} rad/s, "
        f"max speed {ex['max_speed']:.2f} m/s, commands trim +-{ex['command_deviation_max']:.2f} {ex.get('command_unit', 'V^2')}",
        f"position   max difference {r['max_position_difference']:.3e} m",
        f"attitude   max difference {r['max_attitude_difference']:.3e} rad",
        f"velocity   max difference {r['max_velocity_difference']:.3e} m/s",
        f"rates      max difference {r['max_rate_difference']:.3e} rad/s",
    ]
    fd, rk4 = lin["transitionFD"], lin["rk4_step_logm"]
    lines.append(f"linearisation (relative to the largest entry): mjd_transitionFD A {fd['A']:.2e}, "
                 f"B {fd['B']:.2e}; RK4 step + logm A {rk4['A']:.2e}, B {rk4['B']:.2e}")
    lines += [f"left out  {item}" for item in r["left_out"]]
    m = r["motor"]
    lines.append(f"motor      {m.get('preset') or 'the file'}'s: tau_up {m['motor_tau_up']:g} s, tau_down "
                 f"{m['motor_tau_down']:g} s, delay {m['delay']:g} s ({m['delay_steps']} steps), rotor inertia "
                 f"{m['rotor_inertia']:g} kg m^2 at {m['rotor_speed_constant']:g} rad/s per V")
    wm = r["with_motor_model"]
    lines.append(f"with motor model (plant with the motor vs analytic model with the same motor): max position "
                 f"difference {wm['max_position_difference']:.3e} m, "
                 f"attitude {wm['max_attitude_difference']:.3e} rad")
    lines.append("design model residual (motorless analytic model vs the plant with each effect):")
    for name, e in r["residual_by_effect"].items():
        lines.append(f"  {name:14s} max position {e['max_position_difference']:.3e} m, attitude "
                     f"{e['max_attitude_difference']:.3e} rad, "
                     f"final position {e['final_position_difference']:.3e} m")
    if "air" in r:
        a = r["air"]
        lines.append(f"air        density {a['density']:g} kg/m^3 ({a.get('fluid_model', 'none')}), rotor drag "
                     f"{a['rotor_drag']:g} N/(m/s), wind {a['wind_ned']} m/s NED")
        for name, e in a["effects"].items():
            d, f = e["drag_terms"], e["drag_free"]
            lines.append(f"  {name:<11} max drag {e['max_drag_force']:.3f} N; with the drag terms: position "
                         f"{d['max_position_difference']:.3e} m, attitude {d['max_attitude_difference']:.3e} rad; "
                         f"drag-free: position {f['max_position_difference']:.3e} m, attitude "
                         f"{f['max_attitude_difference']:.3e} rad")
    if "light" in r:
        from quadsim.analysis.compare_light import light_lines

        lines += light_lines(r["light"])
    if "reference" in r:
        lines += reference_lines(r["reference"])
    if r["plant_unstable"]:
        lines.append("warning: MuJoCo raised an instability warning; the comparison is void")
    return "\n".join(lines) + "\n"


def reference_lines(a: dict[str, Any]) -> list[str]:
    """The text of the ``reference`` section (:func:`quadsim.analysis.compare_reference.fly`)."""
    def m(e, key):
        return "-" if e is None else f"{e[key]:.2e}"

    keys = ",".join(f"{k}={v}" for k, v in a["reference_params"].items())
    lines = [f"reference  {a['reference']}{':' + keys if keys else ''} flown by {a['controller']} for "
             f"{a['duration']:g} s{' (DIVERGED at %.3f s)' % a['diverged_at'] if a['diverged'] else ''}: max reference "
             f"speed {a['max_reference_speed']:.2f} m/s, max tilt {math.degrees(a['max_tilt']):.1f} deg, max tracking "
             f"error {a['max_tracking_error']:.3f} m",
             f"  {a['windows']} windows of {a['horizon']:g} s every {a['window_step']:g} s, the recorded commands open "
             "loop from the plant's state; position difference at the window's end [m]:",
             f"  {'all windows':22s} nonlinear max {m(a['nonlinear'], 'max_position_difference')}, "
             f"linearised max {m(a['linearised'], 'max_position_difference')}"]
    for title, rows, key, scale, unit in (("speed", a["by_speed"], "speed", 1.0, "m/s"),
                                          ("tilt", a["by_tilt"], "tilt", math.degrees(1.0), "deg")):
        for row in rows:
            span = f"{title} {row[key + '_min'] * scale:.2f}-{row[key + '_max'] * scale:.2f} {unit}"
            lines.append(f"  {span:22s} {row['windows']:3d} windows: nonlinear mean "
                         f"{m(row['nonlinear'], 'mean_position_difference')}, linearised mean "
                         f"{m(row['linearised'], 'mean_position_difference')}")
    return lines


def main(args: argparse.Namespace) -> int:
    from quadsim.outputs import command_outputs

    outputs = command_outputs(args)
    plot_path = outputs.claim(args.plot, ".png", "--plot")
    if getattr(args, "plugin", None):  # its reference kinds and controllers, before any name is checked
        from quadsim.plugins import load_plugins, resolve_paths

        load_plugins(resolve_paths(args.plugin, None))
    if args.seed < 0:
        raise ConfigError(f"--seed must be an integer >= 0, got {args.seed}")
    if not math.isfinite(args.duration) or args.duration <= 0:
        raise ConfigError(f"--duration must be a positive finite number of seconds, got {args.duration}")
    if args.timestep is not None and (not math.isfinite(args.timestep) or args.timestep <= 0):
        raise ConfigError(f"--timestep must be a positive number of seconds, got {args.timestep}")
    from quadsim.analysis.compare import compare, plot_residuals
    from quadsim.vehicle.model import load_vehicle

    for flag, value in (("--motor-tau", args.motor_tau), ("--delay", args.delay)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"{flag} must be a finite number of seconds, got {value}")
    if args.plant is not None:
        from quadsim.plant.settings import preset

        preset(args.plant)  # an unknown preset is refused before the model is loaded
        if args.plant == "light":
            # compare's --plant sets the motor only: with "light" the comparison would fly the RK4
            # plant under the light plant's name
            raise ConfigError("--plant light is the light plant's physics, which compare's --plant (the motor) "
                              "does not set: --light compares the light plant with the RK4 one")
    case = air_case(args)
    along = {k: getattr(args, k) for k in ("controller", "horizon", "window_step", "bins")
             if getattr(args, k) is not None}
    if along and args.reference is None and not (args.light and set(along) == {"controller"}):
        flag = "--" + next(iter(along)).replace("_", "-")
        raise ConfigError(f"{flag} needs --reference (it sets the check along a reference)")
    if args.bins is not None and args.bins < 1:
        raise ConfigError(f"--bins must be an integer >= 1, got {args.bins}")
    if args.controller is not None:
        from quadsim import controllers

        if args.controller not in controllers.registered():
            raise ConfigError(f"unknown controller {args.controller!r}; choose one of "
                              f"{', '.join(controllers.registered())}")
    vehicle = load_vehicle(args.model)
    print_warnings("compare", vehicle.warnings)
    reference = None
    if args.reference is not None:  # checked (kind, keys, reachable) before anything flies
        from quadsim.analysis import compare_reference

        reference = compare_reference.prepare(
            vehicle, args.reference, along.get("controller", compare_reference.CONTROLLER), args.duration,
            plant=args.plant, plant_params={"motor_tau": args.motor_tau, "delay": args.delay},
            horizon=along.get("horizon", compare_reference.HORIZON), step=along.get("window_step",
                                                                                    compare_reference.STEP))
    result = compare(vehicle, seed=args.seed, duration=args.duration, keep_series=plot_path is not None,
                     timestep=args.timestep, integrator=args.integrator, plant=args.plant,
                     plant_params={"motor_tau": args.motor_tau, "delay": args.delay}, air=case,
                     light=args.light, light_controller=args.controller)
    if reference is not None:
        result["reference"] = compare_reference.fly(
            reference, along.get("horizon", compare_reference.HORIZON),
            along.get("window_step", compare_reference.STEP), along.get("bins", compare_reference.BINS))
    with outputs:
        if plot_path is not None:
            plot_residuals(result, plot_path, outputs=outputs)
        outputs.publish()
        result.pop("series", None)
        if args.json:
            print_json(result)
        else:
            sys.stdout.write(format_text(result))
    return 0
