"""Where the hover design ends (issue 23 items 4-5): a reference the vehicle cannot reach is
refused before flying on every command that flies; bad references are refused the same way;
``compare --reference`` measures the models' drift per speed and tilt; the campaign axis over
reference keys; the speed axis of the paper's envelope."""

from __future__ import annotations

import json
import math

import pytest

from quadsim import cli
from quadsim.cli.app import main
from quadsim.analysis import compare_reference
from quadsim.errors import ConfigError, SpecError
from quadsim.references import reach
from quadsim.vehicle import plausibility
from quadsim.vehicle.model import load_vehicle

RADIUS = 2.0


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


def _critical_speed(vehicle) -> float:
    """The circle speed at which the X-pro's thrust runs out, from its thrust-to-weight (the
    plausibility check's, an independent sum) and level-flight trigonometry: the share of the
    thrust kept for flying carries the weight at tilt acos(1 / (share TW)), whose centripetal
    acceleration v^2 / R is g tan(tilt)."""
    tw = plausibility._thrust_to_weight(vehicle).value
    tilt = math.acos(1.0 / (reach.THRUST_SHARE * tw))
    return math.sqrt(RADIUS * vehicle.params.gravity * math.tan(tilt))


def _circle(speed: float) -> str:
    return f"circle:radius={RADIUS:g},speed={speed:.6g}"


def test_the_reachable_speed_is_where_the_thrust_to_weight_says(vehicle):
    from quadsim.loop.rollout import Rollout
    from quadsim.references import parse_reference
    from quadsim.scenario import Scenario

    v = _critical_speed(vehicle)
    assert 2.0 < v < 20.0  # a sane X-pro: it flies a 2 m circle at walking pace, not at 20 m/s

    def build(speed):
        kind, params = parse_reference(_circle(speed))
        return Rollout(Scenario(controller="lqr", duration=8.0, reference=kind, reference_params=params))

    build(0.97 * v)  # below: accepted
    with pytest.raises(ConfigError, match=r"reference 'circle' cannot be flown .* tilt of"):
        build(1.03 * v)
    # A climb faster than the thrust allows is refused too (thrust, not tilt): 1 m up in 0.1 s.
    with pytest.raises(ConfigError, match="cannot be flown"):
        build_wp = Scenario(controller="lqr", duration=2.0, reference="waypoints",
                            reference_params=(("points", ((0.0, 0.0, -2.0), (0.0, 0.0, -4.0))),
                                              ("times", (0.0, 0.15))))
        Rollout(build_wp)


#: (the flag, the same reference as a [reference] table, what the one line says)
BAD = [
    ("waypoints:points=[[0,0,-2]],speed=1", 'kind = "waypoints"\npoints = [[0, 0, -2]]\nspeed = 1\n', "at least two"),
    ("waypoints:points=[[0,0,-2],[1,0,-2],[2,0,-2]],times=[0,2,1]",
     'kind = "waypoints"\npoints = [[0, 0, -2], [1, 0, -2], [2, 0, -2]]\ntimes = [0, 2, 1]\n', "strictly increasing"),
    ("csv:file={nan}", 'kind = "csv"\nfile = "{nan}"\n', "must be finite"),
    ("csv:file={nocol}", 'kind = "csv"\nfile = "{nocol}"\n', "no column 'z'"),
    ("csv:file={dup}", 'kind = "csv"\nfile = "{dup}"\n', "column 'z' twice"),
    ("circle:radius=1,speed=30", 'kind = "circle"\nradius = 1\nspeed = 30\n', "cannot be flown"),
    # 1 m in 0.1 ms, between two control steps: the segment's own peak is read, not only the steps'
    ("waypoints:points=[[0,0,-2],[1,0,-2]],times=[0.5,0.5001]",
     'kind = "waypoints"\npoints = [[0, 0, -2], [1, 0, -2]]\ntimes = [0.5, 0.5001]\n', "cannot be flown"),
]


