"""What ``quadsim paper`` (:mod:`quadsim.report.paper`) makes of its flights: the claims of Section 5
and of the extensions evaluated on the measured summaries, the sweep's table, the figures
analogous to Figs. 4-12, the vehicle facts and claims for ``--model``, and REPORT.md's text.

Split from quadsim/report/paper.py (issue #13: no file over about 500 lines); every name here is also
importable from :mod:`quadsim.report.paper`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsim.campaign import RECOVERY_TOLERANCE, recovered
from quadsim.report.paper_runs import (
    FAULT_KINDS,
    ONSET,
    SWEEP_CONTROLLERS,
    SWEEP_DURATION,
    SWEEP_FACTORS,
    SWEEP_ONSETS,
    TORQUE_MODEL_SET,
)

SWITCH_DEADLINE = 0.2  # [s] mm-l1 must switch to the right model within this of the fault
MAX_ERROR_RECOVERED = 0.25  # [m] worst error after the fault for mm-l1 on an inversion
FINAL_ERROR_RECOVERED = RECOVERY_TOLERANCE  # [m], the campaign's
LOST_ERROR = 1.0  # [m] a single-model controller "loses the vehicle" if diverged or worse than this


def _m(v: float | None, fmt: str = ".3g") -> str:
    return "-" if v is None else format(v, fmt)


def _lost(s: dict) -> bool:
    err = s["max_position_error_after_fault"]
    return bool(s["diverged"] or (err is not None and err > LOST_ERROR))


def _worst(s: dict) -> float:
    """The worst error after the fault [m]; inf for a flight lost before it (None)."""
    err = s["max_position_error_after_fault"]
    return np.inf if err is None else err


def _recovered(s: dict, max_error: float = 0.3, final: float = FINAL_ERROR_RECOVERED) -> bool:
    return (not s["diverged"] and s["max_position_error_after_fault"] is not None
            and s["max_position_error_after_fault"] <= max_error and s["final_position_error"] < final)


def _switched_to(s: dict, model: int) -> tuple[bool, float | None]:
    """(switched to ``model`` within the deadline and stayed, delay)."""
    sw = s["active_model"]
    after = [(t, i) for t, i in sw[1:] if t >= ONSET]
    if not after:
        return False, None
    t_first, first = after[0]
    stayed = first == model and len(after) == 1 and s["final_model"] == model
    delay = s["first_switch_delay"]
    return stayed and delay <= SWITCH_DEADLINE, delay


def _fmt_run(s: dict) -> str:
    if s["diverged"]:
        return f"lost at {s['diverged_at']:.2f} s ({s['diverged_reason']})"
    return (f"max err {_m(s['max_position_error_after_fault'])} m, final {_m(s['final_position_error'])} m, "
            f"alt. loss {_m(s['max_altitude_loss'])} m")


def evaluate_claims(r: dict[str, dict], unit: str = "V^2") -> list[dict]:
    """Each claim of Section 5 (and the extensions) with what was measured; ``unit`` is the
    vehicle's command unit, in which hover margins are printed (:meth:`VehicleParams.command_unit_label`)."""
    claims: list[dict] = []

    def add(claim: str, measured: str, ok: bool, source: str = "paper") -> None:
        claims.append({"claim": claim, "measured": measured, "reproduced": bool(ok), "source": source})

    a_l1, a_mrac, a_mm, a_mmr = r["a/l1"], r["a/mrac"], r["a/mm-l1"], r["a/mm-mrac"]
    b_l1, b_mrac, b_mm, b_mmr = r["b/l1"], r["b/mrac"], r["b/mm-l1"], r["b/mm-mrac"]
    add("(a) loss only: L1 recovers", _fmt_run(a_l1), _recovered(a_l1))
    add("(a) loss only: MRAC (Gamma = 50) recovers", _fmt_run(a_mrac), _recovered(a_mrac))
    add("(a) L1 has the better transient than MRAC (smaller worst error after the fault)",
        f"L1 {_m(a_l1['max_position_error_after_fault'])} m vs MRAC {_m(a_mrac['max_position_error_after_fault'])} m",
        (a_l1["max_position_error_after_fault"] or np.inf) < (a_mrac["max_position_error_after_fault"] or np.inf))
    add("(a) MRAC has the better steady state than L1 (smaller final error)",
        f"MRAC {_m(a_mrac['final_position_error'])} m vs L1 {_m(a_l1['final_position_error'])} m",
        (a_mrac["final_position_error"] or np.inf) < (a_l1["final_position_error"] or np.inf))
    add("(a) MM-L1 recovers and stays on model 0", _fmt_run(a_mm) + f"; switches {a_mm['active_model']}",
        _recovered(a_mm) and a_mm["switch_count"] == 0)
    add("(a) MM-L1 does at least as well as L1 (worst error after the fault)",
        f"MM-L1 {_m(a_mm['max_position_error_after_fault'])} m vs L1 {_m(a_l1['max_position_error_after_fault'])} m",
        _worst(a_mm) <= _worst(a_l1) + 1e-9, "issue")
    add("(a) M-MRAC recovers", _fmt_run(a_mmr), _recovered(a_mmr))
    add("(b) loss + inversion: L1 is unstable", _fmt_run(b_l1), _lost(b_l1))
    add("(b) loss + inversion: MRAC is unstable", _fmt_run(b_mrac), _lost(b_mrac))
    ok, delay = _switched_to(b_mm, 1)
    add("(b) MM-L1 switches to model 1 and recovers",
        _fmt_run(b_mm) + f"; switched to {b_mm['final_model']} after {_m(delay)} s",
        ok and _recovered(b_mm, MAX_ERROR_RECOVERED))
    _, delay_r = _switched_to(b_mmr, 1)
    add("(b) M-MRAC recovers", _fmt_run(b_mmr) + f"; switched to {b_mmr['final_model']} after {_m(delay_r)} s",
        recovered(b_mmr))
    add("(b) M-MRAC is poorer than MM-L1 (worst error after the fault)",
        f"M-MRAC {_m(b_mmr['max_position_error_after_fault'])} m vs MM-L1 {_m(b_mm['max_position_error_after_fault'])} m",
        (b_mmr["max_position_error_after_fault"] or np.inf) > (b_mm["max_position_error_after_fault"] or np.inf))
    for k in (2, 3, 4):
        s = r[f"b{k}/mm-l1"]
        ok, delay = _switched_to(s, k)
        add(f"(b) on rotor {k}: MM-L1 switches to model {k} within {SWITCH_DEADLINE} s, worst error <= "
            f"{MAX_ERROR_RECOVERED} m, final < {FINAL_ERROR_RECOVERED} m",
            _fmt_run(s) + f"; switched to {s['final_model']} after {_m(delay)} s",
            ok and _recovered(s, MAX_ERROR_RECOVERED), "extension")
        add(f"(b) on rotor {k}: single-model L1 and MRAC lose the vehicle",
            f"L1: {_fmt_run(r[f'b{k}/l1'])}; MRAC: {_fmt_run(r[f'b{k}/mrac'])}",
            _lost(r[f"b{k}/l1"]) and _lost(r[f"b{k}/mrac"]), "extension")
    nf = r["nofault/mm-l1"]
    add("no fault, 60 s: MM-L1 never switches", f"switches {nf['active_model']}, final err {_m(nf['final_position_error'])} m",
        nf["switch_count"] == 0 and not nf["diverged"], "extension")
    uni = r["b-unidirectional/mm-l1"]
    add("(b) with unidirectional motors no hover exists, and MM-L1 cannot save the vehicle",
        f"hover feasible {uni['hover_feasible']} (margin {_m(uni['hover_margin'])} {unit}); {_fmt_run(uni)}",
        (not uni["hover_feasible"]) and _lost(uni), "extension")
    return claims


