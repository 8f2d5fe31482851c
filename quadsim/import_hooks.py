"""Run a function right after a module is imported, without importing it: how ``import quadsim``
stays cheap while MuJoCo's log handlers (:mod:`quadsim.mujoco_log`), the numba cache's repair
(:mod:`quadsim.loop.numba_cache`) and the Gymnasium ids (:mod:`quadsim.rl.gym_ids`) are in
place before anyone uses those libraries.

:func:`after_import` calls ``callback(module)`` at once if the module is imported already, else
puts a finder on ``sys.meta_path`` that finds nothing itself: when the module is imported, it
wraps the real loader so that ``callback`` runs right after the module is executed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


class AfterImport:
    """A ``sys.meta_path`` finder that wraps the loader of the module ``name`` (see the module)."""

    def __init__(self, name: str, callback: Callable[[object], None]):
        self.name, self.callback = name, callback

    def find_spec(self, name: str, path: object = None, target: object = None) -> object:
        if name != self.name:
            return None
        for finder in [f for f in sys.meta_path if f is not self]:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _Loader(spec.loader, self.callback)
                return spec
        return None


class _Loader:
    def __init__(self, loader: object, callback: Callable[[object], None]) -> None:
        self._loader, self._callback = loader, callback

    def create_module(self, spec: object) -> object:
        return self._loader.create_module(spec)

    def exec_module(self, module: object) -> None:
        self._loader.exec_module(module)
        self._callback(module)

    def __getattr__(self, name: str) -> object:  # get_resource_reader, is_package, ...: the real loader's
        return getattr(self._loader, name)


def after_import(name: str, callback: Callable[[object], None]) -> None:
    """``callback(module)`` now if ``name`` is imported, else right after it is (once a finder
    for this ``name`` and ``callback`` is on ``sys.meta_path``, calling again adds none)."""
    if name in sys.modules:
        callback(sys.modules[name])
    elif not any(isinstance(f, AfterImport) and f.name == name and f.callback is callback for f in sys.meta_path):
        sys.meta_path.insert(0, AfterImport(name, callback))
