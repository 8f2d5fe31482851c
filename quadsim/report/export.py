"""The per-step table of a flight (``quadsim run --export FILE.csv|FILE.parquet``, and
``quadsim replay FILE.rrd --export FILE.csv`` from a recording).

One row per control step t_k, columns in this order (``docs/design.md``, "--export table"):

- ``t`` [s];
- the paper-frame state by name, ``x y z`` (NED position [m]), ``u v w`` (body FRD velocity
  [m/s]), ``phi theta psi`` (ZYX Euler angles [rad]), ``p q r`` (body FRD rates [rad/s]); mapped
  from the state vector ``[U V W P Q R X Y Z phi theta psi]`` by :mod:`quadsim.frames`' index
  constants, never by position;
- the reference ``ref_x ref_y ref_z ref_psi`` (NED [m], [rad]); when the flight tracks another
  reference than the default climb (``[reference]``, ``--reference``), then its derivatives
  ``ref_vx ref_vy ref_vz`` [m/s], ``ref_ax ref_ay ref_az`` [m/s^2], ``ref_jx ref_jy ref_jz``
  [m/s^3] (NED; :attr:`RolloutResult.reference_flat`). The climb's table is today's, column for
  column, so every existing export stays byte for byte;
- ``u1..u4``: the rotor commands [V^2] applied from t_k to t_k+1 (after the command hook: a
  transport delay and stuck rotors are in them, and MuJoCo's ctrlrange saturation), i.e. what the
  motors were given over the step;
- ``f1..f4``: the rotor thrusts [N] as MuJoCo applied them from t_k to t_k+1 (gear z x actuator
  force, so after faults and after the motor), positive along the rotor axis (up);
- ``active_model`` (int) when the controller is a multiple-model one.

With a motor, ``f_i = k_f,i s_i(t_k+1)|s_i(t_k+1)|`` where s follows the motor law of
:mod:`quadsim.plant.motor` from ``u_i`` (delay already applied): ``quadsim.plant.motor.simulate(u, h, tau_up,
tau_down, u0=hover command)`` reproduces the f columns of a fault-free flight.

Files are written whole and never replace anything (:mod:`quadsim.outputs`): to a temporary
file in the target's directory, then published under the new name; nothing appears at the path if
writing fails, and an existing file or directory there is refused.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from quadsim import frames
from quadsim.errors import ConfigError, RecordingError, one_line
from quadsim.outputs import Outputs, new_file

#: State columns, in table order, and the paper-state index each one reads.
STATE_COLUMNS: tuple[tuple[str, int], ...] = (
    ("x", frames.X), ("y", frames.Y), ("z", frames.Z),
    ("u", frames.U), ("v", frames.V), ("w", frames.W),
    ("phi", frames.PHI), ("theta", frames.THETA), ("psi", frames.PSI),
    ("p", frames.P), ("q", frames.Q), ("r", frames.R),
)
REF_COLUMNS = ("ref_x", "ref_y", "ref_z", "ref_psi")
#: The reference's derivative columns (NED), after ref_psi, for a reference other than the climb.
REF_DERIVATIVE_COLUMNS = tuple(f"ref_{d}{axis}" for d in "vaj" for axis in "xyz")
SUFFIXES = (".csv", ".parquet")


def table(t: np.ndarray, x: np.ndarray, ref: np.ndarray, u: np.ndarray, thrust: np.ndarray,
          active_model: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The table as ordered columns name -> (N,) array, from the per-step arrays.

    Args:
        t: (N,) times [s]; x: (N, 12) paper-frame states; ref: (N, 4) reference [X, Y, Z, psi];
        u: (N, n) applied commands [V^2]; thrust: (N, n) rotor thrusts [N];
        active_model: (N,) model index of a multiple-model controller, or None.

    Raises:
        ConfigError: an array whose shape does not fit the others (naming it and both shapes).
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    u = np.asarray(u, dtype=float)
    n_rotors = u.shape[1] if u.ndim == 2 else 0
    expected = {"x": (n, 12), "ref": (n, 4), "u": (n, n_rotors), "thrust": (n, n_rotors)}
    given = {"x": x, "ref": ref, "u": u, "thrust": thrust}
    for name, shape in expected.items():
        value = given[name]
        if value is None or np.shape(value) != shape:
            found = None if value is None else np.shape(value)
            raise ConfigError(f"result.{name} must be {shape}, got {'nothing' if found is None else found}")
    x, ref, thrust = (np.asarray(a, dtype=float) for a in (x, ref, thrust))
    cols: dict[str, np.ndarray] = {"t": t}
    for name, index in STATE_COLUMNS:
        cols[name] = x[:, index]
    for j, name in enumerate(REF_COLUMNS):
        cols[name] = ref[:, j]
    for i in range(n_rotors):
        cols[f"u{i + 1}"] = u[:, i]
    for i in range(n_rotors):
        cols[f"f{i + 1}"] = thrust[:, i]
    if active_model is not None:
        if np.shape(active_model) != (n,):
            raise ConfigError(f"result.active_model must be ({n},), got {np.shape(active_model)}")
        cols["active_model"] = np.asarray(active_model, dtype=np.int64)
    return {k: np.ascontiguousarray(v) for k, v in cols.items()}


def columns(result, wind_ned: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The table of a :class:`quadsim.loop.result.RolloutResult` (see the module docstring), with the
    estimate columns ``est_x .. est_r`` when the controller flew on an estimate, and the wind
    ``wind_x wind_y wind_z`` [m/s, NED] when ``wind_ned`` (N, 3) is given (a flight with wind:
    :func:`quadsim.plant.air.flight_wind`)."""
    from quadsim.sensing.sensors import estimate_columns

    cols = table(result.t, result.x, result.ref, result.u, result.thrust, result.active_model)
    cols = with_reference_derivatives(cols, getattr(result, "scenario", None), getattr(result, "reference_flat", None))
    cols.update({k: np.ascontiguousarray(v) for k, v in estimate_columns(result, STATE_COLUMNS).items()})
    if wind_ned is not None:
        wind_ned = np.asarray(wind_ned, dtype=float)
        if wind_ned.shape != (len(result.t), 3):
            raise ConfigError(f"the wind must be ({len(result.t)}, 3), got {wind_ned.shape}")
        for j, axis in enumerate("xyz"):
            cols[f"wind_{axis}"] = np.ascontiguousarray(wind_ned[:, j])
    return cols


