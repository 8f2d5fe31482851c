"""The campaign spec: its TOML keys, fault templates and axes, expanded into configurations.

See :mod:`quadsim.campaign` for the format. Everything here is checked before any rollout:
a malformed spec is one :class:`~quadsim.errors.SpecError` line.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import string
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadsim.faults.environment import MAX_DENSITY, MAX_WIND
from quadsim.errors import QuadsimError, SpecError, no_nul, one_line
from quadsim.scenario import SCENARIO_KEYS, read_toml, scenario_from_dict

#: [kg/m^3] air density used when a [wind] table gives none (ISA sea level, 20 C).
AIR_DENSITY = 1.204
#: Scenario keys a campaign may set (a value, or a list of values = an axis).
SETTING_KEYS = tuple(k for k in SCENARIO_KEYS if k not in ("controller", "faults", "controller_params", "plugins"))
TOP_KEYS = ("controllers", "controller_options", "faults", "axes", "sample", "wind", "plugins", "batch") + SETTING_KEYS
NO_FAULT = "none"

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


def _finite(v: Any) -> bool:
    """A number a float can hold, and not inf or nan (TOML integers have no size limit here)."""
    if not _is_number(v):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _axis_values(name: str, values: Any, source: str) -> list[Any]:
    if not isinstance(values, list) or not values:
        raise SpecError(f"{source}: axis {name!r} must be a non-empty list of values")
    for v in values:
        if not (_finite(v) or isinstance(v, str)):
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
        batch: the spec's ``batch`` (flights flown together per worker call, :mod:`quadsim.batch`),
            or None: ``quadsim campaign --batch`` or its default decides.
    """

    def __init__(self, configurations: list[Configuration], grid_size: int, source: str,
                 batch: int | None = None):
        self.configurations = configurations
        self.grid_size = grid_size
        self.source = source
        self.batch = batch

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
        from quadsim import controllers

        unknown = [k for k in data if k not in TOP_KEYS]
        if unknown:
            raise SpecError(f"{source}: unknown key {unknown[0]!r} (keys: {', '.join(TOP_KEYS)})")
        plugins: tuple[str, ...] = ()
        if "plugins" in data:  # loaded first: their controllers and fault kinds are names below
            from quadsim.errors import ConfigError
            from quadsim.plugins import load_plugins, resolve_paths

            if not isinstance(data["plugins"], list):
                raise SpecError(f"{source}: 'plugins' must be a list of .py file names")
            try:
                for plugin in data["plugins"]:
                    no_nul(plugin, "plugin file")
                plugins = resolve_paths(data["plugins"], base_dir)
                load_plugins(plugins)
            except ConfigError as exc:
                raise SpecError(f"{source}: {exc}") from None
        batch = None
        if "batch" in data:
            from quadsim.batch import check_batch
            from quadsim.errors import ConfigError

            try:
                batch = check_batch(data["batch"], "'batch'")
            except ConfigError as exc:
                raise SpecError(f"{source}: {exc}") from None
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

        options = data.get("controller_options", {})
        if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
            raise SpecError(f"{source}: [controller_options] must hold one table of options per controller, "
                            "e.g. [controller_options.mm-l1]")
        for name in options:
            if name not in ctrls:
                raise SpecError(f"{source}: [controller_options] names {name!r}, which 'controllers' does not list")

        axes_table = data.get("axes", {})
        if not isinstance(axes_table, dict):
            raise SpecError(f"{source}: [axes] must be a table of name = [values]")
        # [axes.reference]: axes over reference keys, each entry's list its values (any value a
        # key takes: a 3-vector, a list of points, a kind's name); not a fault template's axis.
        axes_table = dict(axes_table)
        reference_axes_table = axes_table.pop("reference") if isinstance(axes_table.get("reference"), dict) else None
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

        fixed: dict[str, Any] = {"plugins": list(plugins)} if plugins else {}
        setting_axes: dict[str, list[Any]] = {}
        kind_tables: dict[str, dict[str, Any]] = {}
        if reference_axes_table is not None and "reference" not in data:
            data = {**data, "reference": {}}  # every key of the reference is an axis
        for key in SETTING_KEYS:
            if key not in data:
                continue
            value = data[key]
            if key == "reference" and reference_axes_table is not None:
                if isinstance(value, str):
                    value = {"kind": value}
                elif not isinstance(value, dict):
                    raise SpecError(f"{source}: 'reference' must be a [reference] table with [axes.reference]")
            if key == "model":
                values = value if isinstance(value, list) else [value]
                if not values or not all(isinstance(v, str) for v in values):
                    raise SpecError(f"{source}: 'model' must be a file path or a list of paths")
                for v in values:
                    no_nul(v, f"{source}: model file", SpecError)
                base = base_dir or Path.cwd()
                values = [str((base / v).resolve()) for v in values]
                value = values if isinstance(value, list) else values[0]
            if key == "reference" and isinstance(value, dict):
                value, reference_axes, kind_tables = _reference_axes(value, source, reference_axes_table)
                setting_axes.update(reference_axes)
            if isinstance(value, list):
                setting_axes[key] = _axis_values(key, value, source)
            else:
                fixed[key] = value
        wind_fixed, wind_axis = _wind(data.get("wind"), source)

        winds = wind_axis if wind_axis is not None else [wind_fixed]
        combo_count = math.prod(len(v) for v in setting_axes.values()) * len(winds)
        sizes = [combo_count * math.prod(len(axes[a]) for a in tpl.axes) for tpl in templates]
        count = len(ctrls) * sum(sizes)  # the grid's rows before duplicates merge, counted not built
        sample = data.get("sample")
        if sample is not None:
            size, seed = _sample_table(sample, source)
        if count > MAX_GRID and sample is None:
            raise SpecError(f"{source}: the grid has {count:.3g} rows, more than {MAX_GRID:.0e} (a campaign of "
                            "that many flights takes days and its configurations alone fill gigabytes); add a "
                            "[sample] table (size = N) or split the spec into several campaigns")
        if count > MAX_INDEX:
            raise SpecError(f"{source}: the grid has {count:.3g} rows, beyond what can be indexed (2^62); "
                            "split the spec into several campaigns")

        def build(ctrl: str, tpl: _Template, combo: tuple, wind: dict[str, Any] | None,
                  values: tuple) -> Configuration:
            settings = dict(fixed)
            settings.update(zip(setting_axes, combo))
            for name in [k for k in settings if k.startswith(REFERENCE_AXIS)]:  # back into its table
                settings["reference"] = {**settings["reference"], name[len(REFERENCE_AXIS):]: settings.pop(name)}
            if kind_tables:  # a kind axis: the row's kind with its own keys
                table = settings["reference"]
                settings["reference"] = {**table, **kind_tables.get(table["kind"], {})}
            if settings.get("rotor_direction") is None:
                settings["rotor_direction"] = _file_direction(settings.get("model"))
            chosen = dict(zip(tpl.axes, values))
            specs = []
            for part in tpl.parts:
                try:
                    specs.append(_parse_spec(_fill(part, chosen, source)))
                except SpecError as exc:
                    where = "".join(f", {k}={v}" for k, v in chosen.items())
                    raise SpecError(f"{source}: template {part!r}{where}: {exc}") from None
            try:
                given = {"controller_params": options[ctrl]} if options.get(ctrl) else {}
                sc = scenario_from_dict({**settings, **given, "controller": ctrl, "faults": specs}, source)
            except QuadsimError as exc:
                # Which reference axis values the failing row has (a kind axis: which kind).
                where = "".join(f"{k}={v!r}: " for k, v in zip(setting_axes, combo) if k.startswith(REFERENCE_AXIS))
                text = _prefixed(source, exc)
                raise SpecError(f"{source}: {where}{text[len(source) + 2:]}" if where else text) from None
            config: dict[str, Any] = {"scenario": sc.to_dict()}
            if wind is not None:
                config["wind"] = wind
            axis_values = dict(zip(setting_axes, combo))
            if wind_axis is not None:
                axis_values["wind"] = wind["velocity"]
            axis_values.update(chosen)
            return Configuration(config_key(config), ctrl, tpl.label, axis_values, config)

        configs: dict[str, Configuration] = {}
        if count <= MAX_GRID:
            combos = list(itertools.product(*setting_axes.values())) or [()]
            for ctrl, tpl in itertools.product(ctrls, templates):
                for combo, wind in itertools.product(combos, winds):
                    for values in itertools.product(*(axes[a] for a in tpl.axes)):
                        c = build(ctrl, tpl, combo, wind, values)
                        configs.setdefault(c.key, c)
            ordered = list(configs.values())
            grid_size = len(ordered)
            if sample is not None:
                ordered = _sample(ordered, size, seed)
        else:
            # A grid too large to build: the sample is drawn by row index, and only its rows are
            # built (duplicates among them merged). grid_size is the count before merging.
            for index in _sample_indices(count, size, seed):
                c = build(*_row(index, ctrls, templates, sizes, setting_axes, winds, axes))
                configs.setdefault(c.key, c)
            ordered = list(configs.values())
            grid_size = count
        if check_designs:
            _check_designs(ordered, source)
        return cls(ordered, grid_size, source, batch)


