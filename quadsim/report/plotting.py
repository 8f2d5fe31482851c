"""Static figures of rollouts (matplotlib, Agg backend: works headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsim import frames
from quadsim.outputs import Outputs, new_file
from quadsim.loop.result import RolloutResult


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mark_faults(ax, result: RolloutResult) -> None:
    for e in result.fault_events:
        ax.axvline(e["time"], color="0.5", ls="--", lw=0.8)


def plot_rollout(result: RolloutResult, path: str | Path, *, outputs: Outputs | None = None) -> None:
    """Position vs reference (NED), attitude, rotor commands, adaptive estimates, active model, as
    the new PNG file ``path`` (with ``outputs``: published with the command's other files)."""
    plt = _plt()
    has_mm = result.active_model is not None
    rows = 5 if has_mm else 4
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.2 * rows), sharex=True)
    t = result.t
    ax = axes[0]
    for i, (name, color) in enumerate(zip(("X", "Y", "Z"), ("C0", "C1", "C2"))):
        ax.plot(t, result.x[:, frames.X + i], color=color, label=f"{name}")
        ax.plot(t, result.ref[:, i], color=color, ls=":", lw=1)
    ax.set_ylabel("position NED [m]")
    ax.legend(loc="best", fontsize=8, ncol=3)
    title = f"{result.scenario.controller}  faults: {', '.join(result.scenario.faults) or 'none'}"
    if result.diverged:
        title += f"  (diverged at {result.diverged_at:.2f} s: {result.diverged_reason})"
    ax.set_title(title, fontsize=9)
    ax = axes[1]
    for i, name in enumerate(("phi", "theta", "psi")):
        ax.plot(t, np.degrees(result.x[:, frames.PHI + i]), label=name)
    ax.set_ylabel("attitude [deg]")
    ax.legend(loc="best", fontsize=8, ncol=3)
    ax = axes[2]
    for i in range(4):
        ax.plot(t, result.u[:, i], label=f"rotor {i + 1}", lw=1)
    ax.set_ylabel("command u [V$^2$]")
    ax.legend(loc="best", fontsize=8, ncol=4)
    ax = axes[3]
    if "omega_hat" in result.signals:
        for i in range(4):
            ax.plot(t, result.signals["omega_hat"][:, i], label=f"$\\hat\\omega_{i + 1}$", lw=1)
        ax.set_ylabel("estimate")
        ax.legend(loc="best", fontsize=8, ncol=4)
    else:
        ax.plot(t, result.position_error, color="k", lw=1)
        ax.set_ylabel("|p - r| [m]")
    if has_mm:
        ax = axes[4]
        ax.step(t, result.active_model, where="post", color="k")
        ax.set_ylabel("active model")
        ax.set_yticks(range(max(result.costs.shape[1], 1)))
    for ax in axes:
        _mark_faults(ax, result)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    _save(fig, path, outputs)


def _save(fig, path: str | Path, outputs: Outputs | None = None) -> None:
    """Write the new file whole or not at all (:func:`quadsim.outputs.new_file`), and close the figure."""
    plt = _plt()
    try:
        with new_file(path, outputs) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
