"""Output files: nothing a user owns is overwritten, and a run publishes all its files or none.

Every command that writes a named file refuses an existing one before any work (one line, exit
2, the file byte for byte as it was); two writers racing for one name end with one winner and
one one-line error; an interrupted run (KeyboardInterrupt at each stage, or a SIGINT raised while
publishing) leaves no output and no temporary file. All deterministic: races and signals are
made to happen at a chosen point, never by timing.
"""

from __future__ import annotations

import errno
import os
import signal
from pathlib import Path

import pytest

from quadsim.cli import app as cli
from quadsim import outputs
from quadsim.errors import ConfigError
from quadsim.outputs import NO_OVERWRITE, Outputs, new_file

PRECIOUS = b"precious \x00\xff data\n"
SHORT = ["--duration", "0.2"]


def one_line_error(capsys, argv, needle) -> str:
    """cli.main(argv) exits 2 with exactly one line on stderr holding ``needle``."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("quadsim ") and "Traceback" not in err, err
    assert needle in err, err
    return err


@pytest.fixture
def no_flight(monkeypatch):
    """Any flight, recording read or campaign run fails the test: refusals come before them."""
    from quadsim.viz import replay
    from quadsim.loop import rollout as sim
    from quadsim.cli import campaign as campaign_cli

    def forbidden(*args, **kwargs):
        raise AssertionError("work was done before the output paths were checked")

    monkeypatch.setattr(sim.Rollout, "run", forbidden)
    monkeypatch.setattr(replay, "read_recording", forbidden)
    monkeypatch.setattr(campaign_cli, "run_campaign", forbidden)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "good.rrd"
    assert cli.main(["run", *SHORT, "--save", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def database(tmp_path_factory) -> Path:
    from quadsim.campaign import ResultsDB

    path = tmp_path_factory.mktemp("db") / "k.sqlite"
    ResultsDB(path).close()  # a campaign database with no rows yet
    return path


CASES = {
    "run --export": (["run", *SHORT, "--export", "{f}"], "mine.csv"),
    "run --export parquet": (["run", *SHORT, "--export", "{f}"], "mine.parquet"),
    "run --save": (["run", *SHORT, "--save", "{f}"], "mine.rrd"),
    "run --plot": (["run", *SHORT, "--plot", "{f}"], "mine.png"),
    "compare --plot": (["compare", "--duration", "0.01", "--plot", "{f}"], "mine.png"),
    "replay --export": (["replay", "{rec}", "--export", "{f}"], "mine.csv"),
    "replay --summary --export": (["replay", "{rec}", "--summary", "--export", "{f}"], "mine.csv"),
    "campaign --summary --export": (["campaign", "--summary", "{db}", "--export", "{f}"], "camp.csv"),
    "campaign --summary --heatmap": (["campaign", "--summary", "{db}", "--heatmap", "{f}"], "map.png"),
    "campaign --export": (["campaign", "{spec}", "--out", "{new_db}", "--export", "{f}"], "camp.csv"),
    "campaign --heatmap": (["campaign", "{spec}", "--out", "{new_db}", "--heatmap", "{f}"], "map.png"),
}


@pytest.mark.parametrize("mode", [0o644, 0o444], ids=["writable", "read-only"])
@pytest.mark.parametrize("case", list(CASES))
def test_an_existing_file_is_refused_before_any_work_and_left_unchanged(
        case, mode, tmp_path, recording, database, no_flight, capsys):
    """The review's finding: each of these replaced the file with exit 0 (a chmod 444 one too,
    as root). Now: one line naming the flag and the path, exit 2, the file untouched, nothing
    flown or read, and nothing new in the directory."""
    argv, name = CASES[case]
    target = tmp_path / name
    target.write_bytes(PRECIOUS)
    target.chmod(mode)
    spec = tmp_path / "spec.toml"
    spec.write_text('duration = 0.01\ncontrollers = ["lqr"]\nfaults = ["none"]\n')
    before = sorted(os.listdir(tmp_path))
    names = {"f": target, "rec": recording, "db": database, "spec": spec, "new_db": tmp_path / "r.sqlite"}
    argv = [a.format(**names) for a in argv]
    flag = argv[argv.index(str(target)) - 1]
    err = one_line_error(capsys, argv, f"{flag} {target} exists; {NO_OVERWRITE}")
    assert err.startswith(f"quadsim {argv[0]}: error: ")
    assert target.read_bytes() == PRECIOUS and (target.stat().st_mode & 0o777) == mode
    assert sorted(os.listdir(tmp_path)) == before


def test_a_dangling_symlink_is_an_existing_name(tmp_path, no_flight, capsys):
    link = tmp_path / "gone.csv"
    link.symlink_to(tmp_path / "nowhere" / "target.csv")
    one_line_error(capsys, ["run", *SHORT, "--export", str(link)], "exists; quadsim does not overwrite")
    assert link.is_symlink() and not (tmp_path / "nowhere").exists()


def test_a_name_whose_temporary_file_would_not_fit_is_refused_before_flying(tmp_path, capsys):
    """The temporary file's name is 15 bytes longer than the target's: a name the file system
    takes but whose temporary file it would not is refused before the flight, not after it."""
    longest = os.pathconf(tmp_path, "PC_NAME_MAX") - 15
    too_long = tmp_path / ("a" * (longest - 3) + ".csv")
    fits = tmp_path / ("b" * (longest - 4) + ".csv")
    one_line_error(capsys, ["run", "--duration", "0.01", "--export", str(too_long)],
                   f"the file name is too long (at most {longest} bytes here)")
    assert cli.main(["run", "--duration", "0.01", "--export", str(fits)]) == 0
    assert _listing(tmp_path) == [fits.name]
    capsys.readouterr()


def test_two_flags_naming_one_file_are_refused_before_flying(tmp_path, no_flight, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('duration = 0.01\ncontrollers = ["lqr"]\nfaults = ["none"]\n')
    same = tmp_path / "same.csv"
    one_line_error(capsys, ["campaign", str(spec), "--out", str(same), "--export", str(same)],
                   "name the same file")
    assert sorted(os.listdir(tmp_path)) == ["spec.toml"]


def test_an_existing_recording_of_a_rollout_to_fly_is_refused_before_flying(tmp_path, no_flight, capsys):
    from quadsim.campaign import load_campaign

    spec = tmp_path / "spec.toml"
    spec.write_text('duration = 0.01\ncontrollers = ["lqr"]\nfaults = ["none", "loe:rotor=1,factor=0.5@0"]\n')
    keys = [c.key for c in load_campaign(spec).configurations]
    rrd = tmp_path / "rrd"
    rrd.mkdir()
    (rrd / f"{keys[1]}.rrd").write_bytes(PRECIOUS)
    argv = ["campaign", str(spec), "--out", str(tmp_path / "r.sqlite"), "--save-rrd", str(rrd)]
    one_line_error(capsys, argv, f"--save-rrd {rrd}: {keys[1]}.rrd exists; {NO_OVERWRITE}")
    assert (rrd / f"{keys[1]}.rrd").read_bytes() == PRECIOUS and not (tmp_path / "r.sqlite").exists()


# --------------------------------------------------------------------------- publishing


def _listing(d: Path) -> list[str]:
    return sorted(os.listdir(d))


def test_two_writers_racing_for_one_name_end_with_one_winner_and_one_line_error(tmp_path):
    """Both pass the check (nothing is there yet) and write their temporary files; the first
    to publish wins, the second gets one line and its temporary file is gone."""
    final = tmp_path / "race.csv"
    first, second = Outputs(), Outputs()
    with first, second:
        with new_file(final, first) as tmp:
            tmp.write_text("first")
        with new_file(final, second) as tmp:
            tmp.write_text("second")
        first.publish()
        with pytest.raises(ConfigError) as exc:
            second.publish()
    message = str(exc.value)
    assert "\n" not in message and f"{final} exists (it appeared during the run); {NO_OVERWRITE}" in message
    assert final.read_text() == "first" and _listing(tmp_path) == ["race.csv"]


def test_a_command_publishes_all_its_files_or_none(tmp_path):
    """A racer took the second name: the first file, already linked, is removed again."""
    save, export = tmp_path / "race.rrd", tmp_path / "race.csv"
    mine = Outputs()
    assert mine.claim(str(save), ".rrd", "--save") == save
    assert mine.claim(str(export), ".csv", "--export") == export
    with mine:
        with new_file(save, mine) as tmp:
            tmp.write_text("mine")
        with new_file(export, mine) as tmp:
            tmp.write_text("mine")
        with new_file(export) as tmp:  # another process, publishing on its own
            tmp.write_text("theirs")
        with pytest.raises(ConfigError, match=f"--export {export} exists"):
            mine.publish()
    assert _listing(tmp_path) == ["race.csv"] and export.read_text() == "theirs"


def test_a_file_that_appears_during_the_flight_is_kept_and_nothing_is_published(tmp_path, monkeypatch, capsys):
    """Another process writes k.csv while this run flies: its file stays, this run publishes
    neither k.rrd nor k.csv and says why in one line."""
    from quadsim.loop import rollout as sim

    fly = sim.Rollout.run
    argv, files = _run_with_outputs(tmp_path)

    def someone_writes_k_csv(self, on_step=None):
        result = fly(self, on_step=on_step)
        files[1].write_bytes(PRECIOUS)
        return result

    monkeypatch.setattr(sim.Rollout, "run", someone_writes_k_csv)
    one_line_error(capsys, argv, f"--export {files[1]} exists (it appeared during the run); {NO_OVERWRITE}; "
                                 "none of the run's output files were written")
    assert _listing(tmp_path) == ["k.csv"] and files[1].read_bytes() == PRECIOUS


def test_without_hard_links_the_file_is_created_exclusively(tmp_path, monkeypatch):
    """A file system that refuses os.link (FAT, some network mounts): O_EXCL creation and a copy,
    so an existing name is still refused and never replaced."""

    def refused(src, dst, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", refused)
    final = tmp_path / "f.csv"
    with new_file(final) as tmp:
        tmp.write_bytes(PRECIOUS)
    assert final.read_bytes() == PRECIOUS and _listing(tmp_path) == ["f.csv"]
    with pytest.raises(ConfigError, match="f.csv exists"):
        with new_file(final):
            pass
    racer = Outputs()
    with racer:
        with new_file(tmp_path / "h.csv", racer) as tmp:
            tmp.write_text("racer")
        (tmp_path / "h.csv").write_text("first")
        with pytest.raises(ConfigError, match="h.csv exists"):
            racer.publish()
    assert (tmp_path / "h.csv").read_text() == "first" and _listing(tmp_path) == ["f.csv", "h.csv"]


# --------------------------------------------------------------------------- interrupts

RUN = ["run", *SHORT, "--sensors", "mocap"]


def _run_with_outputs(tmp_path: Path) -> tuple[list[str], list[Path]]:
    files = [tmp_path / "k.rrd", tmp_path / "k.csv", tmp_path / "k.png"]
    return [*RUN, "--save", str(files[0]), "--export", str(files[1]), "--plot", str(files[2])], files


def _interrupted(capsys, argv) -> None:
    assert cli.main(argv) == 130
    err = capsys.readouterr().err
    assert err == "quadsim run: interrupted\n", err


def test_an_interrupt_during_the_flight_leaves_nothing(tmp_path, monkeypatch, capsys):
    from quadsim.loop import rollout as sim

    fly = sim.Rollout.run

    def interrupted_at_step_50(self, on_step=None):
        def observer(k, *args):
            if k == 50:
                raise KeyboardInterrupt
        return fly(self, on_step=observer)

    monkeypatch.setattr(sim.Rollout, "run", interrupted_at_step_50)
    argv, _ = _run_with_outputs(tmp_path)
    _interrupted(capsys, argv)
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("stage", ["recording", "table", "plot"])
def test_an_interrupt_while_writing_any_output_leaves_none_of_them(stage, tmp_path, monkeypatch, capsys):
    """The review's finding: k.rrd complete, k.csv missing. Each file is written to a temporary
    file first; an interrupt while writing any of them removes every one."""
    from quadsim.report import export, plotting
    from quadsim.viz import log as rerun_log

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    target = {"recording": (rerun_log, "log_rollout"), "table": (export, "_write_csv"),
              "plot": (plotting, "_plt")}[stage]
    if stage == "plot":
        real = plotting._plt
        calls = iter(range(10))
        monkeypatch.setattr(plotting, "_plt", lambda: real() if next(calls) == 0 else interrupt())
    else:
        monkeypatch.setattr(*target, interrupt)
    argv, _ = _run_with_outputs(tmp_path)
    _interrupted(capsys, argv)
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_an_ending_signal_while_publishing_undoes_what_was_published(tmp_path, monkeypatch, capsys, sig):
    """A SIGINT (or SIGTERM, SIGHUP) that arrives after the first file is linked is held until
    all are linked, then undoes them: one line, exit 128 + the signal, no output, no temporary
    file."""
    link = outputs._link_new
    count = iter(range(10))

    def link_then_signal(*args):
        stat = link(*args)
        if next(count) == 0:
            signal.raise_signal(sig)  # the handler runs before this returns
        return stat

    monkeypatch.setattr(outputs, "_link_new", link_then_signal)
    argv, _ = _run_with_outputs(tmp_path)
    assert cli.main(argv) == 128 + sig
    how = "interrupted" if sig == signal.SIGINT else f"interrupted by {sig.name}"
    assert capsys.readouterr().err == f"quadsim run: {how}\n"
    assert _listing(tmp_path) == []


def test_a_sigint_after_publishing_is_too_late(tmp_path, monkeypatch, capsys):
    """Once every file is published the run has finished: a Ctrl-C while the summary is printed
    changes nothing (exit 0, every file whole), and the usual handler is back afterwards."""
    from quadsim.cli import run as run_cmd
    from quadsim.report.export import read_table

    summary = run_cmd.format_summary

    def sigint_then_summary(s):
        signal.raise_signal(signal.SIGINT)
        return summary(s)

    monkeypatch.setattr(run_cmd, "format_summary", sigint_then_summary)
    handler = signal.getsignal(signal.SIGINT)
    argv, files = _run_with_outputs(tmp_path)
    assert cli.main(argv) == 0
    assert "flight completed" in capsys.readouterr().out
    assert _listing(tmp_path) == ["k.csv", "k.png", "k.rrd"]
    assert len(read_table(files[1])["t"]) == 201
    assert signal.getsignal(signal.SIGINT) is handler


def test_replay_summary_and_export_together_do_both(recording, tmp_path, capsys):
    """The review's finding: --summary with --export silently skipped the summary."""
    out = tmp_path / "f.csv"
    assert cli.main(["replay", str(recording), "--summary", "--export", str(out)]) == 0
    text = capsys.readouterr().out
    assert "time range: 0.000 s to 0.200 s" in text and f"wrote 201 rows x 25 columns to {out}" in text
    assert out.read_bytes().startswith(b"t,x,y,z,")