def sweep_table(sweep: dict[str, dict]) -> dict[str, dict[str, list[int]]]:
    """controller -> factor -> [recovered, flown] over rotors and onsets."""
    table: dict[str, dict[str, list[int]]] = {}
    for key, s in sweep.items():
        if not key.startswith("sweep/"):
            continue
        _, ctrl, _, factor, _ = key.split("/")
        cell = table.setdefault(ctrl, {}).setdefault(factor, [0, 0])
        cell[0] += recovered(s)
        cell[1] += 1
    return table


def evaluate_sweep(sweep: dict[str, dict]) -> list[dict]:
    """Claims measured on the sweep (beyond the paper)."""
    table = sweep_table(sweep)
    claims = []
    mm = table["mm-l1"]
    strong = [f"{f:g}" for f in SWEEP_FACTORS if f >= 0.5]
    rec = sum(mm[f][0] for f in strong)
    flown = sum(mm[f][1] for f in strong)
    claims.append({"claim": "(sweep) MM-L1 recovers from inversion with factor >= 0.5 of every rotor at every onset "
                            f"({', '.join(f'{o:g}' for o in SWEEP_ONSETS)} s)",
                   "measured": f"{rec}/{flown} recovered", "reproduced": rec == flown, "source": "extension"})
    l1 = table["l1"]
    lost = sum(c[1] - c[0] for c in l1.values())
    total = sum(c[1] for c in l1.values())
    claims.append({"claim": "(sweep) single-model L1 recovers from no inversion",
                   "measured": f"{lost}/{total} lost", "reproduced": lost == total, "source": "extension"})
    mmr = table["mm-mrac"]
    rec_r = sum(c[0] for c in mmr.values())
    rec_l = sum(c[0] for c in mm.values())
    total_r = sum(c[1] for c in mmr.values())
    claims.append({"claim": "(sweep) M-MRAC recovers from fewer inversions than MM-L1",
                   "measured": f"M-MRAC {rec_r}/{total_r}, MM-L1 {rec_l}/{total_r}", "reproduced": rec_r < rec_l,
                   "source": "extension"})
    return claims


