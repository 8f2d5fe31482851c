"""The command-line contract: one-line errors with exit 2, --json keys, flags = scenario TOML."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest

from quadsim.cli.app import main

CONTRACT_KEYS = {"controller", "faults", "duration", "rotor_direction", "diverged", "diverged_at",
                 "max_position_error_after_fault", "final_position_error", "rms_position_error",
                 "max_altitude_loss", "active_model", "final_model", "hover_feasible"}


def run_json(capsys, *argv: str) -> dict:
    assert main(["run", *argv, "--json"]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


@pytest.mark.parametrize("argv,needle", [
    (["run", "--controller", "pid"], "unknown controller 'pid'"),
    (["run", "--fault", "loe:rotor=1@13"], "missing key 'factor'"),
    (["run", "--fault", "loe:rotor=5,factor=0.5@13"], "rotor=5"),
    (["run", "--fault", "invert:rotor=1@"], "start time"),
    (["run", "--duration", "-3"], "duration"),
    (["run", "--duration", "nan"], "finite"),
    (["run", "--climb", "inf"], "finite"),
    (["run", "--rotor-direction", "sideways"], "invalid choice"),
    (["run", "--model", "/nonexistent/x.xml"], "model file not found"),
    (["run", "--save", "flight.txt"], "expected a .rrd file"),
    (["run", "/nonexistent/scenario.toml"], "cannot read scenario"),
    (["nosuchcommand"], "invalid choice"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert len(err.strip().splitlines()) == 1, err


def test_argparse_errors_are_exit_2_and_help_is_0(capsys):
    assert main(["run", "--duration", "abc"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["--help"]) == 0
    assert "paper" in capsys.readouterr().out


def test_malformed_scenario_file_is_rejected(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('controller = "l1"\nspeed = 3\n')
    assert main(["run", str(bad)]) == 2
    assert "unknown key 'speed'" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("controller = \n")
    assert main(["run", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_json_contract_and_determinism(capsys):
    argv = ["--controller", "mm-l1", "--fault", "invert:rotor=2,factor=0.5@1", "--duration", "3", "--seed", "4"]
    a = run_json(capsys, *argv)
    b = run_json(capsys, *argv)
    assert CONTRACT_KEYS <= set(a)
    a.pop("wall_time")
    b.pop("wall_time")
    assert a == b
    assert a["active_model"][0] == [0.0, 0] and a["final_model"] == 2
    assert a["faults"] == ["invert:rotor=2,factor=0.5@1"]


def test_scenario_file_equals_flags_and_flags_override(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text('controller = "l1"\nduration = 2.0\nclimb = 0.5\n'
                        '[[fault]]\nkind = "loe"\nrotor = 3\nfactor = 0.7\nstart = 1.0\n')
    from_file = run_json(capsys, str(scenario))
    from_flags = run_json(capsys, "--controller", "l1", "--duration", "2", "--climb", "0.5",
                          "--fault", "loe:rotor=3,factor=0.7@1")
    for d in (from_file, from_flags):
        d.pop("wall_time")
    assert from_file == from_flags
    overridden = run_json(capsys, str(scenario), "--controller", "lqr")
    assert overridden["controller"] == "lqr" and overridden["faults"] == ["loe:rotor=3,factor=0.7@1"]


def test_a_diverged_flight_is_a_result_not_an_error(capsys):
    s = run_json(capsys, "--controller", "l1", "--fault", "invert:rotor=1@1", "--duration", "5")
    assert s["diverged"] is True and 1.0 < s["diverged_at"] < 5.0
    assert s["diverged_reason"]


def test_human_summary_and_plot(tmp_path, capsys):
    png = tmp_path / "flight.png"
    assert main(["run", "--controller", "mm-l1", "--fault", "invert:rotor=3@1", "--duration", "2",
                 "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "active model: 0 from 0.000 s, 3 from" in out
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_design_check_reports_poles_lyapunov_and_condition_18(capsys):
    assert main(["design-check", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    l1 = rep["controllers"]["l1"]["models"]["0"]
    assert l1["a_m_hurwitz"] and l1["p_positive_definite"] and l1["lyapunov_residual"] < 1e-9
    assert l1["L"] == 300.0
    assert l1["condition_18_pass"] == (l1["condition_18"] < 1.0)
    assert len(rep["controllers"]["mm-l1"]["models"]) == 5
    assert "condition_18" not in rep["controllers"]["mrac"]["models"]["0"]


# --------------------------------------------------------------------------- hostile input (issue 12)

ONE_STEP = ["--duration", "0.01"]  # a flight of 10 control steps: cheap, and fully flown


def one_line_error(capsys, argv, needle) -> str:
    """main(argv) exits 2 with exactly one line on stderr naming ``needle``, and no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("quadsim ") and "Traceback" not in err, err
    assert needle in err, err
    return err


