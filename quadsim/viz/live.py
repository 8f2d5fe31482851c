"""Live streaming of a flight to a rerun viewer (:class:`LiveStreamer`) and the helpers that find,
start or reach a viewer."""

from __future__ import annotations

import math
import os
import shutil
import socket
import sys
import time
import uuid
import warnings
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr

from quadsim import frames
from quadsim.errors import ConfigError, RecordingError, one_line
from quadsim.viz.draw import APPLICATION_ID, _send_wind, _time_column, log_static_scene, vehicle_drawing
from quadsim.viz.layout import blueprint
from quadsim.viz.rollout import (_log_samples_style, _send_frames, _send_samples, _series_style,
                                   log_rollout, log_series_styles, signal_series)
from quadsim.vehicle.model import Vehicle

#: Address of a viewer started with plain ``rerun`` on this machine.
DEFAULT_ADDRESS = "rerun+http://127.0.0.1:9876/proxy"


def display_available() -> bool:
    """Whether a viewer window can be opened here (macOS/Windows, or an X11/Wayland display)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_executable() -> str | None:
    """The ``rerun`` viewer binary: on PATH, or installed beside this Python (rerun-sdk ships it)."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else None


def viewer_url(address: str | None) -> str:
    """A rerun gRPC URL from ``HOST:PORT``, ``:PORT``, a full ``rerun+http://`` URL, or None/""
    (the default local viewer)."""
    if address is None or not str(address).strip():
        return DEFAULT_ADDRESS
    address = str(address).strip()
    if "://" in address:
        return address
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"viewer address must be HOST:PORT or a rerun+http:// URL, got {address!r}")
    return f"rerun+http://{host or '127.0.0.1'}:{port}/proxy"


def _estimate_source(rollout):
    """The rollout's sensing component (:class:`quadsim.sensing.sensors.Sensing`) if it is the last at the
    sensing hook, so that its estimate is what the controller is given; else None."""
    from quadsim.sensing.sensors import Sensing

    sensing = [c for c in rollout.components if c.hook == "sensing"]
    return sensing[-1] if sensing and isinstance(sensing[-1], Sensing) else None


def _listening(url: str, timeout: float = 1.0) -> tuple[bool, str]:
    """Whether something accepts TCP connections at the URL's host and port, and 'host:port'."""
    parts = urlsplit(url)
    default = 443 if parts.scheme.endswith("https") else 9876
    try:
        host, port = parts.hostname or "127.0.0.1", parts.port or default
    except ValueError:
        raise ConfigError(f"malformed viewer address {url!r}") from None
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True, f"{host}:{port}"
    except OSError:
        return False, f"{host}:{port}"