def with_reference_derivatives(cols: dict[str, np.ndarray], scenario, flat) -> dict[str, np.ndarray]:
    """The table ``cols`` with :data:`REF_DERIVATIVE_COLUMNS` after ``ref_psi`` when the
    scenario's reference is not the default climb and its flat outputs ``flat``
    (:class:`quadsim.references.Flat`, one row per table row) are given; else ``cols``."""
    if flat is None or scenario is None or scenario.reference_is_default():
        return cols
    derivs = np.column_stack([flat.velocity, flat.acceleration, flat.jerk])
    if derivs.shape != (len(cols["t"]), 9):
        raise ConfigError(f"the reference's flat outputs must have {len(cols['t'])} rows, got {derivs.shape[0]}")
    out: dict[str, np.ndarray] = {}
    for name, value in cols.items():
        out[name] = value
        if name == "ref_psi":
            for j, extra in enumerate(REF_DERIVATIVE_COLUMNS):
                out[extra] = np.ascontiguousarray(derivs[:, j])
    return out


def check_path(path: str | Path) -> Path:
    """An export path checked before any work: .csv or .parquet (ConfigError otherwise), and for
    .parquet that pyarrow imports (RecordingError); the file system checks are
    :func:`quadsim.outputs.output_file`'s and :func:`write_table`'s."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise ConfigError(f"export file must end in .csv or .parquet, got {path.name!r}")
    if path.suffix.lower() == ".parquet":
        _parquet_writer()
    return path


def export_table(result, path: str | Path, wind_ned: np.ndarray | None = None, *,
                 outputs: Outputs | None = None) -> Path:
    """Write the per-step table of ``result`` (and the wind, see :func:`columns`) to the new file
    ``path`` (.csv or .parquet) (:func:`write_table`). Returns the path written."""
    check_path(path)
    return write_table(columns(result, wind_ned), path, outputs=outputs)


def write_table(cols: dict[str, np.ndarray], path: str | Path, *, outputs: Outputs | None = None) -> Path:
    """Write ordered columns (:func:`table`) to the new file ``path`` (.csv or .parquet), whole
    or not at all; with ``outputs``, published with the command's other files
    (:func:`quadsim.outputs.new_file`).

    CSV: a header row of the column names, then one row per step; floats as Python's shortest
    round-trip repr (so the values read back bit for bit), ``active_model`` as an integer.
    Parquet: the same columns (float64, int64), through pyarrow (imported only here).

    Returns:
        The path written (with ``outputs``: to be published there).

    Raises:
        ConfigError: the suffix is neither .csv nor .parquet, or a file exists at ``path``
            (left as it is).
        RecordingError: the path is a directory, its directory is missing, pyarrow is missing
            (parquet), or writing fails; nothing is left at ``path`` then.
    """
    path = check_path(path)
    if path.is_dir():
        raise RecordingError(f"cannot export to {path}: it is a directory")
    parent = path.parent
    if not parent.is_dir():
        raise RecordingError(f"cannot export to {path}: directory {parent} does not exist")
    writer = _write_csv if path.suffix.lower() == ".csv" else _parquet_writer()
    try:
        with new_file(path, outputs) as tmp:
            writer(cols, tmp)
    except OSError as exc:
        raise RecordingError(f"cannot export to {path}: {one_line(exc.strerror or exc)}") from None
    return path


def _write_csv(cols: dict[str, np.ndarray], path: Path) -> None:
    names = list(cols)
    ints = [cols[k].dtype.kind in "iu" for k in names]
    data = [cols[k].tolist() for k in names]  # Python floats/ints: repr round-trips exactly
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*data):
            w.writerow([str(v) if is_int else repr(v) for v, is_int in zip(row, ints)])


def _parquet_writer():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RecordingError("writing .parquet needs pyarrow (pip install pyarrow); .csv needs nothing") \
            from None

    def write(cols: dict[str, np.ndarray], path: Path) -> None:
        table = pa.table({k: pa.array(v) for k, v in cols.items()})
        pq.write_table(table, path)

    return write


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """Read a table written by :func:`export_table` back as columns (for tests and users)."""
    path = Path(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        return {name: table.column(name).to_numpy() for name in table.column_names}
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    names, body = rows[0], rows[1:]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        values = [r[j] for r in body]
        out[name] = np.array(values, dtype=np.int64 if name == "active_model" else float)
    return out
