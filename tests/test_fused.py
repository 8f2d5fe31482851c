"""The fused whole-period loop flies the same bytes as the per-step loop and the generic loop.

The fused loop (``Rollout.run()`` by default, ``fly`` of :mod:`quadsim.loop.stepgen`) runs every
step between two events in one numba call, MuJoCo's step called from compiled code and
``mjData.ncon`` read through a verified offset (:mod:`quadsim.loop.native`). Each case is flown
three ways, fused, per step (``fused=False``) and generic (``compiled=False``), and every field
of the results must be equal to the bit (the wall time aside). The flights reuse controller x
plant combinations the suite already flies (no new kernel to compile). No timing assertions.
"""

from __future__ import annotations

import mujoco
import pytest

from quadsim.errors import ConfigError
from quadsim.loop import native
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario

from tests.helpers import differing

CASES = {
    "no fault": dict(controller="mm-l1", duration=1.0, seed=3),
    "inversion mid-flight": dict(controller="mm-l1", faults=("invert:rotor=1,factor=0.5@0.3",), duration=1.0,
                                 seed=1),
    "lost to the ground": dict(controller="lqr", faults=("invert:rotor=1,factor=0.5@0.3",), duration=1.2),
    "two substeps": dict(controller="mrac", control_rate=500.0, duration=1.0),
    "realistic motor + mocap": dict(controller="l1", sensors="mocap", plant="realistic",
                                    faults=("loe:rotor=2,factor=0.6@0.3",), seed=4, duration=1.0),
    "instability warning": dict(controller="lqr", faults=("invert:rotor=1,factor=1e90@0.005",), duration=0.01),
}


@pytest.fixture(scope="module")
def flown():
    """Each case: (rollout, {loop: result}, (Python-side mj_step calls, event times [s]) of the
    fused flight)."""
    assert native.fused_unavailable() is None  # (its own check steps a probe scene: done before counting)
    out = {}
    for name, kw in CASES.items():
        ro = Rollout(Scenario(**kw))
        calls, events = [], []
        python_step, python_events = mujoco.mj_step, ro._events

        def counted(model, data, nstep=1):
            calls.append(nstep)
            python_step(model, data, nstep)

        def at_events(t):
            events.append(float(t))
            python_events(t)

        mujoco.mj_step, ro._events = counted, at_events
        try:
            fused = ro.run()
        finally:
            mujoco.mj_step = python_step
            del ro._events
        out[name] = (ro, {"fused": fused, "per-step": ro.run(fused=False), "generic": ro.run(compiled=False)},
                     (calls, events))
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_the_fused_loop_is_the_per_step_and_the_generic_loop_bit_for_bit(flown, case):
    ro, results, _ = flown[case]
    assert ro.loop_path()[0] == "compiled" and ro.loop_path()[1].endswith(", fused loop")
    fused = results["fused"]
    assert differing(fused, results["per-step"]) == []
    assert differing(fused, results["generic"]) == []


def test_the_cases_cover_what_they_are_named_for(flown):
    """What each case makes the fused loop do, from the physics of its flight."""
    lost = {name: (r["fused"].diverged_reason, len(r["fused"].t)) for name, (_, r, _) in flown.items()}
    assert lost["no fault"] == (None, 1001) and lost["inversion mid-flight"] == (None, 1001)
    assert lost["lost to the ground"][0] == "ground contact" and 301 < lost["lost to the ground"][1] < 1201
    assert lost["instability warning"][0] == "MuJoCo instability warning"
    ro, results, _ = flown["two substeps"]
    assert ro.substeps == 2 and len(results["fused"].t) == 501
    # The inversion negates rotor 1's thrust: the fault acted, at its event.
    thrust = flown["inversion mid-flight"][1]["fused"].thrust
    assert thrust[299, 0] > 0 > thrust[301, 0]
    # mjData.ncon read from compiled code saw the contact that ended the grounded flight.
    ground = flown["lost to the ground"][0]
    assert ground.plant.data.ncon > 0 and ground.plant.vehicle_contacts() > 0


def test_python_steps_mujoco_only_at_events(flown):
    """Between events MuJoCo is stepped from compiled code: Python's mj_step runs once per event
    step, for the flight's substeps (never in a flight without events; the contact that ends a
    flight is counted in Python, not stepped)."""
    for name, (ro, _, (calls, events)) in flown.items():
        assert calls == [ro.substeps] * len(events), name
    assert flown["no fault"][2] == ([], [])
    assert 0.3 in flown["inversion mid-flight"][2][1]  # the fault's onset


def test_the_ncon_offset_is_verified_and_a_wrong_one_is_rejected(flown):
    offset = native.find_ncon_offset()
    assert offset is not None and native.verify_ncon_offset(offset)
    for wrong in (offset - 8, offset - 4, offset + 4, offset + 8, offset + 2, -4, 1 << 30):
        assert not native.verify_ncon_offset(wrong), wrong
    # On a flight's own data, in contact with the ground and not.
    data = flown["lost to the ground"][0].plant.data
    assert data.ncon > 0 and native.ncon_view(data, offset)[0] == data.ncon
    assert native.ncon_view(data, offset + 4) is None or native.ncon_view(data, offset + 4)[0] != data.ncon
    airborne = flown["no fault"][0].plant.data
    assert airborne.ncon == 0 and native.ncon_view(airborne, offset)[0] == 0


def test_without_a_verified_ncon_the_flight_takes_the_per_step_loop(flown, monkeypatch):
    ro, results, _ = flown["inversion mid-flight"]
    monkeypatch.setattr(native, "_state", {"why": "the place of mjData.ncon could not be verified", "offset": None})
    assert ro.loop_path() == ("compiled", "quadsim.controllers.kernels:adaptive_command, per-step loop: "
                              "the place of mjData.ncon could not be verified")
    with pytest.raises(ConfigError, match="no fused loop for this rollout: the place of mjData.ncon"):
        ro.run(fused=True)
    assert differing(ro.run(), results["fused"]) == []


def test_an_observer_of_every_step_takes_the_per_step_loop(flown):
    ro, results, _ = flown["no fault"]
    assert ro.loop_path(observed=True)[1].endswith("per-step loop: an observer sees every step")
    seen = []
    result = ro.run(on_step=lambda k, t, x, r, u, c: seen.append(k))
    assert seen == list(range(1000)) and differing(result, results["fused"]) == []


def test_a_flight_flown_in_short_calls_is_the_same_flight(flown, monkeypatch):
    """The fused loop returns to Python every FUSED_CHUNK steps (so that Ctrl-C is seen in a long
    flight); where the calls end changes nothing."""
    from quadsim.loop import rollout

    monkeypatch.setattr(rollout, "FUSED_CHUNK", 97)
    for case in ("inversion mid-flight", "lost to the ground", "two substeps"):
        ro, results, _ = flown[case]
        assert differing(ro.run(), results["fused"]) == [], case


def test_bindings_that_cannot_be_checked_mean_the_per_step_loop(flown, monkeypatch):
    """MuJoCo bindings without what the check reads (``MjData._address``, say) are a reason for
    the per-step loop, not an error."""
    def missing():
        raise AttributeError("'MjData' object has no attribute '_address'")

    monkeypatch.setattr(native, "_native_step_unavailable", missing)
    monkeypatch.setattr(native, "_state", {})
    ro, results, _ = flown["two substeps"]
    path, what = ro.loop_path()
    assert path == "compiled" and "per-step loop: MuJoCo's bindings could not be checked" in what and "_address" in what
    assert differing(ro.run(), results["fused"]) == []
