"""What several test files share (imported as ``tests.helpers``, as the tests import each other).

- :func:`same`, :func:`differing`: flight results compared bit for bit, for the loops that must
  give the same bytes (the batch, the fused loop): arrays by dtype, shape and bytes (NaN equal to
  NaN), containers and dataclasses item by item, the fault objects by their specs.
- :func:`serial_local_pool`: ``quadsim.campaign.local_pool`` as an in-process pool, for the tests
  that stub ``quadsim paper``'s flights.
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np


def same(a, b) -> bool:
    """Equal bit for bit: arrays by value and dtype (NaN equal to NaN), containers item by item."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)  # noqa: PLR0124 - NaN floats


def differing(a, b) -> list[str]:
    """The fields in which two RolloutResults differ (wall_time, a clock reading, aside; the
    fault objects are each rollout's own: compared by their specs)."""
    def value(r, name):
        v = getattr(r, name)
        return [f.spec() for f in v] if name == "faults" and v is not None else v

    return [f.name for f in dataclasses.fields(a)
            if f.name != "wall_time" and not same(value(a, f.name), value(b, f.name))]


def serial_local_pool(monkeypatch) -> None:
    """Replace ``quadsim.campaign.local_pool`` (for this test) by a pool that maps in this process,
    in order: no worker starts, and stubbed flight functions are called as they are."""
    from quadsim import campaign

    class Pool:
        def map(self, fn, items, chunksize=1):
            return map(fn, items)

    @contextlib.contextmanager
    def local_pool(workers):
        yield Pool()

    monkeypatch.setattr(campaign, "local_pool", local_pool)
