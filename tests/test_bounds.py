"""Bounds before arithmetic, and what was accepted silently (issue 21, items 3 and 8).

Every number that sizes work or divides has a physical range; an input beyond it is exit 2,
one line naming the setting (and the way forward), nothing written, before any work. Each case
runs the in-process ``quadsim.cli.app.main`` in a fresh directory holding a user's files
(``check_cli`` of the fuzz suite asserts the one line and that nothing changed).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_fuzz import check_cli, example_dir, in_process_campaigns  # noqa: E402,F401  (fixtures)

from quadsim.errors import ConfigError, ModelError, SpecError  # noqa: E402

XPRO = Path(__file__).resolve().parent.parent / "assets" / "draganfly_xpro" / "xpro.xml"
CAMPAIGN = 'controllers = ["lqr"]\nfaults = ["none"]\nduration = 0.01\n'
DEEP = "x = " + "[" * 100000 + "]" * 100000 + "\n"


def model_text(timestep: str = "0.001", numeric: str = "") -> str:
    text = XPRO.read_text().replace('timestep="0.001"', f'timestep="{timestep}"')
    return text.replace("<custom>", "<custom>" + numeric, 1)


def numeric(name: str, value: str) -> str:
    return f'<numeric name="{name}" data="{value}"/>'


#: name -> (files, command line, what the one line must say). Each is exit 2 before any work.
REFUSED: dict[str, tuple[dict[str, str], list[str], str]] = {
    "run --duration 1e308 (OverflowError)": ({}, ["run", "--duration", "1e308"], "duration must be <= 86400 s"),
    "run --climb 1e308 (overflow in the design)": ({}, ["run", "--climb", "1e308"], "|climb| must be <= 10000 m"),
    "run --climb-time 1e-300": ({}, ["run", "--climb-time", "1e-300"], "climb_time must be >= 0.001 s"),
    "run --control-rate 1e-308 (OverflowError)": ({}, ["run", "--control-rate", "1e-308"],
                                                  "control_rate must be >= 0.001 Hz"),
    "run --timestep 1e-308": ({}, ["run", "--timestep", "1e-308"], "timestep must be >= 1e-06 s"),
    "run --timestep 1e308 (LinAlgError)": ({}, ["run", "--timestep", "1e308"], "timestep must be <= 0.1 s"),
    "run --timestep 1e-7 (10^7 steps a second)": ({}, ["run", "--timestep", "1e-7"], "timestep must be >= 1e-06 s"),
    "run: more than 10^8 physics steps": ({}, ["run", "--timestep", "1e-6", "--duration", "1000"],
                                          "1e+09 physics steps, more than 1e+08"),
    "scenario duration 1e308": ({"s.toml": "duration = 1e308\n"}, ["run", "s.toml"], "duration must be <= 86400"),
    "compare --duration 1e308 (OverflowError)": ({}, ["compare", "--duration", "1e308"],
                                                 "--duration must be <= 86400 s"),
    "compare --timestep 1e-7": ({}, ["compare", "--timestep", "1e-7"], "--timestep must be in [1e-06, 0.1] s"),
    "compare --plant light (flew RK4 as if it were the light plant)": ({}, ["compare", "--plant", "light"],
                                                                       "--light compares the light plant"),
    "bench --steps 10**130": ({}, ["bench", "--steps", str(10**130)], "--steps <= 1e+06"),
    "bench --steps 1000001 (was shown as 1e+06, the bound itself)": ({}, ["bench", "--steps", "1000001"],
                                                                     "got --steps 1000001 --rounds 5"),
    "vehicle with timestep 0 (ZeroDivisionError)": ({"m.xml": model_text("0")}, ["vehicle", "m.xml"],
                                                    "physics timestep 0 s is not a positive number"),
    "vehicle with timestep -1": ({"m.xml": model_text("-1")}, ["vehicle", "m.xml"],
                                 "physics timestep -1 s is not a positive number"),
    "vehicle with a negative motor_tau": ({"m.xml": model_text(numeric=numeric("motor_tau", "-1"))},
                                          ["vehicle", "m.xml"], "motor_tau must be a finite number >= 0"),
    "vehicle with a huge motor_tau": ({"m.xml": model_text(numeric=numeric("motor_tau", "1e300"))},
                                      ["vehicle", "m.xml"], "motor_tau must be <= 10 s"),
    "run on a model with a 10 s timestep": ({"m.xml": model_text("10")}, ["run", "--model", "m.xml"],
                                            "the model file's physics timestep 10 s is outside"),
    "scenario nested beyond the TOML parser's recursion": ({"s.toml": DEEP}, ["run", "s.toml"],
                                                           "nests arrays or tables too deeply"),
    "campaign spec nested beyond the TOML parser's recursion": (
        {"c.toml": DEEP}, ["campaign", "c.toml", "--out", "r.sqlite"], "nests arrays or tables too deeply"),
    "plugin path with a NUL (command line)": ({}, ["run", "--plugin", "a\0b.py"], "contains a NUL character"),
    "plugin path with a NUL (scenario)": ({"s.toml": 'plugins = ["a\\u0000b.py"]\n'}, ["run", "s.toml"],
                                          "contains a NUL character"),
    "model path with a NUL (scenario)": ({"s.toml": 'model = "a\\u0000b.xml"\n'}, ["run", "s.toml"],
                                         "contains a NUL character"),
    "--live-rate nan": ({}, ["run", "--duration", "0.01", "--live-rate", "nan"], "--live-rate must be a finite"),
    "--live-rate inf": ({}, ["run", "--duration", "0.01", "--live-rate", "inf"], "--live-rate must be a finite"),
    "--motor-tau 1e308": ({}, ["run", "--duration", "0.01", "--motor-tau", "1e308"], "motor_tau must be <= 10 s"),
    "[plant] rotor_inertia 1e308": ({"s.toml": "[plant]\nrotor_inertia = 1e308\nrotor_speed_constant = 22\n"},
                                    ["run", "s.toml"], "rotor_inertia must be <= 1 kg m^2"),
    "--delay 1e-308 (rounds to no delay)": ({}, ["run", "--duration", "0.01", "--delay", "1e-308"],
                                            "would round to no delay"),
    "mass:factor=1e-300 (flew, then 'no mass')": ({}, ["run", "--fault", "mass:factor=1e-300@0.5"],
                                                  "factor=1e-300 is not a factor in [0.001, 1e+06]"),
    "campaign --executor ''": ({"c.toml": CAMPAIGN}, ["campaign", "c.toml", "--out", "r.sqlite", "--executor", ""],
                               "--executor must be a Dask scheduler address"),
    "campaign grid of 1.6e7 rows": (
        {"c.toml": CAMPAIGN.replace('faults = ["none"]', 'faults = ["loe:rotor=1,factor={f}@0"]')
         + "seed = [" + ", ".join(map(str, range(4000))) + "]\n[axes]\nf = ["
         + ", ".join(str(i / 4000) for i in range(4000)) + "]\n"},
        ["campaign", "c.toml", "--out", "r.sqlite"], "the grid has 1.6e+07 rows, more than 1e+06"),
    "campaign [sample] of more than 10^6 rows": ({"c.toml": CAMPAIGN + "[sample]\nsize = 2000000\n"},
                                                ["campaign", "c.toml", "--out", "r.sqlite"],
                                                "[sample] size must be <= 1e+06"),
    "campaign --batch 0": ({"c.toml": CAMPAIGN}, ["campaign", "c.toml", "--out", "r.sqlite", "--batch", "0"],
                           "--batch must be a whole number of flights in [1, 4096]"),
    "campaign --batch 10**9": ({"c.toml": CAMPAIGN}, ["campaign", "c.toml", "--out", "r.sqlite", "--batch", str(10**9)],
                               "--batch must be a whole number of flights in [1, 4096]"),
}


@pytest.mark.parametrize("name", list(REFUSED))
def test_refused_with_one_line_exit_2_and_nothing_written(example_dir, in_process_campaigns, name):
    files, argv, needle = REFUSED[name]
    root = example_dir()
    for rel, text in files.items():
        (root / rel).write_text(text)
    status, out, err = check_cli(argv, root)  # exit 2: one line, no file changed
    assert status == 2 and needle in err, (argv, err)
    assert out == ""
    assert not (root / "r.sqlite").exists()


def test_nan_timestep_model_is_refused(example_dir):
    root = example_dir()
    (root / "m.xml").write_text(model_text("nan"))
    status, _, err = check_cli(["vehicle", "m.xml"], root)
    assert status == 2 and "physics timestep nan s is not a positive number" in err


@pytest.mark.parametrize("timestep,needle", [("1e-9", "below 1e-06 s"), ("10", "above 0.1 s")])
def test_vehicle_warns_about_a_timestep_flights_refuse(example_dir, timestep, needle):
    root = example_dir()
    (root / "m.xml").write_text(model_text(timestep))
    status, out, err = check_cli(["vehicle", "m.xml"], root)
    assert status == 0 and "warning: physics timestep" in err and needle in err
    assert f"timestep {timestep if timestep != '1e-9' else '1e-09'} s" in out


def test_vehicle_warns_about_an_unknown_custom_numeric(example_dir):
    root = example_dir()
    (root / "m.xml").write_text(model_text(numeric=numeric("motor_taux", "0.05")))
    status, _, err = check_cli(["vehicle", "m.xml"], root)
    assert status == 0 and "<custom> numeric 'motor_taux' is not a quadsim plant setting" in err


def test_a_fault_after_the_end_of_the_flight_is_warned_about(example_dir):
    for onset in ("1e308", "0.02"):
        status, _, err = check_cli(["run", "--duration", "0.01", "--fault", f"loe:rotor=1,factor=0.5@{onset}"],
                                   example_dir())
        assert status == 0 and "it never acts" in err, err
    status, _, err = check_cli(["run", "--duration", "0.01", "--fault", "loe:rotor=1,factor=0.5@0.005"],
                               example_dir())
    assert status == 0 and "never acts" not in err


def test_realistic_preset_supplies_the_speed_constant_for_a_rotor_inertia(example_dir):
    root = example_dir()
    (root / "s.toml").write_text('[plant]\npreset = "realistic"\nrotor_inertia = 1e-3\n')
    status, _, err = check_cli(["run", "s.toml", "--duration", "0.01"], root)
    assert status == 0, err
    (root / "t.toml").write_text("[plant]\nrotor_inertia = 1e-3\n")  # no preset, no file value: refused
    status, _, err = check_cli(["run", "t.toml", "--duration", "0.01"], root)
    assert status == 2 and "needs rotor_speed_constant > 0" in err


def test_a_scenario_model_path_is_relative_to_the_file(example_dir, monkeypatch):
    root = example_dir()
    (root / "sub").mkdir()
    (root / "sub" / "m.xml").write_text(model_text("0.002"))
    (root / "sub" / "s.toml").write_text('model = "m.xml"\nduration = 0.01\ncontroller = "lqr"\n')
    status, out, err = check_cli(["run", "sub/s.toml", "--json"], root)  # run from root, not sub/
    assert status == 0, err
    from quadsim.scenario import load_scenario

    monkeypatch.chdir(root)
    assert load_scenario("sub/s.toml").model == str((root / "sub" / "m.xml").resolve())
    sc = load_scenario("sub/s.toml", {"model": "elsewhere.xml"})  # a flag stays relative to the cwd
    assert sc.model == "elsewhere.xml"


def test_a_nonzero_delay_that_rounds_to_zero_steps_is_refused_at_any_timestep():
    from quadsim.plant.settings import PlantSettings

    with pytest.raises(ConfigError, match="round to no delay"):
        PlantSettings(delay=4e-4).delay_steps(1e-3)
    assert PlantSettings(delay=0.0).delay_steps(1e-3) == 0
    assert PlantSettings(delay=2e-3).delay_steps(1e-3) == 2


def test_plugin_names_must_be_words():
    from quadsim import controllers
    from quadsim.faults.base import Fault, register

    for name in ("", "a b", "x:y", 5):
        with pytest.raises(ValueError, match="must be a non-empty word"):
            controllers.register(name)(lambda design: None)
        with pytest.raises(ValueError, match="must be a non-empty word"):
            register(type("Bad", (Fault,), {"kind": name, "example": f"{name}@1"}))
    assert "" not in controllers.registered()


def test_a_plugin_registering_an_empty_name_is_one_line(example_dir):
    root = example_dir()
    (root / "p.py").write_text("import controllers\n\n@controllers.register('')\ndef make(design):\n    pass\n")
    status, _, err = check_cli(["run", "--plugin", "p.py", "--duration", "0.01"], root)
    assert status == 2 and "p.py" in err and "must be a non-empty word" in err


def test_replay_refuses_another_programs_recording(example_dir):
    import numpy as np
    import rerun as rr

    root = example_dir()
    rec = rr.RecordingStream("someone-else")
    rec.save(root / "other.rrd")
    rec.log("points", rr.Points3D(np.zeros((3, 3))))
    rec.flush()
    del rec
    status, _, err = check_cli(["replay", "other.rrd", "--summary"], root)
    assert status == 2 and "not a quadsim recording" in err


def test_a_sample_of_a_huge_grid_is_drawn_by_index_without_building_it():
    import tracemalloc

    from quadsim.campaign.spec import CampaignSpec

    data = {"controllers": ["lqr", "l1"], "faults": ["loe:rotor={r},factor={f}@0.005"], "duration": 0.01,
            "seed": list(range(1000)), "axes": {"r": [1, 2, 3, 4], "f": [i / 2000 for i in range(2000)]},
            "sample": {"size": 50, "seed": 7}}
    tracemalloc.start()
    spec = CampaignSpec.from_dict(data, check_designs=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert spec.grid_size == 2 * 4 * 2000 * 1000  # 1.6e7 rows, counted
    assert len(spec.configurations) == 50
    assert peak < 50 * 2**20  # the grid (1.6e7 configurations) would be gigabytes
    again = CampaignSpec.from_dict(data, check_designs=False)
    assert [c.key for c in again.configurations] == [c.key for c in spec.configurations]


def test_a_row_drawn_by_index_is_the_row_the_full_grid_holds():
    import quadsim.campaign.spec as spec_module
    from quadsim.campaign.spec import CampaignSpec

    data = {"controllers": ["lqr", "l1"], "faults": ["loe:rotor={r},factor={f}@0.005", "none"],
            "duration": 0.01, "seed": [0, 1, 2], "axes": {"r": [1, 2], "f": [0.1, 0.2, 0.3]}}
    full = CampaignSpec.from_dict(data, check_designs=False)
    by_key = {c.key: c for c in full.configurations}
    old = spec_module.MAX_GRID
    spec_module.MAX_GRID = 5  # force the by-index path on a small grid
    try:
        sampled = CampaignSpec.from_dict({**data, "sample": {"size": 5, "seed": 1}}, check_designs=False)
    finally:
        spec_module.MAX_GRID = old
    assert len(sampled.configurations) == 5
    for c in sampled.configurations:
        assert by_key[c.key].axes == c.axes and by_key[c.key].config == c.config


@pytest.mark.parametrize("kwargs,needle", [
    ({"control_timestep": 1e308}, "control_timestep must be"),
    ({"climb": 10**400}, "climb must be a finite number"),
    ({"climb": 1e308}, "climb must be a finite number within"),
    ({"time_limit": 1e308}, "time_limit must be <= 86400 s"),
    ({"initial_offset": 1e308}, "initial_offset must be"),
    ({"model": 5}, "model must be the path of an MJCF file"),
])
def test_rl_constructor_arguments_are_config_errors(kwargs, needle):
    from quadsim.rl.env import make_env

    with pytest.raises(ConfigError) as info:
        make_env(**kwargs)
    assert needle in str(info.value)


def test_scenario_bounds_are_config_errors_before_any_model_is_loaded():
    from quadsim.scenario import MAX_PHYSICS_STEPS, Scenario, check_physics_steps

    for key, value in (("duration", 1e308), ("climb", -1e308), ("climb_start", 1e308), ("control_rate", 1e308),
                       ("timestep", 1e-308)):
        with pytest.raises(ConfigError, match=key):
            Scenario(**{key: value})
    assert Scenario(duration=86400.0, climb=-1e4).duration == 86400.0
    assert check_physics_steps(30.0, 1e-3) == 30000
    with pytest.raises(ConfigError, match="larger --timestep or a shorter --duration"):
        check_physics_steps(MAX_PHYSICS_STEPS * 1e-3 * 1.01, 1e-3)
    assert math.isfinite(MAX_PHYSICS_STEPS)


def test_deep_toml_is_a_spec_error(tmp_path):
    from quadsim.scenario import read_toml

    (tmp_path / "d.toml").write_text("x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n")
    with pytest.raises(SpecError, match="too deeply"):
        read_toml(tmp_path / "d.toml", "scenario")


def test_model_path_with_nul_is_a_model_error():
    from quadsim.vehicle.model import load_vehicle

    with pytest.raises(ModelError, match="NUL"):
        load_vehicle("a\0b.xml")