#: Prefix of the axis of a reference key: ``reference.speed = [0.5, 1, 2]`` is the axis "reference.speed".
REFERENCE_AXIS = "reference."


def _reference_axes(table: dict[str, Any], source: str, axes_table: dict[str, Any] | None = None
                    ) -> tuple[dict[str, Any], dict[str, list[Any]], dict[str, dict[str, Any]]]:
    """A spec's ``[reference]`` table split into its fixed keys, its axes and, with a kind axis,
    each kind's own keys (docs/campaigns.md):

    - in ``[reference]``, a list given for a key that takes one number or string
      (:func:`quadsim.references.base.scalar_key`: ``speed``, ``radius``, ...) is an axis named
      ``reference.KEY``; any other value (a list for ``points`` or ``centre``) is the key's
      value, as in a scenario file;
    - every entry of ``[axes.reference]`` (``axes_table``) is an axis ``reference.KEY`` whose
      list holds the values, whatever the key takes (``centre = [[0, 2], [1, 2]]``,
      ``points = [[[0,0,-2],[2,0,-2]], ...]``, ``kind = ["circle", "lissajous"]``);
    - with a kind axis, ``[reference.KIND]`` holds the keys of that kind only (fixed values);
      keys directly in ``[reference]`` go to every kind.

    A key both in ``[reference]`` and in ``[axes.reference]``, a shared key that is one value for
    one kind and a list for another, a ``[reference.KIND]`` for a kind the axis does not list,
    or a list for a one-value key inside one: SpecError (one line)."""
    from quadsim import references
    from quadsim.errors import ConfigError

    table = dict(table)
    axes_table = dict(axes_table or {})
    for key in axes_table:
        if key in table:
            raise SpecError(f"{source}: reference key {key!r} is given in [reference] and in [axes.reference]; "
                            "give it in one")
    kind_axis = axes_table.get("kind")
    if "kind" in axes_table:
        kinds = _axis_values(REFERENCE_AXIS + "kind", kind_axis, source)
        if not all(isinstance(k, str) for k in kinds):
            raise SpecError(f"{source}: axis 'reference.kind' must list kind names (strings), got {kind_axis!r}")
    else:
        kind = table.get("kind")
        if not isinstance(kind, str):
            if axes_table:
                raise SpecError(f"{source}: [axes.reference] needs the reference's kind: [reference] kind = \"...\" "
                                "or an axis kind = [...] in [axes.reference]")
            return table, {}, {}  # the scenario's own check names what is wrong
        kinds = [kind]
    try:
        for k in kinds:
            references.reference_class(k)
    except ConfigError as exc:
        raise SpecError(f"{source}: [reference]: {exc}") from None
    kind_tables: dict[str, dict[str, Any]] = {}
    if "kind" in axes_table:
        for name in [n for n, v in table.items() if isinstance(v, dict)]:
            if name in kinds:
                kind_tables[name] = table.pop(name)
            elif name in references.registered():
                raise SpecError(f"{source}: [reference.{name}] names a kind the axis 'reference.kind' does not list "
                                f"({', '.join(kinds)})")
        for name, keys in kind_tables.items():
            for key, value in keys.items():
                if key in table or key in axes_table:
                    raise SpecError(f"{source}: reference key {key!r} is given in [reference.{name}] and for every "
                                    "kind; give it in one")
                if isinstance(value, list) and references.base.scalar_key(name, key):
                    raise SpecError(f"{source}: [reference.{name}] {key} = [...]: a kind's own keys are fixed "
                                    f"values; sweep a key of every kind in [axes.reference]")
    fixed, axes = {}, {}
    for key, value in table.items():
        if key == "kind" or not isinstance(value, list):
            fixed[key] = value
            continue
        takes = [k for k in kinds if key in references.keys_of(k)]
        one_value = {k: references.base.scalar_key(k, key) for k in takes}
        if len(set(one_value.values())) > 1:
            a = next(k for k, v in one_value.items() if v)
            b = next(k for k, v in one_value.items() if not v)
            raise SpecError(f"{source}: [reference] {key} = [...] is an axis for the kind {a!r} and a value for "
                            f"{b!r}; write the axis in [axes.reference] or the value in [reference.{b}]")
        if any(one_value.values()):
            axes[REFERENCE_AXIS + key] = _axis_values(REFERENCE_AXIS + key, value, source)
        else:
            fixed[key] = value
    for key, values in axes_table.items():
        axes[REFERENCE_AXIS + key] = _value_axis(REFERENCE_AXIS + key, values, source)
    return fixed, axes, kind_tables


