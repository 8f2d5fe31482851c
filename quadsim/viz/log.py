"""rerun logging of a flight: live streams, saved recordings (.rrd) and the layout they open on.

Three entry points, all writing the same entities:

* :func:`log_rollout` logs a finished :class:`~quadsim.loop.rollout.RolloutResult` in batches with
  ``send_columns`` (one call per entity for the whole flight, every control step);
* :func:`save_rrd` writes such a recording to a new file (via a temporary file published at the
  end, so an error never leaves a half-written recording, and never replacing a file);
* :class:`LiveStreamer` is an ``on_step`` observer for :meth:`quadsim.loop.rollout.Rollout.run` that
  streams a decimated view (``rate_hz`` frames per simulated second) to a viewer, sending its
  frames in small batches; a step it skips costs one float comparison.

Where the code lives (every name is importable from this module as well):

* :mod:`quadsim.viz.log` (this module): :func:`save_rrd`, and this description;
* :mod:`quadsim.viz.rollout`: :func:`log_rollout`, the series (names, styles,
  :func:`active_model_at`), the frames sent in batches (shared with the live stream) and what a
  saved flight rebuilds (motor states, wind, estimate);
* :mod:`quadsim.viz.draw`: the vehicle drawing (geoms, rotor frames), thrust arrows, the thrust
  gains over time, the static scene and the wind arrow;
* :mod:`quadsim.viz.layout`: the layout a recording opens on (:func:`blueprint`);
* :mod:`quadsim.viz.live`: :class:`LiveStreamer` and the viewer helpers (address, display,
  ``rerun`` binary).

Frames. rerun shows MuJoCo's z-up world: x north, y west, z up (``world`` is logged as
``RIGHT_HAND_Z_UP``). A paper/NED position (N, E, D) is drawn at (N, -E, -D); the vehicle's
body frame in the 3D view is MuJoCo's FLU (x forward, y left, z up). Poses are
:meth:`RolloutResult.mujoco_positions` and the quaternions of
:meth:`RolloutResult.mujoco_quaternions` (computed column-wise by
:func:`quadsim.frames.euler_rows_to_quat_mujoco`);
MuJoCo quaternions are (w, x, y, z), rerun's are (x, y, z, w) and are reordered here. The *time
series* stay in the paper's frame: position and reference in NED [m], attitude as ZYX Euler
roll/pitch/yaw [deg], so the plots read like the paper's figures.

Entities (timeline ``time``, a duration in seconds since the start of the flight):

==============================  =====================================================
``world``                       static: view coordinates (z-up)
``world/vehicle``               Transform3D: the body pose each control step
``world/vehicle/geometry/NAME`` static: the vehicle's MJCF geoms (box, capsule, cylinder,
                                sphere, ellipsoid) in the body frame, with their rgba
``world/vehicle/thrust``        Arrows3D: one arrow per rotor from its site along the thrust
                                it produces, length ``thrust_scale`` m/N, green when the
                                thrust has its nominal sign, red when reversed
``world/wind``                  Arrows3D: the air's velocity at the vehicle, ``WIND_SCALE`` m
                                per m/s, when the flight had wind (wind or gust faults)
``world/trajectory``            LineStrips3D: the flown path (static in a saved file,
                                growing in a live stream)
``world/reference``             LineStrips3D: the reference path
``world/estimate``              LineStrips3D: the estimated path (translucent), when the
                                controller flew on an estimate (``result.measured`` differs
                                from ``result.x``: a sensing preset or noise; growing in a
                                live stream given the rollout, sensing presets only)
``world/sensors/position``      Points3D: each sample of the position sensor the estimator
                                received (``result.position_samples``: noise and bias
                                included), at the time it was taken, z-up (sensing presets;
                                live only given the rollout)
``world/faults/I``              Points3D with a label at the vehicle's position when fault
                                event I (start or end) happened, from its time on
``events``                      TextLog: fault events, active-model switches, divergence
``info``                        static TextDocument: the scenario and model names as JSON
``plots/position``              Scalars [X, X ref, Y, Y ref, Z, Z ref, ||p - r||], NED [m]
``plots/rotors``                Scalars [u_1..u_4 as applied [V^2]; commanded thrusts
                                g_z,i u_i [N] (the thrust an instant motor would give,
                                gear faults included); actual thrusts [N] as MuJoCo applied
                                them (``RolloutResult.thrust``: after the delay and the
                                motor)], thrusts along each rotor's nominal direction
``plots/motor``                 Scalars motor states s_1..s_4 [V] (flights whose motors lag:
                                plant setting motor_tau_up or motor_tau_down > 0)
``plots/wind``                  Scalars [wind_x, wind_y, wind_z] the air's velocity [m/s, NED]
                                each step, float64, named as the ``--export`` table's columns,
                                when the recording knows the flight's whole wind (a steady
                                wind; with gusts only when given, ``wind_ned=``); saved files
                                only
``plots/estimate``              Scalars the state the controller was given, named as the
                                ``--export`` table's ``est_*`` columns, when it is not the
                                true state (a sensing preset or noise; live: at the frames,
                                given the rollout, sensing presets only)
``plots/state``                 Scalars the attitude [phi, theta, psi] [deg] (ZYX Euler) for
                                the plots, then the rest of the paper-frame state and the
                                reference's yaw in SI units, named as the ``--export``
                                table's columns (u v w [m/s] phi theta psi [rad] p q r
                                [rad/s] ref_psi [rad]; body FRD): with ``plots/position`` and
                                ``plots/rotors``, every column of the table, bit for bit
``plots/active_model``          Scalars active model index (multiple-model controllers),
                                stored where it changes and at the first and last step
                                (of the flight; of each batch in a live stream)
``plots/costs``                 Scalars J_i of Eq. (27), one series per model
``plots/signals``               Scalars every internal controller signal (estimates, ...),
                                concatenated in the controller's order; a series is named
                                ``NAME`` or ``NAME[j]``
==============================  =====================================================

Series and rows. A saved recording carries every control step of every series. Related series
share one entity (position with its reference and error; the rest of the state; commands with
thrusts; all controller signals) because rerun stores a row id and a time stamp per row *per
entity*: on a 30 s flight at 1 kHz, 14 entities of 1-8 values took 56 ms to encode, the same
values in 7 entities 39 ms (and one entity of 3 + 10 values costs 6 ms, two entities 9-10 ms).
Each panel of the layout shows its subset of an entity's series with a ``visible_series``
override (the hidden ones stay in the legend, one click away). The active-model index is
piecewise constant and drawn ``stepafter``, so it is stored only at its changes, which loses
nothing: :func:`active_model_at` rebuilds the per-step series from them.

Order of writing. rerun encodes (and compresses) what it is sent in a thread of its own; what
remains of a save's cost is mostly that encoding of the float64 series. So the series go first
(they cost little to prepare), then the poses and arrows, the geometry, and last the layout
(blueprint): the Python work of building those overlaps the encoder instead of waiting for it.
With the shared entities this took saving a 30 s flight from +21-24 % to +12-14 % of the flight's
wall time (``quadsim bench``, entry ``mm-l1+rerun``).

Thrusts. The *commanded* thrust of rotor i is u_i times its thrust gain, the force part of its
actuator gear, which faults change: for a saved flight the gains are rebuilt from the scenario's
fault specs with the fault plugins' own :meth:`faults.Fault.edit` applied to the nominal gear
(from ``vehicle.params``, read when the vehicle was loaded); a live stream reads the gear from
``vehicle.model`` as the schedule has edited it, so the streamer must be given the vehicle the
rollout flies (``Rollout.vehicle``). The *actual* thrust is what MuJoCo applied
(``RolloutResult.thrust``, gear_z x actuator force); with the paper's ideal actuator the two are
equal to rounding, with a motor or a delay the gap between them is the actuator's lag. The
motor state s_i [V] is the one that set the actual thrust over [t_k, t_k+1) (s_i(t_k + h),
:mod:`quadsim.plant.motor`'s timing), recovered exactly by running the flight's motor law
(:func:`quadsim.plant.motor.simulate`, the kernel's own per-step function) on the applied commands
from the hover command. It is recorded for flights whose motors lag (with the ideal actuator, or
a delay alone, it is the command voltage sign(u_i) sqrt(|u_i|): nothing to show). A live stream
has no motor state, and the actual thrust only when it is given the rollout it observes
(``LiveStreamer(..., rollout=)``: gear_z x actuator force from the plant's MjData at each frame,
the loop's own record); a plain ``on_step`` observer sees neither MjData nor the estimate, so its
actual thrust is NaN. ``close(result)`` sends the full-rate recording, both included.

Thrust arrows (3D) show the actual thrust along each rotor's axis (the commanded one in a live
stream not given the rollout), green while it has its nominal sign, red while it is reversed (an
inverted rotor is red until the controller has turned its command around and the motor has
followed), grey when it is zero. Non-finite states (a flight lost to a NaN) are left out of the
pose and arrows.

Wind arrow. The result does not carry the wind. A saved flight draws the steady wind rebuilt
from its ``wind`` fault specs (:func:`quadsim.plant.air.steady_wind_ned`, exact), or the full wind
(gusts included) when the caller passes it (``wind_ned=``, e.g. :func:`quadsim.plant.air.flight_wind`
of the rollout); a live stream reads MuJoCo's ``opt.wind`` as the flight writes it. The arrow is
float32 (rerun's 3D types); the ``--export`` table's wind columns are rebuilt from
``plots/wind``, float64, which is written only when it is the flight's wind bit for bit: the
given wind, or the steady wind of a flight without gusts (a gust flight saved without
``wind_ned`` has the steady arrow and no ``plots/wind``).

Position samples. With a sensing preset the estimator corrects itself from the position
sensor's samples, at its rate and latency (:mod:`quadsim.sensing.sensors`); the result carries those it
received (``result.position_samples``, from :func:`quadsim.sensing.sensors.position_samples` of the
rollout) and a saved flight draws each at the time it was taken, so the 3D view shows the raw
samples beside the flown path and the estimate (``world/estimate``).
"""

