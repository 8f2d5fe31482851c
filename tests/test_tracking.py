"""Tracking a moving reference (issue 23): the feed-forward, the yaw laws, MM-L1's switching on a
manoeuvre, and the paper's faults mid-manoeuvre section."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from quadsim import controllers, frames, references
from quadsim.cli.app import main
from quadsim.controllers.adaptive import SwitchingRule
from quadsim.controllers import feedforward, kernels
from quadsim.errors import ConfigError
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.vehicle.model import load_vehicle

START = np.array([0.0, 0.0, -2.0])  # the X-pro's hover keyframe (NED)
CIRCLE = {"radius": 2.0, "speed": 1.0}
EIGHT = {"amplitudes": [2.0, 1.0], "frequencies": [0.1, 0.2]}


@pytest.fixture(scope="module")
def design():
    return controllers.make_design(AnalyticModel(load_vehicle().params), 1e-3)


def _flat(kind: str, keys: dict, t: np.ndarray, yaw: float = 0.0) -> references.Flat:
    ref = references.make(kind, keys)
    ref.begin(START, yaw)
    return ref.at(t)


def _linear_flight(design, flat, u_ff, dt: float) -> np.ndarray:
    """The linear closed loop x' = A x + B (K_l x + K_g r + u_ff), the input held over each
    step (exact zero-order hold), from the reference's own state at t = 0: outputs C x (N, 4)."""
    a, b = design.a, design.b
    n = len(flat.yaw)
    aug = np.zeros((16, 16))
    aug[:12, :12], aug[:12, 12:] = a * dt, b * dt
    e = scipy.linalg.expm(aug)
    phi, gam = e[:12, :12], e[:12, 12:]
    x = feedforward.reference_state(design, flat)[0][0].copy()
    r = flat.table()
    out = np.zeros((n, 4))
    for k in range(n):
        out[k] = design.c @ x
        u = design.k_l @ x + design.k_g @ r[k] + u_ff[k]
        x = phi @ x + gam @ u
    return out


def test_the_feedforward_makes_the_reference_a_trajectory_of_the_linear_closed_loop(design):
    dt = 1e-3
    t = np.arange(0.0, 12.0, dt)
    flat = _flat("lissajous", EIGHT, t)
    # the state the flat outputs fix is a trajectory of the linear plant with u_ref: B u_ref = x' - A x
    x, xd = feedforward.reference_state(design, flat)
    u_ref = feedforward.reference_input(design, flat)
    assert np.max(np.abs(xd - x @ design.a.T - u_ref @ design.b.T)) < 1e-9 * (1 + np.max(np.abs(xd)))
    u_ff = feedforward.input_feedforward(design, flat)
    with_ff = _linear_flight(design, flat, u_ff, dt)
    without = _linear_flight(design, flat, np.zeros_like(u_ff), dt)
    err_ff = np.max(np.linalg.norm(with_ff[:, :3] - flat.position, axis=1))
    err = np.max(np.linalg.norm(without[:, :3] - flat.position, axis=1))
    # exact up to the zero-order hold of a 1 ms step (the reference moves ~1 mm a step)
    assert err_ff < 2e-3 and err > 0.3


def test_the_feedforward_is_zero_for_a_held_point(design):
    t = np.linspace(0.0, 3.0, 7)
    flat = _flat("hover", {"position": [1.0, -2.0, -3.0], "yaw": 0.7}, t)
    u_ff = feedforward.input_feedforward(design, flat)
    assert np.max(np.abs(u_ff)) < 1e-9 * np.max(np.abs(design.k_g))


@pytest.fixture(scope="module")
def circle_flights():
    """lqr on the circle of radius 2 m at 1 m/s, without and with the feed-forward, 10 s."""
    out = {}
    for ff in (False, True):
        sc = Scenario(controller="lqr", duration=10.0, reference="circle",
                      reference_params=tuple(CIRCLE.items()),
                      controller_params=(("feedforward", True),) if ff else ())
        out[ff] = Rollout(sc).run()
    return out