def _value_axis(name: str, values: Any, source: str) -> list[Any]:
    """An axis of ``[axes.reference]``: a non-empty list of values, each a finite number, a
    string or a list of them (nested: a list of points), none twice."""
    def ok(v: Any) -> bool:
        return _finite(v) or isinstance(v, str) or (isinstance(v, list) and all(ok(x) for x in v))

    if not isinstance(values, list) or not values:
        raise SpecError(f"{source}: axis {name!r} must be a non-empty list of values (each value one the key takes)")
    for v in values:
        if not ok(v):
            raise SpecError(f"{source}: axis {name!r}: {repr(v)[:60]} is not a finite number, a string or a list of them")
    if len({json.dumps(v) for v in values}) != len(values):
        raise SpecError(f"{source}: axis {name!r} lists a value twice")
    return values


#: The most rows a campaign may hold: 10^6. A million flights of the paper's 30 s take about
#: two weeks of one core (~1 s each), and the configurations alone fill about a gigabyte; a
#: larger grid needs a [sample] table (drawn by index, without building the grid) or a split.
MAX_GRID = 10**6
#: The largest grid a [sample] can index (row indices are 64-bit integers).
MAX_INDEX = 2**62


def _row(index: int, ctrls: list[str], templates: list[_Template], sizes: list[int],
         setting_axes: dict[str, list[Any]], winds: list, axes: dict[str, list[Any]]) -> tuple:
    """The (controller, template, setting combination, wind, template axis values) of row
    ``index`` of the grid, in the order the full expansion walks it (controller, template,
    settings, wind, template axes; the last varies fastest)."""
    per_ctrl = sum(sizes)
    ctrl, rest = divmod(index, per_ctrl)
    for tpl, size in zip(templates, sizes):
        if rest < size:
            break
        rest -= size
    values = []
    for a in reversed(tpl.axes):
        rest, i = divmod(rest, len(axes[a]))
        values.append(axes[a][i])
    rest, w = divmod(rest, len(winds))
    combo = []
    for key in reversed(list(setting_axes)):
        rest, i = divmod(rest, len(setting_axes[key]))
        combo.append(setting_axes[key][i])
    return ctrls[ctrl], tpl, tuple(reversed(combo)), winds[w], tuple(reversed(values))


