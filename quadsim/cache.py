"""Where quadsim keeps what it can compute once and reuse: the per-user cache directory.

Two kinds of things live there: the generated fused steps (:mod:`quadsim.loop.stepgen`, in
``steps/``) and, kept by :func:`remember`, the solutions of the linear programs of the hover
checks (:mod:`quadsim.analysis.lp`, in ``lp/``), which every flight solves before it starts and
after it ends. Both are pure functions of their inputs, keyed by a digest of them, so a stale
entry cannot be read for a new input; deleting the directory only costs the time to rebuild it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import tempfile
import zipfile
from collections.abc import Callable, MutableMapping, Sequence
from pathlib import Path

import numpy as np

from quadsim.errors import ConfigError


def user_cache_home(environ: MutableMapping[str, str]) -> Path | None:
    """``$XDG_CACHE_HOME``, else ``$HOME/.cache`` (the password database's home if HOME is
    unset); None if neither is an absolute path. A relative ``XDG_CACHE_HOME`` is ignored, as the
    XDG Base Directory spec says: it would name a folder in whatever the working directory is."""
    base = environ.get("XDG_CACHE_HOME") or ""
    if os.path.isabs(base):
        return Path(base)
    home = environ.get("HOME")
    if not home:
        try:
            import pwd

            home = pwd.getpwuid(os.getuid()).pw_dir
        except (ImportError, KeyError, AttributeError):
            return None
    return Path(home) / ".cache" if os.path.isabs(home) else None


def cache_dir(kind: str) -> Path:
    """A writable directory ``kind`` (e.g. ``"steps"``) in ``$QUADSIM_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/quadsim`` (``~/.cache/quadsim``), else ``<tmp>/quadsim-<uid>``: the first
    where it can be created and written. ConfigError naming them if none can."""
    candidates = []
    if os.environ.get("QUADSIM_CACHE_DIR"):
        candidates.append(Path(os.environ["QUADSIM_CACHE_DIR"]))
    base = user_cache_home(os.environ)
    if base is not None:
        candidates.append(base / "quadsim")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"quadsim-{uid}")
    for d in candidates:
        try:
            (d / kind).mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(d / kind, os.W_OK | os.X_OK):
            return d / kind
    raise ConfigError(f"no writable cache directory for {kind} (tried {', '.join(map(str, candidates))}); "
                      "set QUADSIM_CACHE_DIR")


@functools.cache
def scipy_version() -> str:
    """The installed scipy's version, read from its metadata (without importing scipy)."""
    try:
        return importlib.metadata.version("scipy")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - scipy is a dependency
        return "unknown"


#: Bumped when what a remembered entry holds changes.
MEMO_FORMAT = 1


def _digest(kind: str, name: str, version: str, inputs) -> str:
    h = hashlib.sha256(f"quadsim-memo {MEMO_FORMAT} {kind} {name} {version}".encode())
    for value in inputs:
        if value is None:
            h.update(b"|none")
        elif isinstance(value, np.ndarray):
            h.update(f"|array {value.dtype.str} {value.shape}".encode())
            h.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, float):
            h.update(f"|float {value.hex()}".encode())
        else:
            h.update(f"|{type(value).__name__} {value!r}".encode())
    return h.hexdigest()


#: Entries :func:`remember` read or computed in this process (copies), by directory and digest: a
#: campaign worker asks for the same hover LP at the end of every flight, and reading its file
#: each time cost a few ms a row. The oldest are dropped first beyond :data:`_MEMO_SIZE`.
_MEMO: dict[tuple[str, str], list[np.ndarray]] = {}
_MEMO_SIZE = 256


def _hold(memo: tuple[str, str], out: Sequence[np.ndarray]) -> None:
    if len(_MEMO) >= _MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[memo] = [np.array(a, copy=True) for a in out]


def remember(kind: str, name: str, version: str, inputs: Sequence,
             compute: Callable[[], Sequence[np.ndarray]]) -> list[np.ndarray]:
    """``compute()``'s arrays, read from ``cache_dir(kind)`` if they were computed before for
    the same ``name``, ``version`` (of the library that computes them) and ``inputs`` (arrays,
    by dtype, shape and exact bytes; floats by their hex; None; other values by repr), else
    computed and stored. What is read back is what was computed, to the bit (``.npz``, no
    pickles). ``compute`` must be a pure function of the inputs. An entry that cannot be read
    is computed again, and one that cannot be written is not kept: neither is an error. Within
    a process an entry is read once (then held in memory, :data:`_MEMO`; copies returned)."""
    digest = _digest(kind, name, version, inputs)
    try:
        directory = cache_dir(kind)
    except ConfigError:
        directory = None
    memo = (str(directory), digest)
    held = _MEMO.get(memo)
    if held is not None:  # read or computed before in this process: no file read
        return [a.copy() for a in held]
    path = None if directory is None else directory / f"{digest}.npz"
    if path is not None:
        try:
            with np.load(path, allow_pickle=False) as entry:
                out = [entry[f"out{i}"] for i in range(len(entry.files))]
            _hold(memo, out)
            return out
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass
    out = [np.asarray(a) for a in compute()]
    _hold(memo, out)
    if path is not None:
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem[:16]}.", suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **{f"out{i}": a for i, a in enumerate(out)})
            os.replace(tmp, path)  # atomic: a reader sees no entry or the whole entry
        except (OSError, ValueError):
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
    return out