from __future__ import annotations

import os
import uuid
import warnings
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from quadsim.errors import ConfigError, RecordingError, one_line  # noqa: F401 - re-exported
from quadsim.outputs import Outputs, interrupts_held, new_file
from quadsim.viz.draw import (  # noqa: F401 - re-exported
    _GREEN, _GREY, _RED, _ZERO_THRUST, APPLICATION_ID, TIMELINE, VISIBLE_GEOM_GROUPS, WIND_SCALE,
    _WIND_COLOR, Geom, VehicleDrawing, _gains_over_time, _packed, _quat_rotate, _rgba8, _send_wind,
    _thrust_arrows, _time_column, _xyzw, log_static_scene, vehicle_drawing,
)
from quadsim.viz.layout import _only, _panel, blueprint  # noqa: F401 - re-exported
from quadsim.viz.live import (  # noqa: F401 - re-exported
    DEFAULT_ADDRESS, LiveStreamer, _listening, display_available, viewer_executable, viewer_url,
)
from quadsim.viz.rollout import (  # noqa: F401 - re-exported; log_rollout is save_rrd's (tests patch it here)
    _ROTOR_COLORS, _TRACK_COLORS, _UNITS, MOTOR_SERIES, POSITION_SAMPLES_ENTITY, POSITION_SERIES,
    ROTOR_SERIES, STATE_INDEX, STATE_SERIES, STATE_TABLE_SERIES, WIND_SERIES, _changes, _estimate_series,
    _flight_wind, _info, _log_estimate, _log_position_samples, _model_name, _physics_dt, _result_wind,
    _send_frames, _series_style, _signal_sizes, active_model_at, hover_command, log_rollout,
    log_series_styles, motor_states, plant_settings, signal_series,
)
from quadsim.vehicle.model import Vehicle


