"""Nothing of the user's is lost: hostile folders, logs and databases (issue 21, items 1, 2, 6).

- ``quadsim paper --out DIR`` trusts a manifest it finds in DIR only for names it writes, inside
  DIR, regular files: a planted manifest deletes nothing else (its flights are stubbed here:
  only the output stage runs).
- MuJoCo's own log never opens MUJOCO_LOG.TXT, even through a symlink of that name, and its
  warning about a NaN in a model follows quadsim's one-line error into it, never before it.
- A campaign database that quadsim did not make, or whose rows were edited by hand, is refused
  in one line naming the row, before anything is written to it; a new one never takes over a
  journal-named file beside it.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from quadsim.cli import app as cli
from quadsim.errors import ConfigError, ModelError

from tests.helpers import serial_local_pool

ROOT = Path(__file__).resolve().parent.parent
MINE = b"my own notes \x00\xff\n"


def one_line_error(capsys, argv, *needles) -> str:
    """cli.main(argv) exits 2 with exactly one line on stderr holding every needle."""
    assert cli.main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("quadsim ") and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


def snapshot(d: Path) -> dict[str, object]:
    """Every entry under ``d`` (not following symlinks): file bytes, link targets, directories."""
    out: dict[str, object] = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root) / name
            rel = str(p.relative_to(d))
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = p.read_bytes()
    return out


# --------------------------------------------------------------------------- paper --out manifest


@pytest.fixture
def stub_paper(monkeypatch):
    """``quadsim paper`` with its flights stubbed: it writes REPORT.md, summary.json and one
    figure as the real command does (through a fresh directory and place_outputs). Returns the
    list of calls that would have flown, which a refused --out must leave empty."""
    from quadsim.report import envelope, paper

    flown: list[str] = []

    class Env:
        flights = 0
        wall_time = 0.0

    def figures(results, out):
        (out / "fig04_tracking_loss.png").write_bytes(b"new figure")
        return {"fig04_tracking_loss.png": "Fig. 4"}

    def runs(model=None):
        flown.append("paper runs")
        return []

    serial_local_pool(monkeypatch)
    monkeypatch.setattr(paper, "_vehicle_facts", lambda model: {})
    monkeypatch.setattr(paper, "paper_runs", runs)
    monkeypatch.setattr(paper, "sweep_runs", lambda model: [])
    monkeypatch.setattr(paper, "write_figures", figures)
    monkeypatch.setattr(paper, "write_sweep_figure", lambda sweep, out: {})
    monkeypatch.setattr(paper, "evaluate_claims", lambda summaries, *unit: [])
    monkeypatch.setattr(paper, "evaluate_sweep", lambda sweep: [])
    monkeypatch.setattr(paper, "vehicle_claims", lambda summaries, facts: [])
    monkeypatch.setattr(paper, "render_report", lambda *a: "new report\n")
    monkeypatch.setattr(envelope, "fly", lambda pool, model, on_progress=None: Env())
    monkeypatch.setattr(envelope, "write_figure", lambda env, out: {})
    monkeypatch.setattr(envelope, "summary_keys", lambda env: {})
    monkeypatch.setattr(envelope, "render_section", lambda *a: "")
    from quadsim.report import manoeuvre

    monkeypatch.setattr(manoeuvre, "fly",
                        lambda pool, fly_one=None, on_progress=None: manoeuvre.Outcome({}, 0.0))
    from quadsim.report import paper_robustness

    monkeypatch.setattr(paper_robustness, "fly", lambda workers, model=None, on_progress=None: None)
    return flown


def plant_manifest(out: Path, files: list[str], dirs: list[str] = ()) -> None:
    out.mkdir(exist_ok=True)
    (out / ".quadsim-paper.json").write_text(json.dumps({"written_by": "quadsim paper", "files": files,
                                                         "dirs": list(dirs)}))


def test_a_planted_manifest_naming_paths_outside_out_deletes_nothing_and_is_named_in_one_warning(
        tmp_path, stub_paper, capsys):
    (tmp_path / "notes.txt").write_bytes(MINE)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "thesis.tex").write_bytes(MINE)
    (tmp_path / "empty_a").mkdir()
    (elsewhere / "empty_b").mkdir()
    out = tmp_path / "paper_out"
    plant_manifest(out, ["../notes.txt", str(elsewhere / "thesis.tex"), "REPORT.md", "summary.json"],
                   ["../empty_a", str(elsewhere / "empty_b")])
    (out / "REPORT.md").write_text("an earlier run's report")  # listed and quadsim's: replaced
    outside = {k: v for k, v in snapshot(tmp_path).items() if not k.startswith("paper_out")}
    assert cli.main(["paper", "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    warning_lines = [line for line in err.splitlines() if "warning" in line]
    assert len(warning_lines) == 1, err
    assert warning_lines[0].startswith("quadsim paper: warning: --out ") and "lists 4 entries" in warning_lines[0]
    assert "../notes.txt" in warning_lines[0] and "left alone" in warning_lines[0]
    assert {k: v for k, v in snapshot(tmp_path).items() if not k.startswith("paper_out")} == outside
    assert (out / "REPORT.md").read_text() == "new report\n"
    manifest = json.loads((out / ".quadsim-paper.json").read_text())
    assert manifest["files"] == ["REPORT.md", "fig04_tracking_loss.png", "summary.json"] and manifest["dirs"] == []


def test_a_users_file_the_manifest_lists_is_refused_before_any_flight_and_kept(tmp_path, stub_paper, capsys):
    out = tmp_path / "paper_out"
    plant_manifest(out, ["keep.txt", "REPORT.md"])
    (out / "keep.txt").write_bytes(MINE)
    (out / "REPORT.md").write_text("an earlier run's report")
    before = snapshot(tmp_path)
    one_line_error(capsys, ["paper", "--out", out, "--workers", "1"],
                   "holds files quadsim did not write (keep.txt, listed in .quadsim-paper.json but not a file "
                   "quadsim paper writes)")
    assert snapshot(tmp_path) == before and stub_paper == []


def test_symlinks_in_out_are_never_followed_or_removed(tmp_path, stub_paper, capsys):
    (tmp_path / "notes.txt").write_bytes(MINE)
    theirs = tmp_path / "their_recordings"
    theirs.mkdir()
    (theirs / "a_l1.rrd").write_bytes(MINE)
    out = tmp_path / "paper_out"
    plant_manifest(out, ["envelope.png", "recordings/a_l1.rrd"], ["recordings"])
    (out / "envelope.png").symlink_to("../notes.txt")
    (out / "recordings").symlink_to(theirs)
    before = snapshot(tmp_path)
    one_line_error(capsys, ["paper", "--out", out, "--workers", "1"], "holds files quadsim did not write (envelope.png")
    assert snapshot(tmp_path) == before and stub_paper == []


def test_a_file_replaced_by_a_symlink_during_the_run_is_not_followed(tmp_path):
    """The check before the flights trusts a regular file; if it is a symlink by the time the
    stale files are removed, it is left (and its target too)."""
    from quadsim.report.paper import check_out_dir, place_outputs

    (tmp_path / "notes.txt").write_bytes(MINE)
    out = tmp_path / "paper_out"
    plant_manifest(out, ["old_figure.png", "REPORT.md"])
    (out / "old_figure.png").write_bytes(b"figure")
    (out / "REPORT.md").write_text("old")
    previous = check_out_dir(out)
    assert previous == ({"old_figure.png", "REPORT.md"}, set())
    (out / "old_figure.png").unlink()
    (out / "old_figure.png").symlink_to("../notes.txt")
    fresh = tmp_path / ".paper-fresh"
    fresh.mkdir()
    (fresh / "REPORT.md").write_text("new")
    place_outputs(fresh, out, previous)
    assert (tmp_path / "notes.txt").read_bytes() == MINE and os.readlink(out / "old_figure.png") == "../notes.txt"
    assert (out / "REPORT.md").read_text() == "new" and not fresh.exists()


@pytest.mark.parametrize("entry", [
    "../notes.txt", "/etc/hostname", "sub/../../notes.txt", "./REPORT.md", "recordings/../../notes.txt",
    "REPORT.md/", "", "notes\x00.png", "x" * 5000 + ".png", "notes.txt", "recordings/deep/a.rrd", "Photo.PNG",
])
def test_every_hostile_manifest_entry_is_named_and_none_is_trusted(tmp_path, entry):
    from quadsim.report.paper import ManifestWarning, check_out_dir

    (tmp_path / "notes.txt").write_bytes(MINE)
    out = tmp_path / "paper_out"
    plant_manifest(out, [entry], [entry])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert check_out_dir(out) == (set(), set())
    assert [w.category for w in caught] == [ManifestWarning]
    message = str(caught[0].message)
    assert "lists 1 entry" in message and "\n" not in message and "\0" not in message and len(message) < 300
    if entry and entry.isprintable() and len(entry) < 60:
        assert f"({entry})" in message
    assert (tmp_path / "notes.txt").read_bytes() == MINE


# --------------------------------------------------------------------------- MuJoCo's log


def nan_models(d: Path) -> tuple[Path, Path]:
    """Copies of the X-pro: one with a NaN in its initial position (it loads; MuJoCo warns
    "XML contains a 'NaN'"), one with a NaN mass (MuJoCo warns, then refuses to compile)."""
    src = ROOT / "assets" / "draganfly_xpro"
    shutil.copy(src / "scene.xml", d / "scene.xml")
    text = (src / "xpro.xml").read_text()
    assert '<body name="xpro" pos="0 0 2"' in text and 'mass="2.356"' in text
    (d / "nan_pos.xml").write_text(text.replace('<body name="xpro" pos="0 0 2"', '<body name="xpro" pos="0 0 nan"'))
    (d / "nan_mass.xml").write_text(text.replace('mass="2.356"', 'mass="nan"'))
    return d / "nan_pos.xml", d / "nan_mass.xml"


def quadsim_in(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """The program itself, in a fresh interpreter, in ``cwd`` (this worktree's modules)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "quadsim", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture
def log_trap(tmp_path) -> Path:
    """A working directory whose MUJOCO_LOG.TXT is a symlink to the user's notes."""
    (tmp_path / "notes.txt").write_bytes(MINE)
    (tmp_path / "MUJOCO_LOG.TXT").symlink_to("notes.txt")
    return tmp_path


def assert_untouched(d: Path, extra: tuple[str, ...] = ()) -> None:
    assert (d / "notes.txt").read_bytes() == MINE
    assert os.readlink(d / "MUJOCO_LOG.TXT") == "notes.txt"
    assert sorted(os.listdir(d)) == sorted(["MUJOCO_LOG.TXT", "notes.txt", "scene.xml", "nan_pos.xml",
                                            "nan_mass.xml", *extra])


@pytest.mark.parametrize("command", [
    ["vehicle", "{m}"],
    ["run", "--duration", "0.05", "--model", "{m}"],
    ["compare", "--duration", "0.05", "--model", "{m}"],
    ["paper", "--model", "{m}", "--out", "paper_out", "--workers", "1"],
])
def test_a_model_mujoco_refuses_is_one_line_with_mujocos_warning_in_it_and_no_log(log_trap, command):
    _, nan_mass = nan_models(log_trap)
    got = quadsim_in(log_trap, *[a.replace("{m}", str(nan_mass)) for a in command])
    assert got.returncode == 2, got.stderr
    assert got.stderr.count("\n") == 1 and got.stderr.startswith(f"quadsim {command[0]}: error: cannot compile model")
    assert "(MuJoCo warned: XML contains a 'NaN'. Please check it carefully.)" in got.stderr
    assert_untouched(log_trap)


@pytest.mark.parametrize("command", [
    ["vehicle", "{m}"],
    ["run", "--duration", "0.05", "--model", "{m}"],
    ["compare", "--duration", "0.05", "--model", "{m}"],
])
def test_mujocos_warning_on_a_model_it_loads_is_one_line_on_stderr_and_no_log(log_trap, command):
    nan_pos, _ = nan_models(log_trap)
    got = quadsim_in(log_trap, *[a.replace("{m}", str(nan_pos)) for a in command])
    assert got.returncode == 0, got.stderr
    assert "MuJoCo warning: XML contains a 'NaN'. Please check it carefully.\n" in got.stderr, got.stderr
    assert_untouched(log_trap)


def test_mujoco_imported_anywhere_after_quadsim_writes_no_log(log_trap):
    """No quadsim module that loads models is imported: the handlers come with mujoco's import."""
    nan_pos, _ = nan_models(log_trap)
    code = ("import quadsim, sys, mujoco\n"
            "assert 'quadsim.plant.physics' not in sys.modules and 'quadsim.vehicle.model' not in sys.modules\n"
            f"mujoco.MjModel.from_xml_path({str(nan_pos)!r})\n"
            f"mujoco.MjModel.from_xml_string({NAN_XML!r})\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    got = subprocess.run([sys.executable, "-c", code], cwd=log_trap, env=env, capture_output=True, text=True,
                         timeout=300)
    assert got.returncode == 0, got.stderr
    assert got.stderr.count("MuJoCo warning: XML contains a 'NaN'") == 2, got.stderr
    assert_untouched(log_trap)


NAN_XML = '<mujoco><worldbody><body pos="0 0 nan"><geom size="1"/></body></worldbody></mujoco>'
NAN_WARNING = "XML contains a 'NaN'. Please check it carefully."


def test_held_warnings_join_a_quadsim_error_or_follow_the_block(caplog):
    import mujoco

    from quadsim import mujoco_log

    with pytest.raises(ModelError, match=r"^no good \(MuJoCo warned: XML contains a 'NaN'\. Please check it carefully\.\)$"):
        with mujoco_log.held():
            mujoco.MjModel.from_xml_string(NAN_XML)
            mujoco.MjModel.from_xml_string(NAN_XML)  # the same warning twice is said once
            raise ModelError("no good")
    assert caplog.records == []
    with mujoco_log.held() as notes:
        mujoco.MjModel.from_xml_string(NAN_XML)
        assert notes == [NAN_WARNING] and caplog.records == []
    assert [r.getMessage() for r in caplog.records] == [f"MuJoCo warning: {NAN_WARNING}"]
    assert mujoco.MjLogConfig.get().logto_file == 0


# --------------------------------------------------------------------------- campaign databases

TINY = 'duration = 0.05\ncontrollers = ["lqr"]\nfaults = ["none", "loe:rotor={rotor},factor=0.5@0.02"]\n' \
       '[axes]\nrotor = [1, 2]\n'


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> tuple[Path, Path]:
    """(spec, database) of a campaign of three short rows, flown in this process."""
    from quadsim.campaign import ResultsDB, load_campaign, run_config

    d = tmp_path_factory.mktemp("made")
    spec = d / "tiny.toml"
    spec.write_text(TINY)
    db = d / "made.sqlite"
    with ResultsDB(db, lock=True) as results:  # closed as a campaign closes it (rollback journal)
        for conf in load_campaign(spec).configurations:
            outcome = run_config(conf.config)
            assert outcome["status"] == "ok", outcome
            results.insert(conf, outcome)
    return spec, db


@pytest.fixture
def copy_of(made, tmp_path):
    def _copy(edit: str | None = None) -> Path:
        db = tmp_path / "results.sqlite"
        shutil.copy(made[1], db)
        if edit:
            con = sqlite3.connect(db)
            con.executescript(edit)
            con.commit()
            con.close()
        return db
    return _copy


def key_of_row(db: Path, rowid: int) -> str:
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT key FROM rollouts WHERE rowid = ?", (rowid,)).fetchone()[0]
    finally:
        con.close()


@pytest.fixture
def no_flight(monkeypatch):
    from quadsim.cli import campaign as campaign_cli

    def forbidden(*a, **k):
        raise AssertionError("a refused database must be refused before any rollout")

    monkeypatch.setattr(campaign_cli, "run_campaign", forbidden)
    monkeypatch.setattr(campaign_cli, "_Executor", forbidden)


BAD_ROWS = {
    "axes not JSON": ("UPDATE rollouts SET axes = '{oops' WHERE rowid = 2", "column 'axes' is not JSON ('{oops')"),
    "faults not JSON": ("UPDATE rollouts SET faults = '[1,' WHERE rowid = 2", "column 'faults' is not JSON ('[1,')"),
    "axes a list": ("UPDATE rollouts SET axes = '[1]' WHERE rowid = 2", "column 'axes' is '[1]', not a JSON object"),
    "text in a number column": ("UPDATE rollouts SET final_position_error = 'small' WHERE rowid = 2",
                                "column 'final_position_error' is 'small', not a number"),
    "text in an integer column": ("UPDATE rollouts SET seed = 'zero' WHERE rowid = 2",
                                  "column 'seed' is 'zero', not an integer"),
    "a flag that is not 0/1": ("UPDATE rollouts SET diverged = 'yes' WHERE rowid = 2",
                               "column 'diverged' is 'yes', not 0 or 1"),
    "a blob": ("UPDATE rollouts SET config = X'00FF' WHERE rowid = 2", "column 'config' is b'\\x00\\xff', not JSON"),
    "no controller": ("UPDATE rollouts SET controller = NULL WHERE rowid = 2", "column 'controller' is empty"),
}


def _surfaces(spec: Path, db: Path, tmp_path: Path) -> list[list]:
    """Every command that reads a database: resume, --summary, --export, --heatmap."""
    return [["campaign", spec, "--out", db, "--workers", "1"], ["campaign", "--summary", db],
            ["campaign", "--summary", db, "--export", tmp_path / "rows.csv"],
            ["campaign", "--summary", db, "--heatmap", tmp_path / "map.png"],
            ["campaign", spec, "--out", db, "--workers", "1", "--export", tmp_path / "rows.csv"]]


@pytest.mark.parametrize("case", list(BAD_ROWS))
def test_a_hand_edited_row_is_named_by_its_key_and_nothing_is_written(case, made, copy_of, tmp_path, no_flight,
                                                                       capsys):
    edit, message = BAD_ROWS[case]
    db = copy_of(edit)
    key = key_of_row(db, 2)
    before = snapshot(tmp_path)
    for argv in _surfaces(made[0], db, tmp_path):
        one_line_error(capsys, argv, f"results.sqlite: row {key}: {message}", "fix or delete that row")
        assert snapshot(tmp_path) == before, argv


def test_a_row_without_a_key_is_named_by_its_rowid(made, copy_of, tmp_path, no_flight, capsys):
    db = copy_of("UPDATE rollouts SET key = NULL WHERE rowid = 3")
    before = snapshot(tmp_path)
    for argv in _surfaces(made[0], db, tmp_path):
        one_line_error(capsys, argv, "the row with no key (rowid 3): column 'key' is empty (NULL)")
        assert snapshot(tmp_path) == before, argv


@pytest.mark.parametrize("edit, message", [
    ("ALTER TABLE rollouts DROP COLUMN controller", "its table 'rollouts' has no column 'controller'"),
    ("ALTER TABLE rollouts DROP COLUMN final_position_error", "has no column 'final_position_error'"),
    ("ALTER TABLE rollouts DROP COLUMN final_position_error; ALTER TABLE rollouts ADD COLUMN final_position_error TEXT",
     "column 'final_position_error' of its table 'rollouts' is declared TEXT, quadsim writes REAL there"),
    ("ALTER TABLE rollouts DROP COLUMN axes", "its table 'rollouts' is not a campaign's (no 'axes')"),
    ("CREATE TABLE copy AS SELECT * FROM rollouts; DROP TABLE rollouts; ALTER TABLE copy RENAME TO rollouts",
     "its table 'rollouts' is not a campaign's ('key' is not its primary key)"),  # a copy made by hand
])
def test_a_dropped_or_changed_column_is_refused_before_anything_is_written(edit, message, made, copy_of, tmp_path,
                                                                           no_flight, capsys):
    db = copy_of(edit)
    before = snapshot(tmp_path)
    for argv in _surfaces(made[0], db, tmp_path):
        one_line_error(capsys, argv, message)
        assert snapshot(tmp_path) == before, argv


def test_a_column_added_by_hand_is_kept_and_read_as_stored(made, copy_of, tmp_path, capsys):
    from quadsim.campaign import ResultsDB

    db = copy_of("ALTER TABLE rollouts ADD COLUMN note INTEGER; UPDATE rollouts SET note = 5;"
                 "ALTER TABLE rollouts ADD COLUMN remark TEXT; UPDATE rollouts SET remark = 'not {json'")
    assert cli.main(["campaign", "--summary", str(db), "--export", str(tmp_path / "rows.csv")]) == 0
    out = capsys.readouterr().out
    assert "exported 3 rows" in out and "lqr" in out
    header, *rows = (tmp_path / "rows.csv").read_text().splitlines()
    assert header.endswith(",note,remark") and all(r.endswith(",5,not {json") for r in rows)
    with ResultsDB(db, create=False) as results:
        assert {(r["note"], r["remark"]) for r in results.rows()} == {(5, "not {json")}


@pytest.mark.parametrize("side", ["-wal", "-journal", "-shm"])
def test_a_new_database_never_takes_over_a_journal_named_file_beside_it(side, made, tmp_path, no_flight, capsys):
    from quadsim.campaign import ResultsDB

    (tmp_path / f"new.sqlite{side}").write_bytes(MINE)
    before = snapshot(tmp_path)
    one_line_error(capsys, ["campaign", made[0], "--out", tmp_path / "new.sqlite"],
                   f"new.sqlite{side} exists beside it, and SQLite would take it as the new database's journal")
    with pytest.raises(ConfigError, match=f"new.sqlite{side} exists beside it"):
        ResultsDB(tmp_path / "new.sqlite")
    assert snapshot(tmp_path) == before


def test_an_existing_empty_file_is_not_taken_for_a_new_database(made, tmp_path, no_flight, capsys):
    from quadsim.campaign import ResultsDB

    (tmp_path / "empty.sqlite").touch()
    for argv in (["campaign", made[0], "--out", tmp_path / "empty.sqlite"], ["campaign", "--summary", tmp_path / "empty.sqlite"]):
        one_line_error(capsys, argv, "exists and is empty, not a results database quadsim made")
    with pytest.raises(ConfigError, match="exists and is empty"):
        ResultsDB(tmp_path / "empty.sqlite", lock=True)
    assert sorted(os.listdir(tmp_path)) == ["empty.sqlite"] and (tmp_path / "empty.sqlite").stat().st_size == 0


@pytest.mark.parametrize("make, message", [
    ("PRAGMA user_version = 7", "is an SQLite database quadsim did not make (no table 'rollouts')"),
    ("PRAGMA application_id = 1196444487; CREATE TABLE features (id INTEGER)",
     "is another application's SQLite database (application_id 0x47504b47)"),
])
def test_an_sqlite_file_quadsim_did_not_make_is_refused(make, message, made, tmp_path, no_flight, capsys):
    db = tmp_path / "theirs.sqlite"
    con = sqlite3.connect(db)
    con.executescript(make)
    con.commit()
    con.close()
    before = snapshot(tmp_path)
    one_line_error(capsys, ["campaign", made[0], "--out", db], message, "--allow-other-tables")
    assert snapshot(tmp_path) == before


def test_a_dangling_symlink_is_not_followed_to_create_its_target(made, tmp_path, no_flight, capsys):
    (tmp_path / "results.sqlite").symlink_to("missing/elsewhere.sqlite")
    (tmp_path / "missing").mkdir()
    one_line_error(capsys, ["campaign", made[0], "--out", tmp_path / "results.sqlite"], "is a symlink to a missing file")
    assert os.listdir(tmp_path / "missing") == []


def test_quadsim_marks_its_databases_and_reads_older_ones(made, copy_of, tmp_path, capsys):
    from quadsim.campaign import ResultsDB
    from quadsim.campaign.db import APPLICATION_ID

    def app_id(db: Path) -> int:
        con = sqlite3.connect(db)
        try:
            return con.execute("PRAGMA application_id").fetchone()[0]
        finally:
            con.close()

    assert app_id(made[1]) == APPLICATION_ID
    old = copy_of("PRAGMA application_id = 0")  # as quadsim made them before the marker
    before = old.read_bytes()
    assert cli.main(["campaign", "--summary", str(old)]) == 0 and old.read_bytes() == before  # read-only
    assert "lqr" in capsys.readouterr().out
    with ResultsDB(old, lock=True) as results:  # a campaign resuming it marks it
        assert len(results.keys()) == 3
    assert app_id(old) == APPLICATION_ID


def test_a_database_that_cannot_be_read_is_not_written(copy_of):
    from quadsim.campaign import ResultsDB

    db = copy_of("UPDATE rollouts SET axes = 'nope' WHERE rowid = 1")
    before = db.read_bytes()
    with pytest.raises(ConfigError, match="column 'axes' is not JSON"):
        ResultsDB(db, lock=True)
    assert db.read_bytes() == before and sorted(os.listdir(db.parent)) == ["results.sqlite"]


def test_the_heatmap_draws_rows_lacking_an_axis_and_nan_values(made, tmp_path):
    """Two campaigns of different specs into one database: the earlier rows lack the later
    spec's axis (drawn "unset"); a NaN an edit put in an axis is a column of its own."""
    from quadsim.campaign import ResultsDB, plot_heatmap

    with ResultsDB(made[1], create=False) as results:
        loss = next(r for r in results.rows() if r["axes"])
    rows = [{**loss, "axes": axes} for axes in ({"rotor": 1}, {"rotor": 2}, {}, {"rotor": float("nan")})]
    path = tmp_path / "map.png"
    plot_heatmap(rows, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
