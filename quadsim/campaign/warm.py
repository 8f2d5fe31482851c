"""Warm-up of the campaign pool's forkserver: importing this module flies one tiny flight.

:func:`quadsim.campaign.executors.start_forkserver` lists this module among the server's
preloads, so the server, a fresh interpreter every worker is forked from, pays once what each
worker's first row would otherwise pay again: compiling the X-pro's MJCF, designing a controller,
loading numba's compiled kernels (the frames, the divergence test, a controller's step) and
SciPy's LP solver for the hover check. Workers inherit all of it (fork, copy on write). A flight
that fails here changes nothing: the workers then do the same work themselves, and the error, if
it is a real one, is the first row's.

Nothing is written but the caches a flight fills anyway (the numba and LP caches, keyed by
content); the warm-up's result is dropped.
"""

from __future__ import annotations


def warm_up() -> bool:
    """Fly 2 ms of the paper's l1 flight on the X-pro; True if it flew."""
    try:
        from quadsim.loop.rollout import Rollout
        from quadsim.scenario import Scenario

        Rollout(Scenario(controller="l1", duration=0.002)).run()
    except Exception:  # noqa: BLE001 - a warm-up only: the workers do the work themselves
        return False
    return True


WARMED = warm_up()
