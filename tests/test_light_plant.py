"""The lighter plant (quadsim.plant.light): Euler and contacts off while airborne, opt-in.

Expectations come from a second path, not from a recorded run: a light flight must equal the
same flight with only the integrator switched (contacts left on) bit for bit, since contacts
are off only while no contact can exist; a crash must be found at the same step as with
contacts on; Euler's error against RK4 is first order in the timestep.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from quadsim.analysis import compare_light
from quadsim.analysis.compare import excitation
from quadsim.analysis.open_loop import _fly_plant
from quadsim.errors import ConfigError
from quadsim.loop.components import scenario_components
from quadsim.loop.rollout import Rollout
from quadsim.plant.light import AirborneContacts, Integrator
from quadsim.scenario import Scenario
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.vehicle.model import load_vehicle

#: The closed-loop bound docs/plant.md states for the X-pro at its 1 ms step [m].
CLOSED_LOOP_BOUND = 1e-3

HOVER = dict(controller="lqr", duration=3.0)
# A one-way vehicle whose rotor 1 inverts cannot hover (docs/physics): it falls from 2 m.
CRASH = dict(controller="lqr", duration=3.0, faults=("invert:rotor=1,factor=0.5@1",),
             rotor_direction="unidirectional")


def _fly(settings, plant=None, params=()):
    rollout = Rollout(Scenario(**settings, plant=plant, plant_params=params))
    return rollout, rollout.run()


def _airborne(rollout) -> AirborneContacts:
    return next(c for c in rollout.components if isinstance(c, AirborneContacts))


@pytest.fixture(scope="module")
def hover_flights():
    return {name: _fly(HOVER, *args) for name, args in
            (("rk4", ()), ("light", ("light",)), ("euler", (None, (("integrator", "euler"),))))}


def test_light_is_euler_with_contacts_only_while_they_cannot_matter(hover_flights):
    rk4, light, euler = (hover_flights[k][1] for k in ("rk4", "light", "euler"))
    rollout = hover_flights["light"][0]
    assert rollout.plant.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert rollout.loop_path()[0] == "compiled"  # no kernel added: the compiled loop stays
    # Contacts off from the 2 m hover on, and the flight is the contacts-on Euler flight, byte for byte.
    assert _airborne(rollout).switches[-1] == (0.0, False)
    for field in ("x", "u", "thrust", "measured"):
        assert np.array_equal(getattr(light, field), getattr(euler, field)), field
    # Not the RK4 flight, but within the documented bound of it.
    err = np.abs(light.x[:, 6:9] - rk4.x[:, 6:9]).max()
    assert 0.0 < err < CLOSED_LOOP_BOUND
    again = _fly(HOVER, "light")[1]
    assert np.array_equal(again.x, light.x) and np.array_equal(again.u, light.u)


def test_contacts_off_crash_is_lost_to_ground_contact_at_the_contacts_on_step():
    on_rollout, on = _fly(CRASH, None, (("integrator", "euler"),))
    rollout, light = _fly(CRASH, "light")
    assert on.diverged_reason == light.diverged_reason == "ground contact"
    assert light.diverged_at == on.diverged_at
    assert np.array_equal(light.x, on.x)
    switches = _airborne(rollout).switches
    # Off from take-off, on again only in the last fraction of a second of the fall.
    assert switches[1] == (0.0, False) and switches[-1][1] is True
    assert light.diverged_at - 0.3 < switches[-1][0] < light.diverged_at


def test_defaults_build_nothing_and_bad_values_are_one_line():
    vehicle = load_vehicle()
    built = scenario_components(Scenario(), vehicle, 0.001, 0.001)
    assert not [c for c in built if isinstance(c, (Integrator, AirborneContacts))]
    assert vehicle.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    for params, word in (((("integrator", "rk5"),), "integrator"), ((("contacts", "off"),), "contacts"),
                         ((("contacts", 1.0),), "contacts")):
        with pytest.raises(ConfigError, match=word) as info:
            Scenario(plant_params=params)
        assert "\n" not in str(info.value)
    # A table can put the light physics under another preset's motor.
    sc = Scenario(plant="realistic", plant_params=(("contacts", "off-airborne"), ("integrator", "euler")))
    kinds = {type(c).__name__ for c in scenario_components(sc, vehicle, 0.001, 0.001)}
    assert {"Integrator", "AirborneContacts", "Motor"} <= kinds


def test_open_loop_error_is_first_order_in_the_timestep():
    vehicle = load_vehicle()
    analytic = AnalyticModel(vehicle.params)
    errors = []
    for dt in (0.002, 0.001):
        n = int(round(0.5 / dt))
        u = excitation(analytic.trim(), n, dt, np.random.default_rng(0), vehicle.params.ctrl_range)
        rk4 = _fly_plant(vehicle, u, None, dt, "rk4")["x"]
        errors.append(compare_light.open_loop(vehicle, u, rk4, dt)["final_position_difference"])
    assert 1.6 < errors[0] / errors[1] < 2.5  # Euler: half the step, half the error


def test_closed_loop_report_names_both_flights_and_its_times():
    r = compare_light.closed_loop(load_vehicle(), 1.0, controller="lqr")
    assert r["diverged"] == {"file": None, "light": None}
    assert [s["t"] for s in r["over_time"]] == pytest.approx(np.arange(1, 11) * 0.1)
    assert r["max_position_difference"] >= max(s["position"] for s in r["over_time"]) > 0.0
    lines = compare_light.light_lines({"closed_loop": r, "open_loop": {
        **r, "integrator": "euler", "contacts": "disabled in both"}})
    assert any("closed loop" in line and "lqr" in line for line in lines)


def test_rl_environment_takes_the_light_plant():
    from quadsim.rl.env import make_env

    env = make_env(plant="light", time_limit=0.05, random=0)
    env.reset()
    model = env.physics.model.ptr
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT  # airborne at the hover


def test_compare_light_refuses_an_unknown_controller_in_one_line(capsys):
    from quadsim.cli import app as cli

    assert cli.main(["compare", "--duration", "0.1", "--light", "--controller", "nosuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown controller 'nosuch'" in err[0], err
    # --controller without --light or --reference still names what it needs.
    assert cli.main(["compare", "--duration", "0.1", "--controller", "lqr"]) == 2
    assert "needs --reference" in capsys.readouterr().err


def test_bench_light_figures_are_consistent():
    from quadsim.analysis.bench import LIGHT_TARGET, light_throughput

    r = light_throughput(steps=100, rounds=1, workers=1, controllers=("lqr",))
    assert set(r["single_process"]) == set(r["processes"]) == {"lqr", "bare"}
    floors = r["mj_step_us"]
    assert set(floors) == {"rk4", "rk4_no_contacts", "euler", "euler_no_contacts", "euler_no_contacts_in_c"}
    assert r["ceiling_drone_steps_per_second"] == pytest.approx(1e6 / floors["euler_no_contacts"])
    assert r["mj_step_vs_rk4"]["rk4"] == 1.0
    assert r["target_met"] == (max(r["processes"].values()) >= LIGHT_TARGET)
    assert 0.0 <= r["overlap"] <= 1.0
