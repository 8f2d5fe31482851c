"""The envelope's rows for measured states and air (issue #15 item 4): the paper's controllers
flying on an estimate (``--sensors mocap`` / ``gnss``) and through a 3 m/s wind with moderate
turbulence, and which of Section 5's claims survive each.

**Variants** (:data:`VARIANTS`): each a label, :class:`~quadsim.scenario.Scenario` overrides and
faults added to every flight:

- ``mocap``, ``gnss``: the sensing presets (quadsim.sensing.settings: an ADIS16448-class IMU with
  motion capture at 100 Hz, or a consumer IMU with GNSS at 10 Hz, and the estimator of
  quadsim.sensing.estimator), the ideal actuator, still air;
- ``wind + turbulence``: the true state, air on (``[plant]`` density 1.204 kg/m^3, rotor_drag
  0.138 N s/m, docs/air.md) and :data:`WIND_FAULTS`: a constant wind of 3 m/s from the north
  (``wind:vx=-3``, the air's velocity in NED) and Dryden turbulence of the specification's
  moderate level (W20 = 15.4 m/s) from take-off;
- ``mocap + wind + turbulence``: both at once.

**Designs** (:data:`DESIGNS`): the paper's ``l1`` and ``mm-l1`` as Section 5 flies them, then the
opt-in changes these rows motivate, one after the other: ``unmatched = "dc"`` (L1 compensates
the unmatched part of its estimate at DC: a horizontal drag force does not lie in the span of
B, so without it L1 holds position in wind only through the LQR baseline, 0.24 m downwind);
for MM-L1 also ``switching = {warmup = 0.5}`` (no switch while the costs' integrals fill; on
measured states the paper's rule can switch on noise at take-off,
quadsim.controllers.adaptive.SwitchingRule); and a filter bandwidth K = 10 instead of 160 (with the DC
term, K = 160 passes the noise of the unmatched estimate to the rotors and the vehicle is lost
on either sensing preset).

**Flights**: cases "none", "a" and "b" of :data:`quadsim.report.envelope_runs.CASE_FAULTS` (rotor 1 at
:data:`~quadsim.report.envelope_runs.ONSET` = 8 s), :data:`~quadsim.report.envelope_runs.DURATION` = 15 s, for
each seed of :data:`SEEDS` (the flight's one generator draws the sensor noise and the
turbulence, so the seeds are different noise and gust samples). Metrics are on the true state.

**Entries** (``summary.json`` key ``envelope_sensing_air``, ``entries``): one per flight,
``{variant, controller, options, case, seed, recovered, max_error, final_error, chatter,
final_model, first_switch_delay}``; ``options`` the design's options as text ("" none);
``final_model`` the active model at the end and ``first_switch_delay`` [s] the first switch after
the fault (None for single-model controllers or no switch).

**Claims**: the runs of Section 5 (:func:`quadsim.report.paper_runs.paper_runs`, 30 s, faults at 13 s,
seed 0) flown again on each variant and judged by
:func:`quadsim.report.paper_report.evaluate_claims`, as the realistic motor's are.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from quadsim.report.envelope_runs import CASE_FAULTS, CASES, CLAIM_DURATION, DURATION, ONSET, EnvelopeRun
from quadsim.scenario import Scenario

#: [plant] keys of the air: density [kg/m^3] (sea level, ISA) and the rotor-drag coefficient
#: [N s/m] (docs/air.md).
AIR = (("density", 1.204), ("rotor_drag", 0.138))
#: A 3 m/s wind from the north (the air moves south: NED vx = -3) and moderate Dryden
#: turbulence (W20 = 30 kt = 15.4 m/s), both from take-off.
WIND_FAULTS = ("wind:vx=-3,vy=0,vz=0@0", "gust:intensity=15.4@0")
#: Seeds of every entry's flight.
SEEDS = (0, 1, 2, 3)


@dataclass(frozen=True)
class Variant:
    """A plant/sensing variant: its label (no "/"), Scenario overrides and faults added to
    every flight."""

    label: str
    overrides: tuple[tuple[str, Any], ...] = ()
    faults: tuple[str, ...] = ()


VARIANTS: tuple[Variant, ...] = (
    Variant("mocap", (("sensors", "mocap"),)),
    Variant("gnss", (("sensors", "gnss"),)),
    Variant("wind + turbulence", (("plant_params", AIR),), WIND_FAULTS),
    Variant("mocap + wind + turbulence", (("plant_params", AIR), ("sensors", "mocap")), WIND_FAULTS),
)

#: (controller, options as sorted (key, value) pairs, options as the report shows them).
DESIGNS: tuple[tuple[str, tuple[tuple[str, Any], ...], str], ...] = (
    ("l1", (), ""),
    ("mm-l1", (), ""),
    ("l1", (("unmatched", "dc"),), "unmatched = dc"),
    ("mm-l1", (("switching", (("warmup", 0.5),)), ("unmatched", "dc")), "unmatched = dc, warmup 0.5 s"),
    ("mm-l1", (("k_filter", 10.0), ("switching", (("warmup", 0.5),)), ("unmatched", "dc")),
     "unmatched = dc, K = 10, warmup 0.5 s"),
)

ENTRY_KEYS = ("variant", "controller", "options", "case", "seed", "recovered", "max_error", "final_error",
              "chatter", "final_model", "first_switch_delay")


@dataclass(frozen=True)
class AirRun:
    """One flight of these rows: the envelope run and the design's options text and seed."""

    run: EnvelopeRun
    options: str
    seed: int


