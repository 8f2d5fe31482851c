"""``quadsim compare``: the MuJoCo plant against the paper's analytic model on the same inputs.

Two checks, both computed from the vehicle parameters read from the MJCF model:

1. **Trajectories.** One seeded, exciting rotor-command sequence (collective steps, per-rotor
   doublet pairs and cosines around the hover trim, held constant over each physics step) is flown
   through the MuJoCo plant (on a copy of the model, with the file's own physics options --
   timestep and integrator -- unless ``--timestep`` / ``--integrator`` override them; RK4 at
   1 kHz for the X-pro) and through
   :meth:`quadsim.vehicle.analytic.AnalyticModel.rhs` (Eqs. 5-6) integrated with
   :func:`scipy.integrate.solve_ivp` (DOP853, rtol 1e-11, atol 1e-12), one solve per hold
   interval so the zero-order hold is exact. Both start from the same hover state. Reported:
   the largest position [m], attitude [rad], body-velocity [m/s] and body-rate [rad/s]
   differences over time, and ``left_out``: what the analytic model leaves out for *this* file
   (fluid forces from a density or viscosity, a CoM away from the body origin, contacts, a
   low-order integrator), which is what a large difference is to be read against.

   With a motor (``--plant``, ``--motor-tau``, ``--delay``; the plant settings of
   :mod:`quadsim.plant.settings`, resolved over the file's own numerics as a flight resolves
   them), two more things are reported. ``with_motor_model``: the plant *with* the motor (its
   delay and motor components, built from the settings as a flight builds them) against the
   analytic model given exactly what MuJoCo applies: the commands through
   :func:`quadsim.plant.motor.simulate` (the same zero-order hold and per-step closed form, hence the
   same controls ``s|s|`` as the Motor kernel, step for step) and, with rotor inertia, the same
   reaction and gyroscopic torque (:func:`quadsim.plant.motor.rotor_inertia_torque` from the analytic
   state at the start of each step, held over it, as the kernel holds it in ``qfrc_applied``).
   ``residual_by_effect``: the *motorless* analytic model (the design model) against the plant
   with one effect at a time (:data:`EFFECTS`: ``lag``, ``delay``, ``rotor_inertia``) and with
   all of them (``all``), so the design model's error is reported with its causes.

2. **Linearisation.** ``mujoco.mjd_transitionFD`` (central differences) of the plant at hover,
   converted to the paper's continuous-time coordinates, against the closed-form A, B of
   Eq. (8). mjd_transitionFD does not support the RK4 integrator, so it is evaluated on a copy of
   the model switched to MuJoCo's semi-implicit Euler at the same timestep, whose discrete map is
   inverted exactly (see :func:`continuous_from_euler`); as a second, independent check the RK4
   step the plant actually flies is finite-differenced here (same tangent coordinates) and
   converted with the matrix logarithm of the ZOH-augmented transition matrix
   (:func:`continuous_from_zoh`). Tangent coordinates are MuJoCo's: ``dq = [dpos world (3),
   drot body (3)]``, then ``dv = [dvel world (3), domega body (3)]``; the map to the paper state
   is linearised exactly by central differences of :func:`quadsim.frames.mujoco_to_paper`
   composed with ``mj_integratePos``.

3. **The lighter plant** (``--light``; :mod:`quadsim.analysis.compare_light`): MuJoCo's Euler
   integrator against the file's on the same sequence (open loop), and one controller flown on
   both plants (closed loop), position and attitude differences over time.

4. **Air, per effect** (``--air``, ``--density``, ``--rotor-drag``, ``--wind``; :mod:`quadsim.plant.air`).
   The same command sequence is flown through the plant with one air effect at a time: body
   drag (MuJoCo's fluid model at the density, still air), rotor drag (the H-force kernel, still
   air, no fluid model) and wind (both drags, a steady wind). Each is compared (i) with the
   analytic model carrying the same drag terms (:func:`quadsim.plant.air.air_wrench`; what is left is
   integration and the rotor drag's zero-order hold over each physics step) and (ii) with the
   drag-free analytic model (the effect's size: what a controller designed on Eq. (8) does not
   know about).

Every number comes from the run; nothing is tabulated. The checks live in :mod:`quadsim.analysis.compare_linear`,
:mod:`quadsim.analysis.compare_motor` and :mod:`quadsim.analysis.compare_air` (the shared flights in
:mod:`quadsim.analysis.open_loop`); their names are importable from here too. The command line
(flags, the text report) is :mod:`quadsim.cli.compare`.
"""


