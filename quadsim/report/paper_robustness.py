"""``quadsim paper``'s robustness section: the robustness scores of the built-in fault-tolerant designs
(issue 24), on the quick grid (:mod:`quadsim.robustness`), as a section of REPORT.md and the
``robustness`` key of summary.json: the project's own ``ftc`` beside the paper's ``mm-l1`` and
the motor-aware ``mm-l1-motor``, on the same cells.

On by default (``--no-robustness`` skips it): the quick grid takes 6-45 s per design with warm
kernels (minutes more with a cold numba cache). The standard grid's scores come from
``quadsim robustness --controller NAME`` (docs/robustness.md).
"""

from __future__ import annotations

import shutil
import tempfile
from typing import Any, Callable

#: The designs scored, in the section's order: the project's fault-tolerant design, then the
#: paper's MM-L1 and the motor-aware one it is compared against.
DESIGNS = ("ftc", "mm-l1", "mm-l1-motor")
GRID = "quick"


def fly(workers: int, model: str | None = None, grid: str = GRID,
        on_progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Each design's score on ``grid``, flown in a scratch directory (removed after): per
    design ``{score, passed, failed, infeasible, feasible, grid_size, wall_time_s, failures}``
    (``failures``: the count of each first reason). ``on_progress("robustness", done, total)``
    as flights land, counted over the designs together (``total``: each design's flights times
    the number of designs)."""
    from quadsim.robustness import score

    out: dict[str, Any] = {"grid": grid, "designs": {}}
    scratch = tempfile.mkdtemp(prefix="quadsim-paper-robustness-")
    try:
        for i, name in enumerate(DESIGNS):
            def landed(done: int, total: int, before: int = i) -> None:
                if on_progress is not None:
                    on_progress("robustness", before * total + done, len(DESIGNS) * total)

            s = score(name, grid, f"{scratch}/{name}", workers=workers, model=model, write=False,
                      on_progress=landed)
            reasons: dict[str, int] = {}
            for c in s["cells"]:
                if c["verdict"] == "fail" and c["failures"]:
                    first = c["failures"][0].split()[0]
                    reasons[first] = reasons.get(first, 0) + 1
            out["designs"][name] = {k: s[k] for k in ("score", "passed", "failed", "infeasible", "feasible",
                                                     "grid_size", "wall_time_s")} | {"failures": reasons}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out


def summary_keys(result: dict[str, Any] | None) -> dict[str, Any]:
    """summary.json's ``robustness`` key (nothing with --no-robustness)."""
    return {} if result is None else {"robustness": result}


def render_section(result: dict[str, Any] | None) -> str:
    """REPORT.md's section (empty with --no-robustness)."""
    if result is None:
        return ""
    lines = ["", f"## Robustness scores ({result['grid']} grid, docs/robustness.md)", "",
             "| design | score (passed / feasible) | infeasible | failures by first reason | time [s] |",
             "|---|---|---|---|---|"]
    for name, d in result["designs"].items():
        score = "n/a" if d["score"] is None else f"{100 * d['score']:.0f} %"
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(d["failures"].items())) or "-"
        lines.append(f"| `{name}` | {score} ({d['passed']}/{d['feasible']}) | {d['infeasible']} | {reasons} | "
                     f"{d['wall_time_s']:.0f} |")
    lines += ["", "The standard grid's scores: `quadsim robustness --controller NAME --out DIR`.", ""]
    return "\n".join(lines)
