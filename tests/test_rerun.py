"""rerun recordings: what a saved flight holds, read back with rerun's own reader, and replay.

One short multiple-model flight with a switch (rotor 1 inverted at half thrust at 2 s) is
flown once for the module, saved, and read back with :class:`rerun.chunk.RrdReader`.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import warnings

import mujoco
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from quadsim.cli import app as cli
from quadsim import frames
from quadsim.viz import live as rerun_live, log as rerun_log
from quadsim.errors import ConfigError
from quadsim.viz.replay import read_recording
from quadsim.viz.log import LiveStreamer, RecordingError, save_rrd, viewer_url
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout

SCENARIO = Scenario(controller="mm-l1", faults=("invert:rotor=1,factor=0.5@2",), duration=4.0)


@pytest.fixture(scope="module")
def flight():
    rollout = Rollout(SCENARIO)
    result = rollout.run()
    return rollout, result


@pytest.fixture(scope="module")
def saved(flight, tmp_path_factory):
    rollout, result = flight
    path = tmp_path_factory.mktemp("rrd") / "flight.rrd"
    assert save_rrd(result, rollout.vehicle, path) == path
    return path


@pytest.fixture(scope="module")
def recording(saved):
    return read_recording(saved)


@pytest.fixture
def replay_cli(monkeypatch):
    """``quadsim.cli.app.main`` with only the replay subcommand registered, so this test depends
    on the dispatcher and replay alone, not on every other subcommand importing."""
    monkeypatch.setattr(cli, "COMMANDS", {"replay": cli.COMMANDS["replay"]})
    return cli.main


def _chunks(path, entity):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = RrdReader(path).store()
    return [c.to_record_batch() for c in store.stream() if c.entity_path == entity]


def _series(recording, entity, *names):
    """(N, len(names)) values of the named series of a scalar entity, looked up by the names
    saved with it."""
    series = recording["series"][entity]
    cols = [series["names"].index(n) for n in names]
    return series["values"][:, cols]


def _rows(batch, component, width):
    col = batch.column(component)
    return np.asarray(col.flatten().flatten().to_numpy(zero_copy_only=False)).reshape(len(batch), -1, width)


# --- the saved recording ---------------------------------------------------------------------


def test_flight_has_a_switch(flight):
    _, result = flight
    assert result.active_model[0] == 0 and result.active_model[-1] == 1
    assert not result.diverged


def test_active_model_series_equals_the_rollouts(flight, recording):
    """Stored at the first step, each change and the last step; held in between it is the
    rollout's series at every step."""
    _, result = flight
    am = recording["active_model"]
    np.testing.assert_array_equal(rerun_log.active_model_at(am["t"], am["index"], result.t), result.active_model)
    k = int(np.flatnonzero(np.diff(result.active_model))[0]) + 1
    np.testing.assert_allclose(am["t"], result.t[[0, k, -1]], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(am["index"], [0, 1, 1])
    assert recording["switches"] == [[0.0, 0], [pytest.approx(result.t[k], abs=1e-9), 1]]


def test_active_model_hold_rebuilds_any_piecewise_series():
    rng = np.random.default_rng(3)
    t = np.arange(2000) * 1e-3
    index = np.repeat(rng.integers(0, 5, size=40), 50)
    kept = rerun_log._changes(index.astype(float))
    assert kept[0] and kept[-1] and kept.sum() < len(t)
    np.testing.assert_array_equal(rerun_log.active_model_at(t[kept], index[kept], t), index)
    assert rerun_log.active_model_at([0.5], [3], [0.0, 0.4999, 0.5, 9.0]).tolist() == [-1, -1, 3, 3]


def test_vehicle_pose_equals_the_loops_state_to_float32(flight, recording):
    _, result = flight
    v = recording["vehicle"]
    np.testing.assert_allclose(v["t"], result.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(v["positions"], result.mujoco_positions().astype(np.float32))
    # rerun stores (x, y, z, w); MuJoCo's order is (w, x, y, z).
    wxyz = result.mujoco_quaternions()
    np.testing.assert_array_equal(v["quaternions"], np.roll(wxyz, -1, axis=1).astype(np.float32))


def test_frames_z_up_is_ned_flipped(flight, recording):
    """The 3D world is MuJoCo's z-up: (N, E, D) is drawn at (N, -E, -D); the plots stay NED."""
    _, result = flight
    p = recording["vehicle"]["positions"]
    ned = result.x[:, frames.POSITION]
    np.testing.assert_allclose(p, ned * [1, -1, -1], rtol=0, atol=1e-6)
    assert p[-1, 2] > p[0, 2] + 0.3  # the climb goes up in the 3D view
    z = _series(recording, "/plots/position", "Z (down) [m]", "Z reference [m]")
    np.testing.assert_array_equal(z[:, 0], ned[:, 2])
    np.testing.assert_array_equal(z[:, 1], result.ref[:, 2])


def test_time_series_carry_every_step(flight, recording):
    _, result = flight
    s = recording["series"]
    for entity in ("/plots/position", "/plots/state", "/plots/rotors", "/plots/costs", "/plots/signals"):
        np.testing.assert_allclose(s[entity]["t"], result.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(_series(recording, "/plots/rotors", *[f"u{i} [V^2]" for i in range(1, 5)]),
                                  result.u)
    np.testing.assert_array_equal(s["/plots/costs"]["values"], result.costs)
    np.testing.assert_allclose(_series(recording, "/plots/state", "phi [deg]", "theta [deg]", "psi [deg]"),
                               np.degrees(result.x[:, frames.EULER]), rtol=0,
                               atol=1e-12)
    ned = result.x[:, frames.POSITION]
    np.testing.assert_array_equal(_series(recording, "/plots/position", "X (north) [m]", "Y (east) [m]",
                                          "Z (down) [m]"), ned)
    np.testing.assert_allclose(_series(recording, "/plots/position", "||p - r|| [m]")[:, 0], result.position_error,
                               rtol=1e-12, atol=1e-15)
    for name, values in result.signals.items():
        values = values.reshape(len(result.t), -1)
        names = [name] if values.shape[1] == 1 else [f"{name}[{j}]" for j in range(values.shape[1])]
        np.testing.assert_array_equal(_series(recording, "/plots/signals", *names), values)


def test_recording_carries_every_state_of_the_table_exactly(flight, recording):
    """plots/state holds the rest of the paper state (and the reference yaw) in SI units, bit for
    bit; the info has the control period the rows' times are multiples of."""
    _, result = flight
    names = ["u [m/s]", "v [m/s]", "w [m/s]", "phi [rad]", "theta [rad]", "psi [rad]", "p [rad/s]", "q [rad/s]",
             "r [rad/s]"]
    index = [frames.U, frames.V, frames.W, frames.PHI, frames.THETA, frames.PSI, frames.P, frames.Q, frames.R]
    np.testing.assert_array_equal(_series(recording, "/plots/state", *names), result.x[:, index])
    np.testing.assert_array_equal(_series(recording, "/plots/state", "ref_psi [rad]")[:, 0], result.ref[:, 3])
    assert recording["info"]["control_period"] == 0.001
    assert np.array_equal(np.arange(recording["info"]["steps"]) * recording["info"]["control_period"], result.t)
    assert "/plots/motor" not in recording["entities"]


def test_thrust_shows_the_inverted_rotor(flight, saved, recording):
    """Rotor 1's thrust is k_f u before the fault and -0.5 k_f u after; its arrow goes red
    exactly when that thrust is negative."""
    rollout, result = flight
    kf = rollout.vehicle.params.thrust_coefficients
    commanded = _series(recording, "/plots/rotors", *[f"rotor {i} commanded thrust [N]" for i in range(1, 5)])
    thrust = _series(recording, "/plots/rotors", *[f"rotor {i} thrust [N]" for i in range(1, 5)])
    gain = np.where(result.t >= 2.0, -0.5, 1.0)
    np.testing.assert_allclose(commanded[:, 0], gain * kf[0] * result.u[:, 0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(commanded[:, 1:], kf[1:] * result.u[:, 1:], rtol=1e-12, atol=1e-12)
    # The actual thrust is what MuJoCo applied; with the paper's ideal actuator, the commanded one.
    np.testing.assert_array_equal(thrust, result.thrust)
    np.testing.assert_allclose(thrust, commanded, rtol=1e-12, atol=1e-12)

    (batch,) = [b for b in _chunks(saved, "/world/vehicle/thrust") if "Arrows3D:vectors" in b.schema.names]
    vectors = _rows(batch, "Arrows3D:vectors", 3)  # (N, 4, 3) body FLU
    colors = np.asarray(batch.column("Arrows3D:colors").flatten().to_numpy(zero_copy_only=False))
    colors = colors.reshape(len(batch), 4)
    red = colors == rerun_log._RED.view(">u4")[0]
    green = colors == rerun_log._GREEN.view(">u4")[0]
    assert np.array_equal(red, thrust < 0) and np.array_equal(green, thrust > 0)
    # Arrows point along body z (up) for positive thrust, scaled by the documented gain.
    scale = rerun_log.vehicle_drawing(rollout.vehicle).thrust_scale
    np.testing.assert_allclose(vectors[:, :, 2], thrust * scale, rtol=1e-5, atol=1e-6)
    # Hover commands are positive: rotor 1 is green before the fault and red right after it,
    # until the controller has turned its command around.
    assert green[result.t < 2.0].all()
    assert red[(result.t >= 2.0) & (result.t < 2.01), 0].all()


def test_geometry_comes_from_the_mjcf_geoms(flight, saved, recording):
    rollout, _ = flight
    model = rollout.vehicle.model
    visible, hidden = set(), set()
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == rollout.vehicle.body_id:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            (visible if model.geom_group[g] < 3 else hidden).add(name)
    drawn = {e.rsplit("/", 1)[1] for e in recording["entities"] if e.startswith("/world/vehicle/geometry/")}
    assert drawn == visible and not drawn & hidden
    hub = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "hub")
    (batch,) = _chunks(saved, "/world/vehicle/geometry/hub")
    np.testing.assert_allclose(_rows(batch, "Boxes3D:half_sizes", 3)[0, 0], model.geom_size[hub], rtol=1e-6)
    # A capsule made with fromto="0.05 0 0 0.5 0 0": rerun's capsule starts at its translation
    # and runs `length` along its local +z.
    (batch,) = _chunks(saved, "/world/vehicle/geometry/arm_front")
    start = _rows(batch, "Capsules3D:translations", 3)[0, 0]
    xyzw = _rows(batch, "Capsules3D:quaternions", 4)[0, 0]
    length = float(np.asarray(batch.column("Capsules3D:lengths").flatten())[0])
    axis = np.empty(3)
    mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), np.roll(xyzw.astype(float), 1))
    ends = sorted([tuple(start), tuple(start + length * axis)])  # either direction draws the arm
    np.testing.assert_allclose(ends, [(0.05, 0, 0), (0.5, 0, 0)], atol=1e-6)


def test_recording_names_entities_events_and_layout(flight, saved, recording):
    _, result = flight
    ents = recording["entities"]
    for e in ("/world", "/world/vehicle", "/world/vehicle/thrust", "/world/trajectory", "/world/reference",
              "/world/faults/0", "/events", "/info", "/plots/position", "/plots/state", "/plots/rotors",
              "/plots/active_model", "/plots/costs", "/plots/signals"):
        assert e in ents, e
    assert "Transform3D" in ents["/world/vehicle"]["archetypes"]
    assert recording["time_range"] == (0.0, pytest.approx(result.t[-1], abs=1e-9))
    texts = [text for _, _, text in recording["events"]]
    assert "fault start: invert:rotor=1,factor=0.5@2" in texts
    assert any(text.startswith("active model 0 (nominal) -> 1 (rotor 1 inverted)") for text in texts)
    assert recording["info"]["scenario"]["controller"] == "mm-l1"
    assert recording["info"]["model_names"] == result.model_names
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert len(RrdReader(saved).blueprints()) == 1


def _panels(path):
    """Time-series panels of a recording's saved layout: display name -> (entity, names of the
    series it shows, or None when it shows all), read from the blueprint in the file."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
        (entry,) = reader.blueprints()
        chunks = [(c.entity_path, c.to_record_batch()) for c in reader.store(store=entry).stream()]
    names, origins, visible = {}, {}, {}
    for ent, batch in chunks:
        parts = ent.strip("/").split("/")
        if parts[0] != "view":
            continue
        view = parts[1]
        cols = batch.schema.names
        if len(parts) == 2 and "ViewBlueprint:display_name" in cols:
            names[view] = batch.column("ViewBlueprint:display_name").to_pylist()[-1][0]
        if len(parts) == 2 and "ViewBlueprint:space_origin" in cols:
            origins[view] = batch.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
        if "SeriesLines:visible_series" in cols:
            entity = "/" + "/".join(parts[parts.index("overrides") + 1 : parts.index("visualizers")])
            visible[view] = (entity, batch.column("SeriesLines:visible_series").to_pylist()[-1])
    return {names[v]: (origins[v], visible.get(v, (None, None))) for v in names if v in origins}


def test_layout_panels_show_their_series(flight, saved, recording):
    """Each panel on a shared entity shows exactly its own series (the others stay in its legend)."""
    _, result = flight
    panels = _panels(saved)

    def shown(panel):
        origin, (entity, mask) = panels[panel]
        names = recording["series"][origin]["names"]
        assert entity == origin and len(mask) == len(names)
        return [n for n, v in zip(names, mask) if v]

    assert shown("Z (down) vs reference") == ["Z (down) [m]", "Z reference [m]"]
    assert shown("X (north) vs reference") == ["X (north) [m]", "X reference [m]"]
    assert shown("Y (east) vs reference") == ["Y (east) [m]", "Y reference [m]"]
    assert shown("position error") == ["||p - r|| [m]"]
    assert shown("rotor commands") == [f"u{i} [V^2]" for i in range(1, 5)]
    assert shown("rotor thrust") == [f"rotor {i} thrust [N]" for i in range(1, 5)]
    assert shown("rotor thrust: commanded and actual") == (
        [f"rotor {i} commanded thrust [N]" for i in range(1, 5)] + [f"rotor {i} thrust [N]" for i in range(1, 5)])
    assert shown("attitude (ZYX Euler)") == ["phi [deg]", "theta [deg]", "psi [deg]"]
    assert shown("body velocity (FRD)") == ["u [m/s]", "v [m/s]", "w [m/s]"]
    assert shown("body rates (FRD)") == ["p [rad/s]", "q [rad/s]", "r [rad/s]"]
    assert "motor state" not in panels  # the paper's ideal actuator has no motor state to show
    assert shown("omega_hat") == [f"omega_hat[{j}]" for j in range(4)]
    assert shown("prediction_error") == ["prediction_error"]
    assert set(result.signals) <= set(panels)
    # Panels on an entity of their own show all of it.
    assert panels["active model"] == ("/plots/active_model", (None, None))


# --- a flight with a motor: commanded and actual thrust, motor state -----------------------------

MOTOR_SCENARIO = Scenario(controller="mm-l1", faults=("invert:rotor=1,factor=0.5@1",), duration=2.0,
                          plant="realistic")


@pytest.fixture(scope="module")
def motor_flight(tmp_path_factory):
    rollout = Rollout(MOTOR_SCENARIO)
    result = rollout.run()
    path = tmp_path_factory.mktemp("rrd") / "motor.rrd"
    save_rrd(result, rollout.vehicle, path)
    return rollout, result, path, read_recording(path)


def test_motor_state_is_the_kernels_and_sets_the_thrust(motor_flight):
    """The recorded motor state s is the Motor component's, exactly (its last row is the kernel's
    state at the end of the flight, bit for bit), and the thrust MuJoCo applied over each step is
    g_z s|s| with the gear as faulted (rotor 1 at -0.5 k_f from 1 s)."""
    from quadsim.plant.actuators import Motor

    rollout, result, _, recording = motor_flight
    s = _series(recording, "/plots/motor", *[f"rotor {i} motor state [V]" for i in range(1, 5)])
    (component,) = [c for c in rollout.components if isinstance(c, Motor)]
    assert np.array_equal(s[-1], component.state())
    kf = rollout.vehicle.params.thrust_coefficients
    gain = np.ones((len(result.t), 4))
    gain[result.t >= 1.0, 0] = -0.5
    thrust = _series(recording, "/plots/rotors", *[f"rotor {i} thrust [N]" for i in range(1, 5)])
    np.testing.assert_array_equal(thrust, result.thrust)
    np.testing.assert_allclose(thrust[:-1], gain[:-1] * kf * s[:-1] * np.abs(s[:-1]), rtol=1e-12, atol=1e-12)


def test_motor_flight_shows_the_lag_between_commanded_and_actual_thrust(motor_flight):
    """With a motor the actual thrust trails the commanded one; after the inversion there are steps
    where the command has already turned rotor 1's thrust positive while the rotor still pushes
    down, and its arrow is red exactly while the actual thrust is negative."""
    rollout, result, path, recording = motor_flight
    commanded = _series(recording, "/plots/rotors", *[f"rotor {i} commanded thrust [N]" for i in range(1, 5)])
    actual = _series(recording, "/plots/rotors", *[f"rotor {i} thrust [N]" for i in range(1, 5)])
    assert np.max(np.abs(commanded - actual)) > 0.1  # [N]
    trailing = (commanded[:, 0] > 0) & (actual[:, 0] < 0)
    assert trailing.any()
    (batch,) = [b for b in _chunks(path, "/world/vehicle/thrust") if "Arrows3D:vectors" in b.schema.names]
    colors = np.asarray(batch.column("Arrows3D:colors").flatten().to_numpy(zero_copy_only=False)).reshape(-1, 4)
    red = colors == rerun_log._RED.view(">u4")[0]
    finite = np.all(np.isfinite(result.x), axis=1)
    assert np.array_equal(red, (actual < 0)[finite]) and red[trailing[finite], 0].all()
    vectors = _rows(batch, "Arrows3D:vectors", 3)
    scale = rerun_log.vehicle_drawing(rollout.vehicle).thrust_scale
    np.testing.assert_allclose(vectors[:, :, 2], actual[finite] * scale, rtol=1e-5, atol=1e-6)


def test_motor_flight_layout_has_the_motor_state_panel(motor_flight):
    _, _, path, recording = motor_flight
    panels = _panels(path)
    assert panels["motor state"] == ("/plots/motor", (None, None))
    assert recording["series"]["/plots/motor"]["names"] == [f"rotor {i} motor state [V]" for i in range(1, 5)]


# --- writing safely ----------------------------------------------------------------------------


MOCAP_SCENARIO = Scenario(controller="lqr", sensors="mocap", seed=3, duration=1.0)


@pytest.fixture(scope="module")
def mocap_flight(tmp_path_factory):
    from quadsim.sensing.sensors import position_samples

    rollout = Rollout(MOCAP_SCENARIO)
    result = rollout.run()
    result.position_samples = position_samples(rollout)
    path = save_rrd(result, rollout.vehicle, tmp_path_factory.mktemp("mocap") / "mocap.rrd")
    return rollout, result, read_recording(path)


def test_position_samples_are_points_at_the_sensors_rate(mocap_flight, recording):
    """The mocap preset's position sensor (200 Hz, 6 ms latency, 1 mm noise): the recording holds
    duration x rate (+-1) samples at 1 / rate apart, the first taken at 0, each the recorded sample
    drawn z-up; each is the true position at the time it was taken plus the sensor's noise."""
    from quadsim.sensing.sensors import sensor_settings

    rollout, result, got = mocap_flight
    settings = sensor_settings(MOCAP_SCENARIO)
    rate = settings.position_rate
    pts, samples = got["position_samples"], result.position_samples
    assert "Points3D" in got["entities"]["/world/sensors/position"]["archetypes"]
    assert abs(len(pts["t"]) - MOCAP_SCENARIO.duration * rate) <= 1
    assert len(pts["t"]) == len(samples) and pts["t"][0] == 0.0
    np.testing.assert_allclose(np.diff(pts["t"]), 1.0 / rate, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pts["t"], samples[:, 0], rtol=0, atol=1e-12)  # whole nanoseconds
    np.testing.assert_array_equal(pts["positions"], frames.ned_to_zup(samples[:, 1:4]).astype(np.float32))
    j = np.round(samples[:, 0] / rollout.dt).astype(int)
    noise = samples[:, 1:4] - result.x[j][:, frames.POSITION]
    assert 0 < np.max(np.abs(noise)) < 5 * max(settings.position_noise)
    assert recording["position_samples"] is None  # ideal sensing: no samples to draw
    assert "/world/sensors/position" not in recording["entities"]


def test_save_leaves_no_temporary_file(saved):
    assert sorted(p.name for p in saved.parent.iterdir()) == ["flight.rrd"]


def test_failed_save_leaves_nothing(flight, tmp_path, monkeypatch):
    rollout, result = flight

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(rerun_log, "log_rollout", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save_rrd(result, rollout.vehicle, tmp_path / "f.rrd")
    assert list(tmp_path.iterdir()) == []


def test_save_to_missing_directory_is_a_user_error(flight, tmp_path):
    rollout, result = flight
    with pytest.raises(RecordingError, match="does not exist"):
        save_rrd(result, rollout.vehicle, tmp_path / "nope" / "f.rrd")
    assert list(tmp_path.iterdir()) == []


# --- replay -----------------------------------------------------------------------------------


def test_replay_summary_names_entities_and_switches(flight, saved, replay_cli, capsys):
    _, result = flight
    assert replay_cli(["replay", str(saved), "--summary"]) == 0
    out = capsys.readouterr().out
    k = int(np.flatnonzero(np.diff(result.active_model))[0]) + 1
    for text in ("/world/vehicle ", "/world/vehicle/thrust", "/plots/active_model", "/events",
                 "time range: 0.000 s to 4.000 s", "controller mm-l1",
                 "active-model switches (1): 0.000 s -> 0 (nominal); "
                 f"{result.t[k]:.3f} s -> 1 (rotor 1 inverted)"):
        assert text in out, text


def test_replay_without_display_prints_the_summary(saved, replay_cli, capsys, monkeypatch):
    monkeypatch.setattr(rerun_log, "display_available", lambda: False)
    monkeypatch.setattr("subprocess.run", lambda *a, **k: pytest.fail("no viewer without a display"))
    assert replay_cli(["replay", str(saved)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("no display") and "active-model switches" in out


def test_replay_with_display_opens_the_viewer_on_the_file(saved, replay_cli, monkeypatch):
    calls = []

    class Done:
        returncode = 0

    monkeypatch.setattr(rerun_log, "display_available", lambda: True)
    monkeypatch.setattr("subprocess.run", lambda cmd, **k: calls.append(cmd) or Done())
    assert replay_cli(["replay", str(saved)]) == 0
    (cmd,) = calls
    assert cmd[-1] == str(saved) and "rerun" in " ".join(cmd[:-1])


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "no-footer", "directory"])
def test_replay_bad_file_exits_2_with_one_line(kind, saved, tmp_path, replay_cli, capsys, monkeypatch):
    monkeypatch.setattr("subprocess.run", lambda *a, **k: pytest.fail("no viewer for a bad file"))
    data = saved.read_bytes()
    path = tmp_path / "bad.rrd"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("time,x,y,z\n0,1,2,3\n")
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "no-footer":
        path.write_bytes(data[:-16])
    elif kind == "directory":
        path.mkdir()
    for args in (["replay", str(path), "--summary"], ["replay", str(path)]):
        assert replay_cli(args) == 2
        captured = capsys.readouterr()
        assert captured.out == ""
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("quadsim replay: error: ") and str(path) in lines[0]


# --- live streaming ------------------------------------------------------------------------------


def test_live_streamer_sends_decimated_frames(tmp_path):
    rollout = Rollout(SCENARIO)
    rec = rr.RecordingStream("quadsim-test")
    path = tmp_path / "live.rrd"
    rec.save(path)
    streamer = LiveStreamer(rollout.vehicle, rate_hz=30.0, recording=rec)
    result = rollout.run(on_step=streamer)
    streamer.close()
    got = read_recording(path)
    t = got["vehicle"]["t"]
    k = np.round(t / rollout.dt).astype(int)
    # one frame per 1/30 s of flight: the first step at or after each multiple of 1/30 s
    expected = np.unique(np.ceil(np.arange(0, result.t[-1], 1 / 30) / rollout.dt - 1e-6).astype(int))
    np.testing.assert_array_equal(k, expected[expected < len(result.t) - 1])
    assert streamer.frames == len(k)
    positions = result.mujoco_positions()[k].astype(np.float32)
    np.testing.assert_array_equal(got["vehicle"]["positions"], positions)
    am = got["active_model"]
    np.testing.assert_array_equal(rerun_log.active_model_at(am["t"], am["index"], result.t[k]),
                                  result.active_model[k])
    np.testing.assert_array_equal(_series(got, "/plots/rotors", *[f"u{i} [V^2]" for i in range(1, 5)]),
                                  result.u[k])
    assert got["series"]["/plots/signals"]["names"][0] == next(iter(result.signals))
    assert got["series"]["/plots/costs"]["names"] == [f"J{i} {n}" for i, n in enumerate(result.model_names)]
    texts = [text for _, _, text in got["events"]]
    assert "plant change: rotor 1 thrust gain x-0.5" in texts
    assert "active model 0 -> 1" in texts
    assert "/world/trajectory" in got["entities"] and "/world/faults/0" in got["entities"]


@pytest.mark.parametrize("compiled", [None, False])
def test_live_streamer_given_the_rollout_streams_thrust_estimate_and_samples(tmp_path, compiled):
    """Given the rollout it observes, a live stream carries at each frame the actual rotor thrusts
    (a motor lags them behind the commanded ones) and the estimate the controller was given, the
    same values as the result's (float64 series), and every position sample; on both loops."""
    from quadsim.sensing.sensors import position_samples

    rollout = Rollout(Scenario(controller="l1", sensors="mocap", plant="realistic",
                               faults=("loe:rotor=2,factor=0.6@0.3",), seed=4, duration=1.0))
    rec = rr.RecordingStream("quadsim-test")
    path = tmp_path / "live.rrd"
    rec.save(path)
    streamer = LiveStreamer(rollout.vehicle, rate_hz=50.0, flush_interval=0.0, recording=rec, rollout=rollout)
    result = rollout.run(on_step=streamer, compiled=compiled)
    streamer.close()
    got = read_recording(path)
    t = got["series"]["/plots/rotors"]["t"]
    k = np.round(t / rollout.dt).astype(int)
    assert len(k) == streamer.frames > 40
    actual = _series(got, "/plots/rotors", *[f"rotor {i} thrust [N]" for i in range(1, 5)])
    commanded = _series(got, "/plots/rotors", *[f"rotor {i} commanded thrust [N]" for i in range(1, 5)])
    np.testing.assert_array_equal(actual, result.thrust[k])
    assert np.max(np.abs(actual - commanded)) > 1e-3  # the motor's lag, not the command again
    names = [f"est_{n}" for n in ("x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r")]
    est = got["series"]["/plots/estimate"]
    assert est["names"] == names and np.array_equal(est["t"], t)
    order = [frames.X, frames.Y, frames.Z, frames.U, frames.V, frames.W, frames.PHI, frames.THETA, frames.PSI,
             frames.P, frames.Q, frames.R]
    np.testing.assert_array_equal(est["values"], result.measured[k][:, order])
    assert not np.array_equal(result.measured[k], result.x[k])  # an estimate, not the truth
    assert "/world/estimate" in got["entities"]
    samples = position_samples(rollout)
    np.testing.assert_array_equal(got["position_samples"]["positions"],
                                  frames.ned_to_zup(samples[:, 1:4]).astype(np.float32))


def test_live_streamer_without_the_rollout_has_no_actual_thrust(tmp_path):
    """A plain on_step observer sees neither MjData nor the estimate: the actual thrust is NaN and
    there is no estimate (as before); a rollout of another vehicle is refused."""
    rollout = Rollout(Scenario(controller="lqr", sensors="mocap", duration=0.2))
    rec = rr.RecordingStream("quadsim-test")
    path = tmp_path / "live.rrd"
    rec.save(path)
    streamer = LiveStreamer(rollout.vehicle, rate_hz=50.0, recording=rec)
    rollout.run(on_step=streamer)
    streamer.close()
    got = read_recording(path)
    assert np.all(np.isnan(_series(got, "/plots/rotors", "rotor 1 thrust [N]")))
    assert "/plots/estimate" not in got["series"] and got["position_samples"] is None
    other = Rollout(Scenario(controller="lqr", duration=0.2))
    with pytest.raises(ConfigError, match="must be the rollout's"):
        LiveStreamer(rollout.vehicle, recording=rr.RecordingStream("quadsim-test"), rollout=other)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: [s] Guards against a hang, never a measure of speed: every wait below ends as soon as what it
#: waits for has happened (a loaded one-core machine only makes them take longer).
HANG_GUARD = 600.0


#: Runs the program in argv[1:] with SIGINT at its default and no signal blocked, whatever this
#: test process has (a child inherits an ignored or blocked SIGINT, and a server that never sees
#: the SIGINT below never exits).
_DEFAULT_SIGINT = ("import os, signal, sys; signal.pthread_sigmask(signal.SIG_SETMASK, []); "
                   "signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])")


def _start_rerun_server(exe: str, received) -> tuple[subprocess.Popen, int]:
    """A `rerun` gRPC server saving to ``received``, once it accepts connections. A port taken
    by another process between choosing and binding it makes the server exit: try another."""
    for _ in range(5):
        port = _free_port()
        server = subprocess.Popen([sys.executable, "-c", _DEFAULT_SIGINT, exe, "--port", str(port), "--save",
                                   str(received)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + HANG_GUARD
        while server.poll() is None and time.monotonic() < deadline:
            if rerun_log._listening(f"rerun+http://127.0.0.1:{port}/proxy", timeout=5.0)[0]:
                return server, port
            time.sleep(0.1)
        server.kill()
        server.wait()
    pytest.fail("the rerun server did not start listening on any of 5 ports")


def _stop(server: subprocess.Popen) -> None:
    """SIGINT (the server then writes out what it received) and wait for it to exit."""
    server.send_signal(signal.SIGINT)
    try:
        server.wait(timeout=HANG_GUARD)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()
        pytest.fail(f"the rerun server did not exit within {HANG_GUARD:g} s of SIGINT")


def test_run_connect_streams_to_a_listening_rerun_server(tmp_path, capsys):
    """End to end: `quadsim run --connect` to a real rerun gRPC server (the `rerun` binary
    shipped with rerun-sdk, saving what it receives); the stream holds the decimated frames,
    the plant change and the switch to the right model."""
    exe = rerun_log.viewer_executable()
    assert exe is not None, "rerun-sdk ships the `rerun` binary"
    received = tmp_path / "received.rrd"
    server, port = _start_rerun_server(exe, received)
    try:
        args = ["run", "--controller", "mm-l1", "--fault", "invert:rotor=1,factor=0.5@1", "--duration", "2",
                "--connect", f"127.0.0.1:{port}", "--live-rate", "20", "--json"]
        assert cli.main(args) == 0
        summary = __import__("json").loads(capsys.readouterr().out)
    finally:
        _stop(server)
    # The server's file has no footer (it was streaming); rerun's own tool adds one.
    complete = tmp_path / "complete.rrd"
    with complete.open("wb") as out:
        subprocess.run([exe, "rrd", "optimize", str(received)], stdout=out, stderr=subprocess.DEVNULL,
                       check=True, timeout=HANG_GUARD)
    got = read_recording(complete)
    assert len(got["vehicle"]["t"]) == 40  # 20 frames per simulated second for 2 s
    (_, first), (t_live, model) = got["switches"]
    (_, _), (t_switch, true_model) = summary["active_model"]
    assert first == 0 and model == true_model == 1 and t_switch <= t_live < t_switch + 1 / 20 + 1e-9
    texts = [text for _, _, text in got["events"]]
    assert "plant change: rotor 1 thrust gain x-0.5" in texts and "active model 0 -> 1" in texts


def test_live_streamer_refuses_an_absent_viewer():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    vehicle = Rollout(SCENARIO).vehicle
    with pytest.raises(RecordingError, match=f"no rerun viewer is listening at 127.0.0.1:{port}"):
        LiveStreamer(vehicle, connect=f"127.0.0.1:{port}")


def test_live_streamer_spawn_needs_a_display(monkeypatch):
    monkeypatch.setattr(rerun_live, "display_available", lambda: False)  # where LiveStreamer looks it up
    with pytest.raises(RecordingError, match="no display"):
        LiveStreamer(Rollout(SCENARIO).vehicle, spawn=True)


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), True])
def test_live_streamer_rejects_bad_rates(rate):
    with pytest.raises(ConfigError, match="rate"):
        LiveStreamer(Rollout(SCENARIO).vehicle, rate_hz=rate, recording=rr.RecordingStream("x"))


def test_viewer_addresses():
    assert viewer_url(None) == viewer_url("") == "rerun+http://127.0.0.1:9876/proxy"
    assert viewer_url("10.0.0.2:9000") == "rerun+http://10.0.0.2:9000/proxy"
    assert viewer_url(":9000") == "rerun+http://127.0.0.1:9000/proxy"
    assert viewer_url("rerun+http://h:1/proxy") == "rerun+http://h:1/proxy"
    with pytest.raises(ConfigError, match="HOST:PORT"):
        viewer_url("localhost")
