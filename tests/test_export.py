"""The per-step table (quadsim.report.export, ``quadsim run --export``, ``quadsim replay --export``): exact
columns, values that round-trip, thrusts that obey the motor law, outputs checked before flying,
atomic writes."""

from __future__ import annotations

import sys

import mujoco
import numpy as np
import pytest

from quadsim.cli import app as cli
from quadsim.report import export
from quadsim import frames
from quadsim.plant import motor
from quadsim.errors import ConfigError, RecordingError
from quadsim.plant.settings import preset
from quadsim.scenario import Scenario
from quadsim.loop.rollout import RolloutResult, run_scenario
from quadsim.vehicle.model import load_vehicle

STATE = ["x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r"]
BASE = ["t", *STATE, "ref_x", "ref_y", "ref_z", "ref_psi", "u1", "u2", "u3", "u4", "f1", "f2", "f3", "f4"]


def synthetic(n=50, faults=(), active=False, seed=0) -> RolloutResult:
    """A result with distinct, awkward values in every cell (no flight needed)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.001
    x = rng.normal(size=(n, 12)) * 10.0 ** rng.integers(-12, 3, size=(n, 12))
    x[-1, 0] = np.nan  # a diverged last row
    u = 52.5 + rng.uniform(-100.0, 100.0, (n, 4))
    return RolloutResult(
        scenario=Scenario(controller="mm-l1" if active else "lqr", faults=tuple(faults)),
        t=t, x=x, ref=rng.normal(size=(n, 4)), u=u,
        active_model=rng.integers(0, 5, n) if active else None, costs=None, signals={},
        fault_events=[], diverged=False, diverged_at=None, diverged_reason=None, hover=None, wall_time=0.0,
        thrust=rng.normal(size=(n, 4)) * 7.0,
    )


@pytest.mark.parametrize("active", [False, True])
def test_columns_are_exactly_the_contract(active):
    cols = export.columns(synthetic(active=active))
    assert list(cols) == BASE + (["active_model"] if active else [])


def test_states_are_mapped_by_name_not_position():
    res = synthetic()
    cols = export.columns(res)
    for name, index in (("x", frames.X), ("z", frames.Z), ("u", frames.U), ("w", frames.W),
                        ("phi", frames.PHI), ("psi", frames.PSI), ("p", frames.P), ("r", frames.R)):
        assert cols[name].tobytes() == np.ascontiguousarray(res.x[:, index]).tobytes(), name
    # The state vector starts with velocity U; the table starts with position x.
    assert cols["x"].tobytes() == np.ascontiguousarray(res.x[:, 6]).tobytes()
    assert cols["u"].tobytes() == np.ascontiguousarray(res.x[:, 0]).tobytes()
    assert cols["ref_psi"].tobytes() == np.ascontiguousarray(res.ref[:, 3]).tobytes()


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_values_round_trip_bit_for_bit(tmp_path, suffix):
    res = synthetic(active=True)
    path = export.export_table(res, tmp_path / f"flight{suffix}")
    back = export.read_table(path)
    cols = export.columns(res)
    assert list(back) == list(cols)
    for name in cols:
        assert back[name].dtype == cols[name].dtype, name
        assert back[name].tobytes() == cols[name].tobytes(), name  # NaN included
    assert back["f3"].tobytes() == np.ascontiguousarray(res.thrust[:, 2]).tobytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"flight{suffix}"]  # no temporary left


def test_csv_header_is_the_column_names(tmp_path):
    path = export.export_table(synthetic(), tmp_path / "f.csv")
    assert path.read_text().splitlines()[0] == ",".join(BASE)


def test_a_result_without_thrusts_is_refused():
    res = synthetic()
    res.thrust = None
    with pytest.raises(ConfigError, match=r"result.thrust must be \(50, 4\), got nothing"):
        export.columns(res)


def test_a_real_flight_exports(tmp_path):
    res = run_scenario(Scenario(controller="lqr", duration=0.05))
    back = export.read_table(export.export_table(res, tmp_path / "lqr.csv"))
    assert list(back) == BASE
    assert back["t"].tobytes() == res.t.tobytes()
    assert back["z"].tobytes() == np.ascontiguousarray(res.x[:, frames.Z]).tobytes()
    # Hover: the thrusts carry the weight (k_f u summed = m g to rounding).
    weight = load_vehicle().params.weight
    total = back["f1"] + back["f2"] + back["f3"] + back["f4"]
    np.testing.assert_allclose(total[:5], weight, rtol=1e-6)


def test_bad_thrust_shape_is_an_error(tmp_path):
    res = synthetic()
    res.thrust = np.zeros((3, 4))
    with pytest.raises(ConfigError, match=r"result.thrust must be \(50, 4\)"):
        export.export_table(res, tmp_path / "f.csv")


def test_refuses_a_directory_a_missing_directory_and_a_bad_suffix(tmp_path):
    res = synthetic()
    target = tmp_path / "out.csv"
    target.mkdir()
    (target / "keep").write_text("x")
    with pytest.raises(RecordingError, match="it is a directory"):
        export.export_table(res, target)
    assert (target / "keep").read_text() == "x"
    with pytest.raises(RecordingError, match="does not exist"):
        export.export_table(res, tmp_path / "nowhere" / "f.csv")
    with pytest.raises(ConfigError, match=r"must end in .csv or .parquet, got 'f.xlsx'"):
        export.export_table(res, tmp_path / "f.xlsx")


def test_an_existing_file_is_refused_and_left_as_it_was(tmp_path):
    path = tmp_path / "f.csv"
    path.write_text("old")
    with pytest.raises(ConfigError, match="f.csv exists; quadsim does not overwrite files"):
        export.export_table(synthetic(), path)
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.csv"]


def test_a_failed_write_leaves_nothing(tmp_path, monkeypatch):
    def broken(cols, p):
        p.write_text("half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(export, "_write_csv", broken)
    with pytest.raises(RecordingError, match="No space left on device"):
        export.export_table(synthetic(), tmp_path / "f.csv")
    assert list(tmp_path.iterdir()) == []


def test_missing_pyarrow_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(RecordingError) as err:
        export.export_table(synthetic(), tmp_path / "f.parquet")
    assert "needs pyarrow" in str(err.value) and "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


# --- the commands: quadsim run --export, quadsim replay --export --------------------------------


def _header(path) -> list[str]:
    if path.suffix == ".csv":
        return path.read_text().splitlines()[0].split(",")
    import pyarrow.parquet as pq

    return pq.read_schema(path).names


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
@pytest.mark.parametrize("controller", ["lqr", "mm-l1"])
def test_run_export_writes_exactly_the_contracts_columns(tmp_path, capsys, controller, suffix):
    path = tmp_path / f"flight{suffix}"
    assert cli.main(["run", "--controller", controller, "--duration", "0.05", "--export", str(path)]) == 0
    assert _header(path) == BASE + (["active_model"] if controller == "mm-l1" else [])
    back = export.read_table(path)
    assert len(back["t"]) == 51 and back["t"][-1] == 50 * 0.001
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left


def test_exported_thrusts_of_a_motor_flight_obey_the_motor_law(tmp_path, capsys):
    """The realistic preset (tau_up 60 ms, tau_down 120 ms, 2 ms delay, rotor inertia), fault free,
    through a climb: the exported commands replayed through the motor law from the hover command
    (quadsim.plant.motor.simulate; no second delay: the exported u is what reached the motors) give the
    exported thrusts k_f s|s|, to 1e-9 relative. The delay is in the commands (the first rows are
    the hover command the line started full of) and the motor really lags (f is not k_f u)."""
    path = tmp_path / "motor.csv"
    assert cli.main(["run", "--controller", "l1", "--plant", "realistic", "--duration", "1.5",
                     "--climb-start", "0.2", "--climb-time", "1.0", "--export", str(path)]) == 0
    tab = export.read_table(path)
    u = np.column_stack([tab[f"u{i}"] for i in range(1, 5)])
    f = np.column_stack([tab[f"f{i}"] for i in range(1, 5)])
    vehicle = load_vehicle()
    kf, h = vehicle.params.thrust_coefficients, float(vehicle.model.opt.timestep)
    realistic = preset("realistic")
    key = mujoco.mj_name2id(vehicle.model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    hover = vehicle.model.key_ctrl[key][vehicle.actuator_ids]  # the flight starts on the hover keyframe
    np.testing.assert_allclose(hover, vehicle.params.hover_command(), rtol=1e-12)
    steps = realistic.delay_steps(h)
    assert steps == 2 and np.array_equal(u[:steps], np.tile(hover, (steps, 1)))
    # Row k's thrust acts from t_k to t_k+1; the last row repeats the one before (no step after it).
    ctrl, _ = motor.simulate(u[:-1], h, realistic.tau_up, realistic.tau_down, u0=hover)
    np.testing.assert_allclose(f[:-1], kf * ctrl, rtol=1e-9, atol=0)
    lag = np.max(np.abs(f[:-1] - kf * u[:-1]) / np.abs(kf * u[:-1]))
    assert lag > 1e-3, lag  # an instant motor would not pass the law above
    assert np.max(np.abs(u[:-1] - hover)) > 1.0  # the climb moved the commands


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_run_and_replay_export_the_same_table(tmp_path, capsys, suffix):
    """One flight (mm-l1, motor, inversion: a model switch and reversed thrust), exported by
    ``run --export`` and, from its recording, by ``replay --export``: the same file content."""
    rrd, direct, replayed = tmp_path / "f.rrd", tmp_path / f"run{suffix}", tmp_path / f"replay{suffix}"
    assert cli.main(["run", "--controller", "mm-l1", "--plant", "realistic", "--fault",
                     "invert:rotor=1,factor=0.5@0.5", "--duration", "1.5", "--save", str(rrd),
                     "--export", str(direct)]) == 0
    assert cli.main(["replay", str(rrd), "--export", str(replayed)]) == 0
    assert f"to {replayed}" in capsys.readouterr().out
    a, b = export.read_table(direct), export.read_table(replayed)
    assert list(a) == list(b) == BASE + ["active_model"]
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name
    if suffix == ".csv":
        assert direct.read_bytes() == replayed.read_bytes()
    assert set(a["active_model"].tolist()) == {0, 1} and (a["f1"] < 0).any()


def test_a_flight_on_an_estimate_exports_the_estimate_columns_from_run_and_replay(tmp_path, capsys):
    """With the mocap preset the controller flies on an estimate: the table gains est_x .. est_r
    (what the controller was given), the same from run --export and replay --export."""
    rrd, direct, replayed = tmp_path / "f.rrd", tmp_path / "run.csv", tmp_path / "replay.csv"
    assert cli.main(["run", "--controller", "lqr", "--sensors", "mocap", "--seed", "1", "--duration", "1.0",
                     "--save", str(rrd), "--export", str(direct)]) == 0
    assert cli.main(["replay", str(rrd), "--export", str(replayed)]) == 0
    capsys.readouterr()
    a = export.read_table(direct)
    est = [f"est_{n}" for n in ("x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r")]
    assert list(a) == BASE + est
    assert direct.read_bytes() == replayed.read_bytes()
    err = np.abs(a["est_x"] - a["x"])
    assert 0 < np.max(err[:-1]) < 0.05  # an estimate: close to the truth, not the truth


@pytest.mark.parametrize("target, words", [
    ("out.xlsx", "expected a .csv or .parquet file"),
    ("missing/out.csv", "does not exist"),
    ("adir.csv", "is a directory"),
])
def test_run_export_is_checked_before_flying(tmp_path, capsys, monkeypatch, target, words):
    (tmp_path / "adir.csv").mkdir()
    (tmp_path / "adir.csv" / "keep").write_text("x")
    import quadsim.loop.rollout

    def no_flight(*a, **k):
        raise AssertionError("flew before checking the output")

    monkeypatch.setattr(quadsim.loop.rollout, "Rollout", no_flight)
    assert cli.main(["run", "--duration", "0.05", "--export", str(tmp_path / target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadsim run: error: ") and words in err[0]
    assert (tmp_path / "adir.csv" / "keep").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.csv"]


def test_parquet_without_pyarrow_is_refused_before_flying(tmp_path, capsys, monkeypatch):
    import quadsim.loop.rollout

    monkeypatch.setattr(quadsim.loop.rollout, "Rollout",
                        lambda *a, **k: pytest.fail("flew before checking the output"))
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    assert cli.main(["run", "--duration", "0.05", "--export", str(tmp_path / "f.parquet")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs pyarrow" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_replay_export_refuses_a_recording_without_the_table(tmp_path, capsys):
    """A recording that lacks the table's series (as one saved before they were recorded) is a
    one-line error, exit 2, and nothing is written."""
    import rerun as rr

    path = tmp_path / "old.rrd"
    rec = rr.RecordingStream("quadsim")
    rec.save(path)
    rec.send_columns("plots/position", indexes=[rr.TimeColumn("time", duration=[0.0, 0.001])],
                     columns=rr.Scalars.columns(scalars=np.zeros((2, 7))))
    rec.flush()
    rec.disconnect()
    assert cli.main(["replay", str(path), "--export", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no per-step table" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.rrd"]
    assert cli.main(["replay", str(path), "--export", str(tmp_path / "t.txt")]) == 2
    assert "expected a .csv or .parquet file" in capsys.readouterr().err


def test_a_windy_flight_exports_the_wind_columns(tmp_path, capsys):
    """With a wind fault the table gains wind_x wind_y wind_z [m/s, NED]: zero before the onset,
    the fault's air velocity after it."""
    spec = tmp_path / "w.toml"
    spec.write_text('controller = "lqr"\nduration = 1.0\nfaults = ["wind:vx=-3,vy=1,vz=0@0.5"]\n'
                    '[plant]\ndensity = 1.204\n')
    out = tmp_path / "w.csv"
    assert cli.main(["run", str(spec), "--export", str(out)]) == 0
    capsys.readouterr()
    a = export.read_table(out)
    assert list(a)[-3:] == ["wind_x", "wind_y", "wind_z"]
    before, after = a["t"] < 0.5, a["t"] >= 0.5
    assert np.all(a["wind_x"][before] == 0) and np.all(a["wind_x"][after] == -3.0)
    assert np.all(a["wind_y"][after] == 1.0) and np.all(a["wind_z"] == 0.0)


