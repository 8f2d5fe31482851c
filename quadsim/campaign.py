"""``quadsim campaign``: headless sweeps of controllers x faults into SQLite, resumable.

A campaign spec (TOML) names the controllers, the fault templates and the axes to sweep::

    duration = 20.0                       # [s]; every Scenario key may be given (see below)
    controllers = ["l1", "mm-l1"]
    rotor_direction = "bidirectional"     # a value, or a list: then it is an axis
    faults = ["invert:rotor={rotor},factor={factor}@{onset}",
              "loe:rotor={rotor},factor=0.5@{onset}",
              "none"]                     # "none" = the fault-free flight
    seed = [0, 1]                         # any setting given as a list is an axis too

    [axes]                                # placeholders of the fault templates
    rotor = [1, 2, 3, 4]
    factor = [0.5, 1.0]
    onset = [5.0, 10.0]

    [sample]                              # optional: a seeded random subset of the grid
    size = 100
    seed = 0

    [wind]                                # optional: a steady wind (or a gust) on the plant
    velocity = [3.0, 0.0, 0.0]            # NED [m/s] (from the south here: it blows north);
                                          # a list of vectors is an axis named "wind"
    start = 10.0                          # [s], default 0
    end = 15.0                            # [s], default: to the end of the flight
    density = 1.204                       # air density [kg/m^3] for MuJoCo's fluid model

One rollout per controller x template x combination of the axes that template uses x
combination of the setting axes. Settings (the keys of :class:`~quadsim.scenario.Scenario`
but ``controller`` and ``faults``): ``duration``, ``climb``, ``climb_start``, ``climb_time``,
``rotor_direction``, ``model`` (relative to the spec file), ``seed``, ``control_rate``,
``sensor_noise``, ``unmatched``. A template may also be a list of specs (several faults in
one flight). The whole spec, every expanded fault spec and every controller design is checked
before any rollout starts; a malformed spec is one :class:`~quadsim.errors.SpecError` line.

Wind is not a Scenario setting: it is applied by this module's worker (:func:`run_config`),
which sets ``opt.density`` and ``opt.wind`` (MuJoCo's z-up world, converted from NED) on the
rollout's own model, so the vehicle's inertia-box fluid model feels drag relative to the
moving air. The wind switches on at the first control step at or after ``start`` and off at
the first one at or after ``end``. A windy row is not reproducible with ``quadsim run`` (which
has no wind flag); every other row is, flag for flag.

Results: table ``rollouts`` in SQLite, one row per configuration: ``key`` (the first 32 hex
digits of the SHA-256 of the canonical configuration JSON), ``template``, ``axes`` (JSON of the
axis values), ``config`` (JSON: the Scenario and the wind), ``status`` (``ok``, ``diverged``
or ``error``), ``error`` (one line), then one column per key of ``quadsim run --json``
(:func:`quadsim.metrics.summarise`), lists as JSON text, booleans as 0/1. Rows are written by
the parent process as each rollout finishes, one transaction per row, and never rewritten:
rerunning the same command skips every configuration already present, so a killed campaign
resumes with nothing lost and nothing duplicated (an ``error`` row is not retried either:
delete it to retry). Two templates that expand to the same configuration give one row.

Recordings: with ``--save-rrd DIR`` each rollout flown is also saved as a rerun recording
``DIR/KEY.rrd`` (KEY: its row's key) by the worker that flew it (:func:`run_config`), every
rollout or, with ``--save-rrd-for not-recovered``, only those that did not recover. Skipped
(already present) rows are not flown, so they are not recorded.

Recovery (summary table and heatmap): a flown rollout (``ok`` or ``diverged``) *recovered* if it
did not diverge and its ``final_position_error`` (mean ||p - r|| over the last 2 s) is below
:data:`RECOVERY_TOLERANCE` = 0.05 m. The recovery rate is recovered / flown; ``error`` rows are
counted apart and are not in the rate.

Execution: a local :class:`concurrent.futures.ProcessPoolExecutor` (``--workers``, default all
cores) or, with ``--executor ADDR``, a Dask distributed cluster through its concurrent.futures
executor (``Client(ADDR).get_executor()``); at most two rollouts per worker are in flight.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import hashlib
import itertools
import json
import math
import os
import sqlite3
import string
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadsim.errors import ConfigError, QuadsimError, SpecError, one_line
from quadsim.cli import output_file
from quadsim.scenario import SCENARIO_KEYS, read_toml, scenario_from_dict

#: [m] a rollout recovered if not diverged and final_position_error is below this.
RECOVERY_TOLERANCE = 0.05
#: [kg/m^3] air density used when a [wind] table gives none (ISA sea level, 20 C).
AIR_DENSITY = 1.204
#: Scenario keys a campaign may set (a value, or a list of values = an axis).
SETTING_KEYS = tuple(k for k in SCENARIO_KEYS if k not in ("controller", "faults"))
TOP_KEYS = ("controllers", "faults", "axes", "sample", "wind") + SETTING_KEYS
NO_FAULT = "none"
IN_FLIGHT_PER_WORKER = 2


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class Configuration:
    """One rollout of a campaign.

    Attributes:
        key: 32 hex digits of SHA-256 of the canonical config JSON (the row's unique key).
        controller: controller name.
        template: the fault template it came from ("none", a spec template, or several joined
            with " + ").
        axes: axis name -> value for every axis that varied for it (settings, template axes,
            "wind").
        config: {"scenario": Scenario.to_dict(), "wind": {...} (only if a wind is set)}.
    """

    key: str
    controller: str
    template: str
    axes: dict[str, Any]
    config: dict[str, Any]


def config_key(config: dict[str, Any]) -> str:
    """The unique key of a configuration: SHA-256 of its canonical JSON, 32 hex digits."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _axis_values(name: str, values: Any, source: str) -> list[Any]:
    if not isinstance(values, list) or not values:
        raise SpecError(f"{source}: axis {name!r} must be a non-empty list of values")
    for v in values:
        if not (_is_number(v) or isinstance(v, str)) or (_is_number(v) and not math.isfinite(v)):
            raise SpecError(f"{source}: axis {name!r}: {v!r} is not a finite number or a string")
    if len({json.dumps(v) for v in values}) != len(values):
        raise SpecError(f"{source}: axis {name!r} lists a value twice")
    return values


def _placeholders(template: str, source: str) -> list[str]:
    try:
        names = [name for _, name, _, _ in string.Formatter().parse(template) if name is not None]
    except ValueError as exc:
        raise SpecError(f"{source}: fault template {template!r}: {exc}") from None
    for name in names:
        if not name.isidentifier():
            raise SpecError(f"{source}: fault template {template!r}: placeholder {{{name}}} is not an axis")
    return list(dict.fromkeys(names))


@dataclass
class _Template:
    label: str
    parts: tuple[str, ...]  # fault spec templates; empty for "none"
    axes: tuple[str, ...]  # axis names used, in [axes] order


class CampaignSpec:
    """A validated campaign: its settings and the list of configurations it expands to.

    Build with :meth:`from_dict` or :func:`load_campaign`; SpecError (one line) if malformed.

    Attributes:
        configurations: every rollout, in grid order (controller, template, settings, axes),
            duplicates merged, sampled if the spec has a [sample] table.
        grid_size: number of distinct configurations of the full grid.
        source: where the spec came from (for messages).
    """

    def __init__(self, configurations: list[Configuration], grid_size: int, source: str):
        self.configurations = configurations
        self.grid_size = grid_size
        self.source = source

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "campaign", base_dir: Path | None = None,
                  check_designs: bool = True) -> CampaignSpec:
        """Validate a spec dict and expand it.

        Args:
            data: the parsed TOML.
            source: name for messages (the file).
            base_dir: directory a relative ``model`` path is relative to (default: cwd).
            check_designs: build each distinct vehicle + controller design once, so a bad model
                file or a control rate that is not a whole number of physics steps is a
                SpecError before any rollout.
        """
        import controllers

        unknown = [k for k in data if k not in TOP_KEYS]
        if unknown:
            raise SpecError(f"{source}: unknown key {unknown[0]!r} (keys: {', '.join(TOP_KEYS)})")
        ctrls = data.get("controllers")
        if isinstance(ctrls, str):
            ctrls = [ctrls]
        if not isinstance(ctrls, list) or not ctrls or not all(isinstance(c, str) for c in ctrls):
            raise SpecError(f"{source}: 'controllers' must be a non-empty list of controller names")
        if len(set(ctrls)) != len(ctrls):
            raise SpecError(f"{source}: 'controllers' lists a controller twice")
        for c in ctrls:
            if c not in controllers.registered():
                known = ", ".join(controllers.registered())
                raise SpecError(f"{source}: unknown controller {c!r}; choose from {known}")

        axes_table = data.get("axes", {})
        if not isinstance(axes_table, dict):
            raise SpecError(f"{source}: [axes] must be a table of name = [values]")
        axes: dict[str, list[Any]] = {}
        for name, values in axes_table.items():
            if name in SETTING_KEYS or name in ("controller", "wind"):
                raise SpecError(f"{source}: axis {name!r} is a setting; give it at the top level as a list")
            if not name.isidentifier():
                raise SpecError(f"{source}: axis name {name!r} is not an identifier")
            axes[name] = _axis_values(name, values, source)

        templates = _templates(data.get("faults", [NO_FAULT]), axes, source)
        used = {a for t in templates for a in t.axes}
        for name in axes:
            if name not in used:
                raise SpecError(f"{source}: axis {name!r} is used by no fault template")

        fixed: dict[str, Any] = {}
        setting_axes: dict[str, list[Any]] = {}
        for key in SETTING_KEYS:
            if key not in data:
                continue
            value = data[key]
            if key == "model":
                values = value if isinstance(value, list) else [value]
                if not values or not all(isinstance(v, str) for v in values):
                    raise SpecError(f"{source}: 'model' must be a file path or a list of paths")
                base = base_dir or Path.cwd()
                values = [str((base / v).resolve()) for v in values]
                value = values if isinstance(value, list) else values[0]
            if isinstance(value, list):
                setting_axes[key] = _axis_values(key, value, source)
            else:
                fixed[key] = value
        wind_fixed, wind_axis = _wind(data.get("wind"), source)

        configs: dict[str, Configuration] = {}
        combos = list(itertools.product(*setting_axes.values())) or [()]
        winds = wind_axis if wind_axis is not None else [wind_fixed]
        for ctrl, tpl in itertools.product(ctrls, templates):
            for combo, wind in itertools.product(combos, winds):
                settings = dict(fixed)
                settings.update(zip(setting_axes, combo))
                for values in itertools.product(*(axes[a] for a in tpl.axes)):
                    chosen = dict(zip(tpl.axes, values))
                    specs = []
                    for part in tpl.parts:
                        try:
                            specs.append(_parse_spec(_fill(part, chosen, source)))
                        except SpecError as exc:
                            where = "".join(f", {k}={v}" for k, v in chosen.items())
                            raise SpecError(f"{source}: template {part!r}{where}: {exc}") from None
                    try:
                        sc = scenario_from_dict({**settings, "controller": ctrl, "faults": specs}, source)
                    except QuadsimError as exc:
                        raise SpecError(_prefixed(source, exc)) from None
                    config: dict[str, Any] = {"scenario": sc.to_dict()}
                    if wind is not None:
                        config["wind"] = wind
                    key = config_key(config)
                    if key in configs:
                        continue
                    axis_values = dict(zip(setting_axes, combo))
                    if wind_axis is not None:
                        axis_values["wind"] = wind["velocity"]
                    axis_values.update(chosen)
                    configs[key] = Configuration(key, ctrl, tpl.label, axis_values, config)
        if check_designs:
            _check_designs(configs.values(), source)

        ordered = list(configs.values())
        grid_size = len(ordered)
        sample = data.get("sample")
        if sample is not None:
            ordered = _sample(ordered, sample, source)
        return cls(ordered, grid_size, source)


