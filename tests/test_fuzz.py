"""Fuzzing the inputs a user controls: fault specs, scenario TOML documents, campaign specs and
command lines (issue 12).

The property, for every generated input: ``quadsim`` exits 0, or exits 2 with exactly one
line on stderr; never a traceback; no file changes anywhere but at the output paths the
command line names (an input refused with exit 2 changes nothing at all); and a user's file is
never changed, even when it is named as an output. Each example runs
in a fresh directory holding a user's files, through the in-process ``quadsim.cli.app.main``.

Bounded and seeded: ``derandomize=True`` (the same examples every run, no example database
written), few examples per test, and inputs drawn so that a valid flight is at most a few
hundredths of a second long and a campaign runs in-process on a thread (the pool's start-up
is tested in tests/test_campaign.py). Inputs that once failed are kept below as explicit
regression cases (``REGRESSIONS``).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import io
import itertools
import json
import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadsim import faults
from quadsim.cli import app as cli
from quadsim.errors import SpecError
from quadsim.sensing.settings import KEYS as SENSOR_KEYS


def fuzz(examples: int) -> settings:
    """Seeded (derandomize), no example database written, no deadline (a loaded machine is slow)."""
    return settings(derandomize=True, database=None, deadline=None, max_examples=examples,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large, HealthCheck.filter_too_much])

# --------------------------------------------------------------------------- the property

#: What every example directory holds before the command runs: a user's files.
USER_FILES = {"notes.txt": b"my notes\n", "data/table.csv": b"a,b\n1,2\n", "dir.png/keep.txt": b"keep",
              "old.sqlite": b"not a database, a user's file"}
OUTPUT_FLAGS = ("--plot", "--save", "--out", "--export", "--heatmap", "--save-rrd")


def _snapshot(root: Path) -> dict[str, str]:
    out = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        out[rel] = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _declared(argv: list[str], root: Path) -> set[str]:
    """The paths (relative to ``root``) the command line names as outputs, and what SQLite
    and the recorder put beside them."""
    names = set()
    for flag, value in itertools.pairwise(argv):
        if flag in OUTPUT_FLAGS:
            p = Path(value) if Path(value).is_absolute() else root / value
            try:
                rel = p.resolve().relative_to(root.resolve())
            except ValueError:
                continue  # outside the example directory (e.g. /proc): cannot have been written
            names |= {str(rel), f"{rel}-wal", f"{rel}-shm", f"{rel}-journal"}
    return names


def check_cli(argv: list[str], root: Path) -> tuple[int, str, str]:
    """Run ``quadsim ARGV`` in ``root`` and assert the property; returns (status, stdout, stderr)."""
    for rel, data in USER_FILES.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        if not (root / rel).exists():
            (root / rel).write_bytes(data)
    before = _snapshot(root)
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(root)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = cli.main(argv)
    finally:
        os.chdir(cwd)
    stderr = err.getvalue()
    assert "Traceback" not in stderr, (argv, stderr)
    assert status in (0, 2), (argv, status, stderr)
    after = _snapshot(root)
    changed = {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    if status == 2:
        assert stderr.count("\n") == 1 and stderr.startswith("quadsim"), (argv, stderr)
        assert not changed, (argv, stderr, changed)
    else:
        outputs = _declared(argv, root)
        stray = {c for c in changed if not any(c == o or c.startswith(o + os.sep) for o in outputs)}
        assert not stray, (argv, stray)
    for rel, data in USER_FILES.items():  # even when the command line names one as an output
        assert (root / rel).read_bytes() == data, (argv, rel)
    return status, out.getvalue(), stderr


@pytest.fixture
def example_dir():
    """A factory of fresh directories, one per example (hypothesis runs many in one test)."""
    with tempfile.TemporaryDirectory(prefix="quadsim-fuzz-") as base:
        count = iter(range(10**9))

        def make() -> Path:
            d = Path(base) / f"ex{next(count)}"
            d.mkdir()
            return d

        yield make


class _ThreadExecutor:
    """Stands in for the campaign's pool in the fuzz: the same run loop, on one thread."""

    def __init__(self, workers, address):
        self.executor = cf.ThreadPoolExecutor(1)
        self.restart = None  # a thread does not break as a worker process can: nothing to replace

    def __enter__(self):
        return self.executor, 2, "a fuzz thread"

    def __exit__(self, *exc):
        self.executor.shutdown(wait=True, cancel_futures=True)


