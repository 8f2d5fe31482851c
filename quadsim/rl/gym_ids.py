"""The Gymnasium ids quadsim registers, as entry-point strings, and their registration when
gymnasium is imported.

``import quadsim`` calls :func:`watch`, which neither imports gymnasium (0.5 s here, ten times
``import quadsim``) nor MuJoCo: if gymnasium is imported already the ids are registered at once,
otherwise as soon as it is (a finder on ``sys.meta_path`` wraps gymnasium's loader, as
:mod:`quadsim.mujoco_log` does for MuJoCo's). Without gymnasium installed nothing is installed
(``importlib.util.find_spec``). The entry points name :mod:`quadsim.rl.gym`, imported only by
``gymnasium.make``/``make_vec``.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings

#: id -> (entry_point, vector_entry_point)
IDS = {
    "quadsim/Hover-v0": ("quadsim.rl.gym:make_hover", "quadsim.rl.gym:make_hover_vec"),
    "quadsim/FaultRecovery-v0": ("quadsim.rl.gym:make_fault_recovery", "quadsim.rl.gym:make_fault_recovery_vec"),
}


def register(gymnasium: object | None = None) -> None:
    """Register :data:`IDS` with gymnasium's registry (an id already registered is left as it is)."""
    if gymnasium is None:
        import gymnasium
    for env_id, (entry, vector_entry) in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry, vector_entry_point=vector_entry)


def _register_quietly(module: object) -> None:
    try:
        register(module)
    except Exception as exc:  # noqa: BLE001 - never break gymnasium's import (an incompatible version, say)
        warnings.warn(f"quadsim could not register its Gymnasium environments: {exc}", stacklevel=2)


def watch() -> None:
    """Register now if gymnasium is imported already, else when it is; nothing without gymnasium."""
    if "gymnasium" in sys.modules:
        _register_quietly(sys.modules["gymnasium"])
    elif not any(isinstance(f, _RegisterOnImport) for f in sys.meta_path) and _installed():
        sys.meta_path.insert(0, _RegisterOnImport())


def _installed() -> bool:
    """Whether gymnasium can be imported (without importing it); a finder that refuses it
    counts as absent, so ``import quadsim`` never fails for gymnasium's sake."""
    try:
        return importlib.util.find_spec("gymnasium") is not None
    except (ImportError, ValueError):
        return False


class _RegisterOnImport:
    """Finds nothing itself: when ``gymnasium`` is imported, it wraps the real loader so that the
    ids are registered right after the module is executed."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> object:
        if name != "gymnasium":
            return None
        for finder in [f for f in sys.meta_path if f is not self]:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _Loader(spec.loader)
                return spec
        return None


class _Loader:
    def __init__(self, loader: object) -> None:
        self._loader = loader

    def create_module(self, spec: object) -> object:
        return self._loader.create_module(spec)

    def exec_module(self, module: object) -> None:
        self._loader.exec_module(module)
        _register_quietly(module)

    def __getattr__(self, name: str) -> object:  # get_resource_reader, is_package, ...: the real loader's
        return getattr(self._loader, name)