def test_the_program_ignores_a_ctrl_c_once_its_files_are_published(tmp_path, monkeypatch, capsys):
    """As the ``quadsim`` program (no argv), SIGINT is left ignored from publishing on, so
    neither the command's return nor the interpreter's exit can be interrupted."""
    from quadsim.cli import run as run_cmd

    summary = run_cmd.format_summary

    def sigint_then_summary(s):
        signal.raise_signal(signal.SIGINT)
        return summary(s)

    monkeypatch.setattr(run_cmd, "format_summary", sigint_then_summary)
    argv, _ = _run_with_outputs(tmp_path)
    monkeypatch.setattr("sys.argv", ["quadsim", *argv])
    previous = signal.getsignal(signal.SIGINT)
    try:
        assert cli.main() == 0
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert _listing(tmp_path) == ["k.csv", "k.png", "k.rrd"]
    capsys.readouterr()


def test_an_interrupt_that_left_a_string_exec_still_exits_130(tmp_path):
    """CPython marks a KeyboardInterrupt that leaves a string exec() (dataclasses build methods
    that way, so a Ctrl-C during an import often does) as unhandled even once caught, and under
    ``python -m`` then dies by SIGINT (exit -2) instead of exiting 130. Here the interrupt comes
    from a plugin file's import, at a known point."""
    import subprocess
    import sys

    plugin = tmp_path / "interrupted.py"
    plugin.write_text('exec("raise KeyboardInterrupt")\n')
    repo = Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "quadsim", "run", "--plugin", str(plugin), *SHORT,
                           "--export", str(tmp_path / "k.csv")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert (proc.returncode, proc.stderr) == (130, "quadsim run: interrupted\n")
    assert _listing(tmp_path) == ["interrupted.py"]


