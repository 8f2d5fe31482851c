"""Progress of long commands (issue 25 item 4): plain periodic lines when stderr is not a
terminal, a final line, nothing with --quiet, and the results unchanged by either."""

from __future__ import annotations

import io
import re

from quadsim.cli import app as cli
from quadsim.cli.progress import LINE_SECONDS, ProgressDisplay

from tests.helpers import serial_local_pool
from tests.test_campaign import rows_by_key

TINY = """
duration = 0.2
controllers = ["lqr"]
faults = ["loe:rotor={rotor},factor=0.5@0.1"]

[axes]
rotor = [1, 2, 3, 4]
"""


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_lines_every_tenth_of_the_stage_and_a_final_line():
    out, clock = io.StringIO(), Clock()
    display = ProgressDisplay(stream=out, clock=clock)  # StringIO is not a terminal
    assert display.mode == "lines"
    stage = display.start("campaign", 40)
    for done in range(1, 41):
        clock.t += 0.5
        stage.update(done, f"diverged 0, errors {done // 20}")
    display.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 11, lines  # at 4, 8, ..., 40 rows, then the final line
    assert lines[0] == "campaign: 4/40 rows (10%), 2.00/s, ETA 18 s, diverged 0, errors 0"
    assert lines[-1] == "campaign: 40/40 rows (100%), 2.00/s, done in 20 s, diverged 0, errors 2"


def test_a_line_every_30_seconds_when_the_rows_are_slow():
    out, clock = io.StringIO(), Clock()
    stage = ProgressDisplay(stream=out, clock=clock).start("paper envelope", 1000, unit="flight")
    clock.t += LINE_SECONDS - 1
    stage.update(1)
    assert out.getvalue() == ""
    clock.t += 1
    stage.update(2)
    assert out.getvalue() == "paper envelope: 2/1000 flights (0%), 0.07/s, ETA 4 h 09 min\n"
    stage.close(stopped=True)  # an interrupt: the command's own line says so, no final line
    assert len(out.getvalue().splitlines()) == 1


def test_quiet_display_writes_nothing():
    out = io.StringIO()
    display = ProgressDisplay(quiet=True, stream=out)
    stage = display.start("campaign", 3)
    for done in (1, 2, 3):
        stage.update(done)
    stage.write("  a run")
    display.close()
    assert out.getvalue() == ""


def test_the_callback_opens_a_stage_per_total_and_the_with_block_closes_it():
    """The API a new long command uses (documented in quadsim.cli.progress): on_progress(done,
    total) counts, one stage per total, and a with block that closes the stage as stopped when
    an exception leaves it."""
    out, clock = io.StringIO(), Clock()
    with ProgressDisplay(stream=out, clock=clock) as display:
        on_progress = display.callback("robustness", unit="flight")
        for done in range(0, 11):
            clock.t += 1.0
            on_progress(done, 10)
        first = display.stage
        on_progress(0, 4)  # a second pass of another size: a stage of its own
        assert display.stage is not first and first._closed  # noqa: SLF001
        clock.t += 1.0
        on_progress(2, 4)
    lines = out.getvalue().splitlines()
    assert lines[-4:] == ["robustness: 10/10 flights (100%), 1.00/s, ETA 0 s",
                          "robustness: 10/10 flights (100%), 1.00/s, done in 10 s",
                          "robustness: 2/4 flights (50%), 2.00/s, ETA 1 s",
                          "robustness: 2/4 flights (50%), 2.00/s, done in 1 s"]
    out = io.StringIO()
    try:
        with ProgressDisplay(stream=out, clock=clock) as display:
            display.callback("robustness")(3, 10)
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert "done in" not in out.getvalue() and display.stage is None  # stopped: no final line


def test_a_terminal_gets_a_tqdm_bar():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    display = ProgressDisplay(stream=out)
    assert display.mode == "bar"
    stage = display.start("campaign", 4)
    for done in range(1, 5):
        stage.update(done)
    display.close()
    text = out.getvalue()
    assert "\r" in text and "4/4" in text and "100%" in text  # tqdm's bar: count, percentage, rate


