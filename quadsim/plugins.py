"""Users' own controllers, fault kinds and components, from a file or an installed package.

The pattern is pytest's: a plugin is ordinary Python that registers with the existing
decorators when it is imported.

* A **file**: ``--plugin FILE.py`` (repeatable) on every command that builds a flight, or the
  scenario / campaign-spec key ``plugins = ["FILE.py", ...]`` (paths relative to the TOML file).
  The file is imported once per process under a name derived from its absolute path, so the
  same file named twice is loaded once. Campaign workers (local or on a Dask cluster) load the
  scenario's plugin files themselves before flying; on a cluster the path must exist on the
  workers' machines.
* An **installed package**: entry points in the groups ``quadsim.controllers``,
  ``quadsim.faults`` and ``quadsim.references`` (``[project.entry-points."quadsim.controllers"]`` in its pyproject.toml,
  ``mine = "my_package.my_module"``); every such entry point is imported at the first
  :func:`load_entry_points` (each command calls it) and registers what it defines.

Inside, ``@controllers.register("name")`` adds a controller factory ``(design, **options)``,
``@faults.register`` a :class:`faults.Fault` subclass (at any hook: model, environment,
sensing or command). A file that fails to import, or registers a name that exists, is a
:class:`~quadsim.errors.ConfigError` (one line, exit 2 from the CLI).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
from collections.abc import Iterable
from pathlib import Path

from quadsim.errors import ConfigError, one_line

#: Entry-point groups an installed package may register in.
ENTRY_POINT_GROUPS = ("quadsim.controllers", "quadsim.faults", "quadsim.references")

_loaded_files: dict[str, str] = {}  # absolute path -> module name
_entry_point_modules: list[str] = []  # the modules the entry points named, in load order
_entry_points_loaded = False


def loaded_files() -> dict[str, str]:
    """The plugin files loaded in this process: absolute path -> module name (a copy). With
    :func:`entry_point_modules`, what :mod:`quadsim.loop.usercode` counts as the user's code."""
    return dict(_loaded_files)


def entry_point_modules() -> tuple[str, ...]:
    """The modules the loaded entry points named (``my_package.my_module``)."""
    return tuple(_entry_point_modules)


def _module_name(path: Path) -> str:
    return "quadsim_plugin_" + path.stem.replace("-", "_") + "_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]


def load_plugin_file(path: str | Path) -> str:
    """Import a plugin file (once per process); returns its module name."""
    p = Path(path).expanduser()
    try:
        p = p.resolve(strict=True)
    except (OSError, RuntimeError):
        raise ConfigError(f"plugin {path}: no such file") from None
    key = str(p)
    if key in _loaded_files:
        return _loaded_files[key]
    if p.is_dir() or p.suffix != ".py":
        raise ConfigError(f"plugin {path}: expected a .py file")
    name = _module_name(p)
    spec = importlib.util.spec_from_file_location(name, p)
    if spec is None or spec.loader is None:
        raise ConfigError(f"plugin {path}: cannot be imported")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except ConfigError as exc:
        sys.modules.pop(name, None)
        raise ConfigError(f"plugin {path}: {exc}") from None
    except BaseException as exc:  # noqa: BLE001 - a user's file may raise anything, SystemExit too
        sys.modules.pop(name, None)
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise ConfigError(f"plugin {path} failed to import: {type(exc).__name__}: {one_line(exc)}") from None
    _loaded_files[key] = name
    return name


def load_entry_points() -> list[str]:
    """Import every installed entry point of :data:`ENTRY_POINT_GROUPS` (once per process);
    returns their names."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return []
    _entry_points_loaded = True
    names = []
    for group in ENTRY_POINT_GROUPS:
        for ep in importlib.metadata.entry_points(group=group):
            try:
                ep.load()
            except BaseException as exc:  # noqa: BLE001 - an installed plugin may raise anything
                if isinstance(exc, KeyboardInterrupt):
                    raise
                raise ConfigError(f"plugin {ep.name!r} (entry point {ep.value}, group {group}) failed to load: "
                                  f"{type(exc).__name__}: {one_line(exc)}") from None
            names.append(ep.name)
            _entry_point_modules.append(ep.module)
    return names


def load_plugins(files: Iterable[str | Path] = ()) -> None:
    """Installed entry points, then each file in order."""
    load_entry_points()
    for f in files:
        load_plugin_file(f)


def resolve_paths(files: Iterable[str], base_dir: Path | None) -> tuple[str, ...]:
    """Plugin paths as absolute strings, relative ones taken from ``base_dir`` (a TOML file's
    folder) or the working directory."""
    out = []
    for f in files:
        if not isinstance(f, str) or not f:
            raise ConfigError(f"plugins must be a list of file names, got {f!r}")
        p = Path(f).expanduser()
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        out.append(str(p.resolve()))
    return tuple(out)
