"""quadsim.batch: flights stepped together are each the flight flown alone, bit for bit."""

from __future__ import annotations

import pytest

from quadsim.batch import check_batch, fly, fly_scenarios, groups
from quadsim.errors import ConfigError
from quadsim.loop.hooks import Component
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario

from tests.helpers import differing, same

#: Mixed flights, of controller x plant combinations the suite flies already (no new kernel to
#: compile): three mm-l1 flights share a fused step (different faults, onsets, seeds, durations),
#: two lqr ones (one lost to the ground mid-batch), mrac with sensor noise and two model faults at
#: different events, l1 with GNSS sensing and a stuck rotor (command filter), and the realistic
#: motor under mm-l1-motor.
CASES = [
    dict(controller="mm-l1", faults=("invert:rotor=1,factor=0.5@0.3",), duration=1.0, seed=1),
    dict(controller="mm-l1", faults=("loe:rotor=2,factor=0.5@0.5",), duration=0.8, seed=2),
    dict(controller="mm-l1", faults=(), duration=1.2, seed=3),
    dict(controller="lqr", faults=("invert:rotor=1,factor=0.5@0.3",), duration=1.2),
    dict(controller="lqr", faults=(), duration=0.7),
    dict(controller="mrac", sensor_noise=1e-4, faults=("com:dx=0.01@0.2", "mass:factor=1.2@0.4"), duration=0.9,
         seed=4),
    dict(controller="l1", sensors="gnss", faults=("stuck:rotor=3@0.3",), duration=0.8, seed=5),
    dict(controller="mm-l1-motor", plant="realistic", faults=("invert:rotor=1,factor=0.5@0.4",), duration=0.9),
]


@pytest.fixture(scope="module")
def flown():
    scenarios = [Scenario(**c) for c in CASES]
    alone = [Rollout(sc).run() for sc in scenarios]
    rollouts = [Rollout(sc) for sc in scenarios]
    return scenarios, alone, rollouts, fly(rollouts)


def test_each_batched_flight_is_its_rollout_run_bit_for_bit(flown):
    scenarios, alone, rollouts, batched = flown
    for case, a, b in zip(CASES, alone, batched, strict=True):
        assert differing(a, b) == [], case
    # What the batch covered: a flight lost mid-batch (the others flew on), flights of several
    # lengths, faults starting at several events, and shared fused steps.
    lost = [r.diverged_reason for r in batched]
    assert lost.count(None) == len(CASES) - 1 and "ground contact" in lost
    assert len({len(r.t) for r in batched}) >= 5
    by_step, alone_idx = groups(rollouts)
    assert alone_idx == [] and max(len(v) for v in by_step.values()) == 3


def test_flying_again_gives_the_same_bytes_and_results_come_back_in_order(flown):
    scenarios, alone, rollouts, _ = flown
    again = fly(list(reversed(rollouts[:3])))  # the rollouts reset for a new flight, as run() does
    for a, b in zip(reversed(alone[:3]), again, strict=True):
        assert differing(a, b) == []
        assert b.scenario == a.scenario


class _PythonSensing(Component):
    """A sensing component with no kernel: its flight takes the generic path, alone."""

    hook = "sensing"

    def sense(self, k, t, x):
        return x


def test_a_flight_without_a_compiled_form_flies_alone_in_its_place():
    sc = Scenario(controller="lqr", duration=0.1)
    plain, generic = Rollout(sc), Rollout(sc, components=[_PythonSensing()])
    by_step, alone = groups([plain, generic])
    assert alone == [1] and list(by_step.values()) == [[0]]
    a, b = fly([plain, generic])
    assert differing(a, Rollout(sc).run()) == [] and differing(b, a) == []


