"""`quadsim paper` end to end: it flies Section 5 and the extensions, and its report is built
from the runs of that invocation."""

from __future__ import annotations

import json

from quadsim.cli.app import main

from tests.helpers import serial_local_pool


#: The sweep beyond the paper on a coarser severity x onset grid than `quadsim paper`'s 4 x 4
#: (the README's main command flies that one): the same code end to end, 72 flights instead of
#: 192, a third of this test's time. The hardest severity and an onset in and after the climb.
TEST_SWEEP_FACTORS = (0.25, 0.5, 1.0)
TEST_SWEEP_ONSETS = (3.0, 12.0)


def test_paper_writes_figures_summary_and_a_report_from_its_own_runs(tmp_path, capsys, monkeypatch):
    import quadsim.robustness as R
    from quadsim.report import paper, paper_report, paper_runs

    for module in (paper, paper_report, paper_runs):
        monkeypatch.setattr(module, "SWEEP_FACTORS", TEST_SWEEP_FACTORS)
        monkeypatch.setattr(module, "SWEEP_ONSETS", TEST_SWEEP_ONSETS)
    scored = []

    def quick_score(name, grid, out, **kw):  # the grid's flights are quadsim robustness's, tested there
        scored.append((name, grid, kw["workers"]))
        kw["on_progress"](1, 1)
        return {"score": 0.5, "passed": 1, "failed": 1, "infeasible": 0, "feasible": 2, "grid_size": 2,
                "wall_time_s": 0.0, "cells": [{"verdict": "fail", "failures": ["lost at 3 s"]}]}

    monkeypatch.setattr(R, "score", quick_score)
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--workers", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    # The robustness scores are part of the default invocation (--no-robustness leaves them out).
    assert scored == [("ftc", "quick", 2), ("mm-l1", "quick", 2), ("mm-l1-motor", "quick", 2)]
    assert list(summary["robustness"]["designs"]) == ["ftc", "mm-l1", "mm-l1-motor"]
    runs, claims = summary["runs"], summary["claims"]
    assert {"a/l1", "b/l1", "a/mrac", "b/mrac", "a/mm-l1", "b/mm-l1", "a/mm-mrac", "b/mm-mrac"} <= set(runs)
    # The headline of the paper, on the physics plant.
    assert not runs["a/l1"]["diverged"] and not runs["a/mrac"]["diverged"]
    assert runs["b/l1"]["diverged"] and runs["b/mrac"]["diverged"]
    assert runs["b/mm-l1"]["final_model"] == 1 and not runs["b/mm-l1"]["diverged"]
    assert runs["a/mm-l1"]["active_model"] == [[0.0, 0]]
    for k in (2, 3, 4):
        assert runs[f"b{k}/mm-l1"]["final_model"] == k
    assert runs["b-unidirectional/mm-l1"]["hover_feasible"] is False
    # Every claim in the report carries the numbers of these runs.
    report = (out / "REPORT.md").read_text()
    for c in claims:
        assert c["claim"] in report and c["measured"] in report
    mm = next(c for c in claims if c["claim"].startswith("(b) MM-L1 switches to model 1"))
    assert mm["reproduced"] and f"{runs['b/mm-l1']['max_position_error_after_fault']:.3g}" in mm["measured"]
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 12 and all((out / p).read_bytes()[:4] == b"\x89PNG" for p in pngs)
    # The sweep beyond the paper: every (controller, rotor, factor, onset) flown once.
    sweep = summary["sweep"]
    assert sum(k.startswith("sweep/") for k in sweep) == 3 * 4 * len(TEST_SWEEP_FACTORS) * len(TEST_SWEEP_ONSETS)
    assert all(s["diverged"] or s["max_position_error_after_fault"] > 1.0
               for k, s in sweep.items() if k.startswith("sweep/l1/"))
    assert "severity x onset" in report
    # The speed axis (issue 23): the hover design's fault-free path error grows with the circle's
    # speed, and L1 and MRAC do not survive the inversion mid-turn, as they do not in hover.
    speed = {(e["plant"], e["controller"], e["case"]): e for e in summary["envelope_speed"]}
    lqr = speed[("ideal", "lqr", "none")]
    assert lqr["max_speed"] is not None and lqr["max_speed"] >= 1.0
    errors = [f["path_error"] for f in sorted(lqr["flown"], key=lambda f: f["speed"])]
    assert errors == sorted(errors)
    assert all(speed[("ideal", c, "b")]["max_speed"] is None for c in ("l1", "mrac"))
    assert "circle speed" in report
    assert "claims reproduced" in capsys.readouterr().out
    assert "## Robustness scores (quick grid" in report


