"""The results database: SQLite table ``rollouts``, one row per configuration (see :mod:`quadsim.campaign`)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import sqlite3
from pathlib import Path
from typing import Any

from quadsim.campaign.spec import Configuration
from quadsim.errors import ConfigError
from quadsim.outputs import Outputs, new_file

#: Columns of ``rollouts`` after key/template/axes/config/status/error: the summarise() keys
#: and how each is stored. Keys summarise() adds later get a JSON text column automatically.
METRIC_COLUMNS: dict[str, str] = {
    "controller": "text", "faults": "json", "duration": "real", "rotor_direction": "text",
    "climb": "real", "seed": "integer", "control_rate": "real", "diverged": "bool",
    "diverged_at": "real", "diverged_reason": "text", "flight_time": "real",
    "max_position_error_after_fault": "real", "final_position_error": "real",
    "rms_position_error": "real", "max_altitude_loss": "real", "command_chatter": "real",
    "active_model": "json", "final_model": "integer", "switch_count": "integer",
    "first_switch_delay": "real", "hover_feasible": "bool", "hover_margin": "real", "wall_time": "real",
}
_SQL_TYPES = {"text": "TEXT", "json": "TEXT", "real": "REAL", "integer": "INTEGER", "bool": "INTEGER"}
BASE_COLUMNS = ("key", "template", "axes", "config", "status", "error")
#: Scenario echoes that an error row still carries (what was to be flown).
_ECHO = ("controller", "faults", "duration", "rotor_direction", "climb", "seed", "control_rate")


def _kind(column: str) -> str:
    if column in ("axes", "config"):
        return "json"
    if column in BASE_COLUMNS:
        return "text"
    return METRIC_COLUMNS.get(column, "json")


def _encode(kind: str, value: Any) -> Any:
    if value is None:
        return None
    if kind == "json":
        return json.dumps(value)
    if kind == "bool":
        return int(bool(value))
    return value


def _decode(kind: str, value: Any) -> Any:
    if value is None:
        return None
    if kind == "json":
        return json.loads(value)
    if kind == "bool":
        return bool(value)
    return value


class ResultsDB:
    """The campaign's SQLite file: table ``rollouts``, one row per configuration.

    Nothing in a file that is refused is changed: a file that is not SQLite, a ``rollouts``
    table that is not a campaign's, or (unless ``allow_other_tables``) a database holding other
    tables is a ConfigError before any write.

    Args:
        path: the database file.
        create: create it (or the table) if missing, for writing; False opens an existing
            database read-only (``--summary``), which must hold a campaign's ``rollouts``.
        allow_other_tables: accept a database that also holds other applications' tables
            (the campaign adds its table ``rollouts`` beside them).
        need_table: with ``create=False``, whether the table must exist (False: only the
            checks, as :func:`check_database` does).
        lock: take the file for this campaign (:meth:`lock`) before writing anything to it.
    """

    def __init__(self, path: str | Path, create: bool = True, allow_other_tables: bool = False,
                 *, need_table: bool = True, lock: bool = False):
        self.path = Path(path)
        self._lock_fd: int | None = None
        self._writable = False
        if not create and not self.path.is_file():
            raise ConfigError(f"results database {self.path} does not exist")
        if create and not self.path.parent.is_dir():
            raise ConfigError(f"{self.path}: directory {self.path.parent} does not exist")
        if create and self.path.exists() and not self.path.is_file():
            raise ConfigError(f"{self.path}: exists and is not a file")
        try:
            if create:
                self.conn = sqlite3.connect(str(self.path), timeout=60.0, isolation_level=None)
            else:
                uri = self.path.resolve().as_uri() + "?mode=ro"
                self.conn = sqlite3.connect(uri, uri=True, timeout=60.0, isolation_level=None)
            tables = [r[0] for r in self.conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name")]
            self.columns = [r[1] for r in self.conn.execute("PRAGMA table_info(rollouts)")]
        except sqlite3.DatabaseError as exc:
            self._close_quietly()
            raise ConfigError(f"cannot use {self.path} as a results database: {exc}") from None
        try:
            if "rollouts" in tables:
                missing = [c for c in BASE_COLUMNS if c not in self.columns]
                if missing:
                    raise ConfigError(f"{self.path}: its table 'rollouts' is not a campaign's (no {missing[0]!r})")
            elif not create and need_table:
                raise ConfigError(f"{self.path}: not a campaign's results database (no table 'rollouts')")
            others = [t for t in tables if t != "rollouts"]
            if (create or not need_table) and others and not allow_other_tables:
                raise ConfigError(f"{self.path} holds tables of another application ({', '.join(others[:3])}"
                                  f"{', ...' if len(others) > 3 else ''}); give --out a new file, or "
                                  "--allow-other-tables to add the table 'rollouts' beside them")
        except ConfigError:
            self._close_quietly()
            raise
        if not create:
            return
        if lock:
            try:
                self.lock()
            except ConfigError:
                self._close_quietly()
                raise
        try:
            self.conn.execute("PRAGMA journal_mode=WAL")  # readers (progress monitors) never block the writer
            self.conn.execute(
                "CREATE TABLE IF NOT EXISTS rollouts (key TEXT PRIMARY KEY, template TEXT, axes TEXT, "
                "config TEXT NOT NULL, status TEXT NOT NULL CHECK (status IN ('ok', 'diverged', 'error')), "
                "error TEXT, " + ", ".join(f'"{c}" {_SQL_TYPES[k]}' for c, k in METRIC_COLUMNS.items()) + ")"
            )
            self.columns = [r[1] for r in self.conn.execute("PRAGMA table_info(rollouts)")]
        except sqlite3.DatabaseError as exc:
            self._close_quietly()
            raise ConfigError(f"cannot use {self.path} as a results database: {exc}") from None
        self._writable = True

    def _close_quietly(self) -> None:
        conn = getattr(self, "conn", None)
        if conn is not None:
            conn.close()

    def lock(self) -> None:
        """Take this database for one campaign: an exclusive advisory lock (``flock``) on the
        file, held until :meth:`close` or the process ends (a killed campaign's lock goes with
        it). A second campaign on the same file gets a ConfigError instead of flying the same
        rows; readers (``--summary``) are not blocked."""
        import fcntl

        fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ConfigError(f"{self.path} is in use by another quadsim campaign (locked); wait for it to "
                              "finish, or give --out another file") from None
        self._lock_fd = fd

    def close(self) -> None:
        if self._writable and self._lock_fd is not None:
            # The campaign that wrote the file leaves it with a rollback journal: the -wal and
            # -shm files go, and a later read-only open (--summary) creates none beside it.
            # A reader still connected keeps WAL on (SQLite refuses the switch): nothing lost.
            self.conn.execute("PRAGMA busy_timeout = 0")
            with contextlib.suppress(sqlite3.DatabaseError):
                self.conn.execute("PRAGMA journal_mode=DELETE")
        self.conn.close()
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the lock
            self._lock_fd = None

    def __enter__(self) -> ResultsDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def keys(self) -> set[str]:
        """Keys of the configurations already recorded."""
        return {r[0] for r in self.conn.execute("SELECT key FROM rollouts")}

    def insert(self, conf: Configuration, outcome: dict[str, Any]) -> bool:
        """Record one finished rollout in its own transaction; an existing row is left as it is.

        Returns:
            True if the row was added, False if the key was already present.
        """
        summary = outcome.get("summary")
        if summary is None:
            sc = conf.config["scenario"]
            summary = {k: sc[k] for k in _ECHO}
        row: dict[str, Any] = {"key": conf.key, "template": conf.template, "axes": json.dumps(conf.axes),
                               "config": json.dumps(conf.config, sort_keys=True), "status": outcome["status"],
                               "error": outcome.get("error")}
        for name, value in summary.items():
            if not name.isidentifier():
                raise ValueError(f"metric name {name!r} cannot be a column")
            row[name] = _encode(_kind(name), value)
        cols = list(row)
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            for c in cols:
                if c not in self.columns:
                    self.conn.execute(f'ALTER TABLE rollouts ADD COLUMN "{c}" TEXT')
                    self.columns.append(c)
            cur = self.conn.execute(
                f"INSERT OR IGNORE INTO rollouts ({', '.join(f'{chr(34)}{c}{chr(34)}' for c in cols)}) "
                f"VALUES ({', '.join('?' for _ in cols)})", [row[c] for c in cols])
            self.conn.execute("COMMIT")
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise
        return cur.rowcount == 1

    def raw_rows(self) -> tuple[list[str], list[tuple]]:
        """(column names, rows as stored), in insertion order."""
        cur = self.conn.execute("SELECT * FROM rollouts ORDER BY rowid")
        return [d[0] for d in cur.description], cur.fetchall()

    def rows(self) -> list[dict[str, Any]]:
        """Every row decoded: booleans as bool, JSON columns parsed (metrics as summarise() gives them)."""
        names, raw = self.raw_rows()
        kinds = [_kind(n) for n in names]
        return [{n: _decode(k, v) for n, k, v in zip(names, kinds, r)} for r in raw]

    def export_csv(self, path: str | Path, *, outputs: Outputs | None = None) -> int:
        """Write every row as stored (JSON text, 0/1 booleans) to the new CSV file ``path`` (with
        ``outputs``: published with the command's other files); returns the row count."""
        names, raw = self.raw_rows()
        with new_file(path, outputs) as tmp, open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            writer.writerows(raw)
        return len(raw)


def check_database(path: str | Path, allow_other_tables: bool = False) -> set[str]:
    """The checks :class:`ResultsDB` makes of an existing results file, made read-only (nothing
    is created or changed): ConfigError if ``path`` could not be a campaign's database. Returns
    the keys it holds already (none for a new file)."""
    p = Path(path)
    if p.is_file() and p.stat().st_size > 0:
        with ResultsDB(p, create=False, allow_other_tables=allow_other_tables, need_table=False) as db:
            return db.keys() if db.columns else set()
    return set()


def metrics_of(row: dict[str, Any]) -> dict[str, Any]:
    """The summarise() part of a decoded row (what ``quadsim run --json`` prints)."""
    return {k: v for k, v in row.items() if k not in BASE_COLUMNS}
