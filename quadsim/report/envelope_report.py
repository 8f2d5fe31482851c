"""What ``quadsim paper`` shows of the robustness envelope (:mod:`quadsim.report.envelope`): the
figure ``envelope.png``, the table per controller and case, and the REPORT.md sections (the
envelope, the paper's claims at the realistic preset, beyond the paper).

Split from quadsim/report/envelope.py (issue #13: no file over about 500 lines); every name here is
also importable from :mod:`quadsim.report.envelope`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsim.report.envelope_runs import (
    CASES,
    CHATTER_LIMIT,
    CLAIM_DURATION,
    CONTROLLER_CASES,
    GOAL,
    EnvelopeResults,
)

# ------------------------------------------------------------------------------ figure


#: Cell states of the envelope figure, worst first: lost, not recovered, recovered but chattering
#: (chatter >= :data:`CHATTER_LIMIT`), recovered and smooth.
STATES = ("lost", "not recovered", "recovered, chatters", "recovered")


def cell_state(e: dict) -> int:
    """Index into :data:`STATES` of an entry."""
    if e["chatter"] is None or e["final_error"] is None:
        return 0
    if not e["recovered"]:
        return 1
    return 2 if e["chatter"] >= CHATTER_LIMIT else 3


def grid_points(entries: list[dict]) -> set[tuple[float, float]]:
    """The (tau, delay) points [s] of the entries with one time constant."""
    return {(e["motor_tau"], e["delay"]) for e in entries if not isinstance(e["motor_tau"], list)}


def grid_axes(entries: list[dict]) -> tuple[list[float], list[float]]:
    """The sorted motor time constants and delays [s] of the entries with one time constant."""
    grid = [e for e in entries if not isinstance(e["motor_tau"], list)]
    return sorted({e["motor_tau"] for e in grid}), sorted({e["delay"] for e in grid})


def write_figure(res: EnvelopeResults, out: Path) -> dict[str, str]:
    """``envelope.png``: per controller (columns) and case (rows) the tau x delay grid coloured by
    :func:`cell_state`, each cell labelled with its worst error [m] (cases a, b) or its chatter
    [V^2/step] (no fault). Returns {file name: caption} ({} when nothing was flown)."""
    if not res.entries:
        return {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    taus, delays = grid_axes(res.entries)
    ctrls = list(dict.fromkeys(e["controller"] for e in res.entries))
    cmap = ListedColormap(["#7f0000", "#e34a33", "#fdd49e", "#31a354"])
    fig, axes = plt.subplots(len(CASES), len(ctrls), figsize=(2.9 * len(ctrls), 2.6 * len(CASES)), squeeze=False)
    index = {(e["controller"], e["case"], e["motor_tau"], e["delay"]): e for e in res.entries
             if not isinstance(e["motor_tau"], list)}
    for i, case in enumerate(CASES):
        for j, ctrl in enumerate(ctrls):
            ax = axes[i, j]
            if not any((ctrl, case, t, d) in index for t in taus for d in delays):
                ax.axis("off")
                continue
            grid = np.full((len(taus), len(delays)), np.nan)
            for a, t in enumerate(taus):
                for b, d in enumerate(delays):
                    e = index.get((ctrl, case, t, d))
                    if e is None:
                        continue
                    grid[a, b] = cell_state(e)
                    value = e["chatter"] if case == "none" else e["max_error"]
                    text = "lost" if cell_state(e) == 0 else (f"{value:.2g}" if value is not None else "-")
                    ax.text(b, a, text, ha="center", va="center", fontsize=7)
            ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=3.5, origin="lower", aspect="auto")
            ax.set_xticks(range(len(delays)), [f"{1000 * d:g}" for d in delays], fontsize=7)
            ax.set_yticks(range(len(taus)), [f"{1000 * t:g}" for t in taus], fontsize=7)
            ax.set_title(f"{ctrl}, {'no fault: chatter' if case == 'none' else f'case ({case}): worst error [m]'}",
                         fontsize=8)
            if j == 0:
                ax.set_ylabel("motor tau [ms]", fontsize=8)
            if i == len(CASES) - 1 or (case == "a" and ctrl == "lqr"):
                ax.set_xlabel("delay [ms]", fontsize=8)
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(k)) for k in range(len(STATES))]
    fig.legend(handles, STATES, loc="lower center", ncol=len(STATES), fontsize=8)
    run0 = res.runs[0]
    fig.suptitle(f"Envelope: faults on rotor 1 at {run0.onset:g} s, {run0.scenario.duration:g} s flights; "
                 f"recovered = final error < 0.05 m; chatters = chatter >= {CHATTER_LIMIT:g} V^2/step", fontsize=9)
    fig.tight_layout(rect=(0, 0.04, 1, 0.96))
    fig.savefig(out / "envelope.png", dpi=100)
    plt.close(fig)
    return {"envelope.png": "Robustness envelope: each controller over motor time constant x command delay"}


# ------------------------------------------------------------------------------ report


def _f(v: float | None, fmt: str = ".3g") -> str:
    return "-" if v is None else format(v, fmt)


def _tau_text(tau: float | list[float]) -> str:
    return "/".join(f"{1000 * t:g}" for t in tau) if isinstance(tau, list) else f"{1000 * tau:g}"


def envelope_table(entries: list[dict]) -> list[dict]:
    """Per controller x case: recovered and smooth (recovered with chatter < :data:`CHATTER_LIMIT`)
    out of flown on the grid, the largest tau [s] up to which every flight at delay 0 recovered,
    the largest delay [s] likewise at tau = 0, and the realistic preset's entry (None if absent)."""
    rows = []
    for ctrl, cases in CONTROLLER_CASES:
        for case in cases:
            mine = [e for e in entries if e["controller"] == ctrl and e["case"] == case]
            if not mine:
                continue
            grid = [e for e in mine if not isinstance(e["motor_tau"], list)]
            rows.append({"controller": ctrl, "case": case, "flown": len(grid),
                         "recovered": sum(e["recovered"] for e in grid),
                         "smooth": sum(cell_state(e) == 3 for e in grid),
                         "tau_ok": _largest_ok([e for e in grid if e["delay"] == 0.0], "motor_tau"),
                         "delay_ok": _largest_ok([e for e in grid if e["motor_tau"] == 0.0], "delay"),
                         "realistic": next((e for e in mine if isinstance(e["motor_tau"], list)), None)})
    return rows


