"""Output files: checked before any work, written whole beside their place, published without
replacing anything.

The rule (README, "bad input"): nothing a user owns is deleted or overwritten by quadsim. So

* every output path a command is given is checked before it flies (:meth:`Outputs.claim`,
  :func:`output_file`): a path that exists, even as a dangling symlink, is a one-line
  :class:`~quadsim.errors.ConfigError` naming it;
* every file is written to a fresh temporary file in its own directory (:func:`new_file`):
  ``.NAME.XXXXXXXX.part.SUFFIX``, removed on any failure or interrupt;
* and published with ``os.link(tmp, final)``, which fails if ``final`` exists (a file system
  without hard links: ``O_CREAT | O_EXCL`` and a copy), so a second process racing for the same
  name, or a file that appeared during the flight, gets the same one-line error instead of
  being replaced.

A command's files are published together (:meth:`Outputs.publish`), all or none: if one name
is taken, the links already made are undone. Interrupts (Ctrl-C, SIGTERM and SIGHUP, which
every command turns into one, :mod:`quadsim.interrupts`): one before publishing removes the
temporary files and publishes nothing; one that arrives while the links are made is held, and
undoes them; from the end of publishing until the :class:`Outputs` block closes the command has
finished, so an interrupt is too late and is dropped.

Two outputs are reopened on purpose and are not written here: the campaign database (``--out``
resumes a campaign's own SQLite file) and a paper directory, whose earlier ``quadsim paper``
files are replaced (:mod:`quadsim.report.paper`, with :func:`written_in_place` for its manifest).
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from quadsim.errors import ConfigError
from quadsim.interrupts import Hold, held

#: The end of every refusal of an existing path.
NO_OVERWRITE = "quadsim does not overwrite files (remove it or choose another name)"
#: errno values of a file system that refuses hard links (FAT, some network and FUSE mounts).
_NO_HARD_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.ENOSYS, errno.EMLINK, errno.EXDEV}


def writable_dir(d: Path) -> bool:
    """Whether a file can be created in the existing directory ``d``: write access, and (since
    a privileged user passes ``os.access`` everywhere) a probe file created and removed again."""
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(prefix=".quadsim-probe-", dir=d)
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def output_dir(path: str | Path, flag: str) -> Path:
    """The directory ``path`` a command will write into (created later, by the command): it is
    a directory or does not exist yet, and the nearest of it and its parent is a writable
    directory; else ConfigError naming ``flag`` (e.g. "--out"). Checked before anything is
    flown or written."""
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{flag} {path}: exists and is not a directory")
    parent = d if d.exists() else d.parent
    if not parent.is_dir():
        raise ConfigError(f"{flag} {path}: {_no_directory(parent)}")
    if not writable_dir(parent):
        raise ConfigError(f"{flag} {path}: directory {parent} is not writable")
    return d


def _no_directory(d: Path) -> str:
    """Why ``d`` (not a directory) cannot hold a file: it is a file, or it does not exist."""
    return f"{d} is a file, not a directory" if d.exists() else f"directory {d} does not exist"


def check_new_file(p: Path, name: str | None = None) -> None:
    """ConfigError naming ``name`` (default the path) unless ``p`` can be created as a new file:
    not a directory, nothing there yet (not even a dangling symlink), its directory exists, and
    this process can create a file in it."""
    name = str(p) if name is None else name
    if p.is_dir():
        raise ConfigError(f"{name}: is a directory, not a file")
    if p.exists() or p.is_symlink():
        raise ConfigError(f"{name} exists; {NO_OVERWRITE}")
    if not p.parent.is_dir():
        raise ConfigError(f"{name}: {_no_directory(p.parent)}")
    longest = _name_max(p.parent) - _TEMP_EXTRA  # the temporary file's name must fit too
    if len(os.fsencode(p.name)) > longest:
        raise ConfigError(f"{name}: the file name is too long (at most {longest} bytes here)")
    if not writable_dir(p.parent):
        raise ConfigError(f"{name}: directory {p.parent} is not writable")


def _name_max(d: Path) -> int:
    """The longest file name [bytes] the file system of ``d`` takes (255 if it does not say)."""
    try:
        return int(os.pathconf(d, "PC_NAME_MAX"))
    except (AttributeError, OSError, ValueError):
        return 255


def check_writable_file(p: Path, name: str | None = None) -> None:
    """ConfigError naming ``name`` (default the path) unless ``p`` can be written as a file that
    may already exist: for the campaign database alone, which ``--out`` reopens to resume (its
    content is checked by :func:`quadsim.campaign.db.check_database`)."""
    name = str(p) if name is None else name
    if p.is_dir():
        raise ConfigError(f"{name}: is a directory, not a file")
    if not p.parent.is_dir():
        raise ConfigError(f"{name}: {_no_directory(p.parent)}")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise ConfigError(f"{name}: the file is not writable")
    elif not writable_dir(p.parent):
        raise ConfigError(f"{name}: directory {p.parent} is not writable")


def output_file(path: str | None, suffix: str | tuple[str, ...], flag: str | None = None) -> Path | None:
    """An output file flag checked before any work (ConfigError otherwise, naming ``flag PATH``):
    the right suffix (one, or a tuple of allowed ones) and :func:`check_new_file`. None passes
    through."""
    if path is None:
        return None
    p = Path(path)
    name = f"{flag} {path}" if flag else str(path)
    suffixes = (suffix,) if isinstance(suffix, str) else suffix
    if p.suffix.lower() not in suffixes:
        raise ConfigError(f"{name}: expected a {' or '.join(suffixes)} file")
    check_new_file(p, name)
    return p


def _same_file_key(p: Path) -> Path:
    """One key per file: the directory resolved (symlinks followed), the name as given."""
    return p.parent.resolve() / p.name


class Outputs:
    """The output files of one command: claimed before any work, published together at the end.

    Use as a context manager around the writing::

        outputs = Outputs()
        save = outputs.claim(args.save, ".rrd", "--save")      # before flying
        ...
        with outputs:
            save_rrd(result, vehicle, save, outputs=outputs)     # written to a temporary file
            outputs.publish()                                    # every file, or none
            print(summary)                                       # a Ctrl-C here is too late

    Leaving the block by an exception (a Ctrl-C included) before :meth:`publish` removes every
    temporary file: nothing is published.

    Args:
        ignore_late_interrupts: for the ``quadsim`` program, which exits once its command
            returns: after publishing, the ending signals (SIGINT, SIGTERM, SIGHUP) are left
            ignored when the block closes instead of getting their handlers back, so a Ctrl-C
            in the milliseconds the command takes to return cannot turn a finished run into an
            interrupted one.
    """

    def __init__(self, ignore_late_interrupts: bool = False) -> None:
        self._names: dict[Path, str] = {}
        self._staged: list[tuple[Path, Path]] = []
        self._hold = Hold()
        self._published = False
        self._ignore_late = ignore_late_interrupts

    def claim(self, path: str | None, suffix: str | tuple[str, ...], flag: str) -> Path | None:
        """:func:`output_file`, and remembered for the messages; two flags naming one file are a
        ConfigError. None passes through."""
        p = output_file(path, suffix, flag)
        if p is None:
            return None
        other = self.claimed_by(p)
        if other is not None:
            raise ConfigError(f"{flag} {path} and {other} name the same file")
        self._names[_same_file_key(p)] = f"{flag} {path}"
        return p

    def claimed_by(self, path: Path) -> str | None:
        """``FLAG PATH`` of the claim naming the file ``path``, or None."""
        return self._names.get(_same_file_key(path))

    def name(self, path: Path) -> str:
        """How messages name ``path``: the flag that gave it, or the path itself."""
        return self.claimed_by(path) or str(path)

    def stage(self, tmp: Path, final: Path) -> None:
        """Hand over a complete temporary file, to be published as ``final`` (by :meth:`publish`)."""
        if self._published:
            raise RuntimeError("these outputs are published already")
        self._staged.append((tmp, final))

    def publish(self) -> None:
        """Publish every staged file under its final name, none replacing anything; all or none.

        Raises:
            ConfigError: a final name exists now (it appeared during the run, or another process
                took it): the files already linked are removed again, nothing is published.
            KeyboardInterrupt: a Ctrl-C (or :class:`~quadsim.interrupts.Interrupted`, another
                ending signal) arrived while publishing; nothing is published.
        """
        self._hold.start()  # until the block closes: an ending signal from here on is noted, not raised
        done: list[tuple[Path, os.stat_result]] = []
        try:
            for tmp, final in self._staged:
                done.append((final, _link_new(tmp, final, self.name(final))))
            self._hold.deliver()  # one noted while linking raises now: undo, as if it had come just before
        except BaseException:
            for final, st in done:
                _remove_if_ours(final, st)
            raise
        self._published = True
        for tmp, _ in self._staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, *exc: object) -> None:
        self._hold.stop(ignore=self._published and self._ignore_late)  # a late signal is dropped
        if not self._published:
            for tmp, _ in self._staged:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            self._staged = []


def command_outputs(args: object) -> Outputs:
    """The :class:`Outputs` the command line made for this command (``args.outputs``, with the
    program's policy), or a fresh one for a command called without it."""
    given = getattr(args, "outputs", None)
    return given if isinstance(given, Outputs) else Outputs()


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Run a short step that must not be cut in two (a third-party object half-built by a
    KeyboardInterrupt complains on stderr when collected): a signal that ends the command
    (Ctrl-C, SIGTERM, SIGHUP: :mod:`quadsim.interrupts`) during it is raised once it is done."""
    with held():
        yield


#: What a temporary file's name adds to its target's: "." + "." + 8 random characters + ".part".
_TEMP_EXTRA = 15


def _temp_beside(path: Path) -> Path:
    """A fresh empty file in ``path``'s directory, hidden, named after it and ending in its
    suffix (matplotlib reads the format from it), with the mode a plain ``open()`` gives:
    ``.STEM.XXXXXXXX.partSUFFIX``, :data:`_TEMP_EXTRA` bytes longer than the target's name."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".part{path.suffix}", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # not mkstemp's 0600
    return Path(tmp)


@contextlib.contextmanager
def new_file(path: str | Path, outputs: Outputs | None = None) -> Iterator[Path]:
    """Write a new file whole or not at all: yields a temporary path beside ``path`` to write.

    On success it is handed to ``outputs`` (published with the command's other files by
    :meth:`Outputs.publish`), or without ``outputs`` published at once. On any failure it is
    removed. ConfigError if ``path`` exists, now or at publishing.
    """
    path = Path(path)
    if outputs is None:
        with Outputs() as own:
            with new_file(path, own) as tmp:
                yield tmp
            own.publish()
        return
    if outputs.claimed_by(path) is not None and (path.exists() or path.is_symlink()):
        raise _appeared(outputs.name(path))  # free when the command started
    check_new_file(path, outputs.name(path))
    tmp = _temp_beside(path)
    try:
        yield tmp
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    outputs.stage(tmp, path)


def _link_new(tmp: Path, final: Path, name: str) -> os.stat_result:
    """``final`` made as a second name of ``tmp`` (or, without hard links, a new file copied from
    it); its stat. ConfigError if ``final`` exists."""
    try:
        try:
            os.link(tmp, final)
        except OSError as exc:
            if isinstance(exc, FileExistsError) or exc.errno not in _NO_HARD_LINKS:
                raise
            _copy_new(tmp, final)
    except FileExistsError:
        raise _appeared(name) from None
    return os.stat(final, follow_symlinks=False)


def _appeared(name: str) -> ConfigError:
    """The error for a name that was free when checked and is taken now."""
    return ConfigError(f"{name} exists (it appeared during the run); {NO_OVERWRITE}; none of the run's "
                       "output files were written")


def _copy_new(tmp: Path, final: Path) -> None:
    """``final`` created exclusively (FileExistsError if it exists) with ``tmp``'s bytes and mode;
    removed again if copying fails."""
    mode = os.stat(tmp).st_mode & 0o777
    fd = os.open(final, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), mode)
    try:
        with os.fdopen(fd, "wb") as dst, open(tmp, "rb") as src:
            shutil.copyfileobj(src, dst)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(final)
        raise


def _remove_if_ours(final: Path, st: os.stat_result) -> None:
    """Undo a publication: remove ``final`` if it is still the file made then (same inode)."""
    with contextlib.suppress(OSError):
        now = os.stat(final, follow_symlinks=False)
        if (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino):
            os.unlink(final)


@contextlib.contextmanager
def written_in_place(path: str | Path) -> Iterator[Path]:
    """Rewrite a file quadsim itself owns, whole or not at all (the paper directory's manifest,
    never a user's file): yields a temporary path beside ``path``; on success it replaces
    ``path``, on any failure it is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = _temp_beside(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