def test_paper_rejects_a_file_as_output_directory(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["paper", "--out", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_rotor_direction_reaches_every_run_but_the_one_way_inversion_and_is_recorded(tmp_path, monkeypatch):
    """`quadsim paper --rotor-direction` (flights stubbed): every scenario of the runs and the
    sweep flies the direction asked for, b-unidirectional keeps its own, summary.json's settings
    and REPORT.md say it; on the X-pro a direction its file does not have skips the envelope."""
    seen = _stubbed_paper(monkeypatch)
    reports = seen["reports"]

    def directions():  # (key, rotor direction) of every flight
        return [(k, sc.rotor_direction) for k, sc in seen["runs"]]

    assert main(["paper", "--model", "crazyflie2", "--rotor-direction", "bidirectional", "--out", str(tmp_path / "cf"),
                 "--workers", "1", "--quiet"]) == 0
    flown = directions()
    kept = {key: d for key, d in flown if key == "b-unidirectional/mm-l1"}
    assert kept == {"b-unidirectional/mm-l1": "unidirectional"}
    assert len(flown) > 200 and {d for key, d in flown if key not in kept} == {"bidirectional"}
    summary = json.loads((tmp_path / "cf" / "summary.json").read_text())
    assert summary["settings"] == {"model": "crazyflie2", "rotor_direction": "bidirectional",
                                   "file_rotor_direction": "unidirectional", "rotor_direction_flown": "bidirectional"}
    assert reports[-1][5]["rotor_direction_flown"] == "bidirectional" and reports[-1][6] == summary["settings"]

    seen["runs"].clear()
    assert main(["paper", "--rotor-direction", "unidirectional", "--out", str(tmp_path / "xpro"), "--workers", "1",
                 "--quiet"]) == 0
    summary = json.loads((tmp_path / "xpro" / "summary.json").read_text())
    assert summary["settings"]["file_rotor_direction"] == "bidirectional"
    assert "--rotor-direction unidirectional" in summary["envelope_skipped"]
    assert {d for _, d in directions()} == {"unidirectional"}


def _stubbed_paper(monkeypatch) -> dict:
    """``quadsim paper`` with its flights, figures, claims and report stubbed: what it would fly
    (``runs``: (key, scenario) in order), whether the envelope and the manoeuvre section were
    flown, and render_report's arguments."""
    from quadsim.report import envelope, manoeuvre, paper, paper_robustness

    seen = {"runs": [], "envelope": 0, "manoeuvre": 0, "robustness": 0, "reports": []}

    def fly(run):
        seen["runs"].append((run.key, run.scenario))
        return run.key, {"diverged": False, "max_position_error_after_fault": 0.1}, None

    def flew(name, value):
        def stub(*a, **k):
            seen[name] += 1
            return value
        return stub

    serial_local_pool(monkeypatch)
    monkeypatch.setattr(paper, "_fly", fly)
    monkeypatch.setattr(paper, "_summary_only", lambda run: fly(run)[0:2])
    monkeypatch.setattr(paper, "write_figures", lambda results, out: {})
    monkeypatch.setattr(paper, "write_sweep_figure", lambda sweep, out: {})
    for name in ("evaluate_claims", "evaluate_sweep"):
        monkeypatch.setattr(paper, name, lambda *a: [{"claim": "c", "source": "s", "measured": "m", "reproduced": True}])
    monkeypatch.setattr(paper, "render_report", lambda *a: seen["reports"].append(a) or "report\n")
    monkeypatch.setattr(envelope, "fly", flew("envelope", envelope.EnvelopeResults()))
    monkeypatch.setattr(envelope, "write_figure", lambda env, out: {})
    monkeypatch.setattr(envelope, "render_section", lambda *a: "")
    monkeypatch.setattr(manoeuvre, "fly", flew("manoeuvre", manoeuvre.Outcome({}, 0.0)))
    monkeypatch.setattr(manoeuvre, "claims", lambda moves: [])
    monkeypatch.setattr(paper_robustness, "fly", flew("robustness", None))
    return seen


def test_paper_reference_flies_every_run_and_the_sweep_on_it_and_says_so(tmp_path, monkeypatch, capsys):
    """`quadsim paper --reference` (flights stubbed): with ``climb`` the same flights and the same
    summary as without the flag; with a circle every run and sweep flight is today's scenario on
    the circle, the envelope and the manoeuvre section are not flown, and summary.json, each
    claim and REPORT.md name the reference. Bad references: one line, exit 2, nothing flown or written."""
    from dataclasses import replace

    from quadsim.report.paper import render_report

    seen = _stubbed_paper(monkeypatch)
    outputs = {}
    for name, flag in (("none", []), ("climb", ["--reference", "climb"]),
                       ("circle", ["--reference", "circle:radius=2,speed=1"])):
        seen["runs"].clear()
        out = tmp_path / name
        assert main(["paper", "--out", str(out), "--workers", "1", "--quiet", *flag]) == 0
        summary = json.loads((out / "summary.json").read_text())
        summary.pop("elapsed_s")
        outputs[name] = (list(seen["runs"]), summary, seen["envelope"], seen["manoeuvre"], seen["reports"][-1])
    base, climb, circle = outputs["none"], outputs["climb"], outputs["circle"]
    assert climb[0] == base[0] and climb[1] == base[1] and "reference" not in base[1]["settings"]
    assert climb[4][6] == base[4][6]  # the report's settings: the same text
    assert len(base[0]) > 200 and circle[0] and [k for k, _ in circle[0]] == [k for k, _ in base[0]]
    for (_, moved), (_, paper_sc) in zip(circle[0], base[0]):
        assert moved.reference == "circle" and dict(moved.reference_params) == {"radius": 2, "speed": 1}
        assert replace(moved, reference="climb", reference_params=()) == paper_sc
    # the envelope and the manoeuvre flew for the first two invocations only
    assert (base[2], base[3], climb[2], climb[3], circle[2], circle[3]) == (1, 1, 2, 2, 2, 2)
    settings = circle[1]["settings"]
    assert settings["reference"] == {"spec": "circle:radius=2,speed=1", "kind": "circle",
                                     "params": {"radius": 2, "speed": 1}}
    assert "--reference circle:radius=2,speed=1" in circle[1]["envelope_skipped"]
    assert "manoeuvre" not in json.dumps(sorted(circle[1]))
    assert all(c["reference"] == "circle:radius=2,speed=1" for c in circle[1]["claims"])
    text = render_report({}, [], {}, 1.0, None, None, settings)
    assert "fly the reference `circle:radius=2,speed=1` instead of the paper's climb" in text
    assert "1 m climb" not in text and "1 m climb" in render_report({}, [], {}, 1.0, None, None, base[1]["settings"])
    # a plugin's kind: its file goes with every run to the pool's workers
    from pathlib import Path

    plugin = str(Path(__file__).parent / "plugins" / "sway_reference.py")
    seen["runs"].clear()
    assert main(["paper", "--out", str(tmp_path / "sway"), "--workers", "1", "--quiet", "--plugin", plugin,
                 "--reference", "sway:amplitude=0.3"]) == 0
    assert {(sc.reference, sc.plugins) for _, sc in seen["runs"]} == {("sway", (plugin,))}
    assert json.loads((tmp_path / "sway" / "summary.json").read_text())["settings"]["reference"]["plugins"] == [plugin]
    capsys.readouterr()
    for spec, needle in (("circle:radius=1,speed=30", "cannot be flown by"), ("nope", "unknown reference 'nope'"),
                         ("climb:climb=2", "takes no keys"), ("circle:radius=-1", "radius must be > 0"),
                         ("circle:speed=nan", "speed must be"), ("waypoints:points=[[0,0,-2]],speed=1", "at least two")):
        seen["runs"].clear()
        assert main(["paper", "--out", str(tmp_path / "bad"), "--workers", "1", "--quiet", "--reference", spec]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, (spec, err)
        assert not seen["runs"] and not (tmp_path / "bad").exists()


def test_the_report_says_the_rotor_direction_flown_and_claims_follow_it(fly):
    """On the one-way Crazyflie flown with reversible motors the one-way claim and section go,
    and the plant line says which motors were flown and that the file has the other kind."""
    from quadsim.report.paper import render_report, vehicle_claims

    s, _ = fly("lqr", duration=0.5, model="crazyflie2")
    runs = {f"b/{c}": s for c in ("l1", "mrac", "mm-l1", "mm-mrac")}
    facts = {"model": "crazyflie2", "name": "crazyflie2", "rotor_direction": "unidirectional", "timestep": 0.001,
             "warnings": []}
    settings = {"model": "crazyflie2", "rotor_direction": "bidirectional", "file_rotor_direction": "unidirectional",
                "rotor_direction_flown": "bidirectional"}
    assert len(vehicle_claims(runs, facts)) == 1  # as the file says: one-way
    two_way = {**facts, "rotor_direction_flown": "bidirectional"}
    assert vehicle_claims(runs, two_way) == []
    report = render_report(runs, [], {}, 1.0, None, two_way, settings)
    assert "Motors: **bidirectional**" in report and "reversible motors the vehicle's file does not have" in report
    assert "One-way motors" not in report
    assert "Motors:" not in render_report(runs, [], {}, 1.0, None, facts)


def test_a_flight_lost_before_the_fault_is_drawn_as_lost():
    """A vehicle too weak for the climb is lost before 13 s: the every-rotor figure draws it at
    the cap instead of failing on an empty window (quadsim paper --model on such a file)."""
    from types import SimpleNamespace

    import numpy as np

    from quadsim.report.paper_report import LOST_BAR, ONSET, worst_after_onset

    t = np.arange(0.0, 0.5, 0.001)
    assert worst_after_onset(SimpleNamespace(t=t, position_error=np.full(t.size, 0.2), diverged=True)) == LOST_BAR
    t = np.arange(0.0, ONSET + 1.0, 0.001)
    err = np.where(t >= ONSET, 0.3, 5.0)  # the climb's error before the fault does not count
    assert worst_after_onset(SimpleNamespace(t=t, position_error=err, diverged=False)) == 0.3
