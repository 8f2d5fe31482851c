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


# ------------------------------------------- the rate policy asks the controller (issue 20 item 7)

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "plugins" / "my_plugin.py"


@pytest.fixture(scope="module")
def rates_pd(tmp_path_factory):
    """The README's hover-pd controller (examples/plugins/my_plugin.py, its controller only) as a
    plugin file outside the repository, registered as ``zz-rates-pd``, plus a subclass that
    describes itself as the LQR state feedback, ``zz-rates-pd-linear``."""
    from quadsim.controllers.base import _REGISTRY
    from quadsim.plugins import load_plugin_file

    text = EXAMPLE.read_text().split("@faults.register")[0].replace('"hover-pd"', '"zz-rates-pd"')
    text += (
        "\nfrom quadsim.controllers.linear import state_feedback\n\n\n"
        "@controllers.register('zz-rates-pd-linear')\n"
        "class Linear(HoverPD):\n"
        "    def linear_loop(self):\n"
        "        return state_feedback(self.gain * self.design.k_l, 'gain K_l x')\n"
    )
    path = tmp_path_factory.mktemp("rates_plugin") / "rates_pd.py"
    path.write_text(text)
    load_plugin_file(path)
    yield path
    for name in ['zz-rates-pd', 'zz-rates-pd-linear']:  # later tests check every registered controller
        _REGISTRY.pop(name, None)


def test_a_plugin_controller_gets_the_default_rate_plan(rates_pd, monkeypatch):
    """No override: no option is rescaled at 100 Hz (not even one named gamma), and the sampled
    check is the design's baseline alone, the number quadsim.controllers.discrete gives."""
    from quadsim.loop.rates import loop_stability, make_controller

    design = _design(None, 0.01)
    ctrl = make_controller("zz-rates-pd", design, {})
    assert ctrl.gain == 1.0 and ctrl.rate_options({}) is None
    s = loop_stability(ctrl, design)
    assert set(s) == {"control_period", "baseline", "stable"}
    assert s["baseline"] == spectral_radius(design, None) and s["stable"] is True
    ro = Rollout(Scenario(controller="zz-rates-pd", control_rate=100.0, duration=1.0))
    assert (ro.substeps, ro.controller.gain, ro.design_warnings) == (10, 1.0, [])

    class WithGamma(controllers.Controller):  # an option named gamma means nothing to the policy
        def __init__(self, design, gamma: float = 1000.0):
            super().__init__(design)
            self.gamma = gamma

        def reset(self, x0):
            pass

        def compute(self, t, x, r):
            return self.design.u_eq.copy()

    from quadsim.controllers.base import _REGISTRY

    monkeypatch.setitem(_REGISTRY, "zz-rates-gamma", WithGamma)
    assert make_controller("zz-rates-gamma", design, {}).gamma == 1000.0


def test_a_plugin_with_a_linear_loop_gets_its_own_sampled_loop(rates_pd):
    """linear_loop() = gain K_l x: the default sampled_loops() samples it, ``linear``; with gain 1
    it is the baseline, and at 10 Hz (baseline unstable) both loops are named in the warnings."""
    from quadsim.loop.rates import design_warnings, loop_stability, make_controller

    design = _design(None, 0.001)
    s = loop_stability(make_controller("zz-rates-pd-linear", design, {}), design)
    assert s["linear"] == pytest.approx(s["baseline"], rel=1e-12, abs=0)
    slow = _design(None, 0.1)
    for gain in (1.0, 0.5):  # at half the gain the plugin's own loop is stable sampled at 10 Hz
        ctrl = make_controller("zz-rates-pd-linear", slow, {"gain": gain})
        lines = design_warnings(ctrl, slow)
        radius = float(np.max(np.abs(np.linalg.eigvals(discrete_loop_with_gain(slow, gain)))))
        assert loop_stability(ctrl, slow)["linear"] == pytest.approx(radius, rel=1e-12)
        assert (radius >= 1.0) == (gain == 1.0) and len(lines) == (2 if gain == 1.0 else 1)
        assert "LQR baseline (K_l) is unstable sampled at 10 Hz" in lines[0]
        if gain == 1.0:
            assert (f"linear loop of zz-rates-pd-linear is unstable sampled at 10 Hz "
                    f"(spectral radius {radius:.4g}") in lines[1]


def discrete_loop_with_gain(design, gain):
    """exp(A dt) + int_0^dt exp(A s) ds B (gain K_l): the ZOH-sampled state feedback, built here."""
    e = scipy.linalg.expm(np.block([[design.a, design.b], [np.zeros((4, 16))]]) * design.dt)
    return e[:12, :12] + e[:12, 12:] @ (gain * design.k_l)


