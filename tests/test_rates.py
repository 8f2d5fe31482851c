"""Rates that work (issue 16): the rate policy, designs discretised for the control period they
run at, the sampled loop's stability, and the X-configuration model at 100 Hz physics flown
without editing its file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from quadsim import controllers
from quadsim.controllers.design import adaptation_gain_scale
from quadsim.controllers.discrete import discrete_loop, spectral_radius
from quadsim.cli import app as cli
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.errors import ConfigError
from quadsim.loop.rates import DEFAULT_CONTROL_RATE, plan_rates
from quadsim.scenario import Scenario, scenario_from_dict
from quadsim.loop.rollout import Rollout
from quadsim.vehicle.model import load_vehicle

X_QUAD = Path(__file__).resolve().parent / "fixtures" / "x_quad_100hz.xml"


# ---------------------------------------------------------------------------- the policy


def test_a_whole_number_of_steps_is_flown_exactly_and_silently():
    plan = plan_rates(0.001, 500.0)
    assert (plan.substeps, plan.control_period, plan.note) == (2, 0.002, None)
    assert plan.control_rate == 500.0 and plan.timestep_source == "file"


def test_default_rate_on_a_100_hz_file_runs_at_100_hz_and_says_so():
    plan = plan_rates(0.01, DEFAULT_CONTROL_RATE)
    assert plan.substeps == 1 and plan.control_rate == pytest.approx(100.0)
    assert "control at 100 Hz" in plan.note and "fastest whole multiple not above 1000 Hz" in plan.note
    # 3 ms physics: every step (333 Hz), not two steps (167 Hz).
    assert plan_rates(0.003, DEFAULT_CONTROL_RATE).control_rate == pytest.approx(1000.0 / 3)


def test_scenario_timestep_overrides_the_file():
    plan = plan_rates(0.01, DEFAULT_CONTROL_RATE, timestep=0.001)
    assert (plan.timestep, plan.timestep_source, plan.substeps, plan.note) == (0.001, "scenario", 1, None)


def test_a_chosen_rate_that_does_not_fit_is_refused_with_the_ways_forward():
    with pytest.raises(ConfigError) as err:
        plan_rates(0.001, 300.0)
    msg = str(err.value)
    assert "not a whole number of physics steps of 0.001 s" in msg
    assert "333.333 Hz (3 steps) or 250 Hz (4 steps)" in msg and "--timestep" in msg


def test_timestep_is_a_scenario_key_and_absent_from_the_config_when_unset():
    sc = scenario_from_dict({"timestep": 0.002, "model": str(X_QUAD)})
    assert sc.timestep == 0.002 and sc.to_dict()["timestep"] == 0.002
    assert "timestep" not in Scenario().to_dict()  # campaign keys of existing specs do not change
    with pytest.raises(ConfigError, match="timestep must be a positive number"):
        Scenario(timestep=-0.001)


def test_adaptation_step_held_at_its_1_khz_value():
    assert adaptation_gain_scale(0.001) == 1.0 and adaptation_gain_scale(0.0005) == 1.0
    assert adaptation_gain_scale(0.01) == pytest.approx(0.1)
    ro = Rollout(Scenario(controller="mm-l1", model=str(X_QUAD), duration=1.0))
    assert ro.dt == pytest.approx(0.01) and ro.controller.bank.gamma == pytest.approx(100.0)
    assert Rollout(Scenario(controller="mm-l1", duration=1.0)).controller.bank.gamma == 1000.0


# ------------------------------------------------------------------ the sampled loop


def _design(path, dt, rotor_direction=None):
    return controllers.make_design(AnalyticModel(load_vehicle(path, rotor_direction).params), dt)


def test_baseline_sampled_loop_is_exp_of_a_m_for_small_periods():
    """Closed form: sampling the LQR loop with a zero-order hold gives exp(A_m dt) + O(dt^2)."""
    for dt in (1e-4, 1e-3):
        d = _design(None, dt)
        err = np.max(np.abs(discrete_loop(d, None) - scipy.linalg.expm(d.a_m * dt)))
        assert err < 10 * (np.max(np.abs(d.a_m)) * dt) ** 2


@pytest.mark.parametrize(("path", "dt", "gamma", "steps"), [(None, 1e-3, 1000.0, 400), (X_QUAD, 0.01, 1000.0, 6)])
def test_discrete_loop_linearisation_matches_the_controller_kernel(path, dt, gamma, steps):
    """The linear map of quadsim.controllers.discrete against the L1 controller's own compiled step on the
    exactly sampled linear plant, from a 1e-9 perturbation of the hover at Z = -3 m: the same
    trajectory (to second order). The second case is a design unstable at its period (the paper's
    Gamma at 100 Hz): it grows as the map says. (Two-way limits: no command is clipped.)"""
    d = _design(path, dt, "bidirectional")
    ctrl = controllers.make("l1", d, gamma=gamma)
    x_op = np.zeros(12)
    x_op[8] = -3.0
    rng = np.random.default_rng(4)
    dx = 1e-9 * rng.normal(size=12)
    m = discrete_loop(d, "l1", gamma, ctrl.k_filter, x0=x_op)
    ad, bd = (lambda e: (e[:12, :12], e[:12, 12:]))(
        scipy.linalg.expm(np.block([[d.a, d.b], [np.zeros((4, 16))]]) * dt))
    x = x_op + dx
    ctrl.reset(x)
    z = np.zeros(m.shape[0])
    z[:12] = z[12:24] = dx
    z[-4:] = -d.k_l @ dx
    r = np.array([0.0, 0.0, -3.0, 0.0])
    for k in range(steps):
        u = ctrl.compute(k * dt, x, r) - d.u_eq  # total command minus trim
        x = x_op + ad @ (x - x_op) + bd @ u
        z = m @ z
        assert np.max(np.abs((x - x_op) - z[:12])) <= 1e-3 * np.max(np.abs(z[:12])) + 1e-15
    grew = np.max(np.abs(z[:12])) / np.max(np.abs(dx))
    rho = spectral_radius(d, "l1", gamma, ctrl.k_filter, x0=x_op)
    assert (rho < 1.0) == (path is None) and (grew > 100.0) == (path is not None)


def test_design_check_says_whether_the_sampled_loop_is_stable(capsys):
    assert cli.main(["design-check", "--model", str(X_QUAD), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["control_rate"] == pytest.approx(100.0) and out["timestep"] == 0.01
    assert "dt Gamma" in out["discretisation"]
    for name, rep in out["controllers"].items():
        assert rep["discrete_loop"]["stable"] is True, name
        assert rep["discrete_loop"]["control_period"] == pytest.approx(0.01)
    assert out["controllers"]["l1"]["gamma"] == pytest.approx(100.0)


# ------------------------------------------------------- the X layout flown, file unedited


def _run_json(capsys, *args):
    assert cli.main(["run", "--json", *args]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


@pytest.mark.parametrize("extra", [[], ["--timestep", "0.001"]], ids=["rate-policy", "timestep-0.001"])
def test_x_quad_at_100_hz_flies_l1_to_final_error_below_5_cm(capsys, extra):
    s, err = _run_json(capsys, "--model", str(X_QUAD), "--controller", "l1", "--duration", "12", *extra)
    assert not s["diverged"] and s["final_position_error"] < 0.05
    assert s["rotor_direction"] == "unidirectional"  # as the file says
    assert s["design_warnings"] == []
    if extra:
        assert (s["timestep"], s["control_rate"], s["rate_note"]) == (0.001, 1000.0, None)
    else:
        assert (s["timestep"], s["control_rate"]) == (0.01, 100.0)
        assert "control at 100 Hz" in s["rate_note"] and f"note: {s['rate_note']}" in err


def test_x_quad_flies_mm_l1_through_a_loss_of_effectiveness(fly):
    s, _ = fly("mm-l1", "loe:rotor=1,factor=0.5@8", duration=12.0, model=str(X_QUAD))
    assert not s["diverged"] and s["max_position_error_after_fault"] < 0.05 and s["final_position_error"] < 0.01
    assert s["active_model"] == [[0.0, 0]]


def test_x_quad_with_reversible_motors_recovers_an_inversion_with_mm_l1(fly):
    """Asked for bidirectional on a one-way file (allowed, warned, in the JSON), at 1 kHz: the
    degraded model of the inverted rotor is selected and the vehicle recovers."""
    s, _ = fly("mm-l1", "invert:rotor=1,factor=0.5@8", duration=14.0, model=str(X_QUAD),
               rotor_direction="bidirectional", timestep=0.001)
    assert s["rotor_direction"] == "bidirectional"
    assert any("bidirectional on a file with one-way limits" in w for w in s["vehicle_warnings"])
    assert not s["diverged"] and s["final_model"] == 1 and s["max_position_error_after_fault"] < 0.25
    assert s["final_position_error"] < 0.05


def test_a_flight_at_a_rate_where_its_design_is_unstable_says_so(capsys):
    s, err = _run_json(capsys, "--controller", "lqr", "--control-rate", "10", "--duration", "4")
    (warning,) = s["design_warnings"]
    assert "LQR baseline (K_l) is unstable sampled at 10 Hz" in warning
    assert f"warning: {warning}" in err
    quiet, _ = _run_json(capsys, "--controller", "lqr", "--duration", "1")
    assert quiet["design_warnings"] == []