def write_sweep_figure(sweep: dict[str, dict], out: Path) -> dict[str, str]:
    """Recovery over onset x severity for each controller (rotors pooled: k/4 per cell)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SWEEP_CONTROLLERS), figsize=(4 * len(SWEEP_CONTROLLERS), 3.6), squeeze=False)
    for ax, ctrl in zip(axes[0], SWEEP_CONTROLLERS):
        grid = np.zeros((len(SWEEP_FACTORS), len(SWEEP_ONSETS)))
        for i, f in enumerate(SWEEP_FACTORS):
            for j, onset in enumerate(SWEEP_ONSETS):
                grid[i, j] = sum(recovered(sweep[f"sweep/{ctrl}/{k}/{f:g}/{onset:g}"]) for k in (1, 2, 3, 4))
        ax.imshow(grid / 4, cmap="RdYlGn", vmin=0, vmax=1, origin="lower", aspect="auto")
        for i in range(len(SWEEP_FACTORS)):
            for j in range(len(SWEEP_ONSETS)):
                ax.text(j, i, f"{int(grid[i, j])}/4", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(SWEEP_ONSETS)), [f"{o:g}" for o in SWEEP_ONSETS])
        ax.set_yticks(range(len(SWEEP_FACTORS)), [f"{f:g}" for f in SWEEP_FACTORS])
        ax.set_xlabel("onset [s] (climb from 2 to 5 s)")
        ax.set_ylabel("inversion factor")
        ax.set_title(ctrl, fontsize=9)
    fig.suptitle("Inversion of one rotor: rotors recovered out of 4 (final error < 0.05 m)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "sweep_onset_severity.png", dpi=100)
    plt.close(fig)
    return {"sweep_onset_severity.png": "Beyond the paper: inversion of each rotor by severity and onset, 20 s flights"}


# ---------------------------------------------------------------------------------------- figures


#: [m] the every-rotor figure's cap: a lost flight is drawn at this height.
LOST_BAR = 10.0


def worst_after_onset(res) -> float:
    """The worst position error [m] of a flight from the fault on (:data:`ONSET`), capped at
    :data:`LOST_BAR`; a flight that ended before the fault was lost before it (a rollout stops
    early only when it diverges: a vehicle too weak for the climb), so it is drawn as lost."""
    after = res.position_error[res.t >= ONSET]
    return min(float(after.max()), LOST_BAR) if after.size else LOST_BAR


def write_figures(results: dict, out: Path) -> dict[str, str]:
    """Figures analogous to the paper's Figs. 4-12, plus the every-rotor summary. Returns name -> caption."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, str] = {}

    def tracking(keys: list[str], labels: list[str], name: str, caption: str) -> None:
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for key, label in zip(keys, labels):
            res = results[key]
            for i, axis in enumerate(("X", "Y", "Z")):
                axes[i].plot(res.t, res.x[:, 6 + i], label=label + (" (lost)" if res.diverged else ""))
        ref = results[keys[0]]
        for i, axis in enumerate(("X", "Y", "Z")):
            axes[i].plot(ref.t, ref.ref[:, i], "k:", lw=1, label="reference")
            axes[i].set_ylabel(f"{axis} NED [m]")
            axes[i].axvline(ONSET, color="0.5", ls="--", lw=0.8)
            axes[i].grid(alpha=0.3)
        axes[2].set_ylim(-4.5, -1.0)
        axes[0].set_ylim(-1.0, 1.0)
        axes[1].set_ylim(-1.0, 1.0)
        axes[0].legend(fontsize=8, loc="upper left")
        axes[-1].set_xlabel("time [s]")
        axes[0].set_title(caption, fontsize=9)
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        figs[name] = caption

    def commands(keys: list[str], labels: list[str], name: str, caption: str) -> None:
        fig, axes = plt.subplots(len(keys), 1, figsize=(8, 2.6 * len(keys)), sharex=True, squeeze=False)
        for ax, key, label in zip(axes[:, 0], keys, labels):
            res = results[key]
            for i in range(4):
                ax.plot(res.t, res.u[:, i], lw=0.9, label=f"rotor {i + 1}")
            ax.set_ylabel(f"{label}\nu [V$^2$]")
            ax.axvline(ONSET, color="0.5", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=8, ncol=4)
        axes[0, 0].set_title(caption, fontsize=9)
        axes[-1, 0].set_xlabel("time [s]")
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        figs[name] = caption

    def switching(key: str, name: str, caption: str) -> None:
        res = results[key]
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for i in range(res.costs.shape[1]):
            axes[0].semilogy(res.t, np.maximum(res.costs[:, i], 1e-12), label=f"J_{i}", lw=1)
        axes[0].set_ylabel("switching cost J_i (27)")
        axes[0].legend(fontsize=8, ncol=5)
        axes[1].step(res.t, res.active_model, where="post", color="k")
        axes[1].set_ylabel("active model")
        axes[1].set_yticks(range(res.costs.shape[1]))
        for ax in axes:
            ax.axvline(ONSET, color="0.5", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
        axes[0].set_title(caption, fontsize=9)
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        figs[name] = caption

    tracking(["a/l1", "a/mrac"], ["L1", "MRAC"], "fig04_tracking_loss.png",
             "Fig. 4: nominal controllers, 50% loss of rotor 1 at 13 s")
    commands(["a/l1", "a/mrac"], ["L1", "MRAC"], "fig05_commands_loss.png",
             "Fig. 5: rotor commands, 50% loss of rotor 1")
    tracking(["b/l1", "b/mrac"], ["L1", "MRAC"], "fig06_tracking_inversion.png",
             "Fig. 6: nominal controllers, 50% loss with inversion of rotor 1 at 13 s")
    tracking(["a/mm-l1", "a/mm-mrac"], ["MM-L1", "M-MRAC"], "fig07_mm_tracking_loss.png",
             "Fig. 7: multiple-model controllers, 50% loss of rotor 1")
    commands(["a/mm-l1", "a/mm-mrac"], ["MM-L1", "M-MRAC"], "fig08_mm_commands_loss.png",
             "Fig. 8: multiple-model rotor commands, 50% loss of rotor 1")
    switching("a/mm-l1", "fig09_switching_loss.png", "Fig. 9: MM-L1 switching function, 50% loss of rotor 1")
    tracking(["b/mm-l1", "b/mm-mrac"], ["MM-L1", "M-MRAC"], "fig10_mm_tracking_inversion.png",
             "Fig. 10: multiple-model controllers, 50% loss with inversion of rotor 1")
    commands(["b/mm-l1", "b/mm-mrac"], ["MM-L1", "M-MRAC"], "fig11_mm_commands_inversion.png",
             "Fig. 11: multiple-model rotor commands, inversion of rotor 1")
    switching("b/mm-l1", "fig12_switching_inversion.png", "Fig. 12: MM-L1 switching function, inversion of rotor 1")

    # Beyond the paper: inversion of every rotor, worst error per controller.
    fig, ax = plt.subplots(figsize=(8, 3.5))
    width = 0.27
    for j, ctrl in enumerate(("l1", "mrac", "mm-l1")):
        vals = []
        for k in (1, 2, 3, 4):
            res = results["b/" + ctrl] if k == 1 else results[f"b{k}/{ctrl}"]
            vals.append(worst_after_onset(res))
        ax.bar(np.arange(4) + (j - 1) * width, vals, width, label=ctrl)
    ax.set_xticks(range(4), [f"rotor {k}" for k in (1, 2, 3, 4)])
    ax.set_yscale("log")
    ax.axhline(MAX_ERROR_RECOVERED, color="k", ls=":", lw=1)
    ax.set_ylabel("worst |p - r| after fault [m]\n(capped at 10 = lost)")
    ax.set_title("50% loss with inversion at 13 s, each rotor", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "every_rotor_inversion.png", dpi=100)
    plt.close(fig)
    figs["every_rotor_inversion.png"] = "Beyond the paper: inversion of each rotor, worst error after the fault"
    return figs


def _vehicle_facts(model: str | None) -> dict | None:
    """None for the X-pro (the report as it always was); else what the report says about the
    vehicle flown: its file, name, motor kind and timestep (ModelError if it cannot be flown)."""
    if model is None:
        return None
    from quadsim.vehicle.model import load_vehicle

    v = load_vehicle(model)
    return {"model": str(model), "name": v.model.names.split(b"\0", 1)[0].decode() or str(model),
            "rotor_direction": v.file_rotor_direction, "timestep": float(v.model.opt.timestep),
            "warnings": list(v.warnings), "command_unit": v.params.command_unit_label()}


def _flown(facts: dict) -> str:
    """The rotor direction the runs flew: ``--rotor-direction``'s, else the file's."""
    return facts.get("rotor_direction_flown") or facts["rotor_direction"]


def vehicle_claims(r: dict[str, dict], facts: dict | None) -> list[dict]:
    """With a vehicle flown with one-way motors: the inversion cannot be recovered (the hover LP
    says no hover exists) -- checked on the flights of case (b)."""
    if facts is None or _flown(facts) != "unidirectional":
        return []
    b = [r[f"b/{c}"] for c in ("l1", "mrac", "mm-l1", "mm-mrac")]
    unit = facts.get("command_unit", "ctrl units")
    verdict = "; ".join(f"{s['controller']}: hover feasible {s['hover_feasible']} (margin {_m(s['hover_margin'])} {unit}), "
                        f"{'lost' if _lost(s) else 'not lost'}" for s in b)
    return [{"claim": "(b) with this vehicle's one-way motors no hover exists after the inversion (hover LP), "
                      "so no controller recovers", "measured": verdict,
             "reproduced": all((not s["hover_feasible"]) and _lost(s) for s in b), "source": "vehicle"}]


def render_report(r: dict, claims: list[dict], figures: dict[str, str], elapsed: float,
                  sweep: dict[str, dict] | None = None, vehicle: dict | None = None,
                  settings: dict | None = None) -> str:
    """REPORT.md's text; ``settings`` is summary.json's (:func:`quadsim.report.paper.rotor_direction_settings`):
    a ``--rotor-direction`` in it is said next to the plant (without one the text is as it always was)."""
    asked = None if settings is None else settings.get("rotor_direction")
    plant = ("Plant: MuJoCo RK4 at 1 kHz, Draganfly X-pro MJCF; controllers at 1 kHz designed on the analytic "
             "hover linearisation; 1 m climb from 2 to 3 m, X, Y, psi held; faults at 13 s; bidirectional "
             "(reversible) motors unless stated.") if vehicle is None else (
             f"Plant: MuJoCo, the vehicle `{vehicle['name']}` of `{vehicle['model']}` with its own physics options "
             f"(timestep {vehicle['timestep']:g} s); controllers designed on the analytic hover linearisation of that "
             f"vehicle's MJCF, at the rate policy's control period; 1 m climb, X, Y, psi held; faults at 13 s; "
             f"{vehicle['rotor_direction']} motors as the file says unless stated.")
    moving = None if settings is None else settings.get("reference")
    if moving is not None:  # --reference: the flights and the claims are on it, not on the climb
        plant = plant.replace("1 m climb from 2 to 3 m, X, Y, psi held", f"reference `{moving['spec']}`").replace(
            "1 m climb, X, Y, psi held", f"reference `{moving['spec']}`")
        plant += (f" **Every run and the sweep fly the reference `{moving['spec']}` instead of the paper's climb** "
                  f"(`--reference`): the claims below are the paper's, with its thresholds, evaluated on that "
                  "reference (errors from the moving reference point, so a design that lags it reads as an "
                  "error); the envelope and the faults mid-manoeuvre fly their own flights and were not flown.")
    if asked is not None:
        plant += (f" Motors: **{asked}** for every run but `b-unidirectional/mm-l1` (`--rotor-direction {asked}`; "
                  f"the file's are {settings['file_rotor_direction']})."
                  + (" These are reversible motors the vehicle's file does not have: the recovery claims are tested "
                     "on the vehicle as if its ESCs could reverse." if asked == "bidirectional"
                     and settings["file_rotor_direction"] == "unidirectional" else ""))
    lines = [
        "# Section 5 of Souanef, Whidborne & Boubakir (2023) on the MuJoCo plant",
        "",
        "Generated by `quadsim paper` from the runs of this invocation "
        f"({len(r)} flights, {elapsed:.0f} s wall time). " + plant,
        "",
        f"**{sum(c['reproduced'] for c in claims)} of {len(claims)} claims reproduced.**",
        "",
        "| claim | source | measured | reproduced |",
        "|---|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c['claim']} | {c['source']} | {c['measured']} | {'yes' if c['reproduced'] else '**no**'} |")
    if vehicle is not None and _flown(vehicle) == "unidirectional":
        b_mm = r["b/mm-l1"]
        lines += ["", "## One-way motors: the inversion cannot be recovered", "",
                  "This vehicle's command limits are one-way (its file's ctrlrange starts at 0), and the paper's recovery "
                  "from an inverted rotor needs reversible motors: with rotor 1 inverted the pitch or roll balance forces "
                  "two rotors to zero and then yaw cannot be balanced. The hover LP (`quadsim.analysis.feasibility`) at the end "
                  f"of case (b) with MM-L1: hover feasible **{b_mm['hover_feasible']}**, margin "
                  f"{_m(b_mm['hover_margin'])} {vehicle.get('command_unit', 'ctrl units')} (negative: by how much the "
                  "best command violates the limits). "
                  f"Measured: {_fmt_run(b_mm)}. The (b) recovery claims in the table above are therefore expected to read **no**."]
    if vehicle is not None and vehicle["warnings"]:
        lines += ["", "Vehicle warnings: " + "; ".join(vehicle["warnings"])]
    lines += ["", "## Runs", "", "| run | controller | faults | rotors | diverged | max err after fault [m] | "
              "final err [m] | max alt. loss [m] | switches | hover feasible |", "|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in r.items():
        sw = "; ".join(f"{i}@{t:.3f}s" for t, i in s["active_model"]) or "-"
        lines.append(
            f"| {key} | {s['controller']} | {', '.join(s['faults']) or 'none'} | {s['rotor_direction']} | "
            f"{'at %.2f s' % s['diverged_at'] if s['diverged'] else 'no'} | {_m(s['max_position_error_after_fault'])} | "
            f"{_m(s['final_position_error'])} | {_m(s['max_altitude_loss'])} | {sw} | {s['hover_feasible']} |"
        )
    if sweep:
        table = sweep_table(sweep)
        during = "the climb runs from 2 to 5 s" if moving is None else f"on the reference `{moving['spec']}`"
        lines += ["", "## Beyond the paper: severity x onset sweep", "",
                  f"Inversion `invert:rotor=k,factor=f@onset` of each rotor k = 1..4, onsets "
                  f"{', '.join(f'{o:g}' for o in SWEEP_ONSETS)} s ({during}), {SWEEP_DURATION:g} s "
                  "flights. Recovered = not lost and final error < 0.05 m; counts over rotors and onsets.", "",
                  "| controller | " + " | ".join(f"factor {f:g}" for f in SWEEP_FACTORS) + " |",
                  "|---|" + "---|" * len(SWEEP_FACTORS)]
        for ctrl in SWEEP_CONTROLLERS:
            cells = [f"{table[ctrl][f'{f:g}'][0]}/{table[ctrl][f'{f:g}'][1]}" for f in SWEEP_FACTORS]
            lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
        lines += ["", "## Beyond the paper: one flight per fault kind (rotor 1, at 13 s, 30 s)", "",
                  "| fault | l1 | mm-l1 |", "|---|---|---|"]
        for spec in FAULT_KINDS:
            kind = spec.split(":")[0]
            row = []
            for ctrl in ("l1", "mm-l1"):
                s_ = sweep[f"kinds/{ctrl}/{kind}"]
                model = "" if s_["final_model"] is None else f", model {s_['final_model']}"
                row.append(_fmt_run(s_) + model + f", hover feasible {s_['hover_feasible']}")
            lines.append(f"| `{spec}` | {row[0]} | {row[1]} |")
        tq = sweep["kinds/mm-l1+torque-models/invert-torque"]
        lines += ["", f"With the torque-inversion hypotheses added (`--models {TORQUE_MODEL_SET}`), mm-l1 on "
                  f"`invert-torque:rotor=1@13`: {_fmt_run(tq)}, final model {tq['final_model']} "
                  f"(switches {tq['active_model']}; models 5-8 are 'rotor 1-4 torque inverted')."]
    lines += ["", "## Figures", ""]
    for name, caption in figures.items():
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    lines += [
        "## Reading the table",
        "",
        "- \"lost\" means the flight was ended by divergence detection (position error > 10 m, tilt > 90 deg, "
        "ground contact, non-finite state or a MuJoCo instability warning) or had a worst error > 1 m.",
        "- \"recovers\" means not lost, worst error after the fault <= 0.3 m (0.25 m for MM-L1 on inversions), "
        "and mean error over the last 2 s < 0.05 m.",
        "- A claim marked **no** is a difference between the paper and this plant, reported as measured.",
        "",
    ]
    return "\n".join(lines)