@pytest.fixture
def bad_files(tmp_path):
    (tmp_path / "nan.csv").write_text("t,x,y,z\n" + "".join(f"{i},{'nan' if i == 3 else 0},0,-2\n" for i in range(8)))
    (tmp_path / "nocol.csv").write_text("t,x,y\n" + "".join(f"{i},0,0\n" for i in range(8)))
    (tmp_path / "dup.csv").write_text("t,x,y,z,z\n" + "".join(f"{i},0,0,-2,-3\n" for i in range(8)))
    return {k: tmp_path / f"{k}.csv" for k in ("nan", "nocol", "dup")}


@pytest.mark.parametrize("spec, table, needle", BAD)
@pytest.mark.parametrize("command", ["run", "compare", "campaign"])
def test_bad_and_unreachable_references_are_one_line_exit_2_before_flying(tmp_path, capsys, bad_files, command,
                                                                          spec, table, needle):
    out = tmp_path / "out"
    if command == "run":
        argv = ["run", "--reference", spec.format(**bad_files), "--duration", "3", "--export", f"{out}.csv"]
        written = tmp_path / "out.csv"
    elif command == "compare":
        argv = ["compare", "--reference", spec.format(**bad_files), "--duration", "3", "--plot", f"{out}.png"]
        written = tmp_path / "out.png"
    else:
        (tmp_path / "c.toml").write_text('controllers = ["lqr"]\nduration = 3.0\n[reference]\n'
                                         + table.format(**bad_files))
        argv = ["campaign", str(tmp_path / "c.toml"), "--out", f"{out}.sqlite"]
        written = tmp_path / "out.sqlite"
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not written.exists()


# ------------------------------------------------------------------------- compare --reference


@pytest.fixture(scope="module")
def circle(vehicle):
    rollout = compare_reference.prepare(vehicle, "circle:radius=2,speed=2.5", duration=4.0)
    return compare_reference.fly(rollout, horizon=0.3, step=0.5, bins=4)


def test_along_a_hover_reference_the_nonlinear_model_is_the_plant(vehicle):
    rollout = compare_reference.prepare(vehicle, "hover:position=[0.3,0,-2.2]", duration=1.0)
    r = compare_reference.fly(rollout, horizon=0.5, step=0.5, bins=2)
    assert not r["diverged"] and r["windows"] == 2  # at 0 and 0.5 s
    # A set-point step of 0.37 m: the vehicle moves and tilts, and MuJoCo's RK4 at 1 kHz and the
    # model's RK4 on the same commands agree to the integrators' error (~h^4 of a smooth flight).
    assert r["max_tilt"] > math.radians(1)
    assert r["nonlinear"]["max_position_difference"] < 1e-7
    assert r["nonlinear"]["max_attitude_difference"] < 1e-7
    # ...while the hover linearisation is already off by more than that.
    assert r["linearised"]["max_position_difference"] > 100 * r["nonlinear"]["max_position_difference"]


def test_along_a_circle_the_linearisation_error_grows_with_speed_and_tilt(circle):
    r = circle
    assert not r["diverged"] and r["max_reference_speed"] == pytest.approx(2.5, rel=1e-6)
    # The cruise tilt is atan(v^2 / (R g)) = 17.7 deg; the plant flies about that.
    assert r["max_tilt"] == pytest.approx(math.atan(2.5**2 / (2 * 9.81)), rel=0.35)
    for bins in (r["by_speed"], r["by_tilt"]):
        filled = [b for b in bins if b["windows"]]
        assert len(filled) >= 3
        lin = [b["linearised"]["mean_position_difference"] for b in filled]
        assert lin == sorted(lin), lin  # monotone in speed, and in tilt
        assert lin[-1] > 5 * lin[0]
        # The nonlinear model stays with the plant in every bin, far below the linearisation.
        assert all(b["nonlinear"]["max_position_difference"] < 1e-6 for b in filled)
    assert sum(b["windows"] for b in r["by_speed"]) == r["windows"] == sum(b["windows"] for b in r["by_tilt"])