def _prefixed(source: str, exc: Exception) -> str:
    text = one_line(exc)
    return text if text.startswith(source) else f"{source}: {text}"


def _fill(template: str, values: dict[str, Any], source: str) -> str:
    try:
        return template.format(**values)
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise SpecError(f"{source}: fault template {template!r} with {values}: {exc}") from None


def _parse_spec(text: str) -> str:
    from faults import parse_fault

    return parse_fault(text).spec()


def _templates(items: Any, axes: dict[str, list[Any]], source: str) -> list[_Template]:
    if isinstance(items, str):
        items = [items]
    if not isinstance(items, list) or not items:
        raise SpecError(f"{source}: 'faults' must be a non-empty list of templates (or \"none\")")
    out: list[_Template] = []
    for item in items:
        parts = item if isinstance(item, list) else [item]
        if not parts or not all(isinstance(p, str) and p.strip() for p in parts):
            raise SpecError(f"{source}: fault template {item!r} must be a spec string or a list of them")
        if item == NO_FAULT:
            out.append(_Template(NO_FAULT, (), ()))
            continue
        if NO_FAULT in parts:
            raise SpecError(f"{source}: \"none\" cannot be combined with other faults in {item!r}")
        names: list[str] = []
        for p in parts:
            for name in _placeholders(p, source):
                if name not in axes:
                    raise SpecError(f"{source}: fault template {p!r} uses {{{name}}}, not in [axes]")
                names.append(name)
        used = tuple(a for a in axes if a in names)
        out.append(_Template(" + ".join(parts), tuple(parts), used))
    labels = [t.label for t in out]
    if len(set(labels)) != len(labels):
        raise SpecError(f"{source}: 'faults' lists a template twice")
    return out


