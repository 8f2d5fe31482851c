"""References as a plugin kind (issue 23, first slice): the built-ins' flat outputs, the
minimum-snap waypoints, the wiring (scenario table, --reference, the loop, --export) and bad
input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quadsim import references
from quadsim.cli.app import main
from quadsim.errors import ConfigError, SpecError
from quadsim.loop.result import climb_reference_table
from quadsim.report.export import read_table
from quadsim.scenario import Scenario, load_scenario, scenario_from_dict

PLUGINS = Path(__file__).parent / "plugins"
START = np.array([0.0, 0.0, -2.0])  # the X-pro's hover keyframe (NED)

KINDS = {
    "climb": {"climb": 1.5, "climb_start": 1.0, "climb_time": 3.0},
    "hover": {"position": [1.0, -1.0, -3.0], "yaw": 0.5},
    "circle": {"radius": 2.0, "speed": 1.5, "ramp": 2.0, "start": 0.5, "altitude": 3.0},
    "lissajous": {"amplitudes": [2.0, 1.0, 0.3], "frequencies": [0.1, 0.2, 0.3], "phases": [0.0, 0.0, 1.0],
                  "centre": [1.0, 0.5]},
    "waypoints": {"points": [[0, 0, -2], [2, 0, -2.5], [2, 3, -2], [0, 1, -3]], "times": [0.5, 2.5, 5.0, 8.0]},
}
#: Times where a kind's derivatives up to snap are not smooth (the climb's jerk steps there).
KINKS = {"climb": (1.0, 4.0), "circle": (0.5, 2.5), "lissajous": (0.0, 2.0), "waypoints": (0.5, 2.5, 5.0, 8.0)}


def _built(kind: str, keys: dict) -> references.Reference:
    ref = references.make(kind, keys)
    ref.begin(START, 0.2)
    return ref


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_derivative_is_the_finite_difference_of_the_one_before(kind):
    ref = _built(kind, KINDS[kind])
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0.0, 9.0, 200))
    t = t[np.min(np.abs(t[:, None] - np.array(KINKS.get(kind, (-1.0,)))[None, :]), axis=1) > 0.01]
    h = 1e-4
    here, up, down = ref.at(t), ref.at(t + h), ref.at(t - h)
    orders = references.base.ORDERS
    for lower, higher in zip(orders, orders[1:]):
        fd = (getattr(up, lower) - getattr(down, lower)) / (2 * h)
        exact = getattr(here, higher)
        scale = 1.0 + np.max(np.abs(exact))
        assert np.max(np.abs(fd - exact)) < 1e-5 * scale, (kind, higher)
    assert np.all(here.yaw_rate == 0.0) and np.all(here.yaw == (0.5 if kind == "hover" else 0.2))
    scalar = ref.at(float(t[3]))
    assert scalar.position.shape == (3,) and scalar.position.tolist() == here.position[3].tolist()


def test_the_climb_kind_is_the_old_table_bit_for_bit():
    sc = Scenario(climb=0.7, climb_start=1.5, climb_time=2.5)
    x0 = np.zeros(12)
    x0[6:9], x0[11] = [0.3, -0.1, -2.0], 0.4
    t = np.arange(6001) * 1e-3
    # the formula as it was written before references were a kind
    r0 = np.array([0.3, -0.1, -2.0, 0.4])
    s = np.minimum(np.maximum((t - 1.5) / 2.5, 0.0), 1.0)
    old = np.tile(r0, (len(t), 1))
    old[:, 2] = r0[2] + -0.7 * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    assert climb_reference_table(sc, x0, t).tobytes() == old.tobytes()


def test_minimum_snap_passes_each_waypoint_at_its_time_with_smooth_derivatives():
    keys = KINDS["waypoints"]
    ref = _built("waypoints", keys)
    times, points = np.array(keys["times"]), np.array(keys["points"], dtype=float)
    at = ref.at(times)
    assert np.max(np.abs(at.position - points)) < 1e-9
    for name in ("velocity", "acceleration", "jerk"):  # rest at both ends
        assert np.max(np.abs(getattr(at, name)[[0, -1]])) < 1e-9, name
    eps = 1e-7
    left, right = ref.at(times[1:-1] - eps), ref.at(times[1:-1] + eps)
    for name in ("velocity", "acceleration", "jerk", "snap"):
        jump = np.abs(getattr(right, name) - getattr(left, name))
        assert np.max(jump) < 1e-4, name
    # by speed: the segments' durations are their lengths over the speed
    by_speed = _built("waypoints", {"points": keys["points"], "speed": 2.0, "start": 1.0})
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert np.allclose(by_speed.times, 1.0 + np.concatenate([[0], np.cumsum(lengths / 2.0)]))


def test_a_circle_flown_and_exported_lies_on_its_circle_and_is_tracked(tmp_path, capsys):
    out = tmp_path / "f.csv"
    assert main(["run", "--reference", "circle:radius=2,speed=1", "--controller", "lqr", "--duration", "8",
                 "--export", str(out), "--json"]) == 0
    capsys.readouterr()
    cols = read_table(out)
    names = list(cols)
    i = names.index("ref_psi")
    assert names[i + 1:i + 10] == ["ref_vx", "ref_vy", "ref_vz", "ref_ax", "ref_ay", "ref_az",
                                   "ref_jx", "ref_jy", "ref_jz"]
    t = cols["t"]
    # closed form: centre 2 m south of the start, cruise after the 2 s ramp with tau = t - 1 s
    cruise = t >= 2.0
    theta = (t[cruise] - 1.0) * 1.0 / 2.0
    assert np.allclose(cols["ref_x"][cruise], -2.0 + 2.0 * np.cos(theta), atol=1e-12)
    assert np.allclose(cols["ref_y"][cruise], 2.0 * np.sin(theta), atol=1e-12)
    assert np.all(cols["ref_z"] == -2.0)
    radius = np.hypot(cols["ref_x"] + 2.0, cols["ref_y"])
    assert np.max(np.abs(radius - 2.0)) < 1e-12
    speed = np.hypot(cols["ref_vx"], cols["ref_vy"])
    assert np.max(np.abs(speed[cruise] - 1.0)) < 1e-12 and speed[0] == 0.0
    assert np.max(np.abs(np.hypot(cols["ref_ax"], cols["ref_ay"])[cruise] - 0.5)) < 1e-12  # V^2 / R
    # LQR on the hover design (K_g r only, no feed-forward) lags the moving reference: about
    # 0.82 m at 1 m/s (docs/references.md); it stays on a circle of the same size, behind.
    error = np.linalg.norm(np.column_stack([cols["x"] - cols["ref_x"], cols["y"] - cols["ref_y"],
                                            cols["z"] - cols["ref_z"]]), axis=1)
    assert np.max(error) < 0.9 and np.max(error[t > 4]) > 0.5
    flown_radius = np.hypot(cols["x"] + 2.0, cols["y"])[t > 4]
    assert np.max(np.abs(flown_radius - 2.0)) < 0.25


def test_reference_climb_is_no_reference_bit_for_bit(tmp_path, capsys):
    default, explicit = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["run", "--controller", "lqr", "--duration", "0.5", "--export", str(default)]) == 0
    assert main(["run", "--controller", "lqr", "--duration", "0.5", "--reference", "climb",
                 "--export", str(explicit)]) == 0
    capsys.readouterr()
    assert default.read_bytes() == explicit.read_bytes()
    assert "ref_vx" not in read_table(default)
    sc = Scenario(reference="climb")
    assert sc == Scenario() and hash(sc) == hash(Scenario()) and sc.to_dict() == Scenario().to_dict()
    assert "reference" not in Scenario().to_dict()


def test_a_scenario_file_reference_table_round_trips(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('duration = 2.0\n[reference]\nkind = "waypoints"\n'
                    'points = [[0, 0, -2], [1, 0, -2], [1, 1, -2]]\nspeed = 0.5\n')
    sc = load_scenario(path)
    assert sc.reference == "waypoints" and hash(sc) is not None
    d = sc.to_dict()
    assert d["reference"] == "waypoints" and d["reference_params"]["points"][2] == [1, 1, -2]
    assert scenario_from_dict(d) == sc
    # a flag replaces the file's reference, kind and keys
    flagged = load_scenario(path, {"reference": "circle", "reference_params": (("radius", 1.0),)})
    assert flagged.reference == "circle" and flagged.reference_params == (("radius", 1.0),)


def test_a_users_reference_from_a_plugin_file_flies_and_is_exported(tmp_path, capsys):
    out, rrd, again = tmp_path / "sway.csv", tmp_path / "sway.rrd", tmp_path / "again.csv"
    assert main(["run", "--plugin", str(PLUGINS / "sway_reference.py"), "--reference", "sway:amplitude=0.3,period=2",
                 "--controller", "lqr", "--duration", "1", "--export", str(out), "--save", str(rrd), "--json"]) == 0
    # replay rebuilds the reference from the saved scenario (its plugin too): the same table
    assert main(["replay", str(rrd), "--export", str(again)]) == 0
    capsys.readouterr()
    assert again.read_bytes() == out.read_bytes()
    cols = read_table(out)
    w = math.pi
    assert np.allclose(cols["ref_y"], 0.3 * (1 - np.cos(w * cols["t"])), atol=1e-12)
    assert np.allclose(cols["ref_vy"], 0.3 * w * np.sin(w * cols["t"]), atol=1e-12)
    assert cols["y"][-1] > 0.05  # it moved the vehicle east


@pytest.mark.parametrize("spec, needle", [
    ("waypoints:points=[[0,0,-2]],speed=1", "at least two"),
    ("waypoints:points=[[0,0,-2],[1,0,-2],[2,0,-2]],times=[0,2,1]", "strictly increasing"),
    ("waypoints:points=[[0,0,-2],[1,0,-2]],times=[0,1],speed=1", "not both"),
    ("circle:radius=0", "radius must be > 0"),
    ("circle:radius=2,sped=1", "takes no key 'sped'"),
    ("lissajous:amplitudes=[1,1]", "needs the key 'frequencies'"),
    ("spiral", "unknown reference 'spiral'"),
    ("circle:radius", "is not key=value"),
    ("climb:climb=2", "takes no keys"),
    # huge numbers: named, not an overflow warning, a traceback or a lost flight
    ("circle:speed=1e308", "its snap overflows"),
    ("circle:radius=1e-300,speed=1", "its snap overflows"),
    ("lissajous:amplitudes=[1,1],frequencies=[1e308,1]", "its snap overflows"),
    ("circle:radius=1e7", "radius must be within 1e+06 m"),
    ("waypoints:points=[[0,0,-2],[1e308,0,-2]],speed=1", "points[1][0] must be within 1e+06 m"),
    ("hover:position=[0,0,1e308]", "position[2] must be within 1e+06 m"),
    ("circle:yaw=1e308", "flat().yaw is 1e+308 rad at t = 0 s, beyond 1e+06 rad"),
    ("lissajous:amplitudes=[1,1],frequencies=[-1,1]", "frequencies must be >= 0 Hz, got [-1, 1]"),
])
def test_bad_references_are_one_line_exit_2_before_flying(tmp_path, capsys, spec, needle):
    out = tmp_path / "f.csv"
    assert main(["run", "--reference", spec, "--duration", "0.1", "--export", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_an_export_into_a_file_is_one_line_naming_it(tmp_path, capsys):
    (tmp_path / "f.csv").write_text("x")
    out = tmp_path / "f.csv" / "g.csv"
    assert main(["run", "--reference", "circle:radius=2", "--duration", "0.1", "--export", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'f.csv'} is a file, not a directory" in err and len(err.strip().splitlines()) == 1


def test_a_reference_table_without_a_kind_is_one_line(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[reference]\nradius = 2\n")
    with pytest.raises(SpecError, match="needs kind"):
        load_scenario(path)
    with pytest.raises(ConfigError, match="reference 'hover'"):
        Scenario(reference="hover", reference_params={"position": [1, 2]})


def test_a_plugin_reference_whose_init_raises_or_overflows_is_one_line(capsys):
    """A plugin kind's __init__ raising anything, or its flat() overflowing, is one ConfigError
    line naming the kind, with no RuntimeWarning on stderr."""
    import warnings

    class Raises(references.Reference):
        def __init__(self, k: float = 1.0):
            raise KeyError("no such table")

    class Overflows(references.Reference):
        def flat(self, t):
            out = references.Flat.hold(np.zeros(3), 0.0, len(t))
            out.snap[:, 0] = np.float64(1e308) * (10.0 * t)  # inf beyond t = 0
            return out

    references.register("test-raises")(Raises)
    references.register("test-overflows")(Overflows)
    try:
        with pytest.raises(ConfigError, match=r"^reference 'test-raises': __init__ raised KeyError: 'no such table'$"):
            references.make("test-raises")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an overflow warning would raise here
            with pytest.raises(ConfigError, match=r"flat\(\)\.snap is not finite at t = 1 s"):
                references.make("test-overflows").at(np.arange(3.0))
    finally:
        from quadsim.references import base

        base._REGISTRY.pop("test-raises", None)
        base._REGISTRY.pop("test-overflows", None)


def test_a_plugin_reference_that_returns_the_wrong_shape_is_one_line():
    class Bad(references.Reference):
        def flat(self, t):
            out = references.Flat.hold(np.zeros(3), 0.0, len(t))
            out.velocity = out.velocity[:, :2]
            return out

    with pytest.raises(ConfigError, match=r"flat\(\)\.velocity must be \(4, 3\)"):
        Bad().at(np.arange(4.0))


def _samples(path: Path, t: np.ndarray, extra: str = "") -> Path:
    rows = ["t,x,y,z,psi" + extra] + [f"{v!r},{math.sin(v)!r},{0.5 * v!r},-2.0,{0.1 * v!r}" for v in map(float, t)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_csv_reference_interpolates_its_samples_with_smooth_derivatives(tmp_path):
    t = np.linspace(0.0, 6.0, 61)
    ref = _built("csv", {"file": str(_samples(tmp_path / "r.csv", t))})
    at = ref.at(t)
    assert np.max(np.abs(at.position[:, 0] - np.sin(t))) < 1e-12  # through every sample
    assert np.max(np.abs(at.yaw - 0.1 * t)) < 1e-12
    mid = np.linspace(1.0, 5.0, 97)[1:-1] + 0.013
    assert np.max(np.abs(ref.at(mid).position[:, 0] - np.sin(mid))) < 2e-5  # the ends are clamped at rest
    assert np.max(np.abs(ref.at(mid).velocity[:, 0] - np.cos(mid))) < 1e-3
    h = 1e-4
    up, down, here = ref.at(mid + h), ref.at(mid - h), ref.at(mid)
    for lower, higher in zip(references.base.ORDERS, references.base.ORDERS[1:]):
        fd = (getattr(up, lower) - getattr(down, lower)) / (2 * h)
        assert np.max(np.abs(fd - getattr(here, higher))) < 1e-5 * (1 + np.max(np.abs(getattr(here, higher))))
    assert np.all(ref.at(np.array([0.0, 6.0, 7.0])).velocity == 0.0)  # at rest at both ends and after
    # a scenario file's path is relative to the file
    (tmp_path / "s.toml").write_text('[reference]\nkind = "csv"\nfile = "r.csv"\n')
    sc = load_scenario(tmp_path / "s.toml")
    assert sc.reference_params == (("file", str((tmp_path / "r.csv").resolve())),)


@pytest.mark.parametrize("body, needle", [
    ("t,x,y\n" + "".join(f"{i},0,0\n" for i in range(8)), "no column 'z'"),
    ("t,x,y,z\n" + "".join(f"{i},{'nan' if i == 3 else 0},0,-2\n" for i in range(8)), "row 5: x must be finite"),
    ("t,x,y,z\n0,0,0,-2\n1,0,0,-2\n", "needs 6 to"),
    ("t,x,y,z\n" + "".join(f"{min(i, 4)},0,0,-2\n" for i in range(8)), "strictly increasing"),
])
def test_bad_csv_references_are_one_line_exit_2(tmp_path, capsys, body, needle):
    (tmp_path / "r.csv").write_text(body)
    assert main(["run", "--reference", f"csv:file={tmp_path / 'r.csv'}", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err


def test_a_campaign_spec_takes_a_fixed_reference_table_and_keeps_its_keys_without_one(tmp_path):
    from quadsim.campaign.spec import load_campaign

    plain = tmp_path / "plain.toml"
    plain.write_text('controllers = ["lqr"]\nduration = 0.5\n')
    moving = tmp_path / "moving.toml"
    moving.write_text('controllers = ["lqr"]\nduration = 0.5\n[reference]\nkind = "circle"\nradius = 2.0\n')
    (base,), (circle,) = load_campaign(plain).configurations, load_campaign(moving).configurations
    assert "reference" not in base.config["scenario"]
    assert circle.config["scenario"]["reference"] == "circle"
    assert circle.config["scenario"]["reference_params"] == {"radius": 2.0} and circle.key != base.key


def test_campaign_reference_flag_flies_the_rows_of_that_reference_table(tmp_path, capsys):
    """``campaign --reference`` is the spec with that ``[reference]`` table, row for row (same keys,
    same configurations); with a list for a scalar key it is an axis, as in the file; a spec that
    sweeps its reference is refused with the flag, and so is a bad reference, one line each."""
    from quadsim.campaign.spec import load_campaign

    plain = tmp_path / "plain.toml"
    plain.write_text('controllers = ["lqr", "l1"]\nduration = 0.5\n[reference]\nkind = "hover"\n')
    table = tmp_path / "table.toml"
    table.write_text('controllers = ["lqr", "l1"]\nduration = 0.5\n'
                     '[reference]\nkind = "circle"\nradius = 2\nspeed = [0.5, 1]\n')
    flagged = load_campaign(plain, reference="circle:radius=2,speed=[0.5,1]").configurations
    written = load_campaign(table).configurations
    assert len(flagged) == 4 and [c.key for c in flagged] == [c.key for c in written]
    assert [c.config for c in flagged] == [c.config for c in written]
    assert {c.config["scenario"]["reference_params"]["speed"] for c in flagged} == {0.5, 1}

    swept = tmp_path / "swept.toml"
    swept.write_text('controllers = ["lqr"]\nduration = 0.5\n[reference]\nkind = "circle"\n'
                     '[axes.reference]\ncentre = [[0, 0, -2], [1, 0, -2]]\n')
    for spec, flag, needle in ((swept, "hover", "sweeps it"), (plain, "circle:radius=-1", "radius must be > 0"),
                               (plain, "circle:radius", "is not key=value")):
        out = tmp_path / f"out{len(needle)}.sqlite"
        assert main(["campaign", str(spec), "--out", str(out), "--reference", flag]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and "\n" not in err and not out.exists()