@pytest.mark.parametrize("published", [True, False])
def test_the_programs_outputs_leave_sigint_ignored_only_once_published(published, tmp_path):
    previous = signal.getsignal(signal.SIGINT)
    try:
        with Outputs(ignore_late_interrupts=True) as outs:
            with new_file(tmp_path / "f.csv", outs) as tmp:
                tmp.write_text("x")
            if published:
                outs.publish()
        assert signal.getsignal(signal.SIGINT) is (signal.SIG_IGN if published else previous)
        assert _listing(tmp_path) == (["f.csv"] if published else [])
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_a_c_callback_could_not_raise_still_ends_as_an_interrupt(tmp_path, monkeypatch, capsys):
    """llvmlite calls back into Python while numba compiles; a KeyboardInterrupt there cannot
    propagate (Python reports it as unraisable) and numba then fails with a RuntimeError. The
    program counts it as the interrupt it was: one line, 130, no output; and the complaints of
    objects the Ctrl-C left half-built stay quiet."""
    import gc
    import sys

    from quadsim.loop import rollout as sim

    class InterruptedCallback:
        def __del__(self):
            raise KeyboardInterrupt

    class HalfBuilt:
        def __del__(self):
            raise AttributeError("'HalfBuilt' object has no attribute '_ptr'")

    def compile_fails(self, on_step=None):
        InterruptedCallback()  # collected at once: the unraisable KeyboardInterrupt
        gc.collect()
        raise RuntimeError("no compiled object yet for <Library 'step'>")

    monkeypatch.setattr(sim.Rollout, "run", compile_fails)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # restored afterwards
    argv, _ = _run_with_outputs(tmp_path)
    monkeypatch.setattr(sys, "argv", ["quadsim", *argv])
    previous = signal.getsignal(signal.SIGINT)
    try:
        assert cli.main() == 130
        HalfBuilt()
        gc.collect()
    finally:
        signal.signal(signal.SIGINT, previous)
    assert capsys.readouterr().err == "quadsim run: interrupted\n"
    assert _listing(tmp_path) == []