def _sample_indices(n: int, size: int, seed: int) -> list[int]:
    """``size`` distinct row indices of ``range(n)``, sorted, drawn without building the range
    (Floyd's algorithm: memory of the sample, not of the grid)."""
    import numpy as np

    size = min(size, n)
    rng = np.random.default_rng(seed)
    chosen: set[int] = set()
    for j, t in zip(range(n - size, n), rng.integers(0, np.arange(n - size, n, dtype=np.int64) + 1)):
        t = int(t)
        chosen.add(j if t in chosen else t)
    return sorted(chosen)


def _prefixed(source: str, exc: Exception) -> str:
    text = one_line(exc)
    return text if text.startswith(source) else f"{source}: {text}"


def _fill(template: str, values: dict[str, Any], source: str) -> str:
    try:
        return template.format(**values)
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise SpecError(f"{source}: fault template {template!r} with {values}: {exc}") from None


def _parse_spec(text: str) -> str:
    from quadsim.faults import parse_fault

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
    return isinstance(v, list) and len(v) == 3 and all(_finite(x) for x in v)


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
        if k in table and not _finite(table[k]):
            raise SpecError(f"{source}: [wind] {k} must be a finite number, got {table[k]!r}")
    start = float(table.get("start", 0.0))
    end = table.get("end")
    density = float(table.get("density", AIR_DENSITY))
    if start < 0 or (end is not None and end <= start):
        raise SpecError(f"{source}: [wind] needs 0 <= start < end")
    if not 0 < density <= MAX_DENSITY:
        raise SpecError(f"{source}: [wind] density must be in (0, {MAX_DENSITY:g}] kg/m^3 (the wind fault's "
                        f"range: ~80 times sea level's air), got {table['density']!r}")
    velocity = table.get("velocity", [0.0, 0.0, 0.0])
    if _vector(velocity):
        vectors, is_axis = [velocity], False
    elif isinstance(velocity, list) and velocity and all(_vector(v) for v in velocity):
        vectors, is_axis = velocity, True
    else:
        raise SpecError(f"{source}: [wind] velocity must be [north, east, down] in m/s, or a list of them")
    for v in vectors:
        if any(abs(x) > MAX_WIND for x in v):
            raise SpecError(f"{source}: [wind] velocity {v!r} must be within +-{MAX_WIND:g} m/s per axis (the "
                            "wind fault's bound; a hurricane is ~70 m/s)")
    winds = [{"velocity": [float(x) for x in v], "start": start, "end": None if end is None else float(end),
              "density": density} for v in vectors]
    return (None, winds) if is_axis else (winds[0], None)


