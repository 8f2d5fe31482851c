"""Shared fixtures: flights are expensive, so each distinct scenario is flown once per session."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "disable")


@pytest.fixture(scope="session")
def fly():
    """fly(controller, *faults, duration=30.0, **scenario_keys) -> (summary dict, RolloutResult), cached."""
    from quadsim.analysis.metrics import summarise
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import run_scenario

    cache: dict = {}

    def _fly(controller: str, *faults: str, duration: float = 30.0, **keys):
        key = (controller, faults, duration, tuple(sorted(keys.items())))
        if key not in cache:
            result = run_scenario(Scenario(controller=controller, faults=faults, duration=duration, **keys))
            cache[key] = (summarise(result), result)
        return cache[key]

    return _fly
