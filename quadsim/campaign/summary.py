"""Recovery: the summary table and the heatmap of a campaign's rows (see :mod:`quadsim.campaign`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadsim.campaign.spec import NO_FAULT, _is_number
from quadsim.errors import ConfigError

#: [m] a rollout recovered if not diverged and final_position_error is below this.
RECOVERY_TOLERANCE = 0.05

def recovered(row: dict[str, Any], tolerance: float = RECOVERY_TOLERANCE) -> bool:
    """Flown, not diverged, and final_position_error < tolerance [m]. ``row`` is a database row
    or a :func:`quadsim.analysis.metrics.summarise` dict (an ``error`` row has no final error)."""
    fpe = row.get("final_position_error")
    return not row.get("diverged") and fpe is not None and fpe < tolerance


def summary_table(rows: Sequence[dict[str, Any]], tolerance: float = RECOVERY_TOLERANCE
                  ) -> list[dict[str, Any]]:
    """One entry per controller x fault template (first-seen order): flown (ok + diverged),
    recovered, recovery_rate (recovered / flown, None if none flown), diverged, errors,
    worst_error (largest max_position_error_after_fault [m] of the flown rows) and worst_axes."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["template"]), []).append(r)
    out = []
    for (ctrl, tpl), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] == NO_FAULT, kv[0][1])):
        flown = [r for r in rs if r["status"] != "error"]
        rec = sum(recovered(r, tolerance) for r in flown)
        errs = [r for r in flown if r.get("max_position_error_after_fault") is not None]
        worst = max(errs, key=lambda r: r["max_position_error_after_fault"], default=None)
        out.append({
            "controller": ctrl, "template": tpl, "flown": len(flown), "recovered": rec,
            "recovery_rate": rec / len(flown) if flown else None,
            "diverged": sum(1 for r in flown if r["status"] == "diverged"),
            "errors": len(rs) - len(flown),
            "worst_error": None if worst is None else worst["max_position_error_after_fault"],
            "worst_axes": None if worst is None else worst["axes"],
        })
    return out