def _sample_table(table: Any, source: str) -> tuple[int, int]:
    """(size, seed) of a [sample] table; SpecError unless they are integers (size in [1, MAX_GRID])."""
    if not isinstance(table, dict) or any(k not in ("size", "seed") for k in table):
        raise SpecError(f"{source}: [sample] takes size = N and optionally seed = S")
    size, seed = table.get("size"), table.get("seed", 0)
    for name, v in (("size", size), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "size" else 0):
            raise SpecError(f"{source}: [sample] {name} must be an integer >= {1 if name == 'size' else 0}")
    if size > MAX_GRID:
        raise SpecError(f"{source}: [sample] size must be <= {MAX_GRID:.0e} rows (a campaign of more flights "
                        f"takes days), got {size}; split the spec into several campaigns")
    return size, seed


def _sample(configs: list[Configuration], size: int, seed: int) -> list[Configuration]:
    if size >= len(configs):
        return configs
    import numpy as np

    chosen = np.sort(np.random.default_rng(seed).choice(len(configs), size=size, replace=False))
    return [configs[i] for i in chosen]


def _file_direction(model: str | None) -> str | None:
    """The rotor direction a model file's limits give (what a run flies when the spec sets none),
    written into each configuration so that its row key is what it was before the default became
    "the file's" (the X-pro: "bidirectional"); None if the model cannot be read (the design check
    reports that)."""
    from quadsim.errors import QuadsimError
    from quadsim.vehicle.model import load_vehicle

    try:
        return load_vehicle(model).rotor_direction
    except QuadsimError:
        return None


#: Scenario keys that shape the vehicle's controller design (one design built per distinct tuple).
DESIGN_KEYS = ("controller", "controller_params", "model", "rotor_direction", "control_rate", "timestep",
               "unmatched", "models")
#: Scenario keys the plant and sensing components are built from (quadsim.loop.components' builders
#: read these and the faults' kinds: the air builder looks for wind and gust faults); one build
#: per distinct tuple and set of fault kinds.
BUILD_KEYS = ("model", "rotor_direction", "control_rate", "timestep", "duration", "sensor_noise", "plant",
              "plant_params", "sensors", "sensor_params")