def _result_blueprint(result, vehicle: Vehicle, wind_ned: np.ndarray | None = None) -> rrb.Blueprint:
    return blueprint(_signal_sizes(result), multiple_model=result.active_model is not None,
                     motor=plant_settings(result, vehicle).has_motor,
                     wind=_flight_wind(result, wind_ned) is not None)


def save_rrd(result, vehicle: Vehicle, path: str | os.PathLike, wind_ned: np.ndarray | None = None, *,
             outputs: Outputs | None = None) -> Path:
    """Write the rollout to a new rerun recording file, every control step (``wind_ned``: as for
    :func:`log_rollout`).

    The file is written beside ``path`` under a temporary name and published when complete
    (with ``outputs``: with the command's other files, :func:`quadsim.outputs.new_file`); on any
    error the temporary file is removed and nothing appears at ``path``. An existing file there
    is never replaced.

    Returns:
        The path written (with ``outputs``: to be published there).

    Raises:
        RecordingError: the directory does not exist or the file cannot be written.
        ConfigError: a file exists at ``path`` (left as it is).
    """
    path = Path(path)
    parent = path.parent
    if path.is_dir():
        raise RecordingError(f"cannot save recording to {path}: it is a directory")
    if not parent.is_dir():
        raise RecordingError(f"cannot save recording to {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise RecordingError(f"cannot save recording to {path}: directory {parent} is not writable")
    with new_file(path, outputs) as tmp:  # rerun truncates and fills the empty temporary file
        with interrupts_held():  # a stream half-built by Ctrl-C prints an error when it is collected
            rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        sc = result.scenario
        rec.send_recording_name(f"{sc.controller} {' '.join(sc.faults) or 'no fault'}")
        rec.save(tmp)
        log_rollout(result, vehicle, rec, wind_ned)
        # Sent last, so building it overlaps rerun's encoding of the flight; stored in the file as
        # the default layout, as ``save(default_blueprint=...)`` would.
        rec.send_blueprint(_result_blueprint(result, vehicle, wind_ned), make_active=False, make_default=True)
        rec.flush()
        rec.disconnect()  # closes the file sink: the footer is written
        _check_complete(tmp, path)
    return path


def _check_complete(tmp: Path, path: Path) -> None:
    """The written file must open with its footer (rerun reports write errors asynchronously)."""
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            RrdReader(tmp).store()
    except Exception as exc:
        first = one_line(exc) or type(exc).__name__
        raise RecordingError(f"writing recording {path} failed: {first}") from None
