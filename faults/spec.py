"""Parsing the fault spec grammar ``KIND[:key=value,...]@START[-END]`` (design.md).

Rotors are numbered 1-4 as in the paper; times in seconds; every kind but ``stuck`` also takes
``ramp=SECONDS`` for a gradual onset. Examples::

    loe:rotor=1,factor=0.5@13          50 % loss of rotor 1 at 13 s (paper case a)
    invert:rotor=1,factor=0.5@13       50 % loss with inversion (paper case b)
    com:dx=0.05,dy=-0.02@10-20         CoM 5 cm forward, 2 cm left, from 10 s to 20 s
    kf:rotor=3,factor=-0.3,ramp=2@8    rotor 3's thrust coefficient goes to -0.3 k_f over 2 s
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from quadsim.faults.base import Fault, fault_class
from quadsim.errors import SpecError


def _number(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SpecError(f"fault {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SpecError(f"fault {spec!r}: {what} must be finite, got {text!r}")
    return value


def _split_times(when: str) -> tuple[str, str | None]:
    """``START[-END]`` split at the dash between the two numbers: not a leading sign (``-1`` is
    a negative start, refused by the fault) and not an exponent's sign (``1e-3`` is one number)."""
    for i, ch in enumerate(when):
        if ch == "-" and i > 0 and when[i - 1] not in "eE":
            return when[:i], when[i + 1:]
    return when, None


def _table_number(value: object, what: str, kind: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"fault table for {kind!r}: {what} must be a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:
        raise SpecError(f"fault table for {kind!r}: {what} {value!r} is too large") from None
    if not math.isfinite(number):
        raise SpecError(f"fault table for {kind!r}: {what} must be finite, got {value!r}")
    return number


def parse_fault(spec: str) -> Fault:
    """Parse one fault spec; SpecError naming the problem if it is malformed."""
    text = spec.strip()
    if "@" not in text:
        raise SpecError(f"fault {spec!r}: missing '@START' (grammar KIND[:key=value,...]@START[-END])")
    head, when = text.rsplit("@", 1)
    kind, _, keytext = head.partition(":")
    cls = fault_class(kind.strip())
    values: dict[str, float] = {}
    if keytext.strip():
        for item in keytext.split(","):
            name, eq, value = item.partition("=")
            name = name.strip()
            if not eq or not name:
                raise SpecError(f"fault {spec!r}: {item.strip()!r} is not key=value")
            if name in values:
                raise SpecError(f"fault {spec!r}: key {name!r} given twice")
            values[name] = _number(value.strip(), f"key {name}", spec)
    start_text, end_text = _split_times(when.strip())
    start = _number(start_text, "start time", spec)
    end = None if end_text is None else _number(end_text, "end time", spec)
    ramp = values.pop("ramp", 0.0)
    try:
        return cls(start=start, end=end, ramp=ramp, **values)
    except SpecError as exc:
        raise SpecError(f"fault {spec!r}: {exc}") from None


def fault_from_table(table: Mapping[str, object]) -> Fault:
    """A fault from a scenario-TOML table: ``{kind = "loe", rotor = 1, factor = 0.5, start = 13}``.

    SpecError naming the kind and the key if the table is not a table, has no string ``kind``
    or ``start``, or holds a value that is not a finite number."""
    if not isinstance(table, Mapping):
        raise SpecError(f"a [[fault]] entry must be a table (kind, start, ...), got {table!r}")
    data = dict(table)
    kind = data.pop("kind", None)
    if not isinstance(kind, str):
        raise SpecError(f"fault table {dict(table)} needs a string 'kind'")
    cls = fault_class(kind)
    if "start" not in data:
        raise SpecError(f"fault table for {kind!r} needs 'start'")
    start = _table_number(data.pop("start"), "start", kind)
    end = data.pop("end", None)
    end = None if end is None else _table_number(end, "end", kind)
    ramp = _table_number(data.pop("ramp", 0.0), "ramp", kind)
    values = {k: _table_number(v, k, kind) for k, v in data.items()}
    try:
        return cls(start=start, end=end, ramp=ramp, **values)
    except SpecError as exc:
        raise SpecError(f"fault table for {kind!r}: {exc}") from None