@pytest.fixture
def in_process_campaigns(monkeypatch):
    import quadsim.cli.campaign as campaign_cli

    monkeypatch.setattr(campaign_cli, "_Executor", _ThreadExecutor)


# --------------------------------------------------------------------------- strategies

KINDS = list(faults.kinds())
NUMBER_TEXT = st.one_of(
    st.sampled_from(["0", "1", "2", "3", "4", "5", "-1", "0.5", "1.5", "1e308", "1e-300", "1e400", "nan", "inf",
                     "-inf", "", "abc", "1_0", " 2 ", "0x1", "1e-3", "-0.3", "999", "1e6", "1e3", "-1e3"]),
    st.integers(-5, 5).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)
TIME_TEXT = st.sampled_from(["0", "0.005", "1e-3", "5e-3-8e-3", "-1", "", "abc", "nan", "inf", "1e400", "0.004-",
                             "--", "0.002-0.001", "0.001-0.002-0.003", "1E-3", " 0.002 ", "0.003-0.006", "-"])


VALID_VALUES = {"rotor": st.sampled_from(["1", "2", "3", "4"]), "factor": st.sampled_from(["0.5", "1", "0", "0.25", "-0.3"]),
                "dx": st.sampled_from(["0.05", "-0.02", "0"]), "dy": st.sampled_from(["0.01", "0"]),
                "dz": st.sampled_from(["0", "-0.01"]), "ramp": st.sampled_from(["0", "0.004"])}
VALID_TIMES = st.sampled_from(["0", "0.005", "1e-3", "5e-3-8e-3", "0.002-0.006", "0.009"])


@st.composite
def valid_fault_specs(draw) -> str:
    """Well-formed specs (a kind's own keys, in-range values), so the checks past parsing run."""
    kind = draw(st.sampled_from(KINDS))
    cls = faults.base._REGISTRY[kind]
    items = [f"{k}={draw(VALID_VALUES.get(k, st.just('1')))}" for k in cls.keys
             if cls.keys[k].default is None or draw(st.booleans())]
    return kind + (":" + ",".join(items) if items else "") + "@" + draw(VALID_TIMES)


@st.composite
def hostile_fault_specs(draw) -> str:
    kind = draw(st.sampled_from(KINDS + ["explode", "", "LOE", "loe "]))
    cls = faults.base._REGISTRY.get(kind.strip())
    names = list(cls.keys) if cls is not None else []
    keys = draw(st.lists(st.sampled_from(names + ["ramp", "rotor", "bogus", ""]), max_size=4))
    items = ",".join(f"{k}={draw(NUMBER_TEXT)}" for k in keys)
    if draw(st.booleans()) and cls is not None:  # mostly well-formed keys: reach the checks past parsing
        items = ",".join(f"{k}={draw(NUMBER_TEXT)}" for k in names)
    head = kind + (":" + items if items or draw(st.booleans()) else "")
    tail = draw(st.sampled_from(["@", "@", "@", "", "@@"]))
    return head + tail + (draw(TIME_TEXT) if tail else "")


def fault_specs() -> st.SearchStrategy[str]:
    return st.one_of(valid_fault_specs(), hostile_fault_specs())