def _check_designs(configs: Iterable[Configuration], source: str) -> None:
    """Build what ``quadsim run`` builds before it flies, without flying: each distinct vehicle and
    controller design once (unreadable model, control period not a whole number of physics
    steps), every configuration's step count and memory (:func:`quadsim.loop.budget.check_flight`) and
    its faults' combined edits (:func:`quadsim.loop.budget.check_fault_edits`), and each distinct set of
    plant and sensing components once (:func:`quadsim.loop.components.scenario_components`: a sensor
    rate that does not divide the control rate, a latency or delay that is not whole steps, a
    sensor the model lacks). So a setting ``quadsim run`` refuses is a SpecError before any
    database exists, not a column of ``error`` rows."""
    from quadsim.faults import parse_fault
    from quadsim.loop.budget import check_fault_edits, check_flight
    from quadsim.loop.components import scenario_components
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    built: dict[str, Rollout] = {}
    components_built: set[str] = set()
    reached: set[str] = set()
    for c in configs:
        sc = c.config["scenario"]
        design = json.dumps([sc.get(k) for k in DESIGN_KEYS], sort_keys=True)
        try:
            if design not in built:
                settings = {k: sc[k] for k in DESIGN_KEYS if sc.get(k) is not None}
                built[design] = Rollout(Scenario(**settings, duration=sc["duration"]))
            rollout = built[design]
            check_flight(sc["duration"], rollout.dt, sc["control_rate"], rollout.controller.n_models)
            faults = [parse_fault(f) for f in sc["faults"]]
            check_fault_edits(faults, rollout.vehicle)
            key = json.dumps([[sc.get(k) for k in BUILD_KEYS], sorted({f.kind for f in faults})], sort_keys=True)
            if key not in components_built:
                scenario = scenario_from_dict(sc, source="campaign configuration")
                scenario_components(scenario, rollout.vehicle, rollout.dt, rollout.plant.dt)
                components_built.add(key)
            if "reference" in sc:  # not the default climb: one the vehicle cannot fly is refused now
                key = json.dumps([[sc.get(k) for k in REACH_KEYS], design], sort_keys=True)
                if key not in reached:
                    _check_reach(scenario_from_dict(sc, source="campaign configuration"), rollout)
                    reached.add(key)
        except (QuadsimError, ValueError, TypeError) as exc:
            # The setting axes of the configuration that failed (one of a control_rate axis may be
            # the only one refused); its own scenario's name is left out.
            where = "".join(f"{k}={v!r}: " for k, v in c.axes.items()
                            if k in SETTING_KEYS or k.startswith(REFERENCE_AXIS))
            text = one_line(exc)
            for prefix in ("campaign configuration: ", f"{source}: "):
                text = text[len(prefix):] if text.startswith(prefix) else text
            raise SpecError(f"{source}: {where}{text}") from None


#: Scenario keys the reachability check of a reference reads (with the design's keys).
REACH_KEYS = ("reference", "reference_params", "duration")


def _check_reach(scenario, rollout) -> None:
    """The check ``quadsim run`` makes before flying a reference other than the climb
    (:func:`quadsim.references.reach.check_reachable`), on the design's vehicle and control times."""
    import numpy as np

    from quadsim import frames, references
    from quadsim.references.reach import check_reachable, vehicle_label

    x0 = rollout.plant.reset().copy()
    times = np.arange(int(round(scenario.duration / rollout.dt)) + 1) * rollout.dt
    check_reachable(references.of_scenario(scenario), rollout.vehicle.params, times, x0[frames.POSITION],
                    float(x0[frames.PSI]), vehicle_label(rollout.vehicle))


def load_campaign(path: str | Path, plugins: Iterable[str] = (), reference: str | None = None) -> CampaignSpec:
    """Read and validate a campaign spec TOML file (SpecError with one line if malformed);
    ``plugins`` (absolute paths, from ``--plugin``) join the spec's own ``plugins``.
    ``reference`` (``--reference KIND[:key=value,...]``, the grammar of ``quadsim run``) replaces
    the spec's ``[reference]`` table, as a table with those keys (so a list for a key that takes
    one number is an axis, as in the file); a spec that sweeps its reference with
    ``[axes.reference]`` or ``[reference.KIND]`` tables is refused with it (one or the other)."""
    path = Path(path)
    data = read_toml(path, "campaign spec")
    source = str(path)
    if reference is not None:
        source = f"{path} (--reference {reference})"  # what a message about the reference names
        from quadsim.references import parse_reference
        from quadsim.references.base import thaw

        kind, params = parse_reference(reference)
        axes_table = data.get("axes")
        old = data.get("reference")
        if (isinstance(axes_table, dict) and "reference" in axes_table) or (
                isinstance(old, dict) and any(isinstance(v, dict) for v in old.values())):
            raise SpecError(f"{source}: --reference replaces the spec's [reference], but the spec sweeps it "
                            "([axes.reference] or [reference.KIND]): give one or the other")
        data["reference"] = {"kind": kind, **{k: thaw(v) for k, v in params}}
    if plugins:
        if not isinstance(data.get("plugins", []), list):
            raise SpecError(f"{path}: 'plugins' must be a list of .py file names")
        data["plugins"] = list(data.get("plugins", [])) + [str(Path(p).resolve()) for p in plugins]
    return CampaignSpec.from_dict(data, source=source, base_dir=path.resolve().parent)