def variant_scenario(base: Scenario, variant: Variant) -> Scenario:
    """``base`` with the variant's overrides and its faults before the base's."""
    return replace(base, faults=(*variant.faults, *base.faults), **dict(variant.overrides))


def air_runs(variants: tuple[Variant, ...] = VARIANTS, designs=DESIGNS, seeds: tuple[int, ...] = SEEDS,
             duration: float = DURATION, onset: float = ONSET) -> list[AirRun]:
    """Every (variant, design, case, seed) flight, in that order (durations, onset [s])."""
    faults = dict(CASE_FAULTS)
    out = []
    for v in variants:
        if "/" in v.label:
            raise ValueError(f"variant label {v.label!r} contains '/'")
        for d, (ctrl, options, shown) in enumerate(designs):
            for case in CASES:
                spec = () if case == "none" else (faults[case].format(onset=onset),)
                for seed in seeds:
                    sc = variant_scenario(Scenario(controller=ctrl, faults=spec, duration=duration, seed=seed,
                                                   controller_params=options), v)
                    key = f"sensing-air/{v.label}/{d}/{case}/{seed}"
                    out.append(AirRun(EnvelopeRun(key, sc, v.label, ctrl, case, float(onset)), shown, seed))
    return out


def claim_runs(variants: tuple[Variant, ...] = VARIANTS, duration: float = CLAIM_DURATION) -> list[EnvelopeRun]:
    """The runs of Section 5 on each variant, keyed "claims/LABEL/PAPER_KEY"."""
    from quadsim.report.paper_runs import ONSET as PAPER_ONSET
    from quadsim.report.paper_runs import paper_runs

    return [EnvelopeRun(f"claims/{v.label}/{r.key}", variant_scenario(r.scenario, v), v.label,
                        r.scenario.controller, r.key, PAPER_ONSET)
            for v in variants for r in paper_runs(duration)]


def entry(a: AirRun, summary: dict) -> dict:
    """The entry of a flown run (module docstring), keys in :data:`ENTRY_KEYS` order."""
    from quadsim.campaign import recovered

    run = a.run
    max_error = summary["max_error_from_onset"] if run.case == "none" else summary["max_position_error_after_fault"]
    return {"variant": run.variant, "controller": run.controller, "options": a.options, "case": run.case,
            "seed": a.seed, "recovered": bool(recovered(summary)), "max_error": max_error,
            "final_error": summary["final_position_error"], "chatter": summary["command_chatter"],
            "final_model": summary["final_model"], "first_switch_delay": summary["first_switch_delay"]}


def results(air: list[AirRun], claims: list[EnvelopeRun], summaries: dict[str, dict],
            variants: tuple[Variant, ...] = VARIANTS) -> dict[str, Any]:
    """What summary.json keeps under ``envelope_sensing_air``: the entries, and per variant the
    claims evaluated on its Section 5 runs (with those runs' summaries)."""
    from quadsim.report.paper_report import evaluate_claims

    per_variant = {}
    for v in variants:
        runs = {r.case: summaries[r.key] for r in claims if r.variant == v.label}
        if runs:
            per_variant[v.label] = {"runs": runs, "claims": evaluate_claims(runs)}
    return {"entries": [entry(a, summaries[a.run.key]) for a in air], "variants": per_variant}


# ------------------------------------------------------------------------------ report


def _g(v: float | None, fmt: str = ".2g") -> str:
    return "-" if v is None else format(v, fmt)


def _median(values: list[float]) -> float | None:
    import numpy as np

    return float(np.median(values)) if values else None


def _cell(entries: list[dict]) -> str:
    """One table cell over a case's seeds: recovered and lost counts, the worst error (largest
    over the seeds) and the median final error [m]; for a multiple-model controller the seeds
    not lost whose final model is the right one (0 for no fault and case (a), 1 for case (b))
    and the range of their first-switch delays [ms]."""
    n = len(entries)
    lost = [e for e in entries if e["final_error"] is None or e["chatter"] is None]
    held = [e for e in entries if e not in lost]
    text = f"{sum(e['recovered'] for e in entries)}/{n} rec."
    if lost:
        text += f", **{len(lost)} lost**"
    worst = [e["max_error"] for e in held if e["max_error"] is not None]
    if held:
        text += f"; {_g(max(worst) if worst else None)} / {_g(_median([e['final_error'] for e in held]))} m"
    if entries[0]["final_model"] is not None and held:
        right = 1 if entries[0]["case"] == "b" else 0
        ok = [e for e in held if e["final_model"] == right]
        text += f"; model {right}: {len(ok)}/{len(held)}"
        delays = [1000 * e["first_switch_delay"] for e in ok if e["first_switch_delay"] is not None]
        if delays and right:
            text += f" at +{min(delays):.0f}-{max(delays):.0f} ms"
    return text