class LiveStreamer:
    """An ``on_step`` observer streaming a decimated view of the flight to a rerun viewer.

    Every ``1 / rate_hz`` simulated seconds it records one frame (pose, thrust arrows, the
    time series); frames are sent with ``send_columns`` in batches, at most one batch per
    ``flush_interval`` of wall time. A step between frames costs one comparison. Fault markers
    and model switches are detected at the frames (from the vehicle model's gears and the
    controller's active model), so they are placed to within one frame; ``close(result)``
    adds the exact, full-rate recording at the end.

    What a step's callback gives (state, reference, applied command, controller) and the
    vehicle's model (gears, ``opt.wind``) is all a plain observer sees. Given the ``rollout`` it
    observes, the stream also carries, per frame and as the saved recording has them: the
    actual rotor thrusts (gear z x actuator force from the plant's MjData, as the loop records
    them), and, when the flight senses through the sensing component (a sensing preset), the
    estimate the controller was given (``plots/estimate``, ``world/estimate``) and the position
    sensor's samples (``world/sensors/position``).

    Args:
        vehicle: the vehicle being flown: pass ``Rollout.vehicle``, whose model the fault
            schedule edits (the thrust arrows and fault markers read its gears live).
        connect: viewer address (``HOST:PORT`` or a ``rerun+http://`` URL). With neither
            ``connect`` nor ``spawn``, the default local viewer (``127.0.0.1:9876``).
        spawn: start a viewer (the ``rerun`` binary) and stream to it; with ``connect`` too,
            the viewer is started and the stream goes to ``connect``.
        rate_hz: frames per simulated second (> 0).
        flush_interval: wall time between sends [s] (>= 0; 0 sends every frame).
        recording: an existing recording stream to log into (no viewer is contacted).
        rollout: the :class:`quadsim.loop.rollout.Rollout` being observed (its ``vehicle`` must be
            ``vehicle``), for the actual thrusts, the estimate and the position samples.

    Raises:
        RecordingError: no viewer listening at the address, no display or no ``rerun`` binary
            to spawn one.
        ConfigError: a bad rate, interval or address.
    """

    def __init__(self, vehicle: Vehicle, connect: str | None = None, spawn: bool = False,
                 rate_hz: float = 30.0, *, flush_interval: float = 0.1,
                 recording: rr.RecordingStream | None = None, rollout=None):
        for name, value, low_ok in (("rate", rate_hz, False), ("flush interval", flush_interval, True)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0 or (value == 0 and not low_ok):
                raise ConfigError(f"live stream {name} must be a finite number {'>=' if low_ok else '>'} 0, "
                                  f"got {value!r}")
        if rollout is not None and rollout.vehicle is not vehicle:
            raise ConfigError("the live stream's vehicle must be the rollout's (Rollout.vehicle): the fault "
                              "schedule edits that one")
        self.vehicle = vehicle
        self._data = rollout.plant.data if rollout is not None else None
        self._sensing = _estimate_source(rollout) if rollout is not None else None
        self.period = 1.0 / float(rate_hz)
        self.flush_interval = float(flush_interval)
        self.drawing = vehicle_drawing(vehicle)
        if recording is not None:
            self.rec = recording
        else:
            self.rec = self._connect(connect, spawn)
        log_static_scene(self.rec, self.drawing)
        log_series_styles(self.rec)
        model = vehicle.model
        self._acts = np.asarray(vehicle.actuator_ids)
        self._gear = model.actuator_gear[self._acts].copy()
        self._body = (float(model.body_mass[vehicle.body_id]), model.body_ipos[vehicle.body_id].copy())
        self._next_t = -math.inf
        self._last_send = time.perf_counter()
        self.frames = 0
        self._rows: list[tuple] = []
        self._path: list[np.ndarray] = []
        self._ref_path: list[np.ndarray] = []
        self._active: int | None = None
        self._events = 0
        self._closed = False
        self._signals_named = False
        self._model_names: list[str] | None = None
        self._wind_rows: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._wind_seen = False
        self._estimate_path: list[np.ndarray] = []
        self._samples_sent = 0
        if self._sensing is not None:
            from quadsim.report.export import STATE_COLUMNS

            self._estimate_index = np.array([index for _, index in STATE_COLUMNS])
            _series_style(self.rec, "plots/estimate", [f"est_{name}" for name, _ in STATE_COLUMNS])
            _log_samples_style(self.rec)

    @staticmethod
    def _connect(connect: str | None, spawn: bool) -> rr.RecordingStream:
        url = viewer_url(connect) if (connect or not spawn) else None
        bp = blueprint()
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        if spawn:
            if not display_available():
                raise RecordingError("cannot spawn a rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY "
                                     "unset); save with --save FILE.rrd, or --connect to a viewer elsewhere")
            exe = viewer_executable()
            if exe is None:
                raise RecordingError("cannot spawn a rerun viewer: no `rerun` binary on PATH or beside "
                                     "this Python")
            rr.spawn(executable_path=exe, connect=url is None, default_blueprint=bp, recording=rec)
            if url is None:
                ok, where = _listening(DEFAULT_ADDRESS)
                if not ok:
                    raise RecordingError(f"the spawned rerun viewer is not listening at {where}")
        if url is not None:
            ok, where = _listening(url)
            if not ok:
                raise RecordingError(f"no rerun viewer is listening at {where} (start one with `rerun`, "
                                     "or use --spawn)")
            rec.connect_grpc(url, default_blueprint=bp)
        return rec

    def __call__(self, k: int, t: float, x: np.ndarray, r: np.ndarray, u: np.ndarray, controller) -> None:
        if t < self._next_t:
            return
        self.frames += 1
        self._next_t = (math.floor(t / self.period + 1e-9) + 1.0 - 1e-9) * self.period
        self._frame(float(t), x, r, u, controller)

    def _frame(self, t: float, x: np.ndarray, r: np.ndarray, u: np.ndarray, controller) -> None:
        gear = self.vehicle.model.actuator_gear[self._acts]
        gains = np.einsum("iab,ib->ia", self.drawing.site_rot, gear[:, 0:3])
        finite = bool(np.all(np.isfinite(x)))
        pos = frames.ned_to_zup(x[frames.POSITION])
        quat = frames.euler_to_quat_mujoco(*x[frames.EULER].tolist()) if finite else np.array([1.0, 0, 0, 0])
        sig = controller.signals() if controller is not None else {}
        costs = sig.pop("J", None)
        if costs is not None and self._model_names is None:
            self._model_names = [h.name for h in getattr(controller, "models", [])]
            _series_style(self.rec, "plots/costs", [f"J{i} {n}" for i, n in enumerate(self._model_names)])
        active = controller.active_model if controller is not None else None
        # As the loop records row k's thrust: the gear in force over the step just flown times the
        # actuator force MuJoCo applied (nothing has changed either since mj_step).
        thrust = None if self._data is None else gear[:, 2] * self._data.actuator_force[self._acts]
        est = None if self._sensing is None else self._sensing.estimate()
        self._rows.append((t, x.copy(), np.array(r, dtype=float), np.array(u, dtype=float), gains, pos, quat,
                           active, None if costs is None else np.ravel(costs), sig, thrust, est))
        if est is not None and np.all(np.isfinite(est[frames.POSITION])):
            self._estimate_path.append(frames.ned_to_zup(est[frames.POSITION]))
        if finite:
            self._path.append(pos)
            wind = self.vehicle.model.opt.wind  # z-up, as the flight wrote it for this step
            self._wind_seen = self._wind_seen or bool(np.any(wind))
            if self._wind_seen:
                self._wind_rows.append((t, pos, wind.copy()))
        self._ref_path.append(frames.ned_to_zup(r[0:3]))
        self._watch_events(t, gear, pos, active)
        now = time.perf_counter()
        if now - self._last_send >= self.flush_interval:
            self._last_send = now
            self._flush_rows()

    def _watch_events(self, t: float, gear: np.ndarray, pos: np.ndarray, active: int | None) -> None:
        model, b = self.vehicle.model, self.vehicle.body_id
        texts = []
        for i in np.flatnonzero(np.any(gear != self._gear, axis=1)):
            old, new = self._gear[i, 0:3], gear[i, 0:3]
            if np.array_equal(old, new):
                texts.append(f"rotor {i + 1} reaction torque gain changed")
            else:
                ratio = float(np.sign(old @ new) * np.linalg.norm(new) / max(np.linalg.norm(old), 1e-300))
                texts.append(f"rotor {i + 1} thrust gain x{ratio:.3g}")
            self._gear[i] = gear[i]
        mass, ipos = float(model.body_mass[b]), model.body_ipos[b]
        if mass != self._body[0] or np.any(ipos != self._body[1]):
            texts.append(f"vehicle body changed: mass {mass:.4g} kg, "
                         f"CoM (FLU) {np.round(ipos, 4).tolist()} m")
            self._body = (mass, ipos.copy())
        if active is not None and active != self._active:
            if self._active is not None:
                self._event(t, f"active model {self._active} -> {active}", "INFO")
            self._active = active
        for text in texts:
            self.rec.send_columns(f"world/faults/{self._events}", indexes=[_time_column([t])],
                                  columns=rr.Points3D.columns(positions=[pos],
                                                              labels=[f"plant change: {text}"],
                                                              radii=[0.06], colors=[(230, 40, 40)]))
            self._events += 1
            self._event(t, f"plant change: {text}", "WARN")

    def _event(self, t: float, text: str, level: str) -> None:
        self.rec.send_columns("events", indexes=[_time_column([t])],
                              columns=rr.TextLog.columns(text=[text], level=[level]))

    def _flush_rows(self) -> None:
        wind, self._wind_rows = self._wind_rows, []
        if wind:
            t_w, pos_w, wind_w = zip(*wind)
            _send_wind(self.rec, np.array(t_w), np.array(pos_w), np.array(wind_w))
        if self._sensing is not None:
            samples = self._sensing.position_samples(self._samples_sent)
            self._samples_sent += len(samples)
            _send_samples(self.rec, samples)
        rows, self._rows = self._rows, []
        if not rows:
            return
        t, x, r, u, gains, pos, quat, active, costs, sig, thrust, est = zip(*rows)
        signals = {name: np.array([np.ravel(s[name]) for s in sig]) for name in sig[0]}
        if signals and not self._signals_named:  # names are known from the first frame on
            self._signals_named = True
            _series_style(self.rec, "plots/signals", signal_series({k: v.shape[1] for k, v in signals.items()}))
        _send_frames(self.rec, self.drawing, np.array(t), np.array(x), np.array(r), np.array(u),
                     np.array(gains), lambda: (np.array(pos), np.array(quat)),
                     None if active[0] is None else np.array(active, dtype=float),
                     None if costs[0] is None else np.array(costs), signals,
                     None if thrust[0] is None else np.array(thrust))
        tc = [_time_column([t[-1]])]
        if est[0] is not None:
            self.rec.send_columns("plots/estimate", indexes=[_time_column(t)],
                                  columns=rr.Scalars.columns(scalars=np.array(est)[:, self._estimate_index]))
        for path, pts, color, radius in (("world/trajectory", self._path, (230, 120, 30), 0.01),
                                         ("world/reference", self._ref_path, (120, 120, 120), 0.01),
                                         ("world/estimate", self._estimate_path, (40, 150, 230, 110), 0.005)):
            if len(pts) >= 2:
                step = max(1, len(pts) // 2000)  # at most ~2000 points per update
                strip = np.array(pts[::step] + ([pts[-1]] if (len(pts) - 1) % step else []))
                cols = rr.LineStrips3D.columns(strips=[strip], colors=[color], radii=[radius])
                self.rec.send_columns(path, indexes=tc, columns=cols)

    def close(self, result=None, timeout: float = 5.0) -> None:
        """Send the frames still buffered and release the viewer connection.

        Args:
            result: optionally the finished rollout; its full-rate recording (every control
                step, the static trajectory, exact fault and switch times) is sent as well.
            timeout: how long to wait for the viewer to take the data [s]; if it is gone, a
                RuntimeWarning says so (the flight's result is not affected).
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._flush_rows()
            if result is not None:
                log_rollout(result, self.vehicle, self.rec)
            self.rec.flush(timeout_sec=timeout)
        except RuntimeError as exc:  # the viewer went away: the flight itself is fine
            warnings.warn(f"rerun live stream incomplete: {one_line(exc)}", RuntimeWarning,
                          stacklevel=2)
        finally:
            self.rec.disconnect()
