"""``quadsim bench``: speed figures as ratios to a bare plant step, measured in one run.

The flags and the table; what is timed and how is :func:`quadsim.analysis.bench.measure` (its
module's docstring), which returns the dict that ``--json`` prints.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from quadsim.cli.app import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--steps", type=int, default=None,
                        help="control steps per timed flight (default 10000)")
    parser.add_argument("--rounds", type=int, default=None, help="interleaved rounds (default 5)")
    parser.add_argument("--quick", action="store_true",
                        help="short run (2000 steps, 3 rounds, small campaign): noisier figures")
    parser.add_argument("--plugin", action="append", metavar="FILE.py",
                        help="load a plugin file first; its controllers are timed too (repeatable)")


def format_table(fig: dict[str, Any]) -> str:
    """The text table of a :func:`quadsim.analysis.bench.measure` result."""
    m = fig["machine"]
    lines = [
        f"quadsim bench: {fig['rounds']} interleaved rounds of {fig['steps']} steps; {m['cpus']} cpus, {m['cpu']}",
        f"python {m['python']}, numpy {m['numpy']}, mujoco {m['mujoco']}, numba {m['numba']}",
        f"floor (bare mj_step): {fig['floor_us_per_step']:.2f} us/step",
        f"{'entry':18s} {'us/step':>8s} {'x floor':>8s} {'steps/s':>9s} {'x real time':>11s}",
    ]
    for name, ratio in fig["ratios"].items():
        us = fig["us_per_step"][name]
        lines.append(f"{name:18s} {us:8.2f} {ratio:8.2f} {fig['steps_per_second'][name]:9.0f} "
                     f"{fig['real_time_factor'][name]:11.1f}")
    lines.append(f"mm-l1, 11 vs 5 models: x{fig['mm_l1_11_vs_5_models']:.2f} per step")
    if "rerun" in fig:
        r = fig["rerun"]
        lines.append(f"rerun: {r['steps']} steps flown in {r['flight_s']:.3f} s, saved in {r['save_s']:.3f} s "
                     f"(medians of {r['rounds']} rounds): saving adds {r['save_overhead']:+.1%} to the flight")
    if "first_flight" in fig:
        f = fig["first_flight"]
        lines.append(f"first flight of a fresh process ({f['controller']}, {f['duration_s']:g} s): "
                     f"cold {f['cold']['first_flight_s']:.2f} s, second process {f['second']['first_flight_s']:.2f} s "
                     f"(x{f['second_vs_warm']:.2f}), warm cache {f['warm']['first_flight_s']:.2f} s; whole process "
                     f"{f['cold']['process_s']:.2f} / {f['second']['process_s']:.2f} / {f['warm']['process_s']:.2f} s")
    if "batched" in fig:
        b = fig["batched"]
        per = ", ".join(f"N={n}: {b['drone_steps_per_second'][n]:.3g}/s (x{b['ratio'][n]:.2f}; one after another "
                        f"{b['sequential_drone_steps_per_second'][n]:.3g}/s)" for n in b["drone_steps_per_second"])
        lines.append(f"batched {b['controller']} flights, drone-steps per second: {per}")
        if "compiled_drone_steps_per_second" in b:
            comp = ", ".join(f"N={n}: {v:.3g}/s (x{b['compiled_ratio'][n]:.2f})"
                             for n, v in b["compiled_drone_steps_per_second"].items())
            lines.append(f"  batched in one compiled call per stretch (path='compiled'): {comp}")
    if "vector_env" in fig:
        ve = fig["vector_env"]
        lines.append(f"vector env {ve['env']} x {ve['num_envs']}, drone-steps per second: compiled lockstep "
                     f"{ve['drone_steps_per_second']:.3g}/s (x{ve['ratio']:.2f} floor), each vehicle's own step "
                     f"{ve['python_drone_steps_per_second']:.3g}/s (x{ve['python_ratio']:.2f})")
    if "light" in fig:
        lt = fig["light"]
        fl = lt["mj_step_us"]
        one = ", ".join(f"{c} {v:.3g}" for c, v in lt["single_process"].items())
        many = ", ".join(f"{c} {v:.3g}" for c, v in lt["processes"].items())
        lines.append(f"light plant, drone-steps per second: one process {one}; {lt['workers']} processes {many} "
                     f"(target {lt['target_drone_steps_per_second']:.3g}: {'met' if lt['target_met'] else 'NOT met'}; "
                     f"crazyflow {lt['crazyflow_drone_steps_per_second'][0]:.2g}-"
                     f"{lt['crazyflow_drone_steps_per_second'][1]:.2g})")
        lines.append(f"bare mj_step [us]: rk4 {fl['rk4']:.2f}, rk4 no contacts {fl['rk4_no_contacts']:.2f}, euler "
                     f"{fl['euler']:.2f}, euler no contacts {fl['euler_no_contacts']:.2f} (in one C call "
                     f"{fl['euler_no_contacts_in_c']:.2f}): ceiling on {lt['workers']} cores "
                     f"{lt['ceiling_drone_steps_per_second']:.3g} drone-steps/s "
                     f"({lt['ceiling_in_c_drone_steps_per_second']:.3g} in C)")
    if "campaign" in fig:
        c = fig["campaign"]
        lines.append(f"campaign: {c['rollouts']} rollouts, {c['workers']} workers: speedup {c['speedup']:.2f}, "
                     f"parallel efficiency {c['efficiency']:.2f}")
    lines += [f"target {target}: {'met' if ok else 'NOT met'}" for target, ok in fig["targets"].items()]
    lines += [f"note: {note}" for note in fig["notes"]]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    from quadsim.analysis.bench import measure
    from quadsim.plugins import load_plugins

    load_plugins(args.plugin or ())
    steps = args.steps if args.steps is not None else (2000 if args.quick else 10000)
    rounds = args.rounds if args.rounds is not None else (3 if args.quick else 5)
    fig = measure(steps=steps, rounds=rounds, campaign_n=8 if args.quick else 32,
                  rerun_duration=5.0 if args.quick else 30.0, rerun_rounds=3 if args.quick else 5,
                  fresh_processes=True, light=True)
    if args.json:
        print_json(fig)
    else:
        sys.stdout.write(format_table(fig))
    return 0
