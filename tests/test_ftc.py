"""The fault-tolerant design ``ftc`` (controllers/ftc.py, docs/controllers.md section ``ftc``).

Short hover flights (no climb) on the paper's ideal plant and the realistic preset (motor lag
60/120 ms, 2 ms delay, rotor inertia), and the paper's case (b) inversion of rotor 1 at factor 0.5
one second in; the expectations come from the vehicle's physics (weight, the hover LP's command of
an inverted rotor), not from a recorded run.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsim import controllers
from quadsim.analysis.metrics import summarise
from quadsim.controllers.design import make_design
from quadsim.errors import ConfigError
from quadsim.loop.rollout import Rollout
from quadsim.scenario import Scenario
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.vehicle.model import load_vehicle

INVERSION = "invert:rotor=1,factor=0.5@1"
#: A 3 cm forward shift of the centre of mass half a second in: a constant pitch moment that a
#: state feedback without integral action leaves as a 9 cm offset (tests/test_controllers.py).
COM = "com:dx=0.03@0.5"
#: The grid's slow motor point (issue 24: tau_up x1.5 of the X-pro's 60 ms, tau_down = 2 tau_up).
SLOW_MOTOR = (("motor_tau_down", 0.18), ("motor_tau_up", 0.09))


def _scenario(controller: str, plant: str | None, fault: str | None, duration: float, sensors: str = "ideal",
              plant_params: tuple = (), **options) -> Scenario:
    return Scenario(controller=controller, plant=plant, faults=(fault,) if fault else (), duration=duration,
                    climb=0.0, sensors=sensors, plant_params=plant_params,
                    controller_params=tuple(sorted(options.items())))


@pytest.fixture(scope="module")
def flights():
    """(controller, plant, fault) -> (summary, result) of the module's flights, flown once."""
    cases = {("ftc", None, COM, 3.0), ("ftc", "realistic", COM, 3.0), ("ftc", "realistic", INVERSION, 4.0),
             ("mm-l1", "realistic", INVERSION, 4.0)}
    out = {}
    for controller, plant, fault, duration in sorted(cases, key=str):
        res = Rollout(_scenario(controller, plant, fault, duration)).run()
        out[controller, plant, fault] = (summarise(res), res)
    return out


@pytest.mark.parametrize("plant", [None, "realistic"])
def test_ftc_holds_hover_without_a_fault_on_the_ideal_and_the_realistic_plant(flights, plant):
    """Hovering through a CoM shift (not a rotor fault): ftc stays on the nominal model, within
    7 cm, and takes the offset out (its integrals and observer), ending with the rotors carrying
    the weight and a command that does not move (no limit cycle through the 60/120 ms motor)."""
    s, res = flights["ftc", plant, COM]
    params = load_vehicle(None).params
    assert not s["diverged"] and s["switch_count"] == 0 and s["final_model"] == 0
    peak, last = float(res.position_error.max()), float(res.position_error[-200:].mean())
    assert peak < 0.07 and last < 0.02 and last < peak / 3  # [m]
    # The rotors' thrust carries the weight m g (MuJoCo's applied forces, not the controller's view).
    np.testing.assert_allclose(res.thrust[-100:].sum(axis=1), params.mass * params.gravity, rtol=1e-2)
    assert np.abs(np.diff(res.u[-500:], axis=0)).max() < 0.01  # [V^2 per step]


def test_ftc_recovers_the_inversion_of_rotor_1_on_the_realistic_plant_where_mm_l1_does_not(flights):
    """Case (b) on the realistic plant: ftc picks model 1 within 50 ms, stays within half a metre
    and ends driving rotor 1 backwards at the hover LP's command -u_eq / factor = -2 u_eq; the
    paper's MM-L1 on the same flight errs by more than twice as much."""
    s, res = flights["ftc", "realistic", INVERSION]
    params = load_vehicle(None).params
    u_eq = params.mass * params.gravity / (4 * params.thrust_coefficients[0])  # the weight shared by four rotors
    assert not s["diverged"]
    assert s["final_model"] == 1 and s["switch_count"] == 1 and s["first_switch_delay"] <= 0.05
    assert s["max_position_error_after_fault"] < 0.5
    assert res.u[-1, 0] == pytest.approx(-2.0 * u_eq, rel=0.05)
    paper, _ = flights["mm-l1", "realistic", INVERSION]
    assert paper["diverged"] or paper["max_position_error_after_fault"] > 2.0 * s["max_position_error_after_fault"]


def test_the_same_seed_flies_the_same_bytes(flights):
    _, res = flights["ftc", "realistic", INVERSION]
    again = Rollout(_scenario("ftc", "realistic", INVERSION, 4.0)).run()
    np.testing.assert_array_equal(again.x, res.x)
    np.testing.assert_array_equal(again.u, res.u)