WINDY = Scenario(controller="lqr", faults=("wind:vx=-3,vy=0,vz=0@0", "gust:intensity=7.7@0.2"), duration=1.0,
                 plant_params=(("density", 1.204), ("rotor_drag", 0.138)))


@pytest.fixture(scope="module")
def windy_flight():
    from quadsim.plant.air import flight_wind
    from quadsim.loop.rollout import Rollout

    rollout = Rollout(WINDY)
    result = rollout.run()
    return rollout, result, flight_wind(rollout, result)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_run_and_replay_export_the_same_table_with_gusts(tmp_path, capsys, windy_flight, suffix):
    """A north wind with Dryden gusts, body and rotor drag: the table ``run --export`` writes (the
    rollout's wind, :func:`quadsim.plant.air.flight_wind`) and the one ``replay --export`` rebuilds from the
    recording saved with that wind (``plots/wind``, float64) are the same file content, wind columns
    included, and the gusts are in them."""
    from quadsim.viz.log import save_rrd

    rollout, result, wind = windy_flight
    rrd, direct, replayed = tmp_path / "f.rrd", tmp_path / f"run{suffix}", tmp_path / f"replay{suffix}"
    export.export_table(result, direct, wind)  # what `quadsim run --export` writes
    save_rrd(result, rollout.vehicle, rrd, wind)
    assert cli.main(["replay", str(rrd), "--export", str(replayed)]) == 0
    assert "note:" not in capsys.readouterr().out
    a, b = export.read_table(direct), export.read_table(replayed)
    assert list(a) == list(b) == BASE + ["wind_x", "wind_y", "wind_z"]
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name
    if suffix == ".csv":
        assert direct.read_bytes() == replayed.read_bytes()
    assert a["wind_x"][0] == -3.0 and np.std(a["wind_x"][a["t"] > 0.3]) > 0.1  # steady, then gusts on top


