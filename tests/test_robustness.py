"""quadsim robustness (issue 24): the grid, the verdicts, the campaign it flies (resume after a
kill, the same verdicts as `quadsim run` of each cell, a plugin's controller) and the sampled-loop
margins design-check reports."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadsim.cli.app import main
from quadsim.robustness import grid as G
from quadsim.robustness import verdict as V

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "tests" / "plugins" / "robust_hold.py"

#: A grid of five flights (four cells and the reference): two delays, fault-free and inverted.
TINY = """\
duration = 2.5
climb_start = 0.2
climb_time = 0.8

[onsets]
hover = 1.5

[[subgrid]]
name = "motor"
delay = [0.002, 0.005]
fault = ["none", "invert"]
pairs = [["delay", "fault"]]
"""


# ------------------------------------------------------------------------------ the grids

def test_the_standard_grid_is_a_few_hundred_flights_around_the_vehicle_and_the_docs_show_it():
    std = G.load_grid("standard")
    cells = std.cells()
    assert 200 <= len(cells) <= 2000
    plant = G.vehicle_plant()
    taus = {G.plant_overrides(c.axes)["motor_tau_up"] for c in cells}
    # tau_up over +-50 % of the vehicle's, tau_down/tau_up from braking to freewheeling, 0-10 ms delay
    assert math.isclose(min(taus), 0.5 * plant.tau_up) and math.isclose(max(taus), 1.5 * plant.tau_up)
    assert {c.axes["tau_ratio"] for c in cells} >= {1.0, 4.0}
    assert {c.axes["delay"] for c in cells} == {0.0, 0.002, 0.005, 0.010}
    assert {c.axes["sensing"] for c in cells} == {"ideal", "mocap", "gnss"}
    assert {c.axes["air"] for c in cells} == {"still", "wind"}
    assert {c.axes["rotor"] for c in cells if c.axes["fault"] == "invert"} == {1, 2, 3, 4}
    assert {c.axes["onset"] for c in cells if c.axes["fault"] == "invert"} == {"climb", "hover"}
    # onsets: one inside the reference's climb, one in hover after it
    assert std.climb_start < std.onsets["climb"] < std.climb_start + std.climb_time < std.onsets["hover"]
    assert any(c.axes["fault"] == "none" for c in cells)
    # the grid is defined once: the page shows the same text
    assert G.STANDARD_TOML in (ROOT / "docs" / "robustness.md").read_text()
    assert G.QUICK_TOML in (ROOT / "docs" / "robustness.md").read_text()
    assert 20 <= len(G.load_grid("quick").cells()) <= 40


def test_a_cell_flies_the_vehicles_plant_scaled_and_its_fault_free_cells_are_flown_once():
    g = G.grid_from_dict({"duration": 5.0, "onsets": {"hover": 3.0},
                          "subgrid": [{"name": "a", "tau_up": [1.5], "tau_ratio": [4.0], "rotor": [1, 2]},
                                      {"name": "b", "tau_up": [1.5], "tau_ratio": [4.0], "fault": ["none"]}]},
                         "t", "test grid")
    cells = g.cells()
    assert len(cells) == 3  # rotor 1, rotor 2, and one fault-free cell shared by both sub-grids
    free = [c for c in cells if c.axes["fault"] == "none"]
    assert len(free) == 1 and free[0].subgrids == ["a", "b"] and free[0].axes["rotor"] is None
    p = G.vehicle_plant()
    table = G.plant_overrides(cells[0].axes)
    assert math.isclose(table["motor_tau_up"], 1.5 * p.tau_up)
    assert math.isclose(table["motor_tau_down"], 4.0 * 1.5 * p.tau_up)
    assert table["delay"] == p.delay and table["rotor_inertia"] == p.rotor_inertia
    second = next(c for c in cells if c.axes["rotor"] == 2)
    assert G.fault_specs(second.axes, g.onsets) == ["invert:rotor=2,factor=0.5@3"]


@pytest.mark.parametrize("bad, needle", [
    ({"subgrid": [{"name": "a", "tau_up": [0.0]}]}, "tau_up"),
    ({"subgrid": [{"name": "a", "onset": ["cruise"]}]}, "onset name"),
    ({"subgrid": [{"name": "a", "sensing": ["lidar"]}]}, "unknown sensing preset"),
    ({"subgrid": [{"name": "a", "delay": [0.0], "pairs": [["delay", "rotor"]]}]}, "pairs"),
    ({"subgrid": []}, "[[subgrid]]"),
])
def test_a_malformed_grid_file_is_one_line_and_exit_2(tmp_path, capsys, bad, needle):
    data = {"duration": 5.0, "onsets": {"hover": 3.0}, **bad}
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    assert main(["robustness", "--controller", "lqr", "--grid", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def _toml(data: dict) -> str:
    lines = [f"duration = {data['duration']}", "[onsets]", "hover = 3.0"]
    for sg in data["subgrid"]:
        lines.append("[[subgrid]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in sg.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ the verdicts

def _summary(**kw):
    base = {"diverged": False, "max_position_error_after_fault": 0.2, "final_position_error": 0.01,
            "command_chatter": 0.01, "active_model": [[0.0, 0], [3.02, 1]], "hover_feasible": True}
    return {**base, **kw}


def test_a_verdict_states_each_failure_and_counts_a_switch_before_the_fault():
    ok = V.verdict(_summary(), "ok", 3.0, 0.0, 0.5)
    assert ok == {"passed": True, "failures": []}
    early = V.verdict(_summary(active_model=[[0.0, 0], [1.0, 2], [3.02, 1]]), "ok", 3.0, 0.0, 0.5)
    assert early["failures"] == ["switched before the fault"]
    free = V.verdict(_summary(max_position_error_after_fault=None), "ok", None, 0.0, 0.5)
    assert free["failures"] == ["switched without a fault"]
    bad = V.verdict(_summary(max_position_error_after_fault=0.6, final_position_error=0.06, command_chatter=0.6),
                    "ok", 3.0, 0.0, 0.5)
    assert [f.split()[0] for f in bad["failures"]] == ["worst", "final", "chatter"]
    # the sensing allowance widens both error bounds by the reference's own hover error
    assert V.verdict(_summary(max_position_error_after_fault=0.6, final_position_error=0.06), "ok", 3.0,
                     0.11, 0.5)["passed"]
    lost = V.verdict(_summary(diverged=True, diverged_at=4.0), "diverged", 3.0, 0.0, 0.5)
    assert lost["failures"] == ["lost at 4.00 s"]
    # the chatter limit is a share of the hover command, or twice the reference's
    assert V.chatter_limit(52.528, None) == pytest.approx(0.5)
    assert V.chatter_limit(52.528, 1.2) == pytest.approx(2.4)


def test_the_reversal_bound_is_the_fall_under_the_lost_lift_in_closed_form():
    # With an instant motor the rotor's thrust is zero after the delay alone: the deficit is
    # (1 + f) T_h over the delay d, so h = (1 + f) g / 4 d^2 / 2.
    f, d, g = 0.5, 0.01, 9.81
    assert V.reversal_altitude_loss(f, 0.0, d, 52.5, 219.0, g) == pytest.approx((1 + f) * g / 4 * d**2 / 2, rel=1e-4)
    # With no delay the deficit falls from (1 + f) T_h to T_h while s decays to zero: between the two falls.
    tau, hover, rev = 0.3, 52.5, 219.0
    t0 = tau * math.log((math.sqrt(hover) + math.sqrt(rev)) / math.sqrt(rev))
    h = V.reversal_altitude_loss(f, tau, 0.0, hover, rev, g)
    assert g / 4 * t0**2 / 2 < h < (1 + f) * g / 4 * t0**2 / 2
    assert V.reversal_altitude_loss(f, tau, 0.0, hover, 0.0, g) == math.inf  # one-way motors never reverse
    inf = V.infeasibility({"fault": "invert", "factor": 0.5}, {"hover_feasible": False, "hover_margin": -3.0},
                          0.1, 0.0, hover, rev, g)
    assert inf["kind"] == "hover" and "-3.000" in inf["bound"]


# ------------------------------------------------------------------------------ the sampled margins

@pytest.fixture(scope="module")
def design_and_points():
    from quadsim import controllers
    from quadsim.loop.rates import hover_points
    from quadsim.plant.physics import Plant
    from quadsim.vehicle.analytic import AnalyticModel
    from quadsim.vehicle.model import load_vehicle

    v = load_vehicle()
    return controllers.make_design(AnalyticModel(v.params), 0.001), hover_points(Plant(v).reset(), 1.0)


def test_the_sampled_loop_without_motor_or_delay_is_the_design_checks_own_discrete_loop(design_and_points):
    from quadsim.analysis import sampled_margins as S
    from quadsim.controllers.discrete import spectral_radius
    from quadsim.loop.rates import make_controller

    design, points = design_and_points
    for name in ("l1", "mrac", "lqr"):
        ctrl = make_controller(name, design, {})
        x0 = S.worst_point(ctrl, points)[0]
        maps, _ = S.controller_maps(ctrl, x0)
        mine = S.radius(design, [maps], 0.0, 0)
        law = None if name == "lqr" else ctrl.law
        ref = spectral_radius(design, law, getattr(getattr(ctrl, "bank", None), "gamma", 0.0),
                              getattr(ctrl, "k_filter", 0.0), getattr(ctrl, "unmatched", "none"), x0)
        assert mine == pytest.approx(ref, abs=1e-6), name


def test_the_sampled_margins_of_l1_are_below_its_reference_systems_and_lqrs_match_the_continuous_loop(
        design_and_points):
    from quadsim.analysis import margins, sampled_margins as S
    from quadsim.loop.rates import make_controller

    design, points = design_and_points
    lqr = make_controller("lqr", design, {})
    cont, _ = margins.motor_tau_max(design.a, design.b, lqr.linear_loop())
    lo, hi = S.stable_tau_range(lqr, points)[0]
    # A 1 ms hold changes the baseline's motor limit by well under 1 %: the two paths agree.
    assert lo == 0.0 and hi == pytest.approx(cont, rel=0.01)
    l1 = make_controller("l1", design, {})
    ref_loop = l1.linear_loop()  # L1's reference system: what `margins` reports
    ref_delay = margins.siso_margins(margins.rotor_loop(design.a, design.b, ref_loop, 0))["delay_margin_s"]
    ref_tau, _ = margins.motor_tau_max(design.a, design.b, ref_loop)
    s = S.sampled_margins(l1, points)
    # The reference system (Gamma -> inf) overstates what Gamma = 1000 tolerates (issue 24).
    assert s["delay_margin_s"] < ref_delay and s["motor_tau_max_s"] < ref_tau
    # At the margin the loop is stable, one physics step beyond it is not.
    maps, _ = S.controller_maps(l1, S.worst_point(l1, points)[0])
    n = round(s["delay_margin_s"] / 0.001)
    assert S.radius(design, [maps], 0.0, n) < 1.0 <= S.radius(design, [maps], 0.0, n + 1)


# ------------------------------------------------------------------------------ flights

def _db_rows(path: Path) -> int:
    if not path.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0)
        try:
            return con.execute("SELECT count(*) FROM rollouts").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


@pytest.fixture(scope="module")
def resumed(tmp_path_factory):
    """The tiny grid flown by `quadsim robustness` in a subprocess, killed (SIGKILL) once its
    first row is written, then run again to the end."""
    d = tmp_path_factory.mktemp("robust")
    spec = d / "tiny.toml"
    spec.write_text(TINY)
    out = d / "out"
    argv = [sys.executable, "-m", "quadsim", "robustness", "--controller", "mm-l1", "--grid", str(spec),
            "--out", str(out), "--workers", "1", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(argv, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    db = out / "robustness.sqlite"
    deadline = time.monotonic() + 600
    while _db_rows(db) < 1 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)  # polling the database, not waiting a fixed time
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    flown_before = _db_rows(db)
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return {"out": out, "flown_before": flown_before, "summary": json.loads((out / "summary.json").read_text()),
            "stdout": done.stdout}


def test_a_killed_run_resumes_with_every_flight_once_and_writes_its_report(resumed):
    s = resumed["summary"]
    assert 1 <= resumed["flown_before"] < s["flights"] == 5
    assert _db_rows(resumed["out"] / "robustness.sqlite") == 5
    assert s["flown_now"] == 5 - resumed["flown_before"]
    assert s["grid_size"] == 4 and s["passed"] + s["failed"] + s["infeasible"] == 4
    assert s["score"] == (s["passed"] / s["feasible"] if s["feasible"] else None)
    assert (resumed["out"] / "REPORT.md").read_text().startswith("# Robustness of `mm-l1`")
    png = resumed["out"] / "map_motor_delay_fault.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "score" in resumed["stdout"]
    # the sampled-loop check along the delay axis is in the report
    assert [r["axis"] for r in s["margins_check"]["axes"]] == ["delay [s]"]


def test_each_cells_verdict_is_that_of_flying_it_with_quadsim_run(resumed, tmp_path, capsys):
    s = resumed["summary"]
    for cell in s["cells"][:2]:  # the fault-free and the inverted flight at 2 ms
        path = tmp_path / f"{cell['key']}.toml"
        path.write_text(G.scenario_toml(cell["scenario"]))
        assert main(["run", str(path), "--json"]) == 0
        flown = json.loads(capsys.readouterr().out)
        for key in ("max_position_error_after_fault", "final_position_error", "command_chatter", "switch_count"):
            assert flown[key] == cell["metrics"][key], key
        b = cell["bounds"]
        onset = 1.5 if cell["axes"]["fault"] == "invert" else None
        again = V.verdict(flown, "diverged" if flown["diverged"] else "ok", onset,
                          b["final_error_m"] - V.FINAL_BOUND, b["chatter_V2_per_step"])
        assert again["passed"] == cell["passed"] and again["failures"] == cell["failures"]


def test_a_plugin_controller_is_scored_like_a_built_in(tmp_path):
    from quadsim.robustness import score

    spec = tmp_path / "tiny.toml"
    text = TINY.replace('fault = ["none", "invert"]', 'fault = ["none"]').replace("duration = 2.5", "duration = 2.0")
    spec.write_text(text)
    s = score("zz-robust-hold", str(spec), tmp_path / "out", workers=1, plugins=(str(PLUGIN),))
    assert s["controller"] == "zz-robust-hold" and s["grid_size"] == 2
    # the plugin's controller is the LQR baseline in Python: it holds the hover without chatter
    assert s["passed"] == 2 and s["score"] == 1.0
    assert all(c["metrics"]["switch_count"] == 0 for c in s["cells"])
    # it describes no linear loop: the check says so instead of predicting
    assert s["margins_check"]["axes"] == [] and "no linear model" in s["margins_check"]["note"]


def test_paper_robustness_scores_ftc_beside_the_papers_designs_on_the_same_grid(monkeypatch):
    """``quadsim paper --robustness`` (quadsim.report.paper_robustness) scores the project's
    ``ftc`` and the paper's ``mm-l1`` and ``mm-l1-motor`` on the one grid, and its section has a
    row for each with its own score and first reasons (``score`` stubbed: the flights are the
    robustness command's, tested above)."""
    import quadsim.robustness as R
    from quadsim.report import paper_robustness

    asked = []

    def fake_score(name, grid, out, **kw):
        asked.append((name, grid))
        passed = {"ftc": 19, "mm-l1": 0, "mm-l1-motor": 11}[name]
        cells = [{"verdict": "fail", "failures": ["worst error 0.6 m > 0.5 m"]}] * (21 - passed)
        return {"score": passed / 21, "passed": passed, "failed": 21 - passed, "infeasible": 0, "feasible": 21,
                "grid_size": 21, "wall_time_s": 1.0, "cells": cells}

    monkeypatch.setattr(R, "score", fake_score)
    result = paper_robustness.fly(1)
    assert asked == [("ftc", "quick"), ("mm-l1", "quick"), ("mm-l1-motor", "quick")]
    text = paper_robustness.render_section(result)
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["ftc", "mm-l1", "mm-l1-motor"]
    assert "90 % (19/21)" in rows[0] and "0 % (0/21)" in rows[1] and "worst 2" in rows[0]
    assert paper_robustness.render_section(None) == "" and paper_robustness.summary_keys(None) == {}