def _vector(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 3 and all(_is_number(x) and math.isfinite(x) for x in v)


def _wind(table: Any, source: str) -> tuple[dict[str, Any] | None, list[dict[str, Any]] | None]:
    """(fixed wind or None, list of winds = an axis, or None)."""
    if table is None:
        return None, None
    if not isinstance(table, dict):
        raise SpecError(f"{source}: [wind] must be a table (velocity, start, end, density)")
    unknown = [k for k in table if k not in ("velocity", "start", "end", "density")]
    if unknown:
        raise SpecError(f"{source}: [wind]: unknown key {unknown[0]!r} (keys: velocity, start, end, density)")
    for k in ("start", "end", "density"):
        if k in table and not (_is_number(table[k]) and math.isfinite(table[k])):
            raise SpecError(f"{source}: [wind] {k} must be a finite number, got {table[k]!r}")
    start = float(table.get("start", 0.0))
    end = table.get("end")
    density = float(table.get("density", AIR_DENSITY))
    if start < 0 or (end is not None and end <= start):
        raise SpecError(f"{source}: [wind] needs 0 <= start < end")
    if density <= 0:
        raise SpecError(f"{source}: [wind] density must be > 0 kg/m^3")
    velocity = table.get("velocity", [0.0, 0.0, 0.0])
    if _vector(velocity):
        vectors, is_axis = [velocity], False
    elif isinstance(velocity, list) and velocity and all(_vector(v) for v in velocity):
        vectors, is_axis = velocity, True
    else:
        raise SpecError(f"{source}: [wind] velocity must be [north, east, down] in m/s, or a list of them")
    winds = [{"velocity": [float(x) for x in v], "start": start, "end": None if end is None else float(end),
              "density": density} for v in vectors]
    return (None, winds) if is_axis else (winds[0], None)


def _sample(configs: list[Configuration], table: Any, source: str) -> list[Configuration]:
    if not isinstance(table, dict) or any(k not in ("size", "seed") for k in table):
        raise SpecError(f"{source}: [sample] takes size = N and optionally seed = S")
    size, seed = table.get("size"), table.get("seed", 0)
    for name, v in (("size", size), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "size" else 0):
            raise SpecError(f"{source}: [sample] {name} must be an integer >= {1 if name == 'size' else 0}")
    if size >= len(configs):
        return configs
    import numpy as np

    chosen = np.sort(np.random.default_rng(seed).choice(len(configs), size=size, replace=False))
    return [configs[i] for i in chosen]


def _check_designs(configs: Iterable[Configuration], source: str) -> None:
    """Build each distinct vehicle/controller design once (no flight): model-dependent errors
    (unreadable model, control period not a whole number of physics steps) before any rollout."""
    from quadsim.scenario import Scenario
    from quadsim.sim import Rollout

    names = ("controller", "model", "rotor_direction", "control_rate", "unmatched")
    seen = set()
    for c in configs:
        design = tuple(c.config["scenario"][k] for k in names)
        if design in seen:
            continue
        seen.add(design)
        try:
            Rollout(Scenario(**dict(zip(names, design))))
        except (QuadsimError, ValueError, TypeError) as exc:
            raise SpecError(_prefixed(source, exc)) from None


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec TOML file (SpecError with one line if malformed)."""
    path = Path(path)
    data = read_toml(path, "campaign spec")
    return CampaignSpec.from_dict(data, source=str(path), base_dir=path.resolve().parent)


# --------------------------------------------------------------------------- the worker


#: Which flown rollouts ``--save-rrd`` records.
RECORD_CHOICES = ("all", "not-recovered")


def run_config(config: dict[str, Any], record: dict[str, str] | None = None) -> dict[str, Any]:
    """Fly one configuration (runs in a worker process or on a Dask worker).

    Args:
        config: a :attr:`Configuration.config`.
        record: optionally ``{"dir": DIR, "when": "all" | "not-recovered"}``: save the flight
            as the rerun recording ``DIR/KEY.rrd`` (KEY = :func:`config_key`, the row's key),
            for every flown rollout or only for those that did not recover. DIR is a path on
            the worker's machine.

    Returns ``{"status": "ok"|"diverged"|"error", "error": message or None, "summary":
    summarise() dict or None}``, plus ``"recording"`` (the path written) or
    ``"recording_error"`` (one line) when a recording was asked for. A rollout that raises is
    an ``error`` outcome, not an exception; a recording that cannot be written leaves the row
    as flown.
    """
    try:
        from quadsim.metrics import summarise
        from quadsim.sim import Rollout

        rollout = Rollout(scenario_from_dict(config["scenario"], source="campaign configuration"))
        on_step = _wind_switch(rollout, config["wind"]) if config.get("wind") else None
        result = rollout.run(on_step=on_step)
        summary = summarise(result)
    except Exception as exc:  # noqa: BLE001 - any failure of one rollout is recorded, not raised
        return {"status": "error", "error": f"{type(exc).__name__}: {one_line(exc)}", "summary": None}
    status = "diverged" if summary["diverged"] else "ok"
    outcome: dict[str, Any] = {"status": status, "error": None, "summary": summary}
    if record is not None and (record["when"] == "all" or not recovered(summary)):
        try:
            from quadsim.rerun_log import save_rrd

            outcome["recording"] = str(save_rrd(result, rollout.vehicle,
                                                Path(record["dir"]) / f"{config_key(config)}.rrd"))
        except Exception as exc:  # noqa: BLE001 - the flight is still a result
            outcome["recording_error"] = f"{type(exc).__name__}: {one_line(exc)}"
    return outcome


def _wind_switch(rollout: Any, wind: dict[str, Any]) -> Callable[..., None]:
    """Set the air density on the rollout's own model and an ``on_step`` observer that turns
    the wind on at the first control step at or after ``start`` and off at or after ``end``."""
    import numpy as np

    from quadsim.frames import T_FLIP

    opt = rollout.vehicle.model.opt
    opt.density = wind["density"]
    wind_zup = T_FLIP @ np.asarray(wind["velocity"], dtype=float)  # NED -> MuJoCo z-up world
    start, end, dt = wind["start"], wind["end"], rollout.dt

    def blowing(t: float) -> bool:
        return t >= start and (end is None or t < end)

    opt.wind[:] = wind_zup if blowing(0.0) else 0.0

    def on_step(k: int, t: float, *_: Any) -> None:
        t_next = (k + 1) * dt  # the time of the next control step, as the loop computes it
        opt.wind[:] = wind_zup if blowing(t_next) else 0.0

    return on_step


# --------------------------------------------------------------------------- results database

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

    Args:
        path: the database file.
        create: create it if missing (else ConfigError).
    """

    def __init__(self, path: str | Path, create: bool = True):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise ConfigError(f"results database {self.path} does not exist")
        if create and not self.path.parent.is_dir():
            raise ConfigError(f"{self.path}: directory {self.path.parent} does not exist")
        try:
            self.conn = sqlite3.connect(str(self.path), timeout=60.0, isolation_level=None)
            self.conn.execute("PRAGMA journal_mode=WAL")  # readers (progress monitors) never block the writer
            self.conn.execute(
                "CREATE TABLE IF NOT EXISTS rollouts (key TEXT PRIMARY KEY, template TEXT, axes TEXT, "
                "config TEXT NOT NULL, status TEXT NOT NULL CHECK (status IN ('ok', 'diverged', 'error')), "
                "error TEXT, " + ", ".join(f'"{c}" {_SQL_TYPES[k]}' for c, k in METRIC_COLUMNS.items()) + ")"
            )
            self.columns = [r[1] for r in self.conn.execute("PRAGMA table_info(rollouts)")]
        except sqlite3.DatabaseError as exc:
            raise ConfigError(f"cannot use {self.path} as a results database: {exc}") from None
        missing = [c for c in BASE_COLUMNS if c not in self.columns]
        if missing:
            raise ConfigError(f"{self.path}: its table 'rollouts' is not a campaign's (no {missing[0]!r})")

    def close(self) -> None:
        self.conn.close()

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

    def export_csv(self, path: str | Path) -> int:
        """Write every row as stored (JSON text, 0/1 booleans) to a CSV file; returns the row count."""
        names, raw = self.raw_rows()
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            writer.writerows(raw)
        return len(raw)


def metrics_of(row: dict[str, Any]) -> dict[str, Any]:
    """The summarise() part of a decoded row (what ``quadsim run --json`` prints)."""
    return {k: v for k, v in row.items() if k not in BASE_COLUMNS}


# --------------------------------------------------------------------------- running


@dataclass
class CampaignReport:
    """What one invocation did. ``not_run`` counts rollouts lost to a failed worker (rerun to retry)."""

    total: int
    skipped: int
    ran: int = 0
    ok: int = 0
    diverged: int = 0
    error: int = 0
    not_run: int = 0
    elapsed: float = 0.0
    failures: list[str] = field(default_factory=list)
    recorded: int = 0
    recording_failures: list[str] = field(default_factory=list)


class Progress:
    """A one-line progress bar with rate and ETA on a terminal; silent otherwise."""

    def __init__(self, total: int, stream: Any = None, enabled: bool | None = None, width: int = 28):
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.width = width
        self.started = time.monotonic()
        self._last = 0.0

    def update(self, report: CampaignReport, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < 0.1:
            return
        self._last = now
        done, total = report.ran + report.not_run, max(self.total, 1)
        elapsed = now - self.started
        rate = report.ran / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else math.inf
        filled = int(self.width * done / total)
        bar = "#" * filled + "-" * (self.width - filled)
        eta_text = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        self.stream.write(f"\r[{bar}] {done}/{self.total} {100 * done / total:3.0f}% {rate:5.2f}/s "
                          f"ETA {eta_text}  diverged {report.diverged} errors {report.error}")
        self.stream.flush()

    def close(self, report: CampaignReport) -> None:
        if self.enabled:
            self.update(report, force=True)
            self.stream.write("\n")
            self.stream.flush()


def run_campaign(spec: CampaignSpec, db: ResultsDB, executor: cf.Executor, in_flight: int,
                 progress: Progress | None = None, record: dict[str, str] | None = None) -> CampaignReport:
    """Run every configuration of ``spec`` not yet in ``db`` on ``executor``; each result is
    written as it arrives. At most ``in_flight`` rollouts are submitted at a time. ``record``
    is passed to :func:`run_config` (rerun recordings of the rollouts flown now)."""
    done = db.keys()
    todo = [c for c in spec.configurations if c.key not in done]
    report = CampaignReport(total=len(spec.configurations), skipped=len(spec.configurations) - len(todo))
    started = time.perf_counter()
    pending: dict[cf.Future, Configuration] = {}
    queue = iter(todo)
    broken = False

    def fill() -> None:
        nonlocal broken
        while not broken and len(pending) < in_flight:
            conf = next(queue, None)
            if conf is None:
                return
            try:
                pending[executor.submit(run_config, conf.config, record)] = conf
            except (cf.BrokenExecutor, RuntimeError) as exc:
                broken = True
                report.failures.append(f"executor failed: {one_line(exc) or type(exc).__name__}")
                report.not_run += 1

    fill()
    while pending:
        finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
        for fut in finished:
            conf = pending.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:  # noqa: BLE001 - the worker itself died; no row, rerun retries
                report.not_run += 1
                report.failures.append(f"{type(exc).__name__}: {one_line(exc)}")
                broken = broken or isinstance(exc, cf.BrokenExecutor)
                continue
            db.insert(conf, outcome)
            report.ran += 1
            if "recording" in outcome:
                report.recorded += 1
            if "recording_error" in outcome:
                report.recording_failures.append(outcome["recording_error"])
            setattr(report, outcome["status"], getattr(report, outcome["status"]) + 1)
            if progress is not None:
                progress.update(report)
        fill()
    report.not_run += sum(1 for _ in queue) if broken else 0
    report.elapsed = time.perf_counter() - started
    if progress is not None:
        progress.close(report)
    return report


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def local_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A process pool whose workers fork from a fresh "forkserver" that has imported quadsim:
    cheap worker starts, and safe even when the caller has threads (a fork of a threaded
    process can deadlock). As with any spawn/forkserver pool, a script that calls this (or
    :func:`parallel_efficiency`) must keep its top-level work under
    ``if __name__ == "__main__":``, since the server imports the main module."""
    import multiprocessing

    # One BLAS thread per worker process. With OpenBLAS's default (a thread per core, spinning
    # after each call) two workers on two cores fight over the cores: measured here, 2-worker
    # efficiency 0.67 with the default, 0.96 with one thread. The forkserver is a fresh
    # interpreter started with this process's environment, so this takes effect there; a value
    # the user set is kept. (Dask's nanny sets the same variables for its workers.)
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["quadsim.campaign", "quadsim.sim", "quadsim.metrics"])
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


class _Executor:
    """Context manager yielding (executor, in_flight, description) for the CLI options."""

    def __init__(self, workers: int | None, address: str | None):
        self.workers, self.address = workers, address
        self.client: Any = None
        self.executor: cf.Executor | None = None

    def __enter__(self) -> tuple[cf.Executor, int, str]:
        if self.address is None:
            n = self.workers or default_workers()
            self.executor = local_pool(n)
            return self.executor, IN_FLIGHT_PER_WORKER * n, f"{n} worker{'s' if n != 1 else ''}"
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ConfigError(f"--executor needs dask.distributed: {exc}") from None
        try:
            self.client = Client(self.address, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler at {self.address}: "
                              f"{one_line(exc) or type(exc).__name__}") from None
        threads = sum(self.client.nthreads().values())
        self.executor = self.client.get_executor(pure=False)
        where = f"Dask at {self.address} ({threads} threads)"
        return self.executor, max(IN_FLIGHT_PER_WORKER * threads, 4), where

    def __exit__(self, *exc: object) -> None:
        interrupted = exc[0] is not None
        if self.executor is not None:
            if isinstance(self.executor, cf.ProcessPoolExecutor):
                self.executor.shutdown(wait=not interrupted, cancel_futures=True)
            else:
                self.executor.shutdown(wait=not interrupted)
        if self.client is not None:
            self.client.close()


# --------------------------------------------------------------------------- summary and heatmap


def recovered(row: dict[str, Any], tolerance: float = RECOVERY_TOLERANCE) -> bool:
    """Flown, not diverged, and final_position_error < tolerance [m]. ``row`` is a database row
    or a :func:`quadsim.metrics.summarise` dict (an ``error`` row has no final error)."""
    fpe = row.get("final_position_error")
    return not row.get("diverged") and fpe is not None and fpe < tolerance


def summary_table(rows: Sequence[dict[str, Any]], tolerance: float = RECOVERY_TOLERANCE
                  ) -> list[dict[str, Any]]:
    """One entry per controller x fault template (first-seen order): flown (ok + diverged),
    recovered, recovery_rate (recovered / flown, None if none flown), diverged, errors,
    worst_error (largest max_position_error_after_fault [m] of the flown rows) and worst_axes."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["template"]), []).append(r)
    out = []
    for (ctrl, tpl), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] == NO_FAULT, kv[0][1])):
        flown = [r for r in rs if r["status"] != "error"]
        rec = sum(recovered(r, tolerance) for r in flown)
        errs = [r for r in flown if r.get("max_position_error_after_fault") is not None]
        worst = max(errs, key=lambda r: r["max_position_error_after_fault"], default=None)
        out.append({
            "controller": ctrl, "template": tpl, "flown": len(flown), "recovered": rec,
            "recovery_rate": rec / len(flown) if flown else None,
            "diverged": sum(1 for r in flown if r["status"] == "diverged"),
            "errors": len(rs) - len(flown),
            "worst_error": None if worst is None else worst["max_position_error_after_fault"],
            "worst_axes": None if worst is None else worst["axes"],
        })
    return out