def test_a_gust_flight_saved_by_the_library_carries_the_wind_it_recorded(tmp_path, capsys, windy_flight):
    """The result keeps the wind the air component wrote at each step (gusts included), so a
    recording saved without an explicit ``wind_ned`` still holds the flight's whole wind, and
    replay --export gives it back."""
    from quadsim.viz.log import save_rrd

    rollout, result, _ = windy_flight
    rrd, out = tmp_path / "f.rrd", tmp_path / "replay.csv"
    save_rrd(result, rollout.vehicle, rrd)
    assert cli.main(["replay", str(rrd), "--export", str(out)]) == 0
    assert "holds no per-step wind" not in capsys.readouterr().out
    table = export.read_table(out)
    assert list(table)[: len(BASE)] == BASE and {"wind_x", "wind_y", "wind_z"} <= set(table)
    wind = result.wind_ned
    np.testing.assert_allclose(np.column_stack([table["wind_x"], table["wind_y"], table["wind_z"]]), wind,
                               rtol=1e-12, atol=1e-12)
    assert np.std(wind[result.t > 0.3, 0]) > 0.1  # the gusts, not only the steady part


def test_run_and_replay_export_the_same_table_with_a_steady_wind(tmp_path, capsys):
    """A steady wind (no gust) is rebuilt exactly from the fault specs, so ``run --save`` records it
    and the two commands' tables are the same bytes, wind columns included."""
    spec = tmp_path / "w.toml"
    spec.write_text('controller = "lqr"\nduration = 0.5\nfaults = ["wind:vx=-3,vy=1,vz=0@0.2"]\n'
                    '[plant]\ndensity = 1.204\n')
    rrd, direct, replayed = tmp_path / "f.rrd", tmp_path / "run.csv", tmp_path / "replay.csv"
    assert cli.main(["run", str(spec), "--save", str(rrd), "--export", str(direct)]) == 0
    assert cli.main(["replay", str(rrd), "--export", str(replayed)]) == 0
    capsys.readouterr()
    assert list(export.read_table(direct))[-3:] == ["wind_x", "wind_y", "wind_z"]
    assert direct.read_bytes() == replayed.read_bytes()