def test_observers_see_each_vehicles_steps_as_run_shows_them():
    sc = [Scenario(controller="lqr", duration=0.2, faults=("invert:rotor=2,factor=0.5@0.1",)),
          Scenario(controller="lqr", duration=0.1)]
    seen_alone, seen_batch = [[], []], [[], []]

    def observer(into):
        return lambda k, t, x, r, u, ctrl: into.append((k, t, x.copy(), u.copy()))

    for i, s in enumerate(sc):
        Rollout(s).run(on_step=observer(seen_alone[i]))
    fly([Rollout(s) for s in sc], [observer(seen_batch[0]), observer(seen_batch[1])])
    assert [len(s) for s in seen_alone] == [200, 100]
    assert same(seen_alone, seen_batch)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "4", 10**6])
def test_a_batch_size_is_a_whole_number_in_range(bad):
    with pytest.raises(ConfigError, match="batch must be a whole number"):
        check_batch(bad)


def test_one_rollout_twice_and_mismatched_observers_are_refused():
    r = Rollout(Scenario(controller="lqr", duration=0.1))
    with pytest.raises(ConfigError, match="each rollout once"):
        fly([r, r])
    with pytest.raises(ConfigError, match="one observer"):
        fly([r], [None, None])
    assert len(fly_scenarios([Scenario(controller="lqr", duration=0.1)] * 3, batch=2)) == 3


def test_what_is_not_a_rollout_or_an_observer_is_refused_before_anything_flies():
    """A Scenario handed to fly (fly_scenarios takes those), a string to fly_scenarios, an
    observer that is not a function: each was an AttributeError or TypeError from inside the
    loop (the observer's only once its flight had flown its first step)."""
    r = Rollout(Scenario(controller="lqr", duration=0.1))
    with pytest.raises(ConfigError, match="rollout 1 is a Scenario .fly_scenarios builds them"):
        fly([r, Scenario(controller="lqr", duration=0.1)])
    with pytest.raises(ConfigError, match="scenario 0 is a str"):
        fly_scenarios(["lqr"])
    with pytest.raises(ConfigError, match=r"on_steps\[0\] must be a function"):
        fly([r], [3])
    assert r.plant.data.time == 0.0  # nothing flew


#: A small mixed batch for the compiled group (path="compiled"): lqr flights in two fused-step
#: modules (plain, and with a stuck rotor's command kernel), faults starting mid-flight at
#: different steps, one flight lost to the ground, durations that differ.
COMPILED_CASES = [
    dict(controller="lqr", faults=("invert:rotor=1,factor=0.5@0.3",), duration=1.2),
    dict(controller="lqr", faults=(), duration=0.7),
    dict(controller="lqr", faults=("loe:rotor=2,factor=0.5@0.25",), duration=0.5, seed=3),
    dict(controller="lqr", faults=("mass:factor=1.2@0.1", "com:dx=0.01@0.35"), duration=0.6),
    dict(controller="lqr", faults=("stuck:rotor=3@0.3",), duration=0.8),
    dict(controller="lqr", faults=("stuck:rotor=2@0.2",), duration=0.4, seed=6),
]


@pytest.mark.parametrize("path", ["compiled", "per-step"])
def test_the_compiled_group_and_the_per_step_lockstep_give_each_flights_bytes(path):
    scenarios = [Scenario(**c) for c in COMPILED_CASES]
    rollouts = [Rollout(sc) for sc in scenarios]
    by_step, alone_idx = groups(rollouts)
    assert alone_idx == [] and sorted(len(v) for v in by_step.values()) == [2, 4]
    batched = fly(rollouts, path=path)
    for case, sc, b in zip(COMPILED_CASES, scenarios, batched, strict=True):
        assert differing(Rollout(sc).run(), b) == [], case
    assert [r.diverged_reason for r in batched].count("ground contact") == 1
    assert len({len(r.t) for r in batched}) == len(COMPILED_CASES)


def test_an_unknown_batch_path_is_refused():
    with pytest.raises(ConfigError, match="path must be one of compiled, sequential, per-step"):
        fly([Rollout(Scenario(controller="lqr", duration=0.1))], path="lockstep")
