"""Hover feasibility: the LP agrees with the closed-form arguments of the paper notes."""

from __future__ import annotations

import numpy as np
import pytest

from quadsim.faults import FaultSchedule, parse_fault
from quadsim.analysis.feasibility import hover_feasibility
from quadsim.vehicle.model import load_vehicle, read_params

U_MAX = 14.8**2
U_EQ = 2.356 * 9.81 / (4 * 0.11)


def faulted_params(specs, rotor_direction="bidirectional"):
    v = load_vehicle(rotor_direction=rotor_direction)
    sched = FaultSchedule([parse_fault(s) for s in specs], v)
    sched.update(100.0)
    return read_params(v.model, v.body_id, v.actuator_ids, v.site_ids, rotor_direction)


@pytest.mark.parametrize("direction,margin", [("bidirectional", U_MAX - U_EQ), ("unidirectional", U_EQ)])
def test_nominal_vehicle_hovers_at_the_trim_with_the_closed_form_margin(direction, margin):
    res = hover_feasibility(faulted_params([], direction))
    assert res.feasible
    # Equal trims are the max-margin point; margin = distance of u_eq to the nearer limit.
    assert res.margin == pytest.approx(margin, rel=1e-9)
    np.testing.assert_allclose(res.command, U_EQ, rtol=1e-9)


def test_half_loss_of_rotor_1_is_feasible_with_rotor_1_at_twice_trim():
    res = hover_feasibility(faulted_params(["loe:rotor=1,factor=0.5@0"], "unidirectional"))
    assert res.feasible
    # Roll: u2 = u4; pitch: 0.5 u1 = u3; yaw: u2 + u4 = 0.5 u1 + u3 = u1; thrust: 2 u1 = 4 u_eq.
    # The hover is unique: u = [2, 1, 1, 1] u_eq, margin = u_eq (rotors 2-4 from 0).
    np.testing.assert_allclose(res.command, [2 * U_EQ, U_EQ, U_EQ, U_EQ], rtol=1e-7)
    assert res.margin == pytest.approx(U_EQ, rel=1e-7)


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_inversion_is_feasible_only_with_reversible_motors(rotor):
    spec = [f"invert:rotor={rotor},factor=0.5@0"]
    bi = hover_feasibility(faulted_params(spec, "bidirectional"))
    uni = hover_feasibility(faulted_params(spec, "unidirectional"))
    assert bi.feasible and bi.margin > 0
    # The recovered vehicle commands the inverted rotor at -2 u_eq (about -105 V^2).
    assert bi.command[rotor - 1] == pytest.approx(-2 * U_EQ, rel=1e-6)
    # u >= 0: the pitch/roll row forces the rotor pair on that axis to 0, then yaw forces the
    # other pair to 0, leaving no thrust.
    assert not uni.feasible


def test_dead_rotor_cannot_hover_with_yaw_held():
    # With one rotor at zero, the pitch row zeroes its opposite and yaw zeroes the other pair.
    assert not hover_feasibility(faulted_params(["loe:rotor=2,factor=0@0"])).feasible


def test_heavy_payload_beyond_total_thrust_is_infeasible():
    # Total thrust at full voltage is 4 * 0.11 * 219.04 = 96.4 N, weight 23.1 N: x4.1 cannot hover.
    assert hover_feasibility(faulted_params(["mass:factor=4.0@0"], "unidirectional")).feasible
    assert not hover_feasibility(faulted_params(["mass:factor=4.3@0"], "unidirectional")).feasible


def test_stuck_rotor_is_a_fixed_command():
    params = faulted_params([])
    assert hover_feasibility(params, fixed={0: U_EQ}).feasible
    assert not hover_feasibility(params, fixed={0: 0.0}).feasible