def _toml(value) -> str:
    """A TOML value (inline), for the generated documents."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def _key(k: str) -> str:
    return json.dumps(k, ensure_ascii=False)  # no surrogate-pair escapes: TOML refuses them


def toml_document(table: dict) -> str:
    return "".join(f"{_key(k)} = {_toml(v)}\n" for k, v in table.items())


TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
SCALARS = st.one_of(st.booleans(), st.integers(-3, 5), st.sampled_from([2**63, 2**64, -(2**63) - 1, 10**30]),
                    st.floats(), TEXT, st.sampled_from(["l1", "lqr", "none", "dc", "bidirectional", "x.xml"]))
ANY = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                    st.dictionaries(TEXT, inner, max_size=3)), max_leaves=6)
#: Durations: short enough to fly in a few milliseconds, or hostile.
DURATIONS = st.sampled_from([0.01, 0.02, 0.005, 1e-9, 0.0, -1.0, 1e9, 1e6, math.nan, math.inf, 20, "3", True, 2**70])
SETTINGS = {
    "controller": st.sampled_from(["l1", "lqr", "mm-l1", "mrac", "mm-mrac", "l1", "lqr", "pid", 5, ["l1"]]),
    "duration": DURATIONS,
    "climb": st.one_of(st.floats(-3, 3), st.sampled_from([math.nan, 1e308, "up"])),
    "climb_start": st.sampled_from([0.0, 2.0, 0.004, 0.0, -1.0, math.inf]),
    "climb_time": st.sampled_from([3.0, 0.01, 1e-300, 3.0, -2.0]),
    "rotor_direction": st.sampled_from(["bidirectional", "unidirectional", "bidirectional", "sideways", 3, {"a": 1}]),
    "model": st.sampled_from(["nonexistent.xml", "notes.txt", "", 5, "data"]),
    "seed": st.sampled_from([0, 7, 0, 2**63 - 1, -1, 2**63, 1.5, "0"]),
    "control_rate": st.sampled_from([1000.0, 500, 1000, 250.0, 300.0, 0.001, 0, -5, math.nan, 1e9, "fast"]),
    "sensor_noise": st.sampled_from([0.0, 0.01, 0.001, -1.0, math.inf]),
    "unmatched": st.sampled_from(["none", "dc", "none", "ac", 0]),
    "models": st.sampled_from(["", "nominal,1,2,3,4", "", "nominal,9", "bogus", 3, "1+2"]),
}
#: Plant and sensor tables with finite but extreme numbers (the hostile review's crashes: huge
#: noises, rates near zero, delays of 1e300 s, integers no float holds), a few valid ones among them.
EXTREMES = st.sampled_from([0.0, 1e-300, 1e-100, 1e-5, 0.001, 0.006, 0.5, 1.0, 5.0, 300.0, 1e3, 1e7, 1e10, 1e160,
                            1e300, 10**400, -1.0, math.nan, "x", True, [0.1, 0.1, 1e10]])
SETTINGS["sensors"] = st.builds(lambda preset, items: {"preset": preset, **items},
                                st.sampled_from(["mocap", "gnss", "ideal", "sonar"]),
                                st.dictionaries(st.sampled_from(list(SENSOR_KEYS)), EXTREMES, max_size=2))
SETTINGS["plant"] = st.dictionaries(st.sampled_from(["motor_tau", "motor_tau_up", "delay", "rotor_inertia",
                                                     "rotor_speed_constant", "density", "rotor_drag"]),
                                    EXTREMES, max_size=2)
#: Mostly the settings that fly (short and valid), for documents meant to reach the flight.
FLYING = {"duration": st.sampled_from([0.01, 0.02, 0.005]), "controller": st.sampled_from(["l1", "lqr", "mm-l1"])}


@st.composite
def fault_tables(draw):
    table = {"kind": draw(st.sampled_from(KINDS + ["nope", 3]))}
    for key in draw(st.lists(st.sampled_from(["rotor", "factor", "start", "end", "ramp", "dx", "x"]), max_size=5)):
        table[key] = draw(st.one_of(st.sampled_from([1, 2, 0.5, 0.005, 0.008, -1, "abc", "later", 10**400, True]),
                                    st.floats()))
    return table


@st.composite
def scenario_documents(draw) -> dict:
    doc = {k: draw(v) for k, v in FLYING.items()} if draw(st.booleans()) else {}
    for key in draw(st.lists(st.sampled_from(list(SETTINGS)), unique=True, max_size=4)):
        doc[key] = draw(SETTINGS[key])
    choice = draw(st.integers(0, 4))
    if choice == 1:
        doc["faults"] = draw(st.lists(fault_specs(), max_size=2))
    elif choice == 2:
        doc["faults"] = draw(st.one_of(fault_specs(), ANY))
    elif choice == 3:
        doc["fault"] = draw(st.one_of(st.lists(fault_tables(), max_size=2), fault_tables(), ANY))
    if draw(st.integers(0, 5)) == 0:
        doc[draw(st.sampled_from(["speed", "plugins", ""]))] = draw(ANY)
    return doc


GOOD_TEMPLATES = st.sampled_from(["none", "loe:rotor={rotor},factor=0.5@0.005", "invert:rotor={rotor},factor={f}@{t}",
                                  "mass:factor={f}@0.005", "com:dx=0.01@{t}"])
BAD_TEMPLATES = st.sampled_from(["loe:rotor={rotor}@0.005", "{oops", "loe:rotor={missing}@1", "com:dx={f}@{t}",
                                 "invert:rotor={rotor},factor={f}@{t}-{t}"])
GOOD_AXES = {"rotor": st.lists(st.sampled_from([1, 2, 3, 4]), min_size=1, max_size=2, unique=True),
             "f": st.lists(st.sampled_from([0.5, 1.0, 1.5]), min_size=1, max_size=2, unique=True),
             "t": st.lists(st.sampled_from([0.0, 0.002, 0.005]), min_size=1, max_size=2, unique=True)}
AXIS_VALUES = st.lists(st.one_of(st.sampled_from([1, 2, 5, 0.5, 1.0, 0.002, 1e308, -1, 10**400, "a"]),
                                 st.floats()), max_size=3)


@st.composite
def campaign_specs(draw) -> dict:
    """Half of them valid (small grids of very short flights), half hostile somewhere."""
    hostile = draw(st.booleans())
    spec: dict = {"controllers": draw(st.lists(st.sampled_from(["lqr", "l1"]), min_size=1, max_size=2, unique=True)),
                  "faults": draw(st.lists(GOOD_TEMPLATES, min_size=1, max_size=2, unique=True)),
                  "duration": draw(st.sampled_from([0.01, 0.02, [0.01, 0.005]])),
                  "axes": {name: draw(values) for name, values in GOOD_AXES.items()}}
    used = {a for t in spec["faults"] for a in GOOD_AXES if "{" + a + "}" in t}
    spec["axes"] = {a: v for a, v in spec["axes"].items() if a in used}
    if not spec["axes"]:
        del spec["axes"]
    if draw(st.booleans()):
        spec["seed"] = draw(st.sampled_from([0, [0, 1], 2**63 - 1]))
    if not hostile:
        return spec
    part = draw(st.sampled_from(["controllers", "faults", "duration", "axes", "setting", "sample", "wind", "bogus"]))
    if part == "controllers":
        spec["controllers"] = draw(st.one_of(st.sampled_from([[], 5, ["lqr", "lqr"], ["pid"], "lqr"]), ANY))
    elif part == "faults":
        spec["faults"] = draw(st.one_of(st.lists(st.one_of(GOOD_TEMPLATES, BAD_TEMPLATES), min_size=1, max_size=2),
                                        BAD_TEMPLATES, ANY))
    elif part == "duration":
        spec["duration"] = draw(st.one_of(DURATIONS, st.lists(DURATIONS, min_size=1, max_size=2)))
    elif part == "axes":
        spec["axes"] = {**spec.get("axes", {}), draw(st.sampled_from(["rotor", "f", "t", "seed", "wind", "unused"])):
                                                  draw(AXIS_VALUES)} if draw(st.booleans()) else draw(ANY)
    elif part == "setting":
        key = draw(st.sampled_from(["seed", "rotor_direction", "control_rate", "climb", "model", "sensors", "plant"]))
        spec[key] = draw(st.one_of(SETTINGS[key], st.lists(SETTINGS[key], max_size=2)))
    elif part == "sample":
        spec["sample"] = draw(st.one_of(st.fixed_dictionaries({"size": st.integers(-1, 3)}), ANY))
    elif part == "wind":
        spec["wind"] = draw(st.one_of(st.fixed_dictionaries({"velocity": st.sampled_from(
            [[1.0, 0.0, 0.0], [1.0, 2.0], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [10**400, 0, 0], [1e6, 0, 0]]),
            "density": st.sampled_from([1.204, 1e300, 0.0, 101.0])}), ANY))
    else:
        spec["bogus"] = draw(ANY)
    return spec


# --------------------------------------------------------------------------- the fuzz tests


@fuzz(400)
@given(spec=fault_specs())
def test_fuzz_fault_spec_parses_or_is_one_spec_error(spec):
    """Parsing alone (cheap, so many examples): a Fault whose spec() parses back to itself, or
    a one-line SpecError."""
    try:
        fault = faults.parse_fault(spec)
    except SpecError as exc:
        assert "\n" not in str(exc)
        return
    again = faults.parse_fault(fault.spec())
    assert (again.spec(), again.start, again.end, again.values) == (fault.spec(), fault.start, fault.end,
                                                                    fault.values)


@fuzz(40)
@given(specs=st.lists(fault_specs(), min_size=1, max_size=2), controller=st.sampled_from(["lqr", "l1", "mm-l1"]))
def test_fuzz_fault_specs_fly_or_exit_2(example_dir, specs, controller):
    argv = ["run", "--controller", controller, "--duration", "0.01", "--json"]
    for s in specs:
        argv += ["--fault", s]
    status, out, _ = check_cli(argv, example_dir())
    if status == 0:
        assert json.loads(out)["faults"] == specs


@fuzz(60)
@given(doc=scenario_documents(), garbage=st.one_of(st.none(), st.binary(min_size=1, max_size=20)))
def test_fuzz_scenario_documents(example_dir, doc, garbage):
    root = example_dir()
    data = toml_document(doc).encode()
    if garbage is not None:  # not TOML, or not UTF-8
        data = data[: len(data) // 2] + garbage
    (root / "scenario.toml").write_bytes(data)
    check_cli(["run", "scenario.toml", "--json"], root)


@fuzz(60)
@given(sensors=SETTINGS["sensors"], plant=SETTINGS["plant"], controller=st.sampled_from(["lqr", "l1", "mm-l1"]))
def test_fuzz_plant_and_sensor_tables(example_dir, sensors, plant, controller):
    """Extreme numbers in the [sensors] and [plant] tables: a flight (a diverged one is a result)
    or one line and exit 2, never a traceback, a hang or an allocation beyond memory."""
    root = example_dir()
    doc = {"controller": controller, "duration": 0.01, "sensors": sensors}
    if plant:
        doc["plant"] = plant
    (root / "s.toml").write_text(toml_document(doc))
    check_cli(["run", "s.toml"], root)


@fuzz(40)
@given(spec=campaign_specs(), heatmap_axes=st.sampled_from([None, None, "rotor,f", "rotor,nosuchaxis", "f,f", "x"]))
def test_fuzz_campaign_specs(example_dir, in_process_campaigns, spec, heatmap_axes):
    root = example_dir()
    (root / "spec.toml").write_text(toml_document(spec))
    argv = ["campaign", "spec.toml", "--out", "results.sqlite", "--workers", "1"]
    if heatmap_axes is not None:
        argv += ["--heatmap", "map.png", "--heatmap-axes", heatmap_axes]
    status, _, _ = check_cli(argv, root)
    if status == 0:  # the summary of what was flown reads back the same database
        check_cli(["campaign", "--summary", "results.sqlite", "--export", "rows.csv"], root)


RUN_FLAGS = {
    "--controller": st.sampled_from(["l1", "lqr", "mm-l1", "mrac", "mm-mrac", "l1", "pid", ""]),
    "--fault": fault_specs(),
    "--duration": st.sampled_from(["0.01", "0.02", "0.01", "1e-9", "0", "-1", "nan", "1e9", "1e6", "abc", "inf"]),
    "--control-rate": st.sampled_from(["1000", "500", "1000", "250", "300", "0.001", "0", "inf", "x"]),
    "--seed": st.sampled_from(["0", "3", "-1", str(2**63), "1.5"]),
    "--rotor-direction": st.sampled_from(["bidirectional", "unidirectional", "sideways"]),
    "--model": st.sampled_from(["nonexistent.xml", "", "notes.txt", "data", "/proc"]),
    "--plot": st.sampled_from(["out.png", "dir.png", "/proc/x.png", "notes.txt", "data", "new/x.png", "out.png"]),
    "--save": st.sampled_from(["out.rrd", "dir.png", "/proc/x.rrd", "notes.txt", "new/x.rrd", "out.rrd"]),
    "--export": st.sampled_from(["out.csv", "data/table.csv", "notes.txt", "dir.png", "/proc/x.csv"]),
    "--sensor-noise": st.sampled_from(["0", "0.01", "-1", "nan"]),
    "--climb": st.sampled_from(["1", "-2", "inf", "1e308"]),
    # Issue 21's bounds: finite extremes that once reached arithmetic, or were accepted silently.
    "--climb-time": st.sampled_from(["3", "1e-300", "1e308", "0.5"]),
    "--climb-start": st.sampled_from(["2", "1e308", "0"]),
    "--timestep": st.sampled_from(["0.001", "0.002", "1e-308", "1e308", "1e-7", "0", "nan"]),
    "--live-rate": st.sampled_from(["30", "nan", "inf", "0", "1e-308"]),
    "--motor-tau": st.sampled_from(["0.05", "1e308", "-1", "nan"]),
    "--delay": st.sampled_from(["0.001", "1e-308", "1e300", "0"]),
    "--unmatched": st.sampled_from(["none", "dc", "ac"]),
    "--models": st.sampled_from(["nominal,1,2", "nominal,9", "", "t1"]),
    "--json": st.just(None),
    "--bogus": st.just(None),
}
OTHER_COMMANDS = {
    "compare": {"--duration": st.sampled_from(["0.01", "1e9", "0", "nan", "-1", "1e-9", "1e6", "1e308"]),
                "--timestep": st.sampled_from(["0.001", "1e-7", "1e308", "1e-308"]),
                "--seed": st.sampled_from(["0", "-1", str(2**64), "-5"]),
                "--plot": st.sampled_from(["c.png", "dir.png", "/proc/c.png", "c.txt"]),
                "--model": st.sampled_from(["nonexistent.xml", "notes.txt"]), "--json": st.just(None)},
    "design-check": {"--control-rate": st.sampled_from(["1000", "0", "nan", "-1", "300", "abc", "inf", "1e9"]),
                     "--model": st.sampled_from(["nonexistent.xml", "notes.txt", "data"]), "--json": st.just(None)},
    "replay": {"": st.sampled_from(["nonexistent.rrd", "notes.txt", "data", "/proc/x.rrd", "old.sqlite"])},
    # Only ever refused: a valid `paper` flies for minutes. Each has an --out it must refuse.
    "paper": {"--out": st.sampled_from([".", "data", "notes.txt", "/proc/paper", "dir.png"]),
              "--workers": st.sampled_from(["2", "0", "-1", "x", "100000"])},
    "campaign": {"": st.sampled_from(["notes.txt", "nonexistent.toml", "data"]),
                 "--out": st.sampled_from(["r.sqlite", "old.sqlite", "notes.txt", "data", "/proc/r.sqlite"]),
                 "--summary": st.sampled_from(["old.sqlite", "notes.txt", "nonexistent.sqlite", "data"]),
                 "--export": st.sampled_from(["rows.csv", "data/table.csv"]),
                 "--workers": st.sampled_from(["0", "-3", "x", "100000"]),
                 "--heatmap-axes": st.sampled_from(["a", "a,b,c", ","])},
    "nosuchcommand": {},
}


@st.composite
def command_lines(draw) -> list[str]:
    command = draw(st.sampled_from(["run", "run", *OTHER_COMMANDS]))
    flags = RUN_FLAGS if command == "run" else OTHER_COMMANDS[command]
    argv = [command]
    chosen = draw(st.lists(st.sampled_from(sorted(flags)), unique=True, max_size=4)) if flags else []
    if command == "paper":
        chosen = sorted(set(chosen) | {"--out"})
    for flag in chosen:
        value = draw(flags[flag])
        argv += ([flag] if flag else []) + ([value] if value is not None else [])
    if command == "run" and "--duration" not in chosen:
        argv += ["--duration", "0.01"]
    if command == "compare" and "--duration" not in chosen:
        argv += ["--duration", "0.01"]
    return argv


@fuzz(80)
@given(argv=command_lines())
def test_fuzz_command_lines(example_dir, in_process_campaigns, argv):
    check_cli(argv, example_dir())


# --------------------------------------------------------------------------- regressions

TINY = 'controllers = ["lqr"]\nfaults = ["none"]\nduration = 0.01\n'

#: Inputs that failed the property, kept as explicit cases: name -> (files to write, command
#: lines run in order). The first was found by this fuzz (a read-only --summary left SQLite's
#: -wal/-shm files beside a database it did not write), the last four while widening the
#: strategies; the others are issue 12's findings.
REGRESSIONS: dict[str, tuple[dict[str, str], list[list[str]]]] = {
    "summary leaves no -wal/-shm beside the database": (
        {"spec.toml": TINY},
        [["campaign", "spec.toml", "--out", "results.sqlite", "--workers", "1"],
         ["campaign", "--summary", "results.sqlite", "--export", "rows.csv"]]),
    "campaign seed >= 2^63": ({"spec.toml": TINY + "seed = 9223372036854775808\n"},
                              [["campaign", "spec.toml", "--out", "results.sqlite"]]),
    "paper --out . with a user's files": ({}, [["paper", "--out", "."]]),
    "scenario faults = 5": ({"s.toml": "faults = 5\n"}, [["run", "s.toml"]]),
    "scenario [[fault]] start = 'abc'": (
        {"s.toml": '[[fault]]\nkind = "loe"\nrotor = 1\nfactor = 0.5\nstart = "abc"\n'}, [["run", "s.toml"]]),
    "fault at 1e-3": ({}, [["run", "--fault", "loe:rotor=1,factor=0.5@1e-3", "--duration", "0.01"]]),
    "0-step flight": ({}, [["run", "--duration", "1e-9"], ["run", "--control-rate", "0.001"]]),
    "results beyond memory": ({}, [["run", "--duration", "1e9"], ["compare", "--duration", "1e9"]]),
    "heatmap axis that does not exist": (
        {"spec.toml": TINY},
        [["campaign", "spec.toml", "--out", "results.sqlite", "--heatmap", "m.png", "--heatmap-axes", "rotor,x"]]),
    "plot into a directory": ({}, [["run", "--duration", "0.01", "--plot", "dir.png"]]),
    # Found while widening the command-line fuzz (ValueError, ZeroDivisionError, 10^6 workers).
    "compare --seed -1": ({}, [["compare", "--seed", "-1", "--duration", "0.01"]]),
    "design-check --control-rate 0": ({}, [["design-check", "--control-rate", "0"]]),
    "two faults whose factors multiply to inf": (
        {}, [["run", "--duration", "0.01", "--fault", "invert:rotor=1,factor=1e308@0", "--fault",
              "kf:rotor=1,factor=1e308@0"]]),
    "campaign --workers 1000000": ({"spec.toml": TINY},
                                   [["campaign", "spec.toml", "--out", "r.sqlite", "--workers", "1000000"]]),
}


@pytest.mark.parametrize("name", list(REGRESSIONS))
def test_fuzz_regressions(example_dir, in_process_campaigns, name):
    files, commands = REGRESSIONS[name]
    root = example_dir()
    for rel, text in files.items():
        (root / rel).write_text(text)
    for argv in commands:
        check_cli(argv, root)


# --------------------------------------------------------------------------- hostile numbers

HUGE = "1" + "0" * 320  # a TOML integer no float can hold
MOCAP = '[sensors]\npreset = "mocap"\n'
CAMPAIGN = 'controllers = ["lqr"]\nfaults = ["none"]\nduration = 0.01\n'

#: Finite but extreme values a hostile review found to crash (exit 1 with a traceback), hang or
#: run out of memory: name -> (files, command line, what the one line must say). Each must now
#: be exit 2, one line naming the setting, and nothing written (check_cli), before any work.
HOSTILE_NUMBERS: dict[str, tuple[dict[str, str], list[str], str]] = {
    "position_noise 1e10 (LinAlgError)": ({"s.toml": MOCAP + "position_noise = 1e10\n"}, ["run", "s.toml"],
                                          "position_noise must be <= 1000 m"),
    "position_noise 1e160 (OverflowError)": ({"s.toml": MOCAP + "position_noise = 1e160\n"}, ["run", "s.toml"],
                                             "position_noise must be <= 1000 m"),
    "acceleration_noise 1e300 (OverflowError)": ({"s.toml": MOCAP + "acceleration_noise = 1e300\n"},
                                                 ["run", "s.toml"], "acceleration_noise must be <= 100"),
    "baro_rate 1e-300 (ValueError)": ({"s.toml": '[sensors]\npreset = "gnss"\nbaro_rate = 1e-300\n'},
                                      ["run", "s.toml"], "baro_rate must be >= 0.01 Hz"),
    "position_rate 1e-300 (ValueError)": ({"s.toml": MOCAP + "position_rate = 1e-300\n"}, ["run", "s.toml"],
                                          "position_rate must be >= 0.01 Hz"),
    "position_latency 1e300 (ValueError)": ({"s.toml": MOCAP + "position_latency = 1e300\n"}, ["run", "s.toml"],
                                            "position_latency must be <= 10 s"),
    "[plant] delay 1e300 (ValueError)": ({"s.toml": "[plant]\ndelay = 1e300\n"}, ["run", "s.toml"],
                                         "delay must be <= 10 s"),
    "--delay 1e300 (ValueError)": ({}, ["run", "--delay", "1e300"], "delay must be <= 10 s"),
    "--delay 1e7 (out of memory)": ({}, ["run", "--delay", "1e7"], "delay must be <= 10 s"),
    "[plant] density of 321 digits (OverflowError)": (
        {"s.toml": f"[plant]\ndensity = {HUGE}\n"}, ["run", "s.toml"],
        "plant setting density must be a finite number, got an integer beyond a float's range"),
    "[plant] motor_tau of 321 digits (OverflowError)": (
        {"s.toml": f"[plant]\nmotor_tau = {HUGE}\n"}, ["run", "s.toml"], "plant setting motor_tau must be a finite"),
    "[sensors] heading_gain of 321 digits (OverflowError)": (
        {"s.toml": MOCAP + f"heading_gain = {HUGE}\n"}, ["run", "s.toml"], "sensor setting heading_gain must be a"),
    "switching warmup of 321 digits (OverflowError)": (
        {"s.toml": f'[controller]\nname = "mm-l1"\nswitching = {{warmup = {HUGE}}}\n'}, ["run", "s.toml"],
        "option switching.warmup must be a finite number"),
    "controller gamma of 321 digits (OverflowError)": (
        {"s.toml": f'[controller]\nname = "l1"\ngamma = {HUGE}\n'}, ["run", "s.toml"],
        "option gamma must be a finite number"),
    "gust speed 1e-300 (OverflowError)": ({}, ["run", "--fault", "gust:intensity=15.4,speed=1e-300@0"],
                                          "speed=1e-300 is not a convection speed in [1, 100] m/s"),
    "gust speed 1e-100 (no turbulence, a raw scipy warning)": (
        {}, ["run", "--fault", "gust:intensity=15.4,speed=1e-100@0"], "speed=1e-100"),
    "compare --air --density 1e300 (ZeroDivisionError)": ({}, ["compare", "--air", "--density", "1e300"],
                                                          "--density must be <= 100 kg/m^3"),
    "compare --air --rotor-drag 1e6 (minutes without end)": ({}, ["compare", "--air", "--rotor-drag", "1e6"],
                                                             "--rotor-drag must be <= 100 N per m/s"),
    "campaign [wind] velocity 1e6 (raw MuJoCo warning)": (
        {"c.toml": CAMPAIGN + "[wind]\nvelocity = [1e6, 0, 0]\n"}, ["campaign", "c.toml", "--out", "r.sqlite"],
        "within +-100 m/s per axis"),
    "campaign [wind] density 1e300": ({"c.toml": CAMPAIGN + "[wind]\ndensity = 1e300\n"},
                                      ["campaign", "c.toml", "--out", "r.sqlite"], "density must be in (0, 100]"),
    "campaign [plant] density 1e300": ({"c.toml": CAMPAIGN + "[plant]\ndensity = 1e300\n"},
                                       ["campaign", "c.toml", "--out", "r.sqlite"], "density must be <= 100"),
    "campaign sensor rate not dividing the control rate (error rows)": (
        {"c.toml": CAMPAIGN + 'sensors = "mocap"\nsensor_params = {position_rate = 300}\n'},
        ["campaign", "c.toml", "--out", "r.sqlite"], "does not divide the control rate 1000 Hz"),
}


@pytest.mark.parametrize("name", list(HOSTILE_NUMBERS))
def test_hostile_numbers_are_one_line_and_exit_2_with_nothing_written(example_dir, in_process_campaigns, name):
    files, argv, needle = HOSTILE_NUMBERS[name]
    root = example_dir()
    for rel, text in files.items():
        (root / rel).write_text(text)
    status, _, err = check_cli(argv, root)  # exit 2 means one line and no file changed
    assert status == 2 and needle in err, (argv, err)
    assert not (root / "r.sqlite").exists()