@pytest.mark.parametrize("text,needle", [
    ("faults = 5\n", "'faults' must be a list of fault spec strings, got 5"),
    ("fault = 5\n", "'fault' must be a [[fault]] table"),
    ("model = 5\n", "model must be the path of an MJCF file, got 5"),
    ("controller = ['l1']\n", "controller must be a string"),
    ("seed = 9223372036854775808\n", "seed must be an integer in [0, 2^63 - 1]"),
    ("duration = 1" + "0" * 400 + "\n", "duration must be a finite number"),
    ('[[fault]]\nkind = "loe"\nrotor = 1\nfactor = 0.5\nstart = "abc"\n', "start must be a number, got 'abc'"),
    ('[[fault]]\nkind = "loe"\nrotor = 1\nfactor = 0.5\nstart = 1\nend = "later"\n', "end must be a number"),
    ('[[fault]]\nkind = "loe"\nrotor = 1\nfactor = 0.5\nstart = 2\nend = 1\n', "must be after start time"),
])
def test_scenario_values_of_the_wrong_type_are_one_line_errors(tmp_path, capsys, text, needle):
    path = tmp_path / "s.toml"
    path.write_text(text)
    err = one_line_error(capsys, ["run", str(path), *ONE_STEP], needle)
    assert str(path) in err


