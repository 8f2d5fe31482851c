"""``quadsim replay FILE.rrd [--summary] [--export FILE.csv|FILE.parquet]``: open a saved flight in the
rerun viewer, say what it holds, or write its per-step table (both, given both flags).

With a display (and without ``--summary``) the file is opened in the rerun viewer (the
``rerun`` binary shipped with rerun-sdk) on the layout it was saved with. Headless, or with
``--summary``, it prints the recording's entities, its time range, the active-model switches
and the events, read back with rerun's own reader (:class:`rerun.chunk.RrdReader`).

With ``--export`` it writes the same table as ``quadsim run --export`` (:mod:`quadsim.report.export`)
from what the recording holds (:func:`recording_table`), bit for bit: the states and reference
from ``plots/position`` and ``plots/state``, commands and thrusts from ``plots/rotors``, the
active model rebuilt from its stored changes, the estimate from ``plots/estimate`` and the wind
from ``plots/wind`` (float64; the 3D wind arrow is float32), and the times as flown from the
recording's control period. A recording saved before quadsim recorded those series is refused
with a one-line error.

A missing, truncated or non-rerun file is a :class:`~quadsim.errors.RecordingError` (one
line, exit status 2). rerun is imported only when a recording is read. The command line (flags,
what is printed) is :mod:`quadsim.cli.replay`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from quadsim.errors import QuadsimError, RecordingError, one_line

#: Entities rerun adds by itself (recording properties); not shown in summaries.
_INTERNAL = ("/__properties",)


def check_recording(path: str | os.PathLike) -> None:
    """RecordingError (one line) unless ``path`` is a readable quadsim recording: what the viewer
    is given is checked first, so a bad file is an error and not an empty viewer window."""
    path = Path(path)
    _reader, entry, _store = _open_store(path)
    from quadsim.viz.draw import APPLICATION_ID

    if entry.application_id != APPLICATION_ID:
        read_recording(path)  # another program's recording is refused here too (by its entities)


def open_viewer(path: Path) -> int:
    """Run the rerun viewer on ``path`` until it is closed; its exit status."""
    from quadsim.viz.log import viewer_executable

    exe = viewer_executable()
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    try:
        return subprocess.run(cmd, check=False).returncode
    except OSError as exc:
        raise RecordingError(f"cannot start the rerun viewer ({cmd[0]}): {exc.strerror}") from None


def _open_store(path: Path):
    """The recording store of ``path`` (rerun's LazyStore), or a one-line RecordingError."""
    err = RecordingError
    if not path.exists():
        raise err(f"recording not found: {path}")
    if path.is_dir():
        raise err(f"{path} is a directory, not a rerun recording")
    if path.stat().st_size == 0:
        raise err(f"{path} is empty, not a rerun recording")
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer" warning; reported below as an error
            reader = RrdReader(path)
            recordings = reader.recordings()
            if not recordings:
                raise err(f"{path} holds no rerun recording")
            return reader, recordings[0], reader.store(store=recordings[0])
    except QuadsimError:
        raise
    except Exception as exc:  # rerun raises RuntimeError/ValueError with the reason
        msg = one_line(exc) or type(exc).__name__
        prefix = f"Failed to read RRD file at {path}: "
        msg = msg[len(prefix):] if msg.startswith(prefix) else msg
        if "Not an RRD file" in msg or "too small to be an RRD" in msg:
            raise err(f"{path} is not a rerun recording (.rrd)") from None
        if "without footer" in msg:
            raise err(f"{path} is incomplete (no footer): truncated, or its writer did not finish") from None
        if "exceeds file size" in msg or "decode" in msg.lower():
            raise err(f"{path} is truncated or corrupt: {msg}") from None
        raise err(f"cannot read recording {path}: {msg}") from None


#: Entities every quadsim recording holds (the vehicle's pose, the flight's settings): a
#: recording with neither, under another application id, was made by another program.
QUADSIM_ENTITIES = ("/world/vehicle", "/info")


def _check_quadsim(path: Path, application_id: str, entities: dict[str, Any], info: Any) -> None:
    """RecordingError unless the recording is quadsim's: its application id, or quadsim's own
    entities (a recording streamed into a caller's RecordingStream has the caller's id)."""
    from quadsim.viz.draw import APPLICATION_ID

    if application_id == APPLICATION_ID or any(e in entities for e in QUADSIM_ENTITIES):
        return
    raise RecordingError(f"{path} is a rerun recording of {application_id!r}, not a quadsim recording (it holds "
                         "no vehicle and no flight settings): replay reads what `quadsim run --save` writes")


def _times(batch) -> np.ndarray:
    import pyarrow as pa

    ns = batch.column("time").cast(pa.int64()).to_numpy(zero_copy_only=False)
    return np.asarray(ns, dtype=np.int64) / 1e9


def _values(batch, component: str, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows with exactly one instance, (M, width) values) of a list-of-instances column."""
    col = batch.column(component)
    lengths = np.asarray(col.value_lengths().fill_null(0).to_numpy(zero_copy_only=False))
    flat = col.flatten()
    if width > 1 or str(flat.type).startswith("fixed_size_list"):
        flat = flat.flatten()
    values = np.asarray(flat.to_numpy(zero_copy_only=False)).reshape(-1, width)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)
    one = lengths == 1
    return one, values[starts[one]]


def read_recording(path: str | os.PathLike) -> dict[str, Any]:
    """Read a quadsim recording back with rerun's reader.

    Returns a dict with:
        ``path``, ``application_id``, ``recording_id``;
        ``entities``: entity path -> {"rows": temporal rows, "static": has static data,
        "archetypes": sorted archetype names};
        ``time_range``: (first, last) time [s] on the ``time`` timeline, or None;
        ``active_model``: {"t": (K,) [s], "index": (K,) int} as stored: at the first step,
        each change and the last step (of each batch, in a live stream), so K is not the
        number of steps (:func:`quadsim.viz.log.active_model_at` gives the index at any
        time), or None;
        ``switches``: [[time, model index], ...] starting with the first sample (as in
        ``quadsim run --json``), empty without an active-model series;
        ``vehicle``: {"t": (N,) [s], "positions": (N, 3) float32 z-up [m],
        "quaternions": (N, 4) float32 (x, y, z, w)} or None;
        ``position_samples``: {"t": (M,) [s], "positions": (M, 3) float32 z-up [m]}, the
        position sensor's samples at the times they were taken (``world/sensors/position``), or
        None (ideal sensing);
        ``events``: [(time [s], level, text)] from the ``events`` text log, in time order;
        ``info``: the scenario and model names saved with the flight (dict), or None;
        ``series``: entity path -> {"t": (N,) [s], "values": (N, k), "names": the k series
        names saved with it, or None} for every scalar time series (``/plots/...``), in time
        order (``/plots/active_model`` has the K stored rows).

    Raises:
        RecordingError: missing, truncated or non-rerun file.
    """
    path = Path(path)
    _reader, entry, store = _open_store(path)
    entities: dict[str, dict[str, Any]] = {}
    t_min, t_max = np.inf, -np.inf
    pose: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    samples: list[tuple[np.ndarray, np.ndarray]] = []
    events: list[tuple[float, str, str]] = []
    series: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    info = None
    series_names: dict[str, list[str]] = {}
    try:
        chunks = list(store.stream())
    except Exception as exc:
        raise RecordingError(f"{path} is truncated or corrupt: {(one_line(exc) or type(exc).__name__)}") from None
    for ch in chunks:
        ent = ch.entity_path
        if ent in _INTERNAL:
            continue
        batch = ch.to_record_batch()
        e = entities.setdefault(ent, {"rows": 0, "static": False, "archetypes": set()})
        for field in batch.schema:
            arch = (field.metadata or {}).get(b"rerun:archetype")
            if arch:
                e["archetypes"].add(arch.decode().rsplit(".", 1)[-1])
        if ch.is_static:
            e["static"] = True
            if ent == "/info" and "TextDocument:text" in batch.schema.names:
                try:
                    info = json.loads(batch.column("TextDocument:text").to_pylist()[-1][0])
                except (ValueError, TypeError, IndexError):
                    info = None
            if "SeriesLines:names" in batch.schema.names:
                rows = [r for r in batch.column("SeriesLines:names").to_pylist() if r]
                if rows:
                    series_names[ent] = [str(n) for n in rows[-1]]
            continue
        e["rows"] += ch.num_rows
        if "time" not in batch.schema.names or ch.num_rows == 0:
            continue
        t = _times(batch)
        t_min, t_max = min(t_min, float(t.min())), max(t_max, float(t.max()))
        names = batch.schema.names
        if "Scalars:scalars" in names:
            col = batch.column("Scalars:scalars")
            lengths = np.asarray(col.value_lengths().fill_null(0).to_numpy(zero_copy_only=False))
            width = int(lengths.max()) if lengths.size else 0
            if width and np.all(lengths == width):
                values = np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=float)
                values = values.reshape(-1, width)
                series.setdefault(ent, []).append((t, values))
        if ent == "/world/vehicle" and {"Transform3D:translation", "Transform3D:quaternion"} <= set(names):
            one_p, p = _values(batch, "Transform3D:translation", 3)
            one_q, q = _values(batch, "Transform3D:quaternion", 4)
            if np.array_equal(one_p, one_q):
                pose.append((t[one_p], p, q))
        elif ent == "/world/sensors/position" and "Points3D:positions" in names:
            one, p = _values(batch, "Points3D:positions", 3)
            samples.append((t[one], p))
        elif ent == "/events" and "TextLog:text" in names:
            texts = [row[0] if row else "" for row in batch.column("TextLog:text").to_pylist()]
            levels = [None] * len(t)
            if "TextLog:level" in names:
                levels = batch.column("TextLog:level").to_pylist()
            events += [(float(tt), (lv or [""])[0] or "", tx) for tt, lv, tx in zip(t, levels, texts)]

    _check_quadsim(path, entry.application_id, entities, info)
    out: dict[str, Any] = {
        "path": str(path),
        "application_id": entry.application_id,
        "recording_id": entry.recording_id,
        "entities": {k: {**v, "archetypes": sorted(v["archetypes"])} for k, v in sorted(entities.items())},
        "time_range": None if t_min > t_max else (t_min, t_max),
        "active_model": None,
        "switches": [],
        "vehicle": None,
        "position_samples": None,
        "events": sorted(events, key=lambda e: e[0]),
        "info": info,
        "series": {},
    }
    for ent, parts in sorted(series.items()):
        if len({p[1].shape[1] for p in parts}) != 1:
            continue
        t = np.concatenate([p[0] for p in parts])
        order = np.argsort(t, kind="stable")
        values = np.concatenate([p[1] for p in parts])[order]
        names = series_names.get(ent)
        out["series"][ent] = {"t": t[order], "values": values,
                              "names": names if names is not None and len(names) == values.shape[1] else None}
    active = out["series"].get("/plots/active_model")
    if active is not None and active["values"].shape[1] == 1:
        t, idx = active["t"], np.round(active["values"][:, 0]).astype(int)
        out["active_model"] = {"t": t, "index": idx}
        keep = np.concatenate([[True], np.diff(idx) != 0])
        out["switches"] = [[float(tt), int(i)] for tt, i in zip(t[keep], idx[keep])]
    if pose:
        t = np.concatenate([p[0] for p in pose])
        order = np.argsort(t, kind="stable")
        out["vehicle"] = {
            "t": t[order],
            "positions": np.concatenate([p[1] for p in pose])[order].astype(np.float32),
            "quaternions": np.concatenate([p[2] for p in pose])[order].astype(np.float32),
        }
    if samples:
        t = np.concatenate([p[0] for p in samples])
        order = np.argsort(t, kind="stable")
        positions = np.concatenate([p[1] for p in samples])[order].astype(np.float32)
        out["position_samples"] = {"t": t[order], "positions": positions}
    return out


def _had_wind(info: dict[str, Any]) -> bool:
    """Whether the flight of a recording had a wind or gust fault (from its saved scenario)."""
    faults = ((info.get("info") or {}).get("scenario") or {}).get("faults") or []
    return any(str(f).split("@", 1)[0].split(":", 1)[0].strip() in ("wind", "gust") for f in faults)


def recording_table(info: dict[str, Any]) -> dict[str, np.ndarray]:
    """The per-step table (:func:`quadsim.report.export.table`, the columns of ``quadsim run --export``)
    of a recording read by :func:`read_recording`.

    Every value is the one the flight recorded, bit for bit: the series are float64 and the
    times are ``arange(steps) * control_period`` (the ``info`` document's), checked against the
    timeline's whole nanoseconds; the active model is rebuilt at every step from its stored
    changes (:func:`quadsim.viz.log.active_model_at`). The estimate columns come from
    ``plots/estimate`` and the wind columns ``wind_x wind_y wind_z`` [m/s, NED] from
    ``plots/wind`` when the recording has them (a gust flight saved without its wind has none:
    :func:`missing_wind` says so).

    Raises:
        RecordingError: the recording lacks a series the table needs (one saved before quadsim
            recorded them, or not by quadsim), or its series do not cover the same steps.
    """
    from quadsim.report.export import table
    from quadsim.frames import POSITION
    from quadsim.viz.log import ROTOR_SERIES, STATE_INDEX, STATE_TABLE_SERIES, WIND_SERIES, active_model_at

    path = info["path"]
    series = info["series"]

    def named(entity: str, names) -> tuple[np.ndarray, np.ndarray]:
        s = series.get(entity)
        missing = [n for n in names if s is None or s["names"] is None or n not in s["names"]]
        if missing:
            raise RecordingError(f"{path} holds no per-step table: series {missing[0]!r} of {entity} is "
                                 "missing (saved by an older quadsim, or not by quadsim); fly it again with "
                                 "--export")
        cols = [s["names"].index(n) for n in names]
        return s["t"], s["values"][:, cols]

    t_pos, pos = named("/plots/position", ("X (north) [m]", "Y (east) [m]", "Z (down) [m]", "X reference [m]",
                                           "Y reference [m]", "Z reference [m]"))
    t_state, rest = named("/plots/state", STATE_TABLE_SERIES)  # the state's SI columns, then ref_psi
    t_rot, rotors = named("/plots/rotors", ROTOR_SERIES[0:4] + ROTOR_SERIES[8:12])
    meta = info.get("info") or {}
    steps, period = meta.get("steps"), meta.get("control_period")
    if not (isinstance(steps, int) and isinstance(period, float) and period > 0):
        raise RecordingError(f"{path} holds no per-step table: its info has no control period "
                             "(saved by an older quadsim); fly it again with --export")
    t = np.arange(steps) * period
    ns = np.round(t * 1e9).astype(np.int64)
    for ts in (t_pos, t_state, t_rot):
        if len(ts) != steps or not np.array_equal(np.round(ts * 1e9).astype(np.int64), ns):
            raise RecordingError(f"{path}: its series do not hold one row per control step "
                                 f"({len(ts)} rows for {steps} steps of {period:g} s)")
    x = np.empty((steps, 12))  # paper state [U V W P Q R X Y Z phi theta psi]
    x[:, POSITION] = pos[:, 0:3]
    x[:, STATE_INDEX] = rest[:, :-1]
    ref = np.column_stack([pos[:, 3:6], rest[:, -1]])  # [X, Y, Z, psi]
    active = None
    if info["active_model"] is not None:
        am = info["active_model"]
        active = active_model_at(am["t"], am["index"], t)
    cols = table(t, x, ref, rotors[:, 0:4], rotors[:, 4:8], active)
    cols = _reference_derivatives(path, meta, cols, x, ref, t)
    est = series.get("/plots/estimate")
    if est is not None and est["names"]:  # the flight flew on an estimate (a sensing preset)
        t_est, values = named("/plots/estimate", est["names"])
        if len(t_est) != steps:
            raise RecordingError(f"{path}: its estimate does not hold one row per control step")
        cols.update({name: np.ascontiguousarray(values[:, i]) for i, name in enumerate(est["names"])})
    if "/plots/wind" in series:  # the flight's whole wind, float64 (quadsim.viz.log.WIND_SERIES)
        t_wind, wind = named("/plots/wind", WIND_SERIES)
        if len(t_wind) != steps or not np.array_equal(np.round(t_wind * 1e9).astype(np.int64), ns):
            raise RecordingError(f"{path}: its wind does not hold one row per control step")
        cols.update({f"wind_{axis}": np.ascontiguousarray(wind[:, j]) for j, axis in enumerate("xyz")})
    return cols


def _reference_derivatives(path, meta: dict[str, Any], cols: dict[str, np.ndarray], x: np.ndarray,
                           ref: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
    """``cols`` with the reference's derivative columns, as ``run --export`` writes them, when the
    recording's flight tracked a reference other than the climb: the reference is rebuilt from
    the saved scenario and the recorded start, and must give the recorded ref columns bit for
    bit (else RecordingError), so its derivatives are the flight's."""
    from quadsim import frames, references
    from quadsim.errors import QuadsimError
    from quadsim.report.export import with_reference_derivatives
    from quadsim.scenario import scenario_from_dict

    saved = meta.get("scenario") or {}
    if not isinstance(saved, dict) or saved.get("reference", references.DEFAULT) == references.DEFAULT:
        return cols
    try:
        scenario = scenario_from_dict(saved, source=f"{path}: the saved scenario")
        reference = references.of_scenario(scenario)
        reference.begin(x[0, frames.POSITION], x[0, frames.PSI])
        flat = reference.at(t)
    except QuadsimError as exc:
        raise RecordingError(f"{path}: cannot rebuild its reference for the derivative columns: {exc}") from None
    if not np.array_equal(flat.table(), ref):
        raise RecordingError(f"{path}: its reference {scenario.reference!r} rebuilt from the saved scenario does not "
                             "give the recorded ref columns (a plugin's reference changed?); fly it again with --export")
    return with_reference_derivatives(cols, scenario, flat)


def missing_wind(info: dict[str, Any]) -> bool:
    """Whether a recording read by :func:`read_recording` is of a flight with wind whose per-step
    wind it does not hold (a gust flight saved without ``wind_ned``): its table then lacks the
    wind columns that ``quadsim run --export`` writes."""
    return _had_wind(info) and "/plots/wind" not in info["series"]


def format_summary(info: dict[str, Any]) -> str:
    """Human-readable lines describing a recording read by :func:`read_recording`."""
    lines = [f"{info['path']}: rerun recording of {info['application_id']!r} (id {info['recording_id']})"]
    meta = info.get("info") or {}
    model_names = list(meta.get("model_names") or [])
    sc = meta.get("scenario")
    if sc:
        faults = ", ".join(sc.get("faults") or []) or "none"
        lost = ""
        if meta.get("diverged"):
            lost = f", lost at {meta['diverged_at']:.3f} s ({meta.get('diverged_reason')})"
        lines.append(f"flight: controller {sc.get('controller')}, faults {faults}, "
                     f"duration {sc.get('duration')} s, {meta.get('steps', '?')} steps{lost}")
    tr = info["time_range"]
    span = "no time-stamped data" if tr is None else f"{tr[0]:.3f} s to {tr[1]:.3f} s (timeline 'time')"
    lines.append(f"time range: {span}")
    ents = info["entities"]
    lines.append(f"entities ({len(ents)}):")
    width = max((len(k) for k in ents), default=0)
    for name, e in ents.items():
        rows = f"{e['rows']} rows" if e["rows"] else "static"
        if e["rows"] and e["static"]:
            rows += " + static"
        lines.append(f"  {name:<{width}}  {rows:<16} {', '.join(e['archetypes'])}")
    if info["active_model"] is None:
        lines.append("active model: none recorded (not a multiple-model controller)")
    else:
        sw = info["switches"]
        parts = [f"{t:.3f} s -> {i}" + (f" ({model_names[i]})" if 0 <= i < len(model_names) else "")
                 for t, i in sw]
        lines.append(f"active-model switches ({max(len(sw) - 1, 0)}): " + "; ".join(parts))
    if info["events"]:
        lines.append("events:")
        lines += [f"  {t:8.3f} s  {lv:<5} {text}" for t, lv, text in info["events"]]
    return "\n".join(lines)
