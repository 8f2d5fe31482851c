"""The flights of ``quadsim paper`` (:mod:`quadsim.report.paper`): Section 5's runs, the sweep beyond
the paper, and :func:`_fly`, which the process pool's workers call on each run.

Split from quadsim/report/paper.py (issue #13: no file over about 500 lines); every name here is also
importable from :mod:`quadsim.report.paper`.
"""

from __future__ import annotations

from dataclasses import dataclass

from quadsim.scenario import Scenario

LOSS = "loe:rotor={k},factor=0.5@13"
INVERSION = "invert:rotor={k},factor=0.5@13"
ONSET = 13.0


@dataclass(frozen=True)
class Run:
    key: str
    scenario: Scenario


def paper_runs(duration: float = 30.0, model: str | None = None) -> list[Run]:
    """The runs of the paper's claims; ``model`` an MJCF file (None: the X-pro)."""
    runs: list[Run] = []
    for ctrl in ("l1", "mrac", "mm-l1", "mm-mrac"):
        runs.append(Run(f"a/{ctrl}", Scenario(controller=ctrl, faults=(LOSS.format(k=1),), duration=duration, model=model)))
        runs.append(Run(f"b/{ctrl}", Scenario(controller=ctrl, faults=(INVERSION.format(k=1),), duration=duration,
                                              model=model)))
    for k in (2, 3, 4):
        for ctrl in ("l1", "mrac", "mm-l1"):
            runs.append(Run(f"b{k}/{ctrl}", Scenario(controller=ctrl, faults=(INVERSION.format(k=k),), duration=duration,
                                                     model=model)))
    runs.append(Run("nofault/mm-l1", Scenario(controller="mm-l1", duration=2 * duration, model=model)))
    runs.append(Run("b-unidirectional/mm-l1", Scenario(controller="mm-l1", faults=(INVERSION.format(k=1),),
                                                        duration=duration, rotor_direction="unidirectional",
                                                        model=model)))
    return runs


SWEEP_CONTROLLERS = ("l1", "mm-l1", "mm-mrac")
SWEEP_FACTORS = (0.25, 0.5, 0.75, 1.0)
SWEEP_ONSETS = (3.0, 6.0, 9.0, 12.0)
SWEEP_DURATION = 20.0
FAULT_KINDS = (
    "loe:rotor=1,factor=0.5@13", "invert:rotor=1,factor=0.5@13", "invert-torque:rotor=1@13",
    "kf:rotor=1,factor=-0.5@13", "com:dx=0.05,dy=-0.03@13", "mass:factor=1.3@13", "stuck:rotor=1@13",
)


TORQUE_MODEL_SET = "nominal,1,2,3,4,t1,t2,t3,t4"


def sweep_runs(model: str | None = None) -> list[Run]:
    """Beyond the paper: inversion of every rotor x severity x onset (onsets during and after
    the climb), 20 s flights; and one flight per fault kind for l1 and mm-l1."""
    from dataclasses import replace

    return [Run(r.key, replace(r.scenario, model=model)) for r in _sweep_runs()]


def _sweep_runs() -> list[Run]:
    runs = []
    for ctrl in SWEEP_CONTROLLERS:
        for k in (1, 2, 3, 4):
            for f in SWEEP_FACTORS:
                for onset in SWEEP_ONSETS:
                    spec = f"invert:rotor={k},factor={f:g}@{onset:g}"
                    runs.append(Run(f"sweep/{ctrl}/{k}/{f:g}/{onset:g}",
                                    Scenario(controller=ctrl, faults=(spec,), duration=SWEEP_DURATION)))
    for ctrl in ("l1", "mm-l1"):
        for spec in FAULT_KINDS:
            runs.append(Run(f"kinds/{ctrl}/{spec.split(':')[0]}", Scenario(controller=ctrl, faults=(spec,))))
    # The paper's set has no model for a torque-only inversion; the same flight with the four
    # torque-inversion hypotheses added (quadsim.controllers.models.torque_inverted).
    runs.append(Run("kinds/mm-l1+torque-models/invert-torque",
                    Scenario(controller="mm-l1", faults=("invert-torque:rotor=1@13",), models=TORQUE_MODEL_SET)))
    return runs


def _summary_only(run: Run):
    key, summary, _ = _fly(run)
    return key, summary


def _fly(run: Run):
    from quadsim.analysis.metrics import summarise
    from quadsim.loop.rollout import run_scenario

    result = run_scenario(run.scenario)
    return run.key, summarise(result), result