def test_a_scenario_or_spec_that_is_not_utf8_is_one_line_naming_the_byte(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes('controller = "l1"  # réglage\n'.encode("latin-1"))
    one_line_error(capsys, ["run", str(path)], "is not UTF-8 text (byte 0xe9 at offset 22)")
    one_line_error(capsys, ["campaign", str(path), "--out", str(tmp_path / "r.sqlite")], "is not UTF-8 text")
    assert not (tmp_path / "r.sqlite").exists()


def test_faults_given_as_one_string_are_one_spec_not_characters(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('faults = "loe:rotor=2,factor=0.5@0.005"\nduration = 0.01\n')
    from_file = run_json(capsys, str(path))
    from_flag = run_json(capsys, "--fault", "loe:rotor=2,factor=0.5@0.005", *ONE_STEP)
    assert from_file["faults"] == ["loe:rotor=2,factor=0.5@0.005"]
    from_file.pop("wall_time"), from_flag.pop("wall_time")
    assert from_file == from_flag


def test_an_exponent_in_a_fault_time_is_a_number_and_a_negative_start_is_named():
    from quadsim.faults import parse_fault

    f = parse_fault("loe:rotor=1,factor=0.5@1e-3")
    assert (f.start, f.end) == (1e-3, None)
    g = parse_fault("loe:rotor=1,factor=0.5@2.5E-3-1e-2")
    assert (g.start, g.end) == (2.5e-3, 1e-2)


def test_a_fault_at_1e_3_flies(capsys):
    s = run_json(capsys, "--fault", "loe:rotor=1,factor=0.5@1e-3", *ONE_STEP)
    assert s["faults"] == ["loe:rotor=1,factor=0.5@1e-3"] and s["max_position_error_after_fault"] is not None


@pytest.mark.parametrize("argv,needle", [
    (["run", "--fault", "loe:rotor=1,factor=0.5@-1"], "start time must be a finite number >= 0, got -1.0"),
    (["run", "--fault", "mass:factor=1e308@1"], "factor=1e+308 is not a factor in [0.001, 1e+06]"),
    (["run", "--fault", "com:dx=1e308@1"], "dx=1e+308 is not a distance in metres, |d| <= 1000"),
    (["run", "--fault", "invert:rotor=1,factor=1e60@1", "--fault", "kf:rotor=1,factor=1e60@2"],
     "takes the vehicle's gear to 1.1e+119 at t = 2 s, beyond 1e+100"),
    (["run", "--seed", str(2**63)], "seed must be an integer in [0, 2^63 - 1]"),
    (["run", "--duration", "1e-9"], "duration 1e-09 s is 0 control steps of 0.001 s"),
    (["run", "--control-rate", "0.001"], "duration 30 s is 0 control steps of 1000 s"),
    # Beyond a day: refused by the duration's bound before the memory budget is reached (that
    # is tested with a given machine below: no duration within a day needs more than ~77 GB).
    (["run", "--duration", "1e6"], "duration must be <= 86400 s"),
    (["run", "--duration", "1e9"], "duration must be <= 86400 s"),
    (["compare", "--duration", "1e9"], "--duration must be <= 86400 s"),
])
def test_hostile_flags_are_one_line_errors_before_flying(capsys, argv, needle):
    err = one_line_error(capsys, argv, needle)
    if "would need" in needle:
        assert "of memory for its results; this machine has" in err and "available (of" in err


def test_memory_budget_compares_the_need_with_what_the_machine_has():
    import re

    from quadsim.loop.budget import ROLLOUT_BYTES_PER_MODEL, ROLLOUT_BYTES_PER_STEP, check_flight, format_bytes
    from quadsim.errors import ConfigError

    gib = 1024**3
    assert check_flight(30.0, 0.001, 1000.0, 5, memory=(gib, 2 * gib)) == 30000
    need = format_bytes((10_000_000 + 1) * (ROLLOUT_BYTES_PER_STEP + 5 * ROLLOUT_BYTES_PER_MODEL))
    assert need.endswith("GiB") and float(need.split()[0]) > 1.0  # more than the machine's 1 GiB
    with pytest.raises(ConfigError, match=r"duration 10000 s \(10000000 control steps\) would need "
                                          + re.escape(need) + r" of memory for its results; this machine has "
                                          r"1\.0 GiB available \(of 2\.0 GiB\)"):
        check_flight(1e4, 0.001, 1000.0, 5, memory=(gib, 2 * gib))
    assert format_bytes(512) == "512 B" and format_bytes(7.5 * 1024**4) == "7.5 TiB"


@pytest.mark.parametrize("make", ["directory", "read-only", "missing"])
def test_plot_and_save_targets_are_checked_before_flying(tmp_path, capsys, make):
    target = {"directory": tmp_path / "flight.png", "read-only": Path("/proc/flight.png"),
              "missing": tmp_path / "nope" / "flight.png"}[make]
    if make == "directory":
        target.mkdir()
        target.with_suffix(".rrd").mkdir()
    needle = {"directory": "is a directory", "read-only": "is not writable", "missing": "does not exist"}[make]
    one_line_error(capsys, ["run", "--plot", str(target)], needle)
    one_line_error(capsys, ["run", "--save", str(target.with_suffix(".rrd"))], needle)
    one_line_error(capsys, ["compare", "--plot", str(target)], needle)


def test_a_mujoco_warning_leaves_no_log_file_in_the_working_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    s = run_json(capsys, "--fault", "invert:rotor=1,factor=1e90@0.005", *ONE_STEP)
    assert s["diverged"] and s["diverged_reason"] == "MuJoCo instability warning"
    assert list(tmp_path.iterdir()) == []


def test_numba_cache_falls_back_to_a_private_per_user_directory(tmp_path):
    from quadsim.loop.numba_cache import ensure_cache_dir

    env = {"HOME": str(tmp_path / "home")}
    got = ensure_cache_dir(env, package_dirs=[Path("/proc/quadsim/__pycache__")])  # never writable
    assert got == tmp_path / "home" / ".cache" / "quadsim" / "numba" and env["NUMBA_CACHE_DIR"] == str(got)
    kept = {"NUMBA_CACHE_DIR": "/somewhere", "HOME": str(tmp_path)}
    assert ensure_cache_dir(kept, package_dirs=[Path("/proc/x")]) is None and kept["NUMBA_CACHE_DIR"] == "/somewhere"
    writable = {"HOME": str(tmp_path)}
    assert ensure_cache_dir(writable, package_dirs=[tmp_path / "pkg" / "__pycache__"]) is None
    assert "NUMBA_CACHE_DIR" not in writable


def test_design_check_on_a_read_only_install_with_no_writable_home(tmp_path):
    """A copy of the packages where no __pycache__ can be made (a file stands in its place, which
    defeats even root) and HOME is not a directory: numba alone raises 'cannot cache function'
    at import; the command line gives it a private cache in TMPDIR."""
    import shutil
    import subprocess
    import sys

    repo = Path(__file__).resolve().parent.parent
    tree = tmp_path / "install"
    for pkg in ("quadsim", "controllers", "faults", "assets"):
        shutil.copytree(repo / pkg, tree / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for pkg in ("quadsim", "controllers", "faults"):
        (tree / pkg / "__pycache__").write_text("not a directory")
    (tmp_path / "home").write_text("not a directory")
    (tmp_path / "tmp").mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(HOME=str(tmp_path / "home"), TMPDIR=str(tmp_path / "tmp"), PYTHONDONTWRITEBYTECODE="1")
    code = f"import sys; sys.path.insert(0, {str(tree)!r}); from quadsim.cli.app import main; sys.exit(main(sys.argv[1:]))"
    bare = subprocess.run([sys.executable, "-c", code.replace("from quadsim.cli.app import main; sys.exit(main(sys.argv[1:]))",
                                                               "import quadsim.controllers.kernels")],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert bare.returncode != 0 and "cannot cache function" in bare.stderr  # the failure this guards against
    run = subprocess.run([sys.executable, "-c", code, "design-check", "--json"], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads(run.stdout)["controllers"]["l1"]["models"]["0"]["a_m_hurwitz"]
    cache = tmp_path / "tmp" / f"quadsim-numba-{os.getuid()}"
    assert cache.is_dir() and (cache.stat().st_mode & 0o077) == 0


# --------------------------------------------------------------------------- quadsim paper --out


def test_paper_out_refuses_a_directory_holding_a_users_file_and_leaves_it_untouched(tmp_path, capsys):
    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.txt").write_bytes(b"my notes \x00\xff")
    one_line_error(capsys, ["paper", "--out", str(out)], "holds files quadsim did not write (notes.txt)")
    assert (out / "notes.txt").read_bytes() == b"my notes \x00\xff" and sorted(os.listdir(out)) == ["notes.txt"]


def test_paper_out_dot_refuses_a_working_directory_with_files(tmp_path, monkeypatch, capsys):
    (tmp_path / "thesis.tex").write_text("chapter 1")
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, ["paper", "--out", "."], "holds files quadsim did not write (thesis.tex)")
    assert os.listdir(tmp_path) == ["thesis.tex"]


def test_paper_out_in_a_read_only_place_is_refused_before_flying(capsys):
    one_line_error(capsys, ["paper", "--out", "/proc/paper_out"], "is not writable")


def _results(base: Path, files: dict[str, str]) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=".paper-", dir=base))
    for name, text in files.items():
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_text(text)
    return tmp


def test_paper_outputs_replace_only_what_an_earlier_run_wrote(tmp_path):
    from quadsim.errors import ConfigError
    from quadsim.report.paper import MANIFEST, check_out_dir, place_outputs

    out = tmp_path / "paper_out"
    first = _results(tmp_path, {"REPORT.md": "1", "fig.png": "1", "recordings/a.rrd": "1"})
    place_outputs(first, out, check_out_dir(out))
    assert sorted(os.listdir(tmp_path)) == ["paper_out"]  # the fresh directory became the output
    second = _results(tmp_path, {"REPORT.md": "2", "new.png": "2"})
    place_outputs(second, out, check_out_dir(out))
    assert sorted(os.listdir(out)) == sorted([MANIFEST, "REPORT.md", "new.png"])  # stale ones removed
    assert (out / "REPORT.md").read_text() == "2" and sorted(os.listdir(tmp_path)) == ["paper_out"]
    assert json.loads((out / MANIFEST).read_text())["files"] == ["REPORT.md", "new.png"]
    # A user's file that appears during a run is never replaced, and the results are kept.
    previous = check_out_dir(out)
    (out / "fig.png").write_text("the user's")
    third = _results(tmp_path, {"REPORT.md": "3", "fig.png": "3"})
    with pytest.raises(ConfigError, match="fig.png appeared there during the run"):
        place_outputs(third, out, previous)
    assert (out / "fig.png").read_text() == "the user's" and (out / "REPORT.md").read_text() == "2"
    assert (third / "REPORT.md").read_text() == "3"
    with pytest.raises(ConfigError, match=r"holds files quadsim did not write \(fig.png\)"):
        check_out_dir(out)


def test_a_flag_completes_a_scenario_file_before_it_is_checked(tmp_path, capsys):
    """A file whose [sensors] table sets a noise but no preset is refused alone (the ideal state
    has no noise to set), and flies with --sensors mocap: the flag is applied before the check,
    and the file's noise is the one flown."""
    path = tmp_path / "noisy.toml"
    path.write_text("[sensors]\nposition_noise = 0.1\n")
    assert main(["run", str(path), "--duration", "0.1"]) == 2
    assert "has no effect with sensors = 'ideal'" in capsys.readouterr().err
    from quadsim.scenario import load_scenario

    sc = load_scenario(path, {"sensors": "mocap", "duration": 0.1, "seed": None})
    assert sc.sensors == "mocap" and dict(sc.sensor_params) == {"position_noise": 0.1} and sc.duration == 0.1
    assert main(["run", str(path), "--sensors", "mocap", "--duration", "0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["diverged"] is False