def test_compare_cli_reference_adds_its_section_and_keeps_the_contract(capsys):
    from quadsim.cli.compare import format_text

    argv = ["compare", "--reference", "hover", "--duration", "0.3", "--horizon", "0.1", "--window-step", "0.1",
            "--bins", "2", "--json"]
    assert cli.main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("max_position_difference", "max_attitude_difference", "linearisation_difference"):
        assert key in r  # the contract's keys, as without --reference
    a = r["reference"]
    assert a["reference"] == "hover" and a["controller"] == "lqr" and a["windows"] == 3  # at 0, 0.1, 0.2 s
    assert len(a["by_speed"]) == 2 and len(a["by_tilt"]) == 2
    assert "reference  hover flown by lqr" in format_text(r)
    assert cli.main(["compare", "--horizon", "0.3"]) == 2
    assert "--horizon needs --reference" in capsys.readouterr().err
    # a plugin's kind: --plugin loads it; its bad value is one line before anything flies
    from pathlib import Path

    plugin = str(Path(__file__).parent / "plugins" / "sway_reference.py")
    assert cli.main(["compare", "--plugin", plugin, "--reference", "sway:amplitude=1e308", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "reference 'sway': flat().position is" in err and len(err.strip().splitlines()) == 1


# ---------------------------------------------------------------------------- campaign axis


def test_a_campaign_sweeps_reference_keys_and_rows_record_them(tmp_path):
    from quadsim.campaign.db import ResultsDB
    from quadsim.campaign.spec import load_campaign
    from quadsim.campaign.worker import run_config

    swept = tmp_path / "swept.toml"
    swept.write_text('controllers = ["lqr"]\nduration = 0.5\n[reference]\nkind = "circle"\n'
                     'centre = [0, 2]\nspeed = [0.5, 1.0]\n')
    fixed = tmp_path / "fixed.toml"
    fixed.write_text('controllers = ["lqr"]\nduration = 0.5\n[reference]\nkind = "circle"\ncentre = [0, 2]\n'
                     'speed = 1.0\n')
    confs = load_campaign(swept).configurations
    assert [c.axes for c in confs] == [{"reference.speed": 0.5}, {"reference.speed": 1.0}]
    # centre, a list the key takes as its value, is not an axis; the row of speed 1 is the
    # fixed table's row, key for key.
    assert confs[1].config == load_campaign(fixed).configurations[0].config
    assert confs[1].key == load_campaign(fixed).configurations[0].key
    assert confs[0].config["scenario"]["reference_params"] == {"centre": [0, 2], "speed": 0.5}
    with ResultsDB(tmp_path / "r.sqlite") as db:
        db.insert(confs[0], run_config(confs[0].config))
        (row,) = db.rows()
    assert row["axes"] == {"reference.speed": 0.5} and row["status"] == "ok"


def test_a_campaign_sweeps_list_valued_reference_keys_and_the_kind_in_axes_reference(tmp_path):
    """[axes.reference]: each entry's list is that key's values (a 3-vector, a list of points, a
    kind), each row's configuration is the fixed table's with that value, key for key; with a
    kind axis [reference.KIND] holds each kind's own keys. A row flies its own reference."""
    from quadsim.campaign.db import ResultsDB
    from quadsim.campaign.spec import load_campaign
    from quadsim.campaign.worker import run_config

    def spec(name, text):
        path = tmp_path / f"{name}.toml"
        path.write_text('controllers = ["lqr"]\nduration = 0.5\n' + text)
        return load_campaign(path).configurations

    points = [[[0, 0, -2], [1, 0, -2]], [[0, 0, -2], [0, 1, -2], [0, 1, -3]]]
    swept = spec("points", f'[reference]\nkind = "waypoints"\nspeed = 1.0\n[axes.reference]\npoints = {points}\n')
    assert [c.axes for c in swept] == [{"reference.points": p} for p in points]
    for conf, p in zip(swept, points):
        (fixed,) = spec("one", f'[reference]\nkind = "waypoints"\nspeed = 1.0\npoints = {p}\n')
        assert conf.key == fixed.key and conf.config == fixed.config
    kinds = spec("kinds", '[reference.circle]\nradius = 2.0\n[reference.lissajous]\namplitudes = [2.0, 1.0]\n'
                          'frequencies = [0.1, 0.2]\n[axes.reference]\nkind = ["circle", "lissajous"]\n'
                          'centre = [[0.0, 2.0], [1.0, 2.0, -3.0]]\n')
    assert [(c.axes["reference.kind"], c.axes["reference.centre"]) for c in kinds] == [
        ("circle", [0.0, 2.0]), ("circle", [1.0, 2.0, -3.0]), ("lissajous", [0.0, 2.0]), ("lissajous", [1.0, 2.0, -3.0])]
    (circle,) = spec("circle", '[reference]\nkind = "circle"\nradius = 2.0\ncentre = [1.0, 2.0, -3.0]\n')
    assert kinds[1].key == circle.key and kinds[1].config == circle.config
    assert kinds[2].config["scenario"]["reference_params"] == {"amplitudes": [2.0, 1.0], "centre": [0.0, 2.0],
                                                               "frequencies": [0.1, 0.2]}
    # hover at the X-pro's start (NED, 2 m up) beside a circle: the hover row holds its point
    held = spec("held", '[reference.hover]\nposition = [0.0, 0.0, -2.0]\n[axes.reference]\nkind = ["circle", "hover"]\n')
    assert [c.config["scenario"]["reference"] for c in held] == ["circle", "hover"]
    with ResultsDB(tmp_path / "r.sqlite") as db:
        db.insert(held[1], run_config(held[1].config))
        (row,) = db.rows()
    assert row["axes"] == {"reference.kind": "hover"} and row["status"] == "ok"
    assert row["final_position_error"] < 1e-6


@pytest.mark.parametrize("text, needle", [
    ('[reference]\nkind = "circle"\nspeed = 1.0\n[axes.reference]\nspeed = [1.0, 2.0]\n',
     "'speed' is given in [reference] and in [axes.reference]"),
    ('[axes.reference]\ncentre = [[0.0, 2.0]]\n', "needs the reference's kind"),
    ('[axes.reference]\nkind = ["circle", "nope"]\n', "unknown reference 'nope'"),
    ('[axes.reference]\nkind = ["circle", "circle"]\n', "lists a value twice"),
    ('[axes.reference]\nkind = [1, 2]\n', "must list kind names"),
    ('[reference]\nkind = "circle"\n[axes.reference]\ncentre = []\n', "non-empty list"),
    ('[reference]\nkind = "circle"\n[axes.reference]\ncentre = [[0.0, nan]]\n', "not a finite number"),
    ('[reference.lissajous]\namplitudes = [1.0, 1.0]\nfrequencies = [0.1, 0.1]\n[axes.reference]\n'
     'kind = ["circle"]\n', "[reference.lissajous] names a kind the axis 'reference.kind' does not list"),
    ('[reference]\nspeed = 1.0\n[reference.circle]\nspeed = 2.0\n[axes.reference]\nkind = ["circle"]\n',
     "'speed' is given in [reference.circle] and for every kind"),
    ('[reference.circle]\nspeed = [1.0, 2.0]\n[axes.reference]\nkind = ["circle"]\n', "a kind's own keys are fixed"),
    ('[reference]\nradius = 2.0\n[axes.reference]\nkind = ["circle", "lissajous"]\n',
     "reference.kind='lissajous': reference 'lissajous' takes no key 'radius'"),
    ('[reference]\ncentre = [[0.0, 2.0], [1.0, 2.0]]\n[axes.reference]\nkind = ["circle", "lissajous"]\n',
     "centre[0] must be a number, got [0.0, 2.0]"),
])
def test_ambiguous_or_bad_reference_axes_are_one_line_exit_2(tmp_path, capsys, text, needle):
    path = tmp_path / "c.toml"
    path.write_text('controllers = ["lqr"]\nduration = 0.5\n' + text)
    assert main(["campaign", str(path), "--out", str(tmp_path / "r.sqlite")]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r.sqlite").exists()


def test_a_campaign_reference_axis_the_vehicle_cannot_fly_names_its_value(tmp_path):
    from quadsim.campaign.spec import load_campaign

    spec = tmp_path / "c.toml"
    spec.write_text('controllers = ["lqr"]\nduration = 3.0\n[reference]\nkind = "circle"\nradius = 1.0\n'
                    'speed = [1.0, 30.0]\n')
    with pytest.raises(SpecError, match=r"reference\.speed=30\.0: reference 'circle' cannot be flown"):
        load_campaign(spec)


# ------------------------------------------------------------------------------ speed axis


def test_the_speed_axis_bisects_to_the_largest_tracked_speed(monkeypatch):
    """The search, with each flight replaced by a stand-in that tracks below a known speed per
    controller: the largest tracked speed is found in ceil(log2(n + 1)) rounds."""
    from quadsim.report import envelope_speed as es

    limit = {"l1": 2.0, "lqr": 0.2, "mrac": 99.0}
    calls = []

    def stand_in(sc):
        speed = dict(sc.reference_params)["speed"]
        calls.append((sc.controller, speed))
        return {"reachable": True, "tracks": speed <= limit[sc.controller], "lost": False, "path_error": 0.0,
                "final_error": 0.0, "max_tilt": 0.0, "reference_tilt": es.math.atan(speed**2 / (es.RADIUS * 9.81))}

    monkeypatch.setattr(es, "fly_one", stand_in)

    class Pool:
        def map(self, f, items):
            return map(f, items)

    cases = (("l1", ("none",)), ("lqr", ("none",)), ("mrac", ("none",)))
    res = es.fly(Pool(), controller_cases=cases, plants=(("ideal", "paper"),))
    got = {e["controller"]: e["max_speed"] for e in res.entries}
    assert got == {"l1": 2.0, "lqr": None, "mrac": es.SPEEDS[-1]}
    assert res.flights == len(calls) <= 3 * math.ceil(math.log2(len(es.SPEEDS) + 1))
    assert es.summary_keys(res)["envelope_speed"][0]["peak_tilt"] == pytest.approx(math.atan(4 / (2 * 9.81)))
    assert "| ideal | lqr | none | < 0.5 |" in es.render_section(res)


def test_the_paper_gets_the_speed_axis_through_the_envelope(monkeypatch):
    """quadsim paper's envelope (claims on) flies the speed axis after its own flights, on the same
    pool and progress stage, and adds its key and section; without claims (a partial envelope) it
    does not."""
    from quadsim.report import envelope
    from quadsim.report import envelope_speed as es

    monkeypatch.setattr(es, "fly_one", lambda sc: {"reachable": True, "tracks": True, "lost": False,
                                                    "path_error": 0.0, "final_error": 0.0, "max_tilt": 0.0,
                                                    "reference_tilt": 0.0})

    class Pool:
        def map(self, f, items, chunksize=1):
            return map(f, items)

    seen = []
    empty = dict(variants=[], designs=(), sensing_air=(), claims=False)
    res = envelope.fly(Pool(), **empty, speed_axis=True, on_progress=lambda done, total: seen.append((done, total)))
    assert res.flights == 0 and res.speed.flights == es.most_flights()
    assert seen[0] == (0, es.most_flights()) and seen[-1] == (es.most_flights(), es.most_flights())
    assert all(e["max_speed"] == es.SPEEDS[-1] for e in envelope.summary_keys(res)["envelope_speed"])
    monkeypatch.setattr(envelope, "_render_envelope", lambda *a: "ENVELOPE\n")  # it needs envelope runs
    assert envelope.render_section(res, {}) == "ENVELOPE\n" + es.render_section(res.speed)
    plain = envelope.fly(Pool(), **empty)
    assert plain.speed is None and "envelope_speed" not in envelope.summary_keys(plain)


def test_a_slow_circle_is_tracked_and_one_beyond_the_thrust_is_not_flown():
    from quadsim.report import envelope_speed as es

    slow = es.fly_one(es.scenario("lqr", "none", "paper", 0.5))
    assert slow["tracks"] and slow["path_error"] < es.PATH_BOUND
    # The path error is the distance to the path, not to the lagging reference point.
    assert slow["final_error"] > slow["path_error"]
    fast = es.fly_one(es.scenario("lqr", "none", "paper", 30.0))
    assert fast == {"reachable": False, "tracks": False, "lost": None, "path_error": None, "final_error": None,
                    "max_tilt": None, "reference_tilt": None}