from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from quadsim import frames
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.loop.budget import COMPARE_BYTES_PER_STEP, check_memory
from quadsim.analysis.compare_air import AirCase, _air_differences, air_effects, fly_air  # noqa: F401
from quadsim.analysis.open_loop import (  # noqa: F401
    ATOL,
    INTEGRATOR,
    RTOL,
    TIMESTEP,
    _attitude_difference,
    _compared_vehicle,
    _fly_analytic,
    _fly_plant,
    origin_offset,
    _hover_state,
    _rotation,
    integrate_analytic,
    integrator_name,
    left_out,
    residuals,
)
from quadsim.analysis.compare_linear import (  # noqa: F401
    FD_EPS,
    _relative_difference,
    _step_jacobian_fd,
    continuous_from_euler,
    continuous_from_zoh,
    linearisation,
    tangent_to_paper_jacobian,
)
from quadsim.analysis.compare_motor import EFFECTS, Effect, _only_settings, fly_motor, plant_scenario  # noqa: F401
from quadsim.errors import ConfigError
from quadsim.outputs import Outputs, new_file
from quadsim.plant.physics import Plant
from quadsim.plant.settings import resolve_plant_settings
from quadsim.vehicle.motor_estimate import preset_values
from quadsim.vehicle.model import Vehicle, load_vehicle

#: Size of the per-rotor (differential) part of the excitation [V^2 at the X-pro's hover trim].
DIFFERENTIAL_GAIN = 5.0


# --------------------------------------------------------------------------------------------
# The input sequence
# --------------------------------------------------------------------------------------------


def excitation(
    trim: np.ndarray, n_steps: int, dt: float, rng: np.random.Generator, ctrl_range: np.ndarray
) -> np.ndarray:
    """A seeded, exciting rotor-command sequence around the hover trim.

    Each rotor's command is the trim plus
    - collective steps (the same on all four rotors) every 0.5 s, biased upward so the vehicle
      climbs away from the floor,
    - two step patterns per rotor, +a for T, -a for 2T, +a for T (a pair of opposite doublets:
      both the rate and the angle they excite return to zero, so attitudes do not drift),
    - two cosines per rotor with random frequency 1-4 Hz and sign (a cosine, unlike a sine,
      excites no secular drift of the attitude; its offset a/(I w^2) is small at w >= 2 pi).

    Args:
        trim: (4,) hover commands [V^2].
        n_steps: number of hold intervals.
        dt: hold interval [s] (the plant's timestep: zero-order hold at 1 kHz).
        rng: the one random generator of the run.
        ctrl_range: (4, 2) command limits [V^2]; the sequence is clipped to them.

    Returns:
        (n_steps, 4) commands [V^2], row k held over [k dt, (k + 1) dt).
    """
    t = np.arange(n_steps) * dt
    duration = n_steps * dt
    n_rotors = trim.shape[0]
    u = np.tile(trim, (n_steps, 1))
    # Amplitudes are set for the X-pro (trim 52.5 V^2) and scale with another vehicle's trim.
    scale = float(np.mean(np.abs(trim))) / 52.5
    diff = DIFFERENTIAL_GAIN * scale
    # Collective steps: -0.5 to +2.5 V^2 per rotor at the X-pro scale (mean +1: a slow climb).
    edges = np.arange(0.0, duration, 0.5)
    levels = scale * (1.0 + rng.uniform(-1.5, 1.5, size=edges.shape))
    u += levels[np.searchsorted(edges, t, side="right") - 1][:, None]
    for i in range(n_rotors):
        # Doublet pairs: + for T, - for 2T, + for T.
        for _ in range(2):
            start = rng.uniform(0.05, 0.75) * duration
            width = rng.uniform(0.1, 0.25)
            amp = diff * rng.uniform(0.8, 1.5) * rng.choice([-1.0, 1.0])
            u[(t >= start) & (t < start + width), i] += amp
            u[(t >= start + width) & (t < start + 3 * width), i] -= amp
            u[(t >= start + 3 * width) & (t < start + 4 * width), i] += amp
        # Cosines.
        for _ in range(2):
            f = rng.uniform(1.0, 4.0)
            amp = diff * rng.uniform(0.5, 1.5) * rng.choice([-1.0, 1.0])
            u[:, i] += amp * np.cos(2 * np.pi * f * t)
    return np.clip(u, ctrl_range[:, 0], ctrl_range[:, 1])


