"""``quadsim design-check``: A_m's poles, the Lyapunov solution P and the L1-norm condition (18),
per controller and, for multiple-model controllers, per model.

Every registered controller is checked, a user's (``--plugin FILE.py``) included: the analytic
design it is built on (A_m = A + B K_l) for all, and what the controller itself reports through
:meth:`quadsim.controllers.base.Controller.design_checks` (the adaptive family: P and condition (18)
per model). Each also gets its loop margins at the plant input (:mod:`quadsim.analysis.margins`: the loop
broken at each rotor on the hover linearisation of the loop the controller describes,
:meth:`~quadsim.controllers.base.Controller.linear_loop`; for L1 the reference system's; ``loop: null``
with the reason for a controller that describes none), and the largest first-order motor time
constant the linear loop tolerates, ``motor_tau_max_s``.

All models of Section 5 share A_m, B and K (degraded models only pre-invert a rotor's
command), so their checks coincide; they are still listed one by one so a user's model set
with different designs is checked the same way.

The design is made for the control period it would be flown at (the rate policy of
:mod:`quadsim.loop.rates`: the model file's timestep unless ``--timestep``), and each controller's
``discrete_loop`` says whether its sampled loops, linearised at the flight's hover points, are
stable at that period (:func:`quadsim.loop.rates.loop_stability`: the design's baseline, and the
loops of :meth:`~quadsim.controllers.base.Controller.sampled_loops`).
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--controller", action="append", metavar="NAME",
                        help="check only this controller (repeatable; default every registered one)")
    parser.add_argument("--plugin", action="append", metavar="FILE.py", help="load a plugin file first (repeatable)")
    parser.add_argument("--model", help="MJCF file of the vehicle (default the Draganfly X-pro)")
    parser.add_argument("--control-rate", type=float, default=1000.0, help="controller rate [Hz]")
    parser.add_argument("--timestep", type=float, metavar="S", help="physics step [s] (default the model file's)")
    parser.add_argument("--climb", type=float, default=1.0, help="climb of the flight [m], for the hover points (default 1)")


#: What scales with the control period in the designs (quadsim.controllers.design's docstring).
DISCRETISATION = ("with dt: Phi = exp(A_m dt), Gamma_d (predictor ZOH), the L1 filter decay exp(-K omega dt), "
                  "the switching decay exp(-c3 dt), the Euler adaptation step dt Gamma with Gamma scaled by "
                  "min(1, 1 ms / dt); fixed: K, the bounds, K_l")


def check_all(model_path: str | None = None, control_rate: float = 1000.0,
              names: list[str] | None = None, timestep: float | None = None, climb: float = 1.0) -> dict:
    """The report of every controller in ``names`` (default: every registered one)."""
    import math

    from quadsim import controllers
    from quadsim.controllers.checks import design_report
    from quadsim.vehicle.analytic import AnalyticModel
    from quadsim.errors import ConfigError, QuadsimError, one_line
    from quadsim.analysis.margins import margins_of
    from quadsim.plant.physics import Plant
    from quadsim.loop.rates import hover_points, loop_stability, make_controller, plan_rates
    from quadsim.vehicle.model import load_vehicle

    if not (math.isfinite(control_rate) and control_rate > 0):
        raise ConfigError(f"--control-rate must be a finite number > 0 Hz, got {control_rate}")
    for name in names or ():
        if name not in controllers.registered():
            raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(controllers.registered())}")
    vehicle = load_vehicle(model_path)
    rates = plan_rates(vehicle.model.opt.timestep, control_rate, timestep)
    points = hover_points(Plant(vehicle, timestep=timestep).reset(), climb)
    design = controllers.make_design(AnalyticModel(vehicle.params), rates.control_period)
    full = design_report(design)
    base = {k: full[k] for k in ("a_m_poles", "a_m_hurwitz")}
    out: dict = {"control_rate": rates.control_rate, "requested_control_rate": control_rate,
                 "timestep": rates.timestep, "rate_note": rates.note, "discretisation": DISCRETISATION,
                 "vehicle_warnings": list(vehicle.warnings), "controllers": {}}
    for name in names or controllers.registered():
        try:
            ctrl = make_controller(name, design, {})
            extra = ctrl.design_checks()
            margins = margins_of(ctrl, name)  # what the controller says its linear loop is
            discrete = loop_stability(ctrl, design, points)
        except QuadsimError:
            raise
        except Exception as exc:  # noqa: BLE001 - a user's controller: one line, not a traceback
            raise ConfigError(f"controller {name!r} failed its design check: {type(exc).__name__}: "
                              f"{one_line(exc)}") from None
        out["controllers"][name] = {**base, **extra, "margins": margins, "discrete_loop": discrete}
    return out


def main(args: argparse.Namespace) -> int:
    from quadsim.cli.app import print_json
    from quadsim.errors import ConfigError

    if not (args.control_rate > 0 and args.control_rate < float("inf")):  # nan fails too
        raise ConfigError(f"--control-rate must be a positive finite number of Hz, got {args.control_rate}")
    from quadsim.plugins import load_plugins
    from quadsim.cli.vehicle import print_warnings

    load_plugins(args.plugin or ())
    result = check_all(args.model, args.control_rate, args.controller, args.timestep, args.climb)
    print_warnings("design-check", result["vehicle_warnings"])
    if result["rate_note"]:
        print_warnings("design-check", [result["rate_note"]], kind="note")
    if args.json:
        print_json(result)
        return 0
    print(f"control at {result['control_rate']:g} Hz, physics step {result['timestep']:g} s; "
          f"discretised {result['discretisation']}")
    for name, rep in result["controllers"].items():
        mg = rep["margins"]
        if mg.get("loop") is not None:
            def ms(v, scale=1e3):
                return "-" if v is None else f"{v * scale:.1f} ms"
            print(f"{name}: delay margin {ms(mg['delay_margin_s'])}, phase margin "
                  f"{'-' if mg['phase_margin_deg'] is None else format(mg['phase_margin_deg'], '.1f')} deg, "
                  f"largest motor time constant {ms(mg['motor_tau_max_s'])} ({mg['loop']})")
        dl = rep["discrete_loop"]
        radii = ", ".join(f"{k} {v:.6f}" for k, v in dl.items() if k not in ("control_period", "stable"))
        print(f"{name}: sampled loop at {1 / dl['control_period']:g} Hz {'stable' if dl['stable'] else 'UNSTABLE'} "
              f"(spectral radius {radii})")
        if "models" not in rep:
            worst = max(p[0] for p in rep["a_m_poles"])
            print(f"{name}: A_m Hurwitz {rep['a_m_hurwitz']} (slowest pole real part {worst:.3f})")
            continue
        for idx, m in rep["models"].items():
            line = (f"{name} model {idx} ({m['name']}): A_m Hurwitz {m['a_m_hurwitz']}, "
                    f"P > 0 {m['p_positive_definite']} (eig {m['p_eigenvalues'][0]:.3g}..{m['p_eigenvalues'][1]:.3g}, "
                    f"residual {m['lyapunov_residual']:.1e})")
            if "condition_18" in m:
                norms = ", ".join(f"omega={w}: {v:.4g}" for w, v in m["gbar_l1_norm"].items())
                line += (f"; ||G_bar||_L1 {norms}; L = {m['L']:g}; ||G_bar|| L = {m['condition_18']:.3g} "
                         f"-> condition (18) {'PASS' if m['condition_18_pass'] else 'FAIL'}")
            print(line)
    return 0
