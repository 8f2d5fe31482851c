"""The plant side of the rotors in flight: the motor law and the delay as the loop applies them.

The law itself is tested against its closed form in tests/test_motor.py; here the flown plant
must obey it step by step (the thrust MuJoCo applied is k_f s|s| of the motor state the law
gives for the applied commands), the delay must shift the thrust by whole steps, both loops
must agree bit for bit, and the paper's plant must be untouched.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsim.cli.app import main
from quadsim.plant.motor import simulate
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout

FAULT = ("invert:rotor=1,factor=0.5@0.5",)


def _fly(compiled=None, **keys):
    ro = Rollout(Scenario(controller="mm-l1", faults=FAULT, duration=1.5, **keys))
    return ro, ro.run(compiled=compiled)


def test_the_paper_plant_builds_nothing_and_flies_as_before():
    base = Rollout(Scenario(controller="mm-l1", faults=FAULT, duration=1.5))
    for keys in ({"plant": "paper"}, {"plant_params": {"motor_tau": 0.0, "delay": 0.0}}):
        ro = Rollout(Scenario(controller="mm-l1", faults=FAULT, duration=1.5, **keys))
        assert [type(c).__name__ for c in ro.components] == [type(c).__name__ for c in base.components]
        a, b = ro.run(), base.run()
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)


@pytest.mark.parametrize("keys", [{"plant": "realistic"}, {"plant_params": {"motor_tau_up": 0.03, "motor_tau_down": 0.08}},
                                  {"plant_params": {"delay": 0.004}}])
def test_motor_and_delay_fly_compiled_and_agree_with_the_generic_loop(keys):
    ro, fast = _fly(**keys)
    assert ro.loop_path()[0] == "compiled"
    slow = ro.run(compiled=False)
    for name in ("x", "u", "thrust", "measured"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)


def test_the_flown_thrust_obeys_the_motor_law_for_the_applied_commands():
    """thrust_k = gear_z k_f-scaled s|s| of the state the law gives after step k (the actuator's
    convention, quadsim.plant.motor), with the fault's gear: rotor 1 at -0.5 k_f after the onset."""
    tau_up, tau_down = 0.03, 0.08
    ro, res = _fly(plant_params={"motor_tau_up": tau_up, "motor_tau_down": tau_down})
    kf = ro.vehicle.params.thrust_coefficients
    ctrl, s = simulate(res.u[:-1], ro.plant.dt, tau_up, tau_down, u0=res.u[0])
    gain = np.tile(kf, (len(ctrl), 1))
    gain[500:, 0] *= -0.5  # the inversion at 0.5 s (step 500) flips and halves rotor 1's gear
    np.testing.assert_allclose(res.thrust[:-1], gain * ctrl, rtol=1e-9, atol=1e-9)
    assert np.min(s[:, 0]) < 0 < np.max(s[:, 0])  # rotor 1 was driven through zero: a reversal
    lag = np.abs(res.thrust[:-1, 1] - kf[1] * res.u[:-1, 1])
    assert lag.max() > 1e-3  # the motor is really there: thrust is not the command


def test_a_delay_holds_each_command_back_by_whole_steps():
    """With a 7 ms delay (7 steps), the command the rotors receive at step k is the controller's
    command of step k - 7 (the hover trim before t = 7 ms); the thrust follows it (no motor)."""
    steps = 7
    ro = Rollout(Scenario(controller="lqr", duration=1.0, climb_start=0.1, climb_time=0.8,
                          plant_params={"delay": steps * 1e-3}))
    issued = []
    inner = ro.controller

    class Logged(type(inner)):  # a Python subclass: the generic loop, which calls compute
        def compute(self, t, x, r):
            u = super().compute(t, x, r).copy()
            issued.append(u)
            return u

    inner.__class__ = Logged
    res = ro.run()
    issued = np.array(issued)
    kf = ro.vehicle.params.thrust_coefficients
    n = len(issued)
    np.testing.assert_array_equal(res.u[steps:n], issued[: n - steps])
    np.testing.assert_array_equal(res.u[:steps], np.tile(res.u[0], (steps, 1)))  # the trim, held
    assert np.max(np.abs(issued[steps:n] - issued[: n - steps])) > 0.1  # the climb: a shift is visible
    np.testing.assert_allclose(res.thrust[:n], kf * res.u[:n], rtol=1e-8)


@pytest.mark.parametrize("argv,needle", [
    (["--motor-tau", "-0.01"], "motor_tau must be a finite number >= 0"),
    (["--motor-tau", "nan"], "--motor-tau must be a finite number"),
    (["--delay", "0.0015"], "not a whole number of physics steps"),
    (["--delay", "0.0005"], "less than half a physics step of 0.001 s: it would round to no delay"),
    (["--plant", "nosuch"], "unknown plant preset 'nosuch'"),
    (["--plant", "realistic", "--control-rate", "500"], "must run at the physics rate"),
    # A delay line of one row per physics step: 1e7 s ran out of memory, 1e300 s overflowed numpy.
    (["--delay", "1e7"], "delay must be <= 10 s (a command that late is a lost link"),
    (["--delay", "1e300"], "delay must be <= 10 s"),
])
def test_bad_plant_settings_are_one_line_errors(capsys, argv, needle):
    assert main(["run", "--duration", "1", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1, err


def test_a_plant_table_in_a_scenario_file(tmp_path, capsys):
    import json

    f = tmp_path / "s.toml"
    f.write_text('controller = "lqr"\nduration = 2.0\n[plant]\npreset = "realistic"\nmotor_tau = 0.02\n')
    assert main(["run", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert not out["diverged"]
    f.write_text('duration = 2.0\n[plant]\nmotor_tau = 0.02\nwhat = 1\n')
    assert main(["run", str(f)]) == 2
    assert "unknown plant setting 'what'" in capsys.readouterr().err