# --------------------------------------------------------------------------------------------
# Trajectories
# --------------------------------------------------------------------------------------------


def fly_both(vehicle: Vehicle, seed: int, duration: float, timestep: float | None = None,
             integrator: str | None = None) -> dict[str, Any]:
    """Fly the seeded sequence through the plant (a copy of ``vehicle.model`` with its file's
    timestep and integrator, or the given ones; the paper's ideal actuator) and through the
    analytic model built from ``vehicle.params``.

    Returns a dict of arrays: ``t`` (N+1,), ``u`` (N, 4), ``x_plant`` and ``x_analytic``
    (N+1, 12), and ``unstable``: whether MuJoCo raised an instability warning.
    """
    dt = Plant(_compared_vehicle(vehicle), timestep=timestep, integrator=integrator).dt
    n = int(round(duration / dt))
    if n < 1:
        raise ConfigError(f"--duration must be at least one timestep ({dt} s), got {duration}")
    check_memory(n * COMPARE_BYTES_PER_STEP, f"--duration {duration:g} s ({n} steps)")
    analytic = AnalyticModel(vehicle.params)
    rng = np.random.default_rng(seed)
    u = excitation(analytic.trim(), n, dt, rng, vehicle.params.ctrl_range)
    flown = _fly_plant(vehicle, u, None, timestep, integrator, seed)
    x_analytic = _fly_analytic(analytic, flown["x"][0], u, dt)
    return {
        "t": np.arange(n + 1) * dt,
        "u": u,
        "x_plant": flown["x"],
        "x_origin": flown["x_origin"],
        "x_analytic": x_analytic,
        "unstable": flown["unstable"],
        "dt": dt,
    }


# --------------------------------------------------------------------------------------------
# The library function
# --------------------------------------------------------------------------------------------


def _differences(x_plant: np.ndarray, x_model: np.ndarray) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """The largest differences (position [m], attitude [rad], velocity [m/s], rate [rad/s]) and
    the final position difference [m] of two flights, and the per-sample residuals."""
    res = residuals(x_plant, x_model)
    summary = {f"max_{k}_difference": float(v.max()) for k, v in res.items()}
    summary["final_position_difference"] = float(res["position"][-1])
    return summary, res


