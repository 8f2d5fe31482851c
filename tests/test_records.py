"""Results recorded where they happen: the motor component keeps its own states as it flies, and
what reads them (rerun, reports) takes the record instead of simulating the motors again."""

from __future__ import annotations

import numpy as np
import pytest

from quadsim.loop.rollout import Rollout
from quadsim.plant import motor
from quadsim.scenario import Scenario


@pytest.fixture(scope="module")
def realistic_flight():
    ro = Rollout(Scenario(controller="mm-l1-motor", plant="realistic", faults=("invert:rotor=1,factor=0.5@0.6",),
                          duration=1.2))
    return ro, ro.run()


def test_the_motor_records_the_states_that_set_each_steps_thrust(realistic_flight):
    """thrust_i = g_z,i s_i|s_i| over each step, with s the recorded state and g the gear as faulted
    (rotor 1 inverted at half strength from 0.6 s)."""
    ro, res = realistic_flight
    s = res.motor_state
    assert s.shape == res.u.shape
    gear = np.array(ro.vehicle.params.thrust_coefficients)
    faulted = gear.copy()
    faulted[0] *= -0.5
    k0 = int(round(0.6 / ro.dt))
    np.testing.assert_allclose(res.thrust[:k0], gear * s[:k0] * np.abs(s[:k0]), rtol=1e-12)
    np.testing.assert_allclose(res.thrust[k0:-1], faulted * s[k0:-1] * np.abs(s[k0:-1]), rtol=1e-12)
    np.testing.assert_array_equal(s[-1], s[-2])  # the last row repeats, as the commands do


def test_the_record_is_the_motor_law_on_the_applied_commands_bit_for_bit(realistic_flight):
    """The closed form of the motor law (quadsim.plant.motor.simulate) on the commands the actuator
    hook received, from rest on the hover command, gives the recorded states exactly: the record
    is the law, not an estimate of it."""
    ro, res = realistic_flight
    settings = ro.components[[type(c).__name__ for c in ro.components].index("Motor")].settings
    ro.plant.reset()  # the hover keyframe's controls into data.ctrl: where the motors start
    hover = ro.plant.data.ctrl[ro.vehicle.actuator_ids].copy()
    _, s = motor.simulate(res.u[:-1], ro.plant.dt, settings.tau_up, settings.tau_down, u0=hover)
    np.testing.assert_array_equal(res.motor_state[:-1], s[1:])


def test_a_flight_without_a_motor_records_none_and_the_view_uses_the_command():
    from quadsim.viz.rollout import motor_states
    from quadsim.vehicle.model import load_vehicle

    res = Rollout(Scenario(controller="lqr", duration=0.2)).run()
    assert res.motor_state is None
    np.testing.assert_array_equal(motor_states(res, load_vehicle()), np.sign(res.u) * np.sqrt(np.abs(res.u)))


def test_a_lost_flight_records_only_the_steps_it_flew():
    res = Rollout(Scenario(controller="lqr", plant="realistic", faults=("loe:rotor=1,factor=0@0.05",),
                           duration=5.0)).run()
    assert res.diverged
    assert res.motor_state.shape == res.u.shape  # no rows beyond the loss