def format_summary(table: Sequence[dict[str, Any]]) -> str:
    """The summary table as aligned text."""
    head = ("controller", "fault template", "flown", "recovered", "rate", "diverged", "errors",
            "worst err [m]", "worst at")
    lines = [head]
    for e in table:
        rate = "-" if e["recovery_rate"] is None else f"{100 * e['recovery_rate']:.0f}%"
        worst = "-" if e["worst_error"] is None else f"{e['worst_error']:.3f}"
        at = "-" if not e["worst_axes"] else ",".join(f"{k}={_label(v)}" for k, v in e["worst_axes"].items())
        lines.append((e["controller"], e["template"], str(e["flown"]), str(e["recovered"]), rate,
                      str(e["diverged"]), str(e["errors"]), worst, at))
    widths = [max(len(r[i]) for r in lines) for i in range(len(head))]
    text = []
    for r in lines:
        cells = (c.ljust(w) if i in (0, 1, 8) else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
        text.append("  ".join(cells).rstrip())
    text.insert(1, "-" * len(text[0]))
    text.append(f"recovered: not diverged and final position error < {RECOVERY_TOLERANCE:g} m; "
                "rate = recovered / flown (error rows apart)")
    return "\n".join(text) + "\n"


def _label(v: Any) -> str:
    if isinstance(v, list):
        return "(" + ",".join(f"{x:g}" if _is_number(x) else str(x) for x in v) + ")"
    return f"{v:g}" if _is_number(v) else str(v)


def _sort_key(v: Any) -> tuple:
    return (0, float(v), "") if _is_number(v) else (1, 0.0, json.dumps(v))


def _axis_values(rows: Sequence[dict[str, Any]], axis: str, values: dict[str, list[Any]]) -> list[Any]:
    """The values of ``axis`` in ``rows``, sorted; None (drawn "unset") first if some row lacks
    the axis: rows of a spec that did not sweep it, added to the database by an earlier
    campaign (a value itself is never None: TOML has no null)."""
    unset = [None] if any(axis not in r["axes"] for r in rows) else []
    return unset + sorted(values[axis], key=_sort_key)


def _index(values: list[Any], v: Any) -> int:
    """Where ``v`` is in ``values`` (a NaN, which equals nothing, at the first NaN)."""
    return next(i for i, x in enumerate(values) if x == v or (x != x and v != v))


def _tick(v: Any) -> str:
    return "unset" if v is None else _label(v)


def plot_heatmap(rows: Sequence[dict[str, Any]], path: str | Path, axes: tuple[str, str] | None = None,
                 tolerance: float = RECOVERY_TOLERANCE) -> None:
    """One PNG: a panel of recovery rate per fault template (rows) x controller (columns), over
    two axes of that template (default: the two that vary most; ``axes`` = (x, y) to choose),
    other axes pooled. Each cell shows recovered/flown; grey = nothing flown."""
    import numpy as np
    from matplotlib.figure import Figure

    flown = [r for r in rows if r["status"] != "error"]
    if not flown:
        raise ConfigError("no flown rollouts to plot")
    ctrls = list(dict.fromkeys(r["controller"] for r in flown))
    tpls = sorted(dict.fromkeys(r["template"] for r in flown), key=lambda t: (t == NO_FAULT, t))
    fig = Figure(figsize=(3.6 * len(ctrls) + 1.2, 3.0 * len(tpls) + 0.6), layout="constrained")
    grid = fig.subplots(len(tpls), len(ctrls), squeeze=False)
    image = None
    for i, tpl in enumerate(tpls):
        t_rows = [r for r in flown if r["template"] == tpl]
        values: dict[str, list[Any]] = {}
        for r in t_rows:
            for k, v in r["axes"].items():
                values.setdefault(k, [])
                if v not in values[k]:
                    values[k].append(v)
        varying = [k for k, vs in values.items() if len(vs) > 1]
        if axes is not None and all(a in values for a in axes):
            pair = list(axes)
        else:
            # The two axes with most values; on a tie the template's own axes (listed after the
            # setting axes) win, so e.g. onset x factor beats rotor_direction.
            order = list(values)
            pair = sorted(varying, key=lambda k: (-len(values[k]), -order.index(k)))[:2]
        xa = pair[0] if pair else None
        ya = pair[1] if len(pair) > 1 else None
        xs = _axis_values(t_rows, xa, values) if xa else [None]
        ys = _axis_values(t_rows, ya, values) if ya else [None]
        for j, ctrl in enumerate(ctrls):
            ax = grid[i, j]
            n = np.zeros((len(ys), len(xs)))
            k = np.zeros((len(ys), len(xs)))
            for r in t_rows:
                if r["controller"] != ctrl:
                    continue
                xi = _index(xs, r["axes"].get(xa)) if xa else 0
                yi = _index(ys, r["axes"].get(ya)) if ya else 0
                n[yi, xi] += 1
                k[yi, xi] += recovered(r, tolerance)
            rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
            image = ax.imshow(np.ma.masked_invalid(rate), cmap="RdYlGn", vmin=0.0, vmax=1.0,
                              origin="lower", aspect="auto")
            ax.set_facecolor("0.8")
            for yi in range(len(ys)):
                for xi in range(len(xs)):
                    if n[yi, xi]:
                        ax.text(xi, yi, f"{int(k[yi, xi])}/{int(n[yi, xi])}", ha="center", va="center",
                                fontsize=7)
            ax.set_xticks(range(len(xs)), [_tick(v) for v in xs] if xa else [""], fontsize=7)
            ax.set_yticks(range(len(ys)), [_tick(v) for v in ys] if ya else [""], fontsize=7)
            if xa:
                ax.set_xlabel(xa, fontsize=8)
            if ya:
                ax.set_ylabel(ya, fontsize=8)
            ax.set_title(f"{ctrl} | {tpl}", fontsize=8)
    fig.colorbar(image, ax=grid, shrink=0.8, label=f"recovery rate (final error < {tolerance:g} m)")
    fig.suptitle("quadsim campaign: recovery by axis pair", fontsize=10)
    fig.savefig(str(path), dpi=110)