def test_ftc_is_registered_with_its_options_and_checks_them():
    assert "ftc" in controllers.registered()
    options = controllers.options_of("ftc")
    assert options["compensator_lag"] == 0.1 and options["motor_tau_up"] == 0.06
    design = make_design(AnalyticModel(load_vehicle(None).params), 1e-3)
    for bad, message in (({"compensator_lag": 0.0}, "compensator_lag must be > 0"),
                         ({"observer_bandwidth": -1.0}, "observer_bandwidth must be a finite number"),
                         ({"latch": 1}, "latch must be true or false"), ({"hysteresis": 2.0}, "hysteresis"),
                         ({"gain_margin": 0.0}, "gain_margin must be in"),
                         ({"yaw_rate_limit_reversal": 1}, "yaw_rate_limit_reversal must be true or false")):
        with pytest.raises(ConfigError, match=message):
            controllers.make("ftc", design, **bad)
    # Its linear loop about hover is stable sampled at the control rate, for design-check.
    ctrl = controllers.make("ftc", design)
    assert ctrl.sampled_loops([np.zeros(12)])["linear"] < 1.0


def test_yaw_gives_way_when_the_reversal_saturates_the_rotors():
    """On the slow motor (90 / 180 ms) the reversal drives rotors to their limits. With yaw giving
    way (the default) the command is moved along the input direction that changes only the yaw
    rate, so thrust, roll and pitch get what they ask: the worst error stays within issue 24's
    0.5 m, and the same design with yaw weighed like the rest (``yaw_priority = false``) errs by
    more; both pick rotor 1, and the limits were reached in both (the shift acts only there)."""
    design = make_design(AnalyticModel(load_vehicle(None).params), 1e-3)
    out = {}
    for flag in (True, False):
        res = Rollout(_scenario("ftc", "realistic", INVERSION, 4.0, plant_params=SLOW_MOTOR,
                                yaw_priority=flag)).run()
        out[flag] = (summarise(res), res)
    (gives, res_gives), (rigid, res_rigid) = out[True], out[False]
    for s, res in out.values():
        assert not s["diverged"] and s["final_model"] == 1 and s["switch_count"] == 1
        assert np.any(res.u == design.u_min[None, :]) or np.any(res.u == design.u_max[None, :])
    assert gives["max_position_error_after_fault"] < 0.5 < rigid["max_position_error_after_fault"]
    # Before the onset the two flights are the same bytes: the shift only acts at the limits.
    before = res_gives.t < 1.0
    np.testing.assert_array_equal(res_gives.u[before], res_rigid.u[before])


def test_the_inverted_rotor_s_gain_is_estimated_and_holds_a_factor_0_3_inversion():
    """Rotor 1 inverted at factor 0.3 must run at u_eq / 0.3 of its range to carry its share of
    the weight. Once it delivers, ftc moves its lost gain from the additive observer into a gain
    estimate g, which must converge to the fault's factor (the rotor's thrust per command, the
    plant's physics); the command's gain is corrected by min(1, g / gain_margin). With the estimate
    the vehicle stops turning (the allocation knows the rotor saturates at 0.3 of its command);
    without it (``effectiveness_rate = 0``) the same flight ends spinning at several rad/s."""
    out = {}
    for rate in (None, 0.0):
        options = {} if rate is None else {"effectiveness_rate": rate}
        rollout = Rollout(_scenario("ftc", "realistic", "invert:rotor=1,factor=0.3@1", 4.0, **options))
        res = rollout.run()
        out[rate] = (summarise(res), res, rollout.controller.packed.views)
    s, res, views = out[None]
    margin = controllers.options_of("ftc")["gain_margin"]
    assert not s["diverged"] and s["final_model"] == 1 and s["switch_count"] == 1
    assert views["gest"][0] == pytest.approx(0.3, rel=0.03)
    assert views["geff"][0] == pytest.approx(views["gest"][0] / margin, rel=1e-12)
    np.testing.assert_array_equal(views["gest"][1:], 1.0)  # only the inverted rotor is estimated
    assert abs(res.x[-1, 5]) < 0.5  # [rad/s] yaw rate
    s_off, res_off, views_off = out[0.0]
    np.testing.assert_array_equal(views_off["geff"], 1.0)
    assert abs(res_off.x[-1, 5]) > 2.0


@pytest.fixture(scope="module")
def mocap_flights():
    """ftc on the realistic plant with motion capture (an IMU at the control rate): no fault, and
    the inversion of rotor 1 one second in."""
    return {fault: summarise(Rollout(_scenario("ftc", "realistic", fault, 2.5, sensors="mocap")).run())
            for fault in (None, INVERSION)}


def test_ftc_switches_right_and_only_on_a_fault_with_noisy_sensing(mocap_flights):
    """With the estimate's noise in every residual, the low-passed residuals still pick rotor 1
    within 40 ms of the inversion (the unfiltered one-step residuals took 85 ms: their noise is
    the differenced sensor noise, which the 5 ms filter removes), and never switch without a
    fault."""
    clean, fault = mocap_flights[None], mocap_flights[INVERSION]
    assert not clean["diverged"] and clean["switch_count"] == 0 and clean["final_model"] == 0
    assert not fault["diverged"] and fault["final_model"] == 1 and fault["switch_count"] == 1
    assert fault["first_switch_delay"] <= 0.04
    assert fault["max_position_error_after_fault"] < 0.5