def test_sampled_transition_of_a_controller_with_states_is_the_closed_form():
    """Plant x' = u, controller x_c' = x, u = c x_c + d_u u (so u = c x_c / (1 - d_u)) held over
    dt: x+ = x + dt u, x_c+ = x_c + dt x + dt^2/2 u."""
    from quadsim.controllers.linear import LinearController, sampled_transition

    c, d_u, dt = -3.0, 0.5, 0.1
    ctrl = LinearController(np.zeros((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), np.array([[c]]),
                            np.zeros((1, 1)), np.array([[d_u]]), "integral")
    g = c / (1 - d_u)
    want = np.array([[1.0, dt * g], [dt, 1.0 + dt * dt / 2 * g]])
    np.testing.assert_allclose(sampled_transition(np.zeros((1, 1)), np.ones((1, 1)), ctrl, dt), want, rtol=1e-12)


def test_a_plugin_that_overrides_the_policy_gets_its_own(monkeypatch):
    """rate_options() rebuilds with the options it asks for (not when the user set them);
    sampled_loops() adds its radii; a wrong answer is one ConfigError naming the controller."""
    from quadsim.controllers.base import _REGISTRY
    from quadsim.loop.rates import loop_stability, make_controller

    class PerPeriod(controllers.Controller):
        name = "zz-per-period"

        def __init__(self, design, gain: float = 1.0, loops=None):
            super().__init__(design)
            self.gain, self.loops = gain, loops

        def reset(self, x0):
            pass

        def compute(self, t, x, r):
            return self.design.u_eq.copy()

        def rate_options(self, options):
            return None if "gain" in options else {**options, "gain": self.gain * self.dt / 1e-3}

        def sampled_loops(self, points):
            return self.loops if self.loops is not None else {"mine": 0.25 * len(points)}

    monkeypatch.setitem(_REGISTRY, "zz-per-period", PerPeriod)
    design = _design(None, 0.01)
    assert make_controller("zz-per-period", design, {}).gain == pytest.approx(10.0)
    assert make_controller("zz-per-period", design, {"gain": 2.0}).gain == 2.0
    assert make_controller("zz-per-period", _design(None, 0.001), {}).gain == pytest.approx(1.0)
    ctrl = make_controller("zz-per-period", design, {})
    s = loop_stability(ctrl, design, [np.zeros(12), np.zeros(12)])
    assert s["mine"] == 0.5 and s["stable"] is True
    for bad in ({"baseline": 0.1}, {"mine": "small"}):
        with pytest.raises(ConfigError, match="zz-per-period.*sampled_loops"):
            loop_stability(make_controller("zz-per-period", design, {"loops": bad}), design)


def test_the_policy_and_the_margins_name_no_controller_class():
    root = Path(__file__).resolve().parents[1] / "quadsim"
    for module in ("loop/rates.py", "analysis/margins.py", "analysis/design_check.py"):
        text = (root / module).read_text()
        for name in ("AdaptiveController", "quadsim.controllers.adaptive", "quadsim.controllers.lqr", "import LQR"):
            assert name not in text, (module, name)


def test_spectral_radius_remembered_by_its_inputs_is_the_computed_one():
    """The remembered spectral radius (a campaign's rows share designs) is the eigenvalue
    computation's own float, and any input that changes the loop gives its own radius: a design
    with another K_l, another gain, the other law."""
    from quadsim.controllers import discrete

    design = _design(None, 1e-3)

    def direct(d, law, gamma):
        return float(np.max(np.abs(np.linalg.eigvals(discrete_loop(d, law, gamma, 50.0)))))

    discrete._RADII.clear()
    first = spectral_radius(design, "l1", 1e4, 50.0)
    assert first == direct(design, "l1", 1e4) and len(discrete._RADII) == 1
    assert spectral_radius(design, "l1", 1e4, 50.0) == first and len(discrete._RADII) == 1
    stiffer = _design(None, 1e-3)
    stiffer.k_l[:] = 3.0 * stiffer.k_l  # the copy make_design hands out (its arrays are its own)
    for d, law, gamma in ((stiffer, "l1", 1e4), (design, "l1", 1e6), (design, "ce", 1e4)):
        assert spectral_radius(d, law, gamma, 50.0) == direct(d, law, gamma) != first
    assert len(discrete._RADII) == 4