def test_campaign_progress_lines_quiet_and_the_same_database(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    shown, quiet = tmp_path / "shown.sqlite", tmp_path / "quiet.sqlite"
    assert cli.main(["campaign", str(spec), "--out", str(shown), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    lines = err.splitlines()
    # pytest's captured stderr is not a terminal: a line per row (each is 25 % of 4), then the final one
    assert [re.sub(r", [\d.]+/s, .*?(, diverged)", r"\1", s) for s in lines] == [
        f"campaign: {k}/4 rows ({25 * k}%), diverged 0, errors 0" for k in (1, 2, 3, 4)] + [
        "campaign: 4/4 rows (100%), diverged 0, errors 0"], err
    assert " done in " in lines[-1] and "ETA" in lines[-2]
    assert cli.main(["campaign", str(spec), "--out", str(quiet), "--workers", "1", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert rows_by_key(shown) == rows_by_key(quiet) and len(rows_by_key(shown)) == 4


def test_paper_shows_its_stages_and_quiet_prints_nothing(tmp_path, monkeypatch, capsys):
    """``quadsim paper`` with its flights stubbed: three runs, two sweep flights, four envelope
    flights and two robustness flights for each of three designs land; stderr has a line per run and the stages' lines, and nothing with --quiet."""
    from types import SimpleNamespace

    from quadsim.report import envelope, paper

    def fly_envelope(pool, model, on_progress=None):
        for done in range(5):
            on_progress(done, 4)
        return SimpleNamespace(flights=4, wall_time=0.0)

    runs = [SimpleNamespace(key=f"run{i}", scenario=i) for i in range(3)]
    serial_local_pool(monkeypatch)
    monkeypatch.setattr(paper, "_vehicle_facts", lambda model: {})
    monkeypatch.setattr(paper, "paper_runs", lambda model=None: runs)
    monkeypatch.setattr(paper, "_fly", lambda run: (run.key, {"diverged": False,
                                                              "max_position_error_after_fault": 0.1}, None))
    monkeypatch.setattr(paper, "sweep_runs", lambda model: [SimpleNamespace(key=f"s{i}", scenario=10 + i)
                                                            for i in range(2)])
    monkeypatch.setattr(paper, "_summary_only", lambda run: (run.key, {}))
    monkeypatch.setattr(paper, "write_figures", lambda results, out: {})
    monkeypatch.setattr(paper, "write_sweep_figure", lambda sweep, out: {})
    for name in ("evaluate_claims", "evaluate_sweep"):
        monkeypatch.setattr(paper, name, lambda *a: [])
    monkeypatch.setattr(paper, "vehicle_claims", lambda summaries, facts: [])
    monkeypatch.setattr(paper, "render_report", lambda *a: "report\n")
    monkeypatch.setattr(envelope, "fly", fly_envelope)
    monkeypatch.setattr(envelope, "write_figure", lambda env, out: {})
    monkeypatch.setattr(envelope, "summary_keys", lambda env: {})
    monkeypatch.setattr(envelope, "render_section", lambda *a: "")
    from quadsim.report import manoeuvre

    monkeypatch.setattr(manoeuvre, "fly",
                        lambda pool, fly_one=None, on_progress=None: manoeuvre.Outcome({}, 0.0))
    import quadsim.robustness as R

    def score(name, grid, out, on_progress=None, **kw):  # two flights a design, three designs
        for done in (1, 2):
            on_progress(done, 2)
        return {"score": 1.0, "passed": 2, "failed": 0, "infeasible": 0, "feasible": 2, "grid_size": 2,
                "wall_time_s": 0.0, "cells": []}

    monkeypatch.setattr(R, "score", score)

    assert cli.main(["paper", "--out", str(tmp_path / "shown"), "--workers", "1"]) == 0
    lines = [re.sub(r", [\d.]+/s, .*", "", s) for s in capsys.readouterr().err.splitlines()]
    run_lines = [s.split()[0] for s in lines if s.startswith("  ")]
    assert run_lines == ["run0", "run1", "run2"]
    stages = [s for s in lines if not s.startswith("  ")]
    assert stages == [f"paper runs: {k}/3 flights ({round(100 * k / 3)}%)" for k in (1, 2, 3)] + [
        "paper runs: 3/3 flights (100%)", "paper sweep: 1/2 flights (50%)", "paper sweep: 2/2 flights (100%)",
        "paper sweep: 2/2 flights (100%)"] + [f"paper envelope: {k}/4 flights ({25 * k}%)" for k in (1, 2, 3, 4)] + [
        "paper envelope: 4/4 flights (100%)"] + [
        f"paper robustness: {k}/6 flights ({round(100 * k / 6)}%)" for k in range(1, 7)] + [
        "paper robustness: 6/6 flights (100%)"], lines
    assert cli.main(["paper", "--out", str(tmp_path / "quiet"), "--workers", "1", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "claims reproduced" in captured.out


class _FailingStream(io.StringIO):
    """A stderr that breaks after its first ``ok`` writes (a pipe whose reader went away)."""

    def __init__(self, ok: int, tty: bool = False):
        super().__init__()
        self.ok, self.tty = ok, tty

    def isatty(self):
        return self.tty

    def write(self, text):
        if self.ok <= 0:
            raise BrokenPipeError(32, "Broken pipe")
        self.ok -= 1
        return super().write(text)


def test_a_stderr_that_breaks_silences_the_progress_and_never_ends_the_command():
    """Progress is a courtesy: a stderr that fails mid-stage (a closed pipe: `2>&1 >out | head`)
    used to raise BrokenPipeError out of the campaign and end it with rows unflown."""
    for tty in (False, True):
        out, clock = _FailingStream(ok=1, tty=tty), Clock()
        display = ProgressDisplay(stream=out, clock=clock)
        assert display.mode == ("bar" if tty else "lines")
        stage = display.start("campaign", 10)
        for done in range(1, 11):
            clock.t += 1.0
            stage.update(done, "diverged 0")  # raised BrokenPipeError at the second line
            stage.write("  a run")
        display.close()
        assert stage.mode == "off" and stage.done == 10


def test_no_stderr_means_no_progress_and_nothing_on_stdout(monkeypatch, capsys):
    """A process started with stderr closed (`2>&-`) has sys.stderr None, and print(file=None)
    writes to stdout: the progress lines used to land in the command's result."""
    monkeypatch.setattr("sys.stderr", None)
    display = ProgressDisplay()
    assert display.mode == "off"
    stage = display.start("campaign", 2)
    stage.update(1)
    stage.update(2)
    display.close()
    assert capsys.readouterr().out == ""


def test_a_campaign_whose_stderr_breaks_flies_every_row(tmp_path, monkeypatch, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path / "r.sqlite"
    monkeypatch.setattr("sys.stderr", _FailingStream(ok=0))
    assert cli.main(["campaign", str(spec), "--out", str(out), "--workers", "1"]) == 0
    assert len(rows_by_key(out)) == 4 and "4 ok" in capsys.readouterr().out
