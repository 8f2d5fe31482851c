"""The command-line contract: one-line errors with exit 2, --json keys, flags = scenario TOML."""

from __future__ import annotations

import json

import pytest

from quadsim.cli import main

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
