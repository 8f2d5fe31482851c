"""Exceptions for bad user input.

Every error a user can cause (a malformed model file, fault spec, scenario or flag) is a
:class:`QuadsimError`. The CLI turns one into a one-line message and exit status 2; library
callers catch it like any exception. A diverged flight is *not* an error: it is a result.
"""

from __future__ import annotations


class QuadsimError(Exception):
    """Base class of every user-facing error; its message is one line naming the problem."""


class ModelError(QuadsimError):
    """The MJCF model is missing, malformed, or not a four-rotor site-actuated vehicle."""


class SpecError(QuadsimError):
    """A fault spec, scenario file or campaign spec is malformed."""


class ConfigError(QuadsimError):
    """A setting (controller name, duration, rate, ...) has an invalid value."""


class RecordingError(QuadsimError):
    """A recording cannot be written, or a file is missing, truncated or not a rerun recording."""


def one_line(text: object) -> str:
    """The first non-blank line of ``text`` (an exception's message, say), stripped; "" if none."""
    for line in str(text).splitlines():
        if line.strip():
            return line.strip()
    return ""


def as_float(value: object, what: str, error: type[QuadsimError] = ConfigError) -> float:
    """``float(value)`` of a number a user gave; ``error`` (one line naming ``what``) if it is an
    integer too large for a float. TOML and JSON integers have no size limit, and float() of one
    beyond ~1.8e308 raises OverflowError, which is not a message. Type checks are the caller's."""
    try:
        return float(value)  # type: ignore[arg-type]
    except OverflowError:
        raise error(f"{what} must be a finite number, got an integer beyond a float's range (1.8e308)"
                    ) from None


def no_nul(path: object, what: str, error: type[QuadsimError] = ConfigError) -> None:
    """``error`` (one line naming ``what``) if the file name ``path`` holds a NUL character: no
    file system can name such a file, and the OS calls raise ValueError on it, not a message.
    (A TOML string can hold one as ``\\u0000``.)"""
    if "\0" in str(path):
        raise error(f"{what} {str(path)!r} contains a NUL character, which no file name can hold")