def render(sensing_air: dict[str, Any], realistic_claims: list[dict], ideal_claims: list[dict] | None) -> list[str]:
    """The REPORT.md section: the table of entries and which claims survive each variant."""
    entries = sensing_air.get("entries", [])
    if not entries:
        return []
    seeds = sorted({e["seed"] for e in entries})
    lines = ["## Robustness: flying on measured states, through wind", "",
             f"Every flight {DURATION:g} s with the faults on rotor 1 at {ONSET:g} s, seeds {', '.join(map(str, seeds))} "
             "(each seed a different sample of sensor noise and turbulence), errors on the true state. Variants: "
             "`--sensors mocap` (100 Hz motion capture, tactical IMU) and `--sensors gnss` (10 Hz GNSS, consumer IMU) "
             "with the estimator of docs/sensing.md; *wind + turbulence*: the air on (density 1.204, rotor_drag 0.138) "
             f"with `{WIND_FAULTS[0]}` (3 m/s from the north) and `{WIND_FAULTS[1]}` (moderate Dryden "
             "turbulence) from take-off; and both. Cells: recovered (final error < 0.05 m) and lost seeds; the "
             "worst error after the fault (largest over the seeds) / the median final error [m]; for MM-L1, of the "
             "seeds not lost those ending on the right model (1 after the inversion, else 0) and their first switch after the "
             "fault. Every entry is in `summary.json` under `envelope_sensing_air`.", "",
             "| variant | design | no fault | (a) loss | (b) loss + inversion |", "|---|---|---|---|---|"]
    for v in dict.fromkeys(e["variant"] for e in entries):
        for ctrl, _, shown in DESIGNS:
            mine = [e for e in entries if e["variant"] == v and e["controller"] == ctrl and e["options"] == shown]
            if not mine:
                continue
            cells = [_cell([e for e in mine if e["case"] == c]) for c in CASES]
            lines.append(f"| {v} | `{ctrl}`{' (' + shown + ')' if shown else ''} | " + " | ".join(cells) + " |")
    lines += [""] + _survival_lines(sensing_air.get("variants", {}), realistic_claims, ideal_claims)
    return lines


def _survival_lines(per_variant: dict[str, dict], realistic_claims: list[dict],
                    ideal_claims: list[dict] | None) -> list[str]:
    columns: list[tuple[str, list[dict]]] = []
    if ideal_claims:
        columns.append(("Section 5 (ideal)", ideal_claims))
    if realistic_claims:
        columns.append(("realistic motor", realistic_claims))
    columns += [(label, data["claims"]) for label, data in per_variant.items()]
    if not columns:
        return []
    names = [c["claim"] for c in columns[-1][1]]
    lines = ["### Which of the paper's claims survive", "",
             "The runs of Section 5 (30 s, faults at 13 s, seed 0) flown again on each variant and judged by the same "
             "criteria as the table at the top (a claim of recovery needs final error < 0.05 m: on GNSS-grade "
             "position the hover error itself is about 0.1 m, see the no-fault column above).", ""]
    for label, claims in columns:
        paper = [c for c in claims if c["source"] == "paper"]
        early = _lost_before_fault(per_variant.get(label, {}).get("runs", {}))
        lines.append(f"- **{label}**: {sum(c['reproduced'] for c in paper)} of the paper's {len(paper)} claims hold."
                     + (f" Lost before any fault: {early}." if early else ""))
    if any(_lost_before_fault(data.get("runs", {})) for data in per_variant.values()):
        lines += ["", "A multiple-model run lost before any fault switched on sensor noise at take-off: the paper's "
                  "switching rule compares costs that are a few steps' prediction errors there (docs/sensing.md). "
                  "`switching = {warmup = 0.5}` holds switches until the costs have filled (with K = 10, the last design "
                  "of the table above, no seed is lost on mocap)."]
    lines += ["", "| claim | source | " + " | ".join(label for label, _ in columns) + " |",
              "|---|---|" + "---|" * len(columns)]
    for i, name in enumerate(names):
        source = columns[-1][1][i]["source"]
        cells = []
        for _, claims in columns:
            c = next((c for c in claims if c["claim"] == name), None)
            cells.append("-" if c is None else ("yes" if c["reproduced"] else "**no**"))
        lines.append(f"| {name} | {source} | " + " | ".join(cells) + " |")
    lines += ["", "What each run measured is in `summary.json` (`envelope_sensing_air.variants.LABEL.claims`).", ""]
    return lines


def _lost_before_fault(runs: dict[str, dict]) -> str:
    """The runs (paper keys) lost before their fault, or without one, with the time [s]: e.g.
    MM-L1 switching on sensor noise at take-off ("" if none)."""
    from quadsim.report.paper_runs import ONSET as PAPER_ONSET

    lost = [(key, s["diverged_at"]) for key, s in runs.items()
            if s["diverged"] and s["diverged_at"] is not None and s["diverged_at"] < PAPER_ONSET]
    return ", ".join(f"`{key}` at {t:.2f} s" for key, t in lost)
