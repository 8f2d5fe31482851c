"""Where numba keeps quadsim's compiled kernels when the installed tree cannot hold them.

The kernels are compiled with ``cache=True``: numba stores the machine code in the source's
``__pycache__`` and, if that is not writable (a read-only install, another user's checkout),
in ``~/.cache/numba``. If neither can be written, decorating the first kernel raises
``RuntimeError: cannot cache function ...`` when the module is imported, and every command
that flies or designs a controller ends in a traceback. :func:`ensure_cache_dir`, called by
the command line before numba is imported, points ``NUMBA_CACHE_DIR`` at a per-user
directory in that case. A value the user set is kept.
"""

from __future__ import annotations

import importlib.util
import os
import stat
import tempfile
from collections.abc import Iterable, MutableMapping
from pathlib import Path

#: Packages whose modules hold ``cache=True`` kernels.
PACKAGES = ("quadsim", "controllers")


def usable(path: Path) -> bool:
    """Whether numba could cache in ``path``: it can be created and a file written in it (the
    test numba itself makes)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def _package_cache_dirs() -> list[Path]:
    dirs = []
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)  # a top-level package: found, not imported
        for location in (spec.submodule_search_locations or []) if spec is not None else []:
            dirs.append(Path(location) / "__pycache__")
    return dirs


def _private_tmp_dir() -> Path | None:
    """``$TMPDIR/quadsim-numba-UID``, made private (0700) to this user; None if it exists and is
    not this user's private directory (someone else's code must never be loaded from it)."""
    path = Path(tempfile.gettempdir()) / f"quadsim-numba-{os.getuid()}"
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
    except OSError:
        return None
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        return None
    return path


def candidates(environ: MutableMapping[str, str]) -> list[Path]:
    """Per-user cache directories to try, in order: $XDG_CACHE_HOME (or ~/.cache)/quadsim/numba,
    then a private directory in the temporary directory."""
    out = []
    base = environ.get("XDG_CACHE_HOME") or (str(Path(environ["HOME"]) / ".cache") if environ.get("HOME") else "")
    if base:
        out.append(Path(base) / "quadsim" / "numba")
    tmp = _private_tmp_dir()
    if tmp is not None:
        out.append(tmp)
    return out


def ensure_cache_dir(environ: MutableMapping[str, str] | None = None,
                     package_dirs: Iterable[Path] | None = None) -> Path | None:
    """Set ``NUMBA_CACHE_DIR`` in ``environ`` (default ``os.environ``) to the first usable
    per-user directory if it is unset and a package's ``__pycache__`` is not usable. Call it
    before numba is imported (numba reads the variable once). Returns the directory set, or
    None (nothing to do, or nowhere usable: numba's own fallbacks then apply)."""
    environ = os.environ if environ is None else environ
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    dirs = _package_cache_dirs() if package_dirs is None else list(package_dirs)
    if all(usable(d) for d in dirs):
        return None
    for path in candidates(environ):
        if usable(path):
            environ["NUMBA_CACHE_DIR"] = str(path)
            return path
    return None