def compare(
    vehicle: Vehicle | None = None, seed: int = 0, duration: float = 5.0, *, keep_series: bool = False,
    timestep: float | None = None, integrator: str | None = None, plant: str | None = None,
    plant_params: Mapping[str, Any] | None = None,
    air: AirCase | None = None, light: bool = False, light_controller: str | None = None,
) -> dict[str, Any]:
    """Compare the MuJoCo plant with the analytic model (Eqs. 5-8) of the same vehicle.

    Args:
        vehicle: the vehicle (default: the Draganfly X-pro). Its model is copied, not edited.
        seed: seed of the input sequence.
        duration: length of the flight [s].
        keep_series: also return the time series under ``"series"`` (numpy arrays, not JSON).
        timestep, integrator: physics step [s] and integrator ("rk4", "euler", "implicit",
            "implicitfast") of the compared plant; default the model file's own.
        plant, plant_params: the motor's settings as a scenario gives them (a preset name, and
            overrides such as ``{"motor_tau": 0.05, "delay": 0.002}``; None values ignored),
            resolved over the model file's numerics (:func:`quadsim.plant.settings.resolve_plant_settings`).
        air: also fly the sequence in this air, one effect at a time (:func:`air_effects`),
            reported under ``"air"``.
        light: also compare the lighter plant (:mod:`quadsim.plant.light`) with this one, open
            loop on the same sequence and closed loop under ``light_controller`` (default mm-l1),
            reported under ``"light"`` (:mod:`quadsim.analysis.compare_light`).

    Returns:
        A JSON-ready dict: ``max_position_difference`` [m], ``max_attitude_difference`` [rad]
        (geodesic angle), ``max_velocity_difference`` [m/s], ``max_rate_difference`` [rad/s]
        between the rigid-body plant (the paper's ideal actuator) and the analytic model;
        ``linearisation_difference`` (mjd_transitionFD vs Eq. 8, relative to the largest entry of
        A and of B, the larger of the two), details under ``"linearisation"``; how exciting
        the flight was (``max_tilt`` [rad], ``max_speed`` [m/s], ``max_rate`` [rad/s], ...);
        ``motor``: the plant settings compared; ``with_motor_model``: the same differences between
        the plant with the motor and the analytic model with the same motor; ``residual_by_effect``:
        for each of :data:`EFFECTS` and ``all``, the differences between the plant with it and the
        motorless analytic model, and the ``settings`` of that plant.
    """
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration must be a positive finite number of seconds, got {duration}")
    from quadsim.scenario import MAX_DURATION, MAX_TIMESTEP, MIN_TIMESTEP, check_physics_steps

    if duration > MAX_DURATION:
        raise ConfigError(f"--duration must be <= {MAX_DURATION:g} s (a day; a multirotor's battery lasts under "
                          f"an hour), got {duration:g}")
    vehicle = load_vehicle() if vehicle is None else vehicle
    dt = float(timestep) if timestep is not None else float(vehicle.model.opt.timestep)
    if not (math.isfinite(dt) and MIN_TIMESTEP <= dt <= MAX_TIMESTEP):
        raise ConfigError(f"{'--timestep' if timestep is not None else 'the model file timestep'} must be in "
                          f"[{MIN_TIMESTEP:g}, {MAX_TIMESTEP:g}] s (finer is over 10^6 steps per simulated second, "
                          f"coarser leaves the attitude dynamics unresolved), got {dt:g}")
    check_physics_steps(float(duration), dt, "the given" if timestep is not None else "the model file's")
    settings = resolve_plant_settings(vehicle.model, plant, plant_params, dt,
                                      preset_values=preset_values(vehicle, plant, dt))
    n = int(round(float(duration) / dt))
    # The motor comparison keeps 2 + len(EFFECTS) more state series (12 values a step) and its controls.
    check_memory(n * 8 * (12 * (2 + len(EFFECTS)) + 8),
                 f"--duration {duration:g} s ({n} steps) with the motor")
    flown = fly_both(vehicle, seed, float(duration), timestep, integrator)
    res = residuals(flown["x_plant"], flown["x_analytic"])
    with_motor = fly_motor(vehicle, flown["u"], settings, flown["x_analytic"], timestep, integrator, seed)
    motor_summary, motor_res = _differences(with_motor["x_plant"], with_motor["x_analytic"])
    by_effect, effect_position = {}, {}
    for name, x_effect in with_motor["effects"].items():
        summary, effect_res = _differences(x_effect, flown["x_analytic"])
        by_effect[name] = {"max_position_difference": summary["max_position_difference"],
                           "max_attitude_difference": summary["max_attitude_difference"],
                           "final_position_difference": summary["final_position_difference"],
                           "settings": with_motor["settings"][name].as_dict()}
        effect_position[name] = effect_res["position"]
    lin = linearisation(vehicle, flown["dt"])
    used = integrator or integrator_name(vehicle.model)
    xp = flown["x_plant"]
    displacement = np.linalg.norm(xp[:, frames.POSITION] - xp[0, frames.POSITION], axis=1)
    tilt = np.arccos(np.clip(np.cos(xp[:, frames.PHI]) * np.cos(xp[:, frames.THETA]), -1.0, 1.0))
    u = flown["u"]
    trim = AnalyticModel(vehicle.params).trim()
    out: dict[str, Any] = {
        "model": str(vehicle.source),
        "seed": int(seed),
        "duration": float(flown["t"][-1]),
        "timestep": flown["dt"],
        "integrator": used,
        "physics_options": "file" if timestep is None and integrator is None else "overridden",
        "analytic_integrator": f"solve_ivp DOP853 rtol={RTOL:g} atol={ATOL:g}, one solve per hold interval",
        "max_position_difference": float(res["position"].max()),
        "max_attitude_difference": float(res["attitude"].max()),
        "max_velocity_difference": float(res["velocity"].max()),
        "max_rate_difference": float(res["rate"].max()),
        "final_position_difference": float(res["position"][-1]),
        "linearisation_difference": lin["transitionFD"]["max"],
        "linearisation": {
            "transitionFD": lin["transitionFD"],
            "rk4_step_logm": lin["rk4_step"],
            "rk4_step_first_order": lin["rk4_first_order"],
            "method": (
                "mjd_transitionFD (centred, eps 1e-6) of the semi-implicit Euler step at hover, "
                "inverted exactly; rk4_step_logm: centred differences of the RK4 step, logm of the "
                "ZOH-augmented transition matrix; both mapped to paper coordinates with the exact "
                "Jacobian of mujoco_to_paper"
            ),
        },
        "excitation": {
            "max_tilt": float(tilt.max()),
            "max_abs_yaw": float(np.abs(xp[:, frames.PSI]).max()),
            "max_speed": float(np.linalg.norm(xp[:, frames.VELOCITY], axis=1).max()),
            "max_rate": float(np.linalg.norm(xp[:, frames.RATES], axis=1).max()),
            "max_displacement": float(displacement.max()),
            "command_deviation_max": float(np.abs(u - trim).max()),
            "command_unit": vehicle.params.command_unit_label(),
        },
        "contacts": "disabled",
        "com_offset": {
            "com": vehicle.params.com.tolist(),
            "modelled": True,
            "max_origin_difference": origin_offset(flown["x_origin"], vehicle.params.com),
            "method": "the plant's states are moved from the body origin to the CoM (p + R c, v + omega x c) "
                      "before every residual: the analytic state is the CoM's. max_origin_difference [m] is "
                      "what comparing the body origin would add (|R c - c|), not model error",
        },
        "left_out": left_out(vehicle, used, flown["dt"]),
        "plant_unstable": bool(flown["unstable"] or with_motor["unstable"]),
        "motor": {**settings.as_dict(), "preset": plant, "delay_steps": settings.delay_steps(flown["dt"]),
                  "ideal": settings.is_ideal},
        "with_motor_model": {
            **motor_summary,
            "model": "the analytic model fed the controls MuJoCo applies: the commands through the delay and "
                     "the motor law (quadsim.plant.motor.simulate, the Motor kernel's zero-order hold), plus the "
                     "rotor-inertia torque held over each step",
            "max_control_difference": float(np.max(np.abs(with_motor["ctrl"] - u))),
        },
        "residual_by_effect": by_effect,
    }
    if air is not None:
        out["air"] = air_effects(vehicle, u, flown["x_analytic"], air, timestep, integrator)
    if light:
        from quadsim.analysis import compare_light

        out["light"] = {
            "open_loop": compare_light.open_loop(vehicle, u, flown["x_plant"], timestep, seed),
            "closed_loop": compare_light.closed_loop(vehicle, float(duration),
                                                     light_controller or compare_light.CONTROLLER, timestep),
        }
    if keep_series:
        out["series"] = {"t": flown["t"], "u": u, **res, "with_motor_position": motor_res["position"],
                         "effect_position": effect_position, "ctrl": with_motor["ctrl"]}
    return out


