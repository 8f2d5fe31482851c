"""The baseline and single-model adaptive controllers: design properties against closed forms,
the projection operator against its defining properties, and flights on the MuJoCo plant
(30 s, climb 1 m, as in the controllers issue)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from quadsim import controllers
from quadsim.controllers.projection import bounded_step, proj
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.vehicle.model import load_vehicle

LOSS = "loe:rotor=1,factor=0.5@13"
INVERSION = "invert:rotor=1,factor=0.5@13"


@pytest.fixture(scope="module")
def design():
    return controllers.make_design(AnalyticModel(load_vehicle().params), 1e-3)


# ------------------------------------------------------------------------------------ design


def test_reference_model_is_hurwitz_with_unit_dc_gain(design):
    assert np.max(np.linalg.eigvals(design.a_m).real) < -2.0
    # K_g = -(C A_m^-1 B)^-1: the DC gain from r to y = C x is the identity.
    dc = -design.c @ np.linalg.solve(design.a_m, design.b) @ design.k_g
    np.testing.assert_allclose(dc, np.eye(4), atol=1e-10)


def test_lyapunov_solution_and_unmatched_basis(design):
    np.testing.assert_allclose(design.a_m.T @ design.p + design.p @ design.a_m, -np.eye(12), atol=1e-10)
    assert np.min(np.linalg.eigvalsh(design.p)) > 0
    # B_u: orthonormal, B^T B_u = 0, [B B_u] full rank (Section 2.2).
    np.testing.assert_allclose(design.b_u.T @ design.b_u, np.eye(8), atol=1e-12)
    np.testing.assert_allclose(design.b.T @ design.b_u, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(np.hstack([design.b, design.b_u])) == 12


def test_lqr_cost_of_a_linear_rollout_equals_x0_S_x0(design):
    """dm_control-style optimality check: int (x'Qx + u'Ru) dt = x0' S x0 for u = K_l x."""
    import control

    from quadsim.controllers.design import LQR_Q, LQR_R

    _, s, _ = control.lqr(design.a, design.b, LQR_Q, LQR_R)
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=12) * 0.1
    dt, horizon = 1e-3, 20.0
    phi = scipy.linalg.expm(design.a_m * dt)
    x, cost = x0.copy(), 0.0
    prev = x @ LQR_Q @ x + (design.k_l @ x) @ LQR_R @ (design.k_l @ x)
    for _ in range(int(horizon / dt)):
        x = phi @ x
        cur = x @ LQR_Q @ x + (design.k_l @ x) @ LQR_R @ (design.k_l @ x)
        cost += 0.5 * (prev + cur) * dt
        prev = cur
    assert cost == pytest.approx(x0 @ s @ x0, rel=1e-3)


def test_zoh_discretisation_matches_the_matrix_exponential(design):
    np.testing.assert_allclose(design.phi, scipy.linalg.expm(design.a_m * design.dt), atol=1e-13)
    # gam = int_0^dt exp(A_m s) ds, so A_m gam = phi - I.
    np.testing.assert_allclose(design.a_m @ design.gam, design.phi - np.eye(12), atol=1e-12)


def test_l1_norm_of_gbar_matches_python_control_impulse_response(design):
    import control

    from quadsim.controllers.checks import l1_norm_gbar

    omega, k = 0.25, 160.0
    wk = omega * k
    a = np.block([[design.a_m, -wk * design.b], [np.zeros((4, 12)), -wk * np.eye(4)]])
    b = np.vstack([design.b, np.eye(4)])
    c = np.hstack([np.eye(12), np.zeros((12, 4))])
    sys = control.ss(a, b, c, np.zeros((12, 4)))
    t = np.linspace(0.0, 15.0, 30001)
    resp = control.impulse_response(sys, T=t)
    y = np.asarray(resp.outputs)  # (12, 4, nt)
    norm = np.max(np.trapezoid(np.abs(y), t, axis=2).sum(axis=1))
    assert l1_norm_gbar(design, omega, k) == pytest.approx(norm, rel=2e-3)


def test_unknown_controller_is_a_config_error(design):
    with pytest.raises(controllers.base.ConfigError, match="unknown controller 'pid'"):
        controllers.make("pid", design)


def test_registry_rejects_a_duplicate_name():
    with pytest.raises(ValueError, match="already registered"):
        controllers.register("l1")(lambda design: None)


# -------------------------------------------------------------------------------- projection