def format_summary(table: Sequence[dict[str, Any]]) -> str:
    """The summary table as aligned text."""
    head = ("controller", "fault template", "flown", "recovered", "rate", "diverged", "errors",
            "worst err [m]", "worst at")
    lines = [head]
    for e in table:
        rate = "-" if e["recovery_rate"] is None else f"{100 * e['recovery_rate']:.0f}%"
        worst = "-" if e["worst_error"] is None else f"{e['worst_error']:.3f}"
        at = "-" if not e["worst_axes"] else ",".join(f"{k}={_label(v)}" for k, v in e["worst_axes"].items())
        lines.append((e["controller"], e["template"], str(e["flown"]), str(e["recovered"]), rate,
                      str(e["diverged"]), str(e["errors"]), worst, at))
    widths = [max(len(r[i]) for r in lines) for i in range(len(head))]
    text = []
    for r in lines:
        cells = (c.ljust(w) if i in (0, 1, 8) else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
        text.append("  ".join(cells).rstrip())
    text.insert(1, "-" * len(text[0]))
    text.append(f"recovered: not diverged and final position error < {RECOVERY_TOLERANCE:g} m; "
                "rate = recovered / flown (error rows apart)")
    return "\n".join(text) + "\n"


def _label(v: Any) -> str:
    if isinstance(v, list):
        return "(" + ",".join(f"{x:g}" if _is_number(x) else str(x) for x in v) + ")"
    return f"{v:g}" if _is_number(v) else str(v)


def _sort_key(v: Any) -> tuple:
    return (0, float(v), "") if _is_number(v) else (1, 0.0, json.dumps(v))


def plot_heatmap(rows: Sequence[dict[str, Any]], path: str | Path, axes: tuple[str, str] | None = None,
                 tolerance: float = RECOVERY_TOLERANCE) -> None:
    """One PNG: a panel of recovery rate per fault template (rows) x controller (columns), over
    two axes of that template (default: the two that vary most; ``axes`` = (x, y) to choose),
    other axes pooled. Each cell shows recovered/flown; grey = nothing flown."""
    import numpy as np
    from matplotlib.figure import Figure

    flown = [r for r in rows if r["status"] != "error"]
    if not flown:
        raise ConfigError("no flown rollouts to plot")
    ctrls = list(dict.fromkeys(r["controller"] for r in flown))
    tpls = sorted(dict.fromkeys(r["template"] for r in flown), key=lambda t: (t == NO_FAULT, t))
    fig = Figure(figsize=(3.6 * len(ctrls) + 1.2, 3.0 * len(tpls) + 0.6), layout="constrained")
    grid = fig.subplots(len(tpls), len(ctrls), squeeze=False)
    image = None
    for i, tpl in enumerate(tpls):
        t_rows = [r for r in flown if r["template"] == tpl]
        values: dict[str, list[Any]] = {}
        for r in t_rows:
            for k, v in r["axes"].items():
                values.setdefault(k, [])
                if v not in values[k]:
                    values[k].append(v)
        varying = [k for k, vs in values.items() if len(vs) > 1]
        if axes is not None and all(a in values for a in axes):
            pair = list(axes)
        else:
            # The two axes with most values; on a tie the template's own axes (listed after the
            # setting axes) win, so e.g. onset x factor beats rotor_direction.
            order = list(values)
            pair = sorted(varying, key=lambda k: (-len(values[k]), -order.index(k)))[:2]
        xa = pair[0] if pair else None
        ya = pair[1] if len(pair) > 1 else None
        xs = sorted(values[xa], key=_sort_key) if xa else [None]
        ys = sorted(values[ya], key=_sort_key) if ya else [None]
        for j, ctrl in enumerate(ctrls):
            ax = grid[i, j]
            n = np.zeros((len(ys), len(xs)))
            k = np.zeros((len(ys), len(xs)))
            for r in t_rows:
                if r["controller"] != ctrl:
                    continue
                xi = xs.index(r["axes"][xa]) if xa else 0
                yi = ys.index(r["axes"][ya]) if ya else 0
                n[yi, xi] += 1
                k[yi, xi] += recovered(r, tolerance)
            rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
            image = ax.imshow(np.ma.masked_invalid(rate), cmap="RdYlGn", vmin=0.0, vmax=1.0,
                              origin="lower", aspect="auto")
            ax.set_facecolor("0.8")
            for yi in range(len(ys)):
                for xi in range(len(xs)):
                    if n[yi, xi]:
                        ax.text(xi, yi, f"{int(k[yi, xi])}/{int(n[yi, xi])}", ha="center", va="center",
                                fontsize=7)
            ax.set_xticks(range(len(xs)), [_label(v) for v in xs] if xa else [""], fontsize=7)
            ax.set_yticks(range(len(ys)), [_label(v) for v in ys] if ya else [""], fontsize=7)
            if xa:
                ax.set_xlabel(xa, fontsize=8)
            if ya:
                ax.set_ylabel(ya, fontsize=8)
            ax.set_title(f"{ctrl} | {tpl}", fontsize=8)
    fig.colorbar(image, ax=grid, shrink=0.8, label=f"recovery rate (final error < {tolerance:g} m)")
    fig.suptitle("quadsim campaign: recovery by axis pair", fontsize=10)
    fig.savefig(str(path), dpi=110)


# --------------------------------------------------------------------------- benchmark


def parallel_efficiency(workers: int = 2, n: int = 24, duration: float = 2.0, controller: str = "l1"
                        ) -> dict[str, Any]:
    """Throughput of the campaign machinery with 1 and with ``workers`` processes on the same
    ``n`` short rollouts (``controller``, loss-of-effectiveness faults), pools warmed first.

    Returns:
        {"workers", "rollouts", "serial_s", "parallel_s", "speedup", "efficiency",
        "machine_efficiency"} where efficiency = serial_s / (workers * parallel_s), and
        machine_efficiency is the same ratio for a pure-Python busy loop on the same pools: the
        ceiling this machine offers at the moment (other load on a shared machine lowers both).
    """
    factors = [round(0.2 + 0.7 * i / max(1, (n + 3) // 4 - 1), 6) for i in range((n + 3) // 4)]
    data = {"duration": duration, "controllers": [controller],
            "faults": ["loe:rotor={rotor},factor={factor}@1.0"],
            "axes": {"rotor": [1, 2, 3, 4], "factor": factors}, "sample": {"size": n, "seed": 0}}
    spec = CampaignSpec.from_dict(data, source="parallel_efficiency")
    times, busy = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, workers):
            with local_pool(w) as ex:
                warm = spec.configurations[:w]
                list(ex.map(run_config, [c.config for c in warm] * 2))
                with ResultsDB(Path(tmp) / f"bench{w}.sqlite") as db:
                    t0 = time.perf_counter()
                    run_campaign(spec, db, ex, IN_FLIGHT_PER_WORKER * w)
                    times[w] = time.perf_counter() - t0
                t0 = time.perf_counter()
                list(ex.map(_busy, [2_000_000] * (2 * workers)))
                busy[w] = time.perf_counter() - t0
    serial, parallel = times[1], times[workers]
    return {"workers": workers, "rollouts": len(spec.configurations), "serial_s": serial,
            "parallel_s": parallel, "speedup": serial / parallel, "efficiency": serial / (workers * parallel),
            "machine_efficiency": busy[1] / (workers * busy[workers])}


def _busy(n: int) -> int:
    """A pure-Python CPU load (the machine's parallel ceiling in :func:`parallel_efficiency`)."""
    s = 0
    for i in range(n):
        s += i * i
    return s


# --------------------------------------------------------------------------- command line


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", nargs="?", metavar="SPEC.toml", help="campaign spec (see quadsim.campaign)")
    parser.add_argument("--out", metavar="RESULTS.sqlite", help="results database (created, or resumed)")
    parser.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    parser.add_argument("--executor", metavar="ADDR", help="Dask scheduler address, e.g. tcp://host:8786")
    parser.add_argument("--export", metavar="FILE.csv", help="write every row of the database as CSV")
    parser.add_argument("--summary", metavar="RESULTS.sqlite",
                        help="only summarise an existing database (no spec, no rollouts)")
    parser.add_argument("--heatmap", metavar="FILE.png", help="recovery heatmap per template x controller")
    parser.add_argument("--heatmap-axes", metavar="X,Y", help="the two axes of each heatmap panel")
    parser.add_argument("--save-rrd", metavar="DIR",
                        help="save a rerun recording of each rollout flown, as DIR/KEY.rrd (KEY: its row's "
                             "key); DIR is created if missing")
    parser.add_argument("--save-rrd-for", choices=RECORD_CHOICES, default=None,
                        help="which rollouts --save-rrd records (default all)")


def _record_dir(path: str) -> Path:
    """The --save-rrd directory, checked before anything is flown or written (created later)."""
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"--save-rrd {path}: exists and is not a directory")
    parent = d if d.exists() else d.parent
    if not parent.is_dir():
        raise ConfigError(f"--save-rrd {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"--save-rrd {path}: directory {parent} is not writable")
    return d


def main(args: argparse.Namespace) -> int:
    export = output_file(args.export, ".csv")
    heatmap = output_file(args.heatmap, ".png")
    pair = None
    if args.heatmap_axes is not None:
        pair = tuple(a.strip() for a in args.heatmap_axes.split(","))
        if len(pair) != 2 or not all(pair):
            raise ConfigError(f"--heatmap-axes takes two axis names X,Y, got {args.heatmap_axes!r}")
    record_dir = None
    if args.save_rrd is not None:
        if args.summary is not None:
            raise ConfigError("--save-rrd records rollouts as they fly; --summary flies none")
        record_dir = _record_dir(args.save_rrd)
        try:
            import quadsim.rerun_log  # noqa: F401 - the workers need it; fail before flying
        except ImportError as exc:
            raise ConfigError(f"--save-rrd needs rerun-sdk, which does not import: {exc}") from None
    elif args.save_rrd_for is not None:
        raise ConfigError("--save-rrd-for needs --save-rrd DIR")
    if args.summary is not None:
        if args.spec is not None or args.out is not None:
            raise ConfigError("--summary reads an existing database; give it without SPEC.toml and --out")
        db = ResultsDB(args.summary, create=False)
    else:
        if args.spec is None or args.out is None:
            raise ConfigError("give SPEC.toml --out RESULTS.sqlite (or --summary RESULTS.sqlite)")
        if args.workers is not None and args.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {args.workers}")
        if args.workers is not None and args.executor is not None:
            raise ConfigError("--workers is for the local pool; a Dask cluster has its own workers")
        spec = load_campaign(args.spec)  # everything is validated before the database or a pool exists
        when = args.save_rrd_for or "all"
        record = None if record_dir is None else {"dir": str(record_dir.resolve()), "when": when}
        with _Executor(args.workers, args.executor) as (executor, in_flight, where):
            # Made once the executor is up: a cluster that cannot be reached leaves nothing behind.
            db = ResultsDB(args.out)
            if record_dir is not None:
                record_dir.mkdir(exist_ok=True)
            done = db.keys()
            progress = Progress(sum(1 for c in spec.configurations if c.key not in done))
            report = run_campaign(spec, db, executor, in_flight, progress, record)
        print(f"campaign {args.spec}: {report.total} configurations ({spec.grid_size} in the grid), "
              f"{report.skipped} already in {args.out}; ran {report.ran} ({report.ok} ok, {report.diverged} "
              f"diverged, {report.error} error) in {report.elapsed:.1f} s on {where}")
        if record is not None:
            which = "" if when == "all" else " (not recovered)"
            print(f"saved {report.recorded} rerun recordings{which} in {record_dir} as KEY.rrd "
                  "(open one with `quadsim replay`)")
    with db:
        rows = db.rows()
        if rows:
            print(format_summary(summary_table(rows)), end="")
        else:
            print(f"{db.path}: no rollouts recorded yet")
        if export is not None:
            count = db.export_csv(export)
            print(f"exported {count} rows to {export}")
        if heatmap is not None and rows:
            plot_heatmap(rows, heatmap, axes=pair)  # type: ignore[arg-type]
            print(f"heatmap written to {heatmap}")
    status = 0
    if args.summary is None and report.recording_failures:
        print(f"quadsim campaign: {len(report.recording_failures)} recordings not written "
              f"({report.recording_failures[0]}); their rows are in the database", file=sys.stderr)
        status = 1
    if args.summary is None and report.not_run:
        print(f"quadsim campaign: {report.not_run} rollouts not run ({report.failures[0]}); "
              "rerun the same command to resume", file=sys.stderr)
        status = 1
    return status