def test_lqr_lags_the_circle_as_its_linear_loop_predicts_and_feedforward_removes_it(design, circle_flights):
    steady = circle_flights[False].t >= 7.0
    errors = {}
    for ff, res in circle_flights.items():
        assert not res.diverged
        gap = res.x[steady][:, frames.POSITION] - res.ref[steady, :3]
        errors[ff] = float(np.mean(np.linalg.norm(gap, axis=1)))
    # The lag of the paper's loop on a circle: y = G(j w) r with G(s) = C (sI - A_m)^-1 B K_g, the
    # circle the phasor 2 [1, -j] e^{j w t} (x = 2 cos, y = 2 sin about its centre), w = v / R.
    w = CIRCLE["speed"] / CIRCLE["radius"]
    g = design.c @ np.linalg.solve(1j * w * np.eye(12) - design.a_m, design.b @ design.k_g)
    phasor = np.array([1.0, -1j, 0.0, 0.0]) * CIRCLE["radius"]
    ts = np.linspace(0.0, 2 * math.pi / w, 400, endpoint=False)
    e = np.real(((g - np.eye(4)) @ phasor)[:3, None] * np.exp(1j * w * ts)[None, :])
    predicted = float(np.mean(np.linalg.norm(e, axis=0)))
    assert abs(errors[False] - predicted) < 0.1 * predicted
    assert errors[True] < errors[False] / 5