def _largest_ok(line: list[dict], key: str) -> float | None:
    """Largest value of ``key`` along a line of entries up to which every entry recovered (None if
    the first already fails)."""
    best = None
    for e in sorted(line, key=lambda e: e[key]):
        if not e["recovered"]:
            break
        best = e[key]
    return best


def render_section(res: EnvelopeResults, figures: dict[str, str], ideal_claims: list[dict] | None = None) -> str:
    """The REPORT.md sections: the envelope, the claims at the realistic preset, the measured-state
    and air rows with the claims that survive each (``ideal_claims``: Section 5's, for
    comparison), beyond the paper."""
    lines = ["", "## Robustness: a motor that lags and commands that arrive late", ""]
    if res.skipped:
        return "\n".join(lines + [res.skipped + ".", ""])
    run0 = res.runs[0]
    taus, delays = grid_axes(res.entries)
    lines += [
        f"{res.flights} flights, {res.wall_time:.0f} s wall time, on this invocation's pool. Faults on rotor 1 at "
        f"{run0.onset:g} s, {run0.scenario.duration:g} s flights (the post-fault timing of a 20 s flight with the fault "
        "at 13 s). Plants: a first-order rotor-speed lag tau (tau_up = tau_down, `--motor-tau`) and a command delay "
        f"(`--delay`), no rotor inertia, at {len(grid_points(res.entries))} points of the grid tau = "
        f"{', '.join(f'{1000 * t:g}' for t in taus)} ms x delay = {', '.join(f'{1000 * d:g}' for d in delays)} ms "
        "(blank cells of the figure are not flown); and the realistic preset "
        "(`--plant realistic`: tau_up 60 ms, tau_down 120 ms, 2 ms delay, rotor inertia). Recovered = the campaign's "
        f"rule (not lost, final error < 0.05 m); a flight *chatters* at command_chatter >= {CHATTER_LIMIT:g} V^2/step. "
        "Every entry is in `summary.json` under `envelope`.", "",
        "| controller | case | recovered on the grid | of which smooth | largest tau recovered, delay 0 [ms] | "
        "largest delay recovered, tau 0 [ms] | realistic: recovered | worst [m] | final [m] | chatter [V^2/step] |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for row in envelope_table(res.entries):
        rl = row["realistic"] or {}
        lines.append(
            f"| {row['controller']} | {row['case']} | {row['recovered']}/{row['flown']} | {row['smooth']} | "
            f"{_tau_text(row['tau_ok']) if row['tau_ok'] is not None else 'none'} | "
            f"{_tau_text(row['delay_ok']) if row['delay_ok'] is not None else 'none'} | "
            f"{'yes' if rl.get('recovered') else '**no**'} | {_f(rl.get('max_error'))} | {_f(rl.get('final_error'))} | "
            f"{_f(rl.get('chatter'))} |")
    lines += ["", "\"Largest ... recovered\" counts along the axis from 0 while every flight recovers; *smooth* = recovered "
              f"with chatter < {CHATTER_LIMIT:g} V^2/step.", ""]
    for name, caption in figures.items():
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    from quadsim.report.envelope_air import render as render_sensing_air

    lines += (_claims_lines(res) + render_sensing_air(res.sensing_air, res.realistic_claims, ideal_claims)
              + _beyond_lines(res))
    return "\n".join(lines)


def _claims_lines(res: EnvelopeResults) -> list[str]:
    claims = res.realistic_claims
    paper = [c for c in claims if c["source"] == "paper"]
    kept = [c for c in paper if c["reproduced"]]
    lost = [c for c in paper if not c["reproduced"]]
    lines = ["## Which of the paper's claims survive a realistic motor", "",
             f"The runs of Section 5 flown again with `--plant realistic` ({CLAIM_DURATION:g} s, faults at 13 s; the "
             f"fault-free flight {2 * CLAIM_DURATION:g} s), judged by the same "
             f"criteria as the table at the top. **{len(kept)} of the paper's {len(paper)} claims survive**"
             + (": " + "; ".join(c["claim"] for c in kept) if kept else "") + ". "
             + ("They do not survive: " + "; ".join(c["claim"] for c in lost) + "." if lost else ""), "",
             *_chatter_lines(res.entries),
             "| claim | source | measured at the realistic preset | holds |", "|---|---|---|---|"]
    for c in claims:
        lines.append(f"| {c['claim']} | {c['source']} | {c['measured']} | {'yes' if c['reproduced'] else '**no**'} |")
    return lines + [""]


def _chatter_lines(entries: list[dict]) -> list[str]:
    """A sentence on the fault-free flights at the realistic preset (envelope entries): which
    controllers chatter there, with their chatter [V^2/step]."""
    real = [e for e in entries if e["case"] == "none" and isinstance(e["motor_tau"], list)]
    if not real:
        return []
    bad = [e for e in real if e["chatter"] is None or e["chatter"] >= CHATTER_LIMIT]
    text = ", ".join(f"{e['controller']} " + ("lost" if e["chatter"] is None else f"{e['chatter']:.2g}") for e in bad)
    return [f"Without any fault, at the realistic preset (envelope flights): {len(bad)} of {len(real)} controllers "
            f"chatter (>= {CHATTER_LIMIT:g} V^2/step){': ' + text if bad else ''}. Where such a flight counts as "
            "recovered, the vehicle is in a limit cycle whose mean error over the last 2 s is below 0.05 m.", ""]


def _fmt(s: dict) -> str:
    if s["diverged"]:
        return f"lost at {s['diverged_at']:.2f} s"
    return f"{_f(s['max_position_error_after_fault'])} / {_f(s['final_position_error'])}"


def _beyond_lines(res: EnvelopeResults) -> list[str]:
    g = GOAL
    lines = ["## Beyond the paper: a design that holds at the realistic preset", "",
             f"Goal (issue #14): MM-L1 recovers case (b) on every rotor with worst error <= {g['max_error']:g} m and final "
             f"error < {g['final_error']:g} m, and the fault-free flight does not chatter (< {g['chatter']:g} V^2/step). "
             f"`--plant realistic`, {CLAIM_DURATION:g} s flights with faults at 13 s (the fault-free flight "
             f"{2 * CLAIM_DURATION:g} s). Cells: worst "
             "error after the fault / final error [m]; for the fault-free flight the chatter [V^2/step] and the "
             "switches.", "",
             "| design | controller | no fault: chatter, switches | (a) | (b) rotor 1 | rotor 2 | rotor 3 | rotor 4 | goal |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in res.beyond:
        fl = row["flights"]
        nf = fl["nofault"]
        nf_text = (f"lost at {nf['diverged_at']:.1f} s" if nf["diverged"]
                   else f"{_f(nf['command_chatter'])}, {nf['switch_count']}")
        cells = [_fmt(fl[c]) + (f" (model {fl[c]['final_model']}, {1000 * fl[c]['first_switch_delay']:.0f} ms)"
                                if c.startswith("b") and fl[c]["first_switch_delay"] is not None else "")
                 if c in fl else "" for c in ("a", "b1", "b2", "b3", "b4")]
        goal = "-" if row["goal"] is None else ("**yes**" if row["goal"] else "no")
        opts = row["options"]
        lines.append(f"| {row['design']} | `{row['controller']}`{' (' + opts + ')' if opts else ''} | {nf_text} | "
                     + " | ".join(cells) + f" | {goal} |")
    lines += ["", "`mm-l1-motor` (controllers/motor_l1.py) keeps the paper's A_m, K_l, Gamma = 1000 and K = 160. Its "
              "predictors are driven by what the rotors deliver, from an internal copy of the motor law with the "
              "delay and the yaw reaction of the rotors' inertia, so the nominal plant leaves nothing for the "
              "estimator to mistake for a disturbance. It switches on one-step residuals of each model's hypothesis "
              "with a 10 ms memory instead of on its predictor's error (docs in the module).", ""]
    if res.other_plants:
        lines += ["Its motor model is a design parameter (here the realistic preset's). The same design on plants "
                  f"whose motor it does not describe ({CLAIM_DURATION:g} s flights, case (b) on rotor 1 at 13 s):", "",
                  "| plant | no fault: chatter [V^2/step] | (b) rotor 1: worst / final [m] |", "|---|---|---|"]
        for row in res.other_plants:
            nf, b1 = row["flights"]["nofault"], row["flights"]["b1"]
            nf_text = f"lost at {nf['diverged_at']:.1f} s" if nf["diverged"] else _f(nf["command_chatter"])
            lines.append(f"| {row['plant']} | {nf_text} | {_fmt(b1)} |")
        lines.append("")
    return lines