def test_projection_equals_the_gradient_inside_the_inner_box():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-0.85, 0.85, size=1000)  # inner box for eps = 0.1 is |theta| <= 0.9
    y = rng.normal(size=1000)
    np.testing.assert_array_equal(proj(theta, y, -1.0, 1.0, eps=0.1), y)


def test_projection_removes_the_outward_component_on_the_bound_only():
    theta = np.array([1.0, 1.0, -1.0, -1.0])
    y = np.array([2.0, -2.0, -3.0, 3.0])
    np.testing.assert_array_equal(proj(theta, y, -1.0, 1.0), [0.0, -2.0, 0.0, 3.0])


def test_projection_is_continuous_across_the_boundary_layer():
    theta = np.linspace(0.8, 1.0, 2001)
    p = proj(theta, np.ones_like(theta), -1.0, 1.0, eps=0.1)
    assert np.max(np.abs(np.diff(p))) < 0.02 and p[0] == 1.0 and p[-1] == 0.0


def test_bounded_steps_keep_estimates_in_their_box_under_huge_rates():
    rng = np.random.default_rng(1)
    theta = np.zeros((4, 12))
    for _ in range(2000):
        bounded_step(theta, rng.normal(size=(4, 12)) * 1e5, 1e-3, -25.0, 25.0)
        assert np.all(np.abs(theta) <= 25.0)
    assert np.max(np.abs(theta)) == 25.0


# ------------------------------------------------------------------- flights on the MuJoCo plant


@pytest.mark.parametrize("name", ["lqr", "l1", "mrac"])
def test_no_fault_climbs_and_holds_smoothly(fly, name):
    s, res = fly(name)
    assert not s["diverged"]
    assert s["final_position_error"] < 0.01
    assert res.x[-1, 8] == pytest.approx(-3.0, abs=0.01)  # climbed 1 m (NED Z from -2 to -3)
    # Smooth commands after settling: RMS step-to-step change over the last 5 s [V^2/step].
    assert s["command_chatter"] < 0.05


@pytest.mark.parametrize("name", ["l1", "mrac"])
def test_adaptive_controllers_recover_from_half_loss_of_rotor_1(fly, name):
    s, _ = fly(name, LOSS)
    assert not s["diverged"]
    assert s["max_position_error_after_fault"] <= 0.3
    assert s["final_position_error"] < 0.05


def test_lqr_without_adaptation_keeps_an_offset_after_the_loss(fly):
    s, _ = fly("lqr", LOSS)
    assert not s["diverged"] and s["final_position_error"] > 0.1


@pytest.mark.parametrize("name", ["l1", "mrac"])
def test_single_model_controllers_lose_the_vehicle_on_inversion(fly, name):
    s, _ = fly(name, INVERSION)
    assert s["diverged"] or s["max_position_error_after_fault"] > 1.0


def test_l1_after_half_loss_commands_the_unique_hover_and_lowers_omega_1(fly):
    """With rotor 1 at 50 %, the only hover with yaw held is u = [2, 1, 1, 1] u_eq (see
    test_feasibility); the adapted loop must end there, with omega_hat_1 lowered and the
    healthy rotors' estimates left near 1."""
    _, res = fly("l1", LOSS)
    u_eq = 2.356 * 9.81 / (4 * 0.11)
    np.testing.assert_allclose(res.u[-1], [2 * u_eq, u_eq, u_eq, u_eq], rtol=1e-3)
    omega = res.signals["omega_hat"][-1]
    assert omega[0] < 0.9
    np.testing.assert_allclose(omega[1:], 1.0, atol=1e-3)
    assert np.all((res.signals["omega_hat"] >= 0.25) & (res.signals["omega_hat"] <= 1.25))


def test_same_seed_gives_identical_results_and_noise_depends_on_it(fly):
    from quadsim.analysis.metrics import summarise
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import run_scenario

    def once(seed):
        res = run_scenario(Scenario(controller="l1", faults=("loe:rotor=2,factor=0.6@1",), duration=2.0,
                                    sensor_noise=1e-4, seed=seed))
        s = summarise(res)
        s.pop("wall_time")
        return s, res

    s1, r1 = once(7)
    s2, r2 = once(7)
    s3, _ = once(8)
    assert s1 == s2
    np.testing.assert_array_equal(r1.x, r2.x)
    np.testing.assert_array_equal(r1.u, r2.u)
    assert s1 != s3