def test_a_flight_with_the_feedforward_off_is_the_paper_law_bit_for_bit():
    sc = Scenario(controller="lqr", duration=0.3)
    a = Rollout(sc).run()
    b = Rollout(Scenario(controller="lqr", duration=0.3, controller_params=(("feedforward", False),))).run()
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_the_controller_flag_takes_options_and_refuses_bad_ones(tmp_path, capsys):
    assert main(["run", "--controller", "lqr:feedforward=true", "--duration", "0.2", "--json"]) == 0
    capsys.readouterr()
    assert main(["run", "--controller", "lqr:feedforward=2", "--duration", "0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "feedforward" in err[0]
    # an inline table's commas do not split the options
    name, keys = references.parse_reference("mm-l1:switching={floor=1e-6,warmup=0.1},feedforward=true",
                                            "controller")
    assert name == "mm-l1" and dict(keys) == {"feedforward": True, "switching": (("floor", 1e-6), ("warmup", 0.1))}


# ------------------------------------------------------------------------------ yaw laws


def test_facing_the_velocity_on_a_circle_is_its_heading_with_rate_v_over_r():
    t = np.arange(0.0, 20.0, 0.01)
    flat = _flat("circle", {**CIRCLE, "yaw": "velocity", "start": 1.0}, t, yaw=0.3)
    assert np.all(flat.yaw[t < 1.0] == 0.3) and np.all(flat.yaw_rate[t < 1.0] == 0.0)  # still: the start's
    cruise = t >= 3.0
    heading = np.arctan2(flat.velocity[:, 1], flat.velocity[:, 0])
    assert np.max(np.abs(np.angle(np.exp(1j * (flat.yaw - heading)))[cruise])) < 1e-12
    assert np.max(np.abs(flat.yaw_rate[cruise] - CIRCLE["speed"] / CIRCLE["radius"])) < 1e-12
    assert np.max(np.abs(flat.yaw_acceleration[cruise])) < 1e-12
    # one step, from the start's heading to the first direction of motion (east), then
    # continuous: it grows by 2 pi a turn and never wraps
    first = int(np.argmax(np.hypot(flat.velocity[:, 0], flat.velocity[:, 1]) > references.yaw.STILL))
    assert flat.yaw[first] == pytest.approx(math.pi / 2, abs=1e-3) and np.all(flat.yaw[:first] == 0.3)
    assert np.max(np.abs(np.diff(flat.yaw[first:]))) < 0.01
    assert flat.yaw[-1] > 2 * math.pi
    # through the ramp, rate and acceleration are the yaw's derivatives
    moving = (t > 1.3) & (t < 19.9)
    assert np.max(np.abs(np.gradient(flat.yaw, t) - flat.yaw_rate)[moving]) < 1e-3
    assert np.max(np.abs(np.gradient(flat.yaw_rate, t) - flat.yaw_acceleration)[moving]) < 1e-2


def test_a_given_heading_and_rate_and_the_default_hold():
    t = np.linspace(0.0, 5.0, 11)
    given = _flat("lissajous", {**EIGHT, "yaw": 0.5, "yaw_rate": 0.2}, t)
    assert np.allclose(given.yaw, 0.5 + 0.2 * t) and np.all(given.yaw_rate == 0.2)
    held = _flat("lissajous", EIGHT, t, yaw=0.3)
    same = _flat("lissajous", {**EIGHT, "yaw": "hold"}, t, yaw=0.3)
    assert np.all(held.yaw == 0.3) and np.array_equal(same.yaw, held.yaw)
    spin = _flat("hover", {"yaw_rate": 0.5}, t, yaw=0.1)
    assert np.allclose(spin.yaw, 0.1 + 0.5 * t)


@pytest.mark.parametrize("keys, needle", [({"yaw": "north"}, "yaw must be"),
                                          ({"yaw": "velocity", "yaw_rate": 1.0}, "yaw_rate"),
                                          ({"yaw_rate": "fast"}, "yaw_rate")])
def test_bad_yaw_laws_are_one_error_naming_the_key(keys, needle):
    with pytest.raises(ConfigError, match=needle):
        references.make("circle", keys)


# ---------------------------------------------------------------- MM-L1 on a figure-eight

#: In the turn at the end of the first lobe (x = +1.9 m; tau = 12 s after the ramp, phase 0.4 pi
#: of x). At the end of the second lobe (t = 8.5 s) the default rule returns to the nominal model
#: 3.9 s after the switch and loses the vehicle (docs/controllers.md, the paper's manoeuvre section).
EIGHT_TURN = 13.0


@pytest.fixture(scope="module")
def eight_flights():
    """mm-l1 at its defaults (no options, no feed-forward) on the figure-eight, with no fault and
    with rotor 1 inverted mid-turn, 6 s after it: on a moving reference its switching rule
    settles (settle = "auto" resolved by the flight)."""
    assert SwitchingRule().settle == "auto"
    out = {}
    for faults in ((), (f"invert:rotor=1,factor=0.5@{EIGHT_TURN:g}",)):
        sc = Scenario(controller="mm-l1", duration=EIGHT_TURN + 6.0, reference="lissajous",
                      reference_params=tuple(EIGHT.items()), faults=faults)
        rollout = Rollout(sc)
        assert rollout.controller.switching.settle is True  # the rule flown
        out[bool(faults)] = rollout.run()
    return out


@pytest.mark.parametrize("reference, given, flown", [
    ((), None, False),  # the paper's climb: its rule as published
    ((("kind", "hover"),), None, True),  # any other reference settles
    ((("kind", "circle"),), False, False),  # an explicit value always wins
    ((), True, True),
])
def test_the_switching_rule_settles_by_default_on_any_reference_but_the_paper_climb(reference, given, flown):
    table = dict(reference)
    kind = table.pop("kind", "climb")
    options = () if given is None else (("switching", (("settle", given),)),)
    for name in ("mm-l1", "mm-mrac"):
        sc = Scenario(controller=name, duration=1.0, reference=kind, reference_params=tuple(table.items()),
                      controller_params=options)
        rollout = Rollout(sc)
        assert rollout.controller.switching.settle is flown
        assert rollout.controller.packed.views["params"][kernels.CP_SETTLE] == float(flown)


def test_run_json_reports_the_switching_rule_flown(capsys):
    import json

    flown = {}
    for name, extra in (("eight", ["--reference", "lissajous:amplitudes=[2,1],frequencies=[0.1,0.2]"]), ("climb", [])):
        assert main(["run", "--controller", "mm-l1", "--duration", "0.2", "--json", *extra]) == 0
        flown[name] = json.loads(capsys.readouterr().out)["switching"]
    assert flown["eight"]["settle"] is True and flown["climb"]["settle"] is False
    assert {k: v for k, v in flown["eight"].items() if k != "settle"} == {
        k: v for k, v in flown["climb"].items() if k != "settle"}
    assert main(["run", "--controller", "lqr", "--duration", "0.2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["switching"] is None


def test_a_controller_built_outside_a_flight_keeps_the_paper_rule(design):
    ctrl = controllers.make("mm-l1", design)
    assert ctrl.switching.settle == "auto"
    assert ctrl.packed.views["params"][kernels.CP_SETTLE] == 0.0
    ctrl.for_reference(paper_climb=True)
    assert ctrl.switching.settle is False


@pytest.mark.parametrize("value", ["AUTO", 1, 0.0, "yes", None])
def test_settle_takes_true_false_or_auto_only(value):
    with pytest.raises(ConfigError, match="settle must be true, false or"):
        SwitchingRule.of({"settle": value})
    assert SwitchingRule.of({"settle": "auto"}).settle == "auto"


def test_mm_l1_never_switches_on_a_figure_eight_without_a_fault(eight_flights):
    res = eight_flights[False]
    assert not res.diverged and np.all(res.active_model == 0)


FLOOR = 1e-6  # the cost floor docs/controllers.md recommends on a manoeuvre


def test_mm_l1_with_the_cost_floor_does_not_switch_on_costs_that_are_all_noise():
    """The slow figure-eight with the feed-forward: the nominal model's cost stays below 1e-6 (and
    the inactive "rotor 3 inverted" model mimics the healthy plant with sigma_hat near its bound).
    With the paper's rule mm-l1 switched to it at 17.9 s on a ratio of two costs near 1e-7 and was
    lost; with the floor it stays."""
    sc = Scenario(controller="mm-l1", duration=18.5, reference="lissajous",
                  reference_params=(("amplitudes", (2.0, 1.0)), ("frequencies", (0.05, 0.1))),
                  controller_params=(("feedforward", True), ("switching", (("floor", FLOOR),))))
    res = Rollout(sc).run()
    assert SwitchingRule().floor == 0.0  # opt-in: the paper's rule has no floor
    assert not res.diverged and np.all(res.active_model == 0)
    # the nominal model explains the fault-free flight: its cost stays under the floor
    assert np.max(res.costs[:, 0]) < FLOOR


def test_mm_l1_switches_to_the_inverted_rotor_mid_turn_and_recovers(eight_flights):
    res, clean = eight_flights[True], eight_flights[False]
    assert not res.diverged
    changes = np.flatnonzero(np.diff(res.active_model)) + 1
    assert list(res.active_model[changes]) == [1]  # one switch, to rotor 1 inverted, and it stays
    assert 0.0 <= res.t[changes[0]] - EIGHT_TURN < 0.2
    # recovered: at the end it tracks as the fault-free flight does (the same lag behind the path)
    last = res.t >= res.t[-1] - 1.0
    err = np.linalg.norm(res.x[last][:, frames.POSITION] - res.ref[last, :3], axis=1)
    err_clean = np.linalg.norm(clean.x[last][:, frames.POSITION] - clean.ref[last, :3], axis=1)
    assert np.max(np.abs(err - err_clean)) < 0.05


# --------------------------------------------------------------- the paper's new section


def test_the_manoeuvre_section_faults_at_its_fixed_phases():
    from quadsim.report import manoeuvre

    runs = manoeuvre.runs()
    designs = {r.key.split("/")[3] for r in runs}
    assert designs == set(manoeuvre.DESIGNS) and len(runs) == len({r.key for r in runs})
    for p in manoeuvre.paths():
        flat = _flat(p.kind, dict(p.params), np.array([p.fault_time]))
        v = flat.velocity[0]
        if p.kind == "circle":  # half a turn: the far side, flying west (clockwise from above)
            speed = dict(p.params)["speed"]
            assert np.allclose(v, [0.0, -speed, 0.0], atol=2e-3 * speed)
            assert flat.position[0][0] == pytest.approx(START[0] - 2 * manoeuvre.CIRCLE_RADIUS, abs=1e-3)
        else:  # the second lobe's end: x at its most negative, moving only east-west
            assert abs(v[0]) < 1e-9 and flat.position[0][0] == pytest.approx(START[0] - 2.0, abs=1e-9)


def test_the_manoeuvre_claims_read_the_summaries():
    from quadsim.report import manoeuvre

    def summary(switches, final, diverged=False):
        return {"active_model": [[0.0, 0], *switches], "final_position_error": final, "diverged": diverged,
                "switch_count": len(switches), "max_position_error_after_fault": 0.2, "diverged_at": None,
                "final_model": switches[-1][1] if switches else 0}

    summaries = {}
    for p in manoeuvre.paths():
        summaries[f"manoeuvre/{p.key}/mm-l1/0"] = summary([], 0.01)
        for k in (1, 2, 3, 4):
            summaries[f"manoeuvre/{p.key}/mm-l1/{k}"] = summary([[p.fault_time + 0.05, k]], 0.01)
        for c in ("lqr", "l1", "mrac", "mm-mrac"):
            summaries[f"manoeuvre/{p.key}/{c}/1"] = summary([], 2.0, diverged=True)
    got = manoeuvre.claims(manoeuvre.Outcome(summaries, 1.0))
    assert [c["reproduced"] for c in got] == [True, True, True, True]
    p = manoeuvre.paths()[0]
    back = [[p.fault_time + 0.05, 2], [p.fault_time + 1.1, 0]]  # switched back to the nominal model
    summaries[f"manoeuvre/{p.key}/mm-l1/2"] = summary(back, 0.5)
    summaries[f"manoeuvre/{p.key}/mm-l1/0"] = summary([[4.0, 3]], 0.01)
    got = manoeuvre.claims(manoeuvre.Outcome(summaries, 1.0))
    assert [c["reproduced"] for c in got] == [False, False, True, True]