def plot_residuals(result: dict[str, Any], path: str | Path, *, outputs: Outputs | None = None) -> None:
    """Residuals vs time (log scale) of a :func:`compare` result made with ``keep_series=True``,
    as the new PNG file ``path`` (:func:`quadsim.outputs.new_file`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result["series"]
    t = s["t"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    floor = 1e-17
    ax = axes[0]
    ax.semilogy(t, np.maximum(s["position"], floor), label="position [m]")
    ax.semilogy(t, np.maximum(s["attitude"], floor), label="attitude [rad]")
    if not result["motor"]["ideal"]:
        ax.semilogy(t, np.maximum(s["with_motor_position"], floor), label="position, with the motor model [m]")
        for name, res in s["effect_position"].items():
            ax.semilogy(t, np.maximum(res, floor), lw=0.8, ls="--",
                        label=f"position, motorless vs {name} [m]")
    ax.set_ylabel("|MuJoCo - analytic|")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(
        f"MuJoCo plant vs analytic model (seed {result['seed']}): max position "
        f"{result['max_position_difference']:.2e} m, attitude {result['max_attitude_difference']:.2e} rad; "
        f"linearisation {result['linearisation_difference']:.1e}",
        fontsize=9,
    )
    ax = axes[1]
    ax.semilogy(t, np.maximum(s["velocity"], floor), label="body velocity [m/s]")
    ax.semilogy(t, np.maximum(s["rate"], floor), label="body rate [rad/s]")
    ax.set_ylabel("|MuJoCo - analytic|")
    ax.legend(loc="best", fontsize=8)
    ax = axes[2]
    for i in range(s["u"].shape[1]):
        ax.plot(t[:-1], s["u"][:, i], lw=0.8, label=f"rotor {i + 1}")
    ax.set_ylabel("command u [V$^2$]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="best", fontsize=8, ncol=4)
    fig.tight_layout()
    try:
        with new_file(path, outputs) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)
