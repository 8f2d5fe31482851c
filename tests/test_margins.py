"""quadsim.analysis.margins against closed forms (python-control style), then on the X-pro.

Closed forms: an integrator loop K/s (gain margin inf, delay margin (pi/2)/K), K/(s+1)^3
(gain margin 8/K), K/(s - a) (lower gain margin a/K, phase margin atan(w_c/a)), a PD loop on a
double integrator with a first-order lag (Routh-Hurwitz: tau_crit = kd/kp), and the L1
reference loop of one channel, L = ((a + K) s + a K)/s^2. On the X-pro: the LQR guaranteed
margins at each rotor, the margins confirmed as stability boundaries by constructions that do
not share this module's code (a Pade delay, a motor lag closed with control.feedback), the
reference loop as the Gamma -> inf limit of the implemented law, and the JSON-ready reports.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from quadsim import controllers
from quadsim.analysis import margins
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.vehicle.model import load_vehicle


@pytest.fixture(scope="module")
def design():
    return controllers.make_design(AnalyticModel(load_vehicle().params), 1e-3)


def siso(a, b, k):
    """Margins of the one-input plant (a, b) under u = k x."""
    a, b = np.atleast_2d(a).astype(float), np.atleast_2d(b).astype(float)
    ctrl = margins.state_feedback(np.atleast_2d(k).astype(float), "test")
    return margins.siso_margins(margins.rotor_loop(a, b, ctrl, 0)), ctrl


def poles(sys):
    return np.linalg.eigvals(sys.A)


def xpro_loop(design, loop_name):
    """The LQR loop or the L1 reference loop at the paper's K = 160."""
    if loop_name == "lqr":
        return margins.lqr_loop(design.k_l)
    return margins.l1_reference_loop(design.k_l, 160.0)


# ------------------------------------------------------------------------------ closed forms


def test_integrator_loop_has_infinite_gain_margin_and_delay_margin_pi_over_2_wc():
    """L = K/s: phase -90 deg everywhere, |L| = 1 at w_c = K, so GM = inf, PM = 90 deg,
    delay margin (pi/2)/K; with a lag, tau s^2 + s + K is stable for every tau."""
    k = 3.0
    out, ctrl = siso([[0.0]], [[1.0]], [[-k]])
    assert out["gain_margin_up"] is None and "inf" in out["reasons"]["gain_margin_up"]
    assert out["phase_margin_deg"] == pytest.approx(90.0, abs=1e-9)
    assert out["crossover_rad_s"] == pytest.approx(k, rel=1e-10)
    assert out["delay_margin_s"] == pytest.approx((math.pi / 2) / k, rel=1e-10)
    assert abs(out["delay_margin_s"] - math.pi / k) > 0.4  # a wrong closed form fails by far
    tau, why = margins.motor_tau_max(np.zeros((1, 1)), np.ones((1, 1)), ctrl)
    assert tau is None and "stable for every tau" in why


def test_third_order_loop_has_gain_margin_8_over_k():
    """L = K/(s+1)^3: phase -180 deg at w = sqrt(3) where |L| = K/8, so GM = 8/K; |L(jw_c)| = 1 at
    w_c = sqrt(K^(2/3) - 1), PM = 180 - 3 atan(w_c) deg, delay margin PM [rad] / w_c."""
    k = 2.0
    plant = control.ss(control.tf([1.0], [1.0, 3.0, 3.0, 1.0]))
    out, _ = siso(plant.A, plant.B, -k * plant.C)
    assert out["gain_margin_up"] == pytest.approx(8.0 / k, rel=1e-9)
    assert out["gain_margin_down"] == 0.0  # open-loop stable: any reduction is tolerated
    wc = math.sqrt(k ** (2 / 3) - 1)
    pm = 180.0 - 3 * math.degrees(math.atan(wc))
    assert out["crossover_rad_s"] == pytest.approx(wc, rel=1e-9)
    assert out["phase_margin_deg"] == pytest.approx(pm, rel=1e-9)
    assert out["delay_margin_s"] == pytest.approx(math.radians(pm) / wc, rel=1e-9)
    # python-control's polynomial method agrees on this low-order loop.
    gm, pm_c, _, _, wgc, _ = control.stability_margins(k * control.tf([1.0], [1.0, 3.0, 3.0, 1.0]))
    assert out["gain_margin_up"] == pytest.approx(gm, rel=1e-9)
    assert out["phase_margin_deg"] == pytest.approx(pm_c, rel=1e-9)


def test_unstable_first_order_plant_has_lower_gain_margin_a_over_k():
    """L = K/(s - a), a > 0: s - a + k K is stable iff k > a/K, so the lower gain margin is a/K
    and there is no upper one; w_c = sqrt(K^2 - a^2), PM = atan(w_c / a)."""
    a, k = 1.0, 2.0
    out, _ = siso([[a]], [[1.0]], [[-k]])
    assert out["gain_margin_down"] == pytest.approx(a / k, rel=1e-9)
    assert out["gain_margin_up"] is None
    wc = math.sqrt(k * k - a * a)
    assert out["phase_margin_deg"] == pytest.approx(math.degrees(math.atan(wc / a)), rel=1e-9)  # 60 deg
    assert out["delay_margin_s"] == pytest.approx(math.atan(wc / a) / wc, rel=1e-9)


def test_an_unstable_closed_loop_has_no_margins():
    out, ctrl = siso([[1.0]], [[1.0]], [[-0.5]])  # s - 1 + 0.5: unstable
    assert out["delay_margin_s"] is None and out["reasons"]["delay_margin_s"] == "closed loop unstable"
    tau, why = margins.motor_tau_max(np.ones((1, 1)), np.ones((1, 1)), ctrl)
    assert tau is None and "unstable without" in why


def test_first_order_lag_in_a_pd_loop_has_the_routh_hurwitz_critical_tau():
    """Double integrator, u = -(kp p + kd v), motor 1/(tau s + 1): the characteristic polynomial
    tau s^3 + s^2 + kd s + kp is Hurwitz iff kd > tau kp, so tau_crit = kd / kp."""
    kp, kd = 4.0, 2.0
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    ctrl = margins.state_feedback(np.array([[-kp, -kd]]), "PD")
    tau, why = margins.motor_tau_max(a, b, ctrl)
    assert why == ""
    assert tau == pytest.approx(kd / kp, rel=1e-5)
    assert abs(tau - kp / kd) > 1.0  # the inverted ratio would fail by far
    # Routh's boundary is a boundary of the augmented eigenvalues.
    for factor, stable in ((0.99, True), (1.01, False)):
        s = margins.spectral_abscissa(margins.closed_loop_matrix(a, b, ctrl, factor * kd / kp))
        assert (s < 0) == stable


def test_l1_reference_loop_of_one_channel_is_the_baseline_plus_an_integral_loop():
    """Plant 1/s with baseline k_l = -a (L_lqr = a/s) and filter gain K: with the loop broken at
    the input, u_cmd = ((s + K)/s) k_l x - (K/s) u_p, so L = (1 + K/s) a/s + K/s
    = ((a + K) s + a K) / s^2; its nominal closed loop has the poles of s^2 + (a + K) s + a K,
    i.e. -a (baseline) and -K (the filter C(s) = K/(s + K))."""
    a, k = 2.0, 30.0
    ctrl = margins.l1_reference_loop(np.array([[-a]]), k)
    loop = margins.rotor_loop(np.zeros((1, 1)), np.ones((1, 1)), ctrl, 0)
    for w in (0.1, 1.0, 7.0, 100.0):
        s = 1j * w
        assert complex(loop(s)) == pytest.approx(((a + k) * s + a * k) / s**2, rel=1e-10)
    closed = margins.closed_loop_matrix(np.zeros((1, 1)), np.ones((1, 1)), ctrl)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(closed).real), [-k, -a], rtol=1e-10)


# ---------------------------------------------------------------------------------- X-pro


def test_lqr_loop_of_the_xpro_has_the_lqr_guaranteed_margins_at_every_rotor(design):
    """R diagonal (R = 1e-3 I): each input channel of an LQR loop tolerates gains in [1/2, inf)
    and phase lags up to 60 deg (Safonov & Athans), so at every rotor gain_margin_up is inf
    (None), gain_margin_down <= 1/2, PM >= 60 deg."""
    from quadsim.controllers.design import LQR_R

    assert np.count_nonzero(LQR_R - np.diag(np.diag(LQR_R))) == 0
    rep = margins.controller_margins("lqr", design)
    assert len(rep["rotors"]) == 4
    for row in rep["rotors"]:
        assert row["gain_margin_up"] is None, row
        assert row["gain_margin_down"] <= 0.5, row
        assert row["phase_margin_deg"] >= 60.0, row
    # python-control's polynomial method agrees on the phase margin and crossover of rotor 1.
    loop = margins.rotor_loop(design.a, design.b, margins.lqr_loop(design.k_l), 0)
    _, pm, _, _, wgc, _ = control.stability_margins(loop)
    assert rep["rotors"][0]["phase_margin_deg"] == pytest.approx(pm, rel=1e-6)
    assert rep["rotors"][0]["crossover_rad_s"] == pytest.approx(wgc, rel=1e-6)


@pytest.mark.parametrize("loop_name", ["lqr", "l1"])
def test_delay_margin_of_the_xpro_is_a_stability_boundary(design, loop_name):
    """An independent check: a 10th-order Pade delay of 0.95 T_dm on rotor 1 leaves the loop
    stable, 1.05 T_dm destabilises it (closed with control.feedback)."""
    ctrl = xpro_loop(design, loop_name)
    loop = margins.rotor_loop(design.a, design.b, ctrl, 0)
    dm = margins.siso_margins(loop)["delay_margin_s"]
    for factor, stable in ((0.95, True), (1.05, False)):
        num, den = control.pade(factor * dm, 10)
        closed = control.feedback(loop * control.ss(control.tf(num, den)), 1)
        assert (np.max(poles(closed).real) < 0) == stable, (factor, dm)


@pytest.mark.parametrize("loop_name", ["lqr", "l1"])
def test_motor_tau_max_of_the_xpro_is_a_stability_boundary(design, loop_name):
    """An independent construction: plant and motors m' = (u_cmd - m)/tau as one python-control
    system with outputs [x, m], the controller (which for the L1 reference reads the applied
    plant input m) closed around it with control.feedback, sign +1."""
    ctrl = xpro_loop(design, loop_name)
    tau, _ = margins.motor_tau_max(design.a, design.b, ctrl)
    n = ctrl.n_states
    k_sys = control.ss(ctrl.a.reshape(n, n), np.hstack([ctrl.b_x, ctrl.b_u]).reshape(n, 16),
                       ctrl.c.reshape(4, n), np.hstack([ctrl.d_x, ctrl.d_u]))
    for factor, stable in ((0.99, True), (1.01, False)):
        t = factor * tau
        a = np.block([[design.a, design.b], [np.zeros((4, 12)), -np.eye(4) / t]])
        b = np.vstack([np.zeros((12, 4)), np.eye(4) / t])
        plant = control.ss(a, b, np.eye(16), np.zeros((16, 4)))
        closed = control.feedback(plant, k_sys, sign=+1)
        assert (np.max(poles(closed).real) < 0) == stable, (factor, tau)


def test_the_reference_loop_is_the_fast_adaptation_limit_of_the_implemented_l1_law(design):
    """The implemented law linearised at hover (adaptive_linearisation) approaches the reference
    system's delay margin as Gamma grows (Cao & Hovakimyan's result for L1 loops); at the
    paper's Gamma = 1000 and the origin it is still far from it."""
    k = 10.0
    ref = margins.siso_margins(margins.rotor_loop(design.a, design.b,
                                                  margins.l1_reference_loop(design.k_l, k), 0))
    fast = margins.siso_margins(margins.rotor_loop(design.a, design.b,
                                                   margins.adaptive_linearisation(design, 1e9, k), 0))
    slow = margins.siso_margins(margins.rotor_loop(design.a, design.b,
                                                   margins.adaptive_linearisation(design, 1e3, k), 0))
    assert fast["delay_margin_s"] == pytest.approx(ref["delay_margin_s"], rel=5e-3)
    assert abs(slow["delay_margin_s"] - ref["delay_margin_s"]) > 0.3 * ref["delay_margin_s"]


def test_certainty_equivalence_with_vanishing_adaptation_is_the_baseline_loop(design):
    lqr = margins.siso_margins(margins.rotor_loop(design.a, design.b, margins.lqr_loop(design.k_l), 0))
    ce = margins.siso_margins(margins.rotor_loop(design.a, design.b,
                                                 margins.adaptive_linearisation(design, 1e-9, None), 0))
    assert ce["delay_margin_s"] == pytest.approx(lqr["delay_margin_s"], rel=1e-6)


def test_linear_tau_max_orders_the_designs_as_the_70ms_flights_did(design):
    """Paper notes: with a 70 ms motor lag L1 (K = 160) limit-cycles while LQR flies, K = 40
    still chatters, K = 10 is clean. The linear tau_max puts 70 ms on the same sides."""
    tau = {k: margins.controller_margins("l1", design, k_filter=k)["motor_tau_max_s"]
           for k in (10.0, 20.0, 40.0, 160.0)}
    lqr = margins.controller_margins("lqr", design)["motor_tau_max_s"]
    assert tau[160.0] < tau[40.0] < tau[20.0] < tau[10.0] < lqr
    assert tau[160.0] < 0.070 < lqr
    assert tau[40.0] < 0.070 < tau[10.0]


@pytest.mark.parametrize("name", controllers.registered())
def test_every_registered_controller_gets_a_json_ready_report(design, name):
    rep = margins.controller_margins(name, design)
    text = json.dumps(rep, allow_nan=False)  # no inf or NaN anywhere
    back = json.loads(text)
    assert back["controller"] == name
    if back["loop"] is None:
        assert back["reasons"]["loop"]
        return
    assert [r["rotor"] for r in back["rotors"]] == [1, 2, 3, 4]
    keys = ("gain_margin_up", "gain_margin_down", "phase_margin_deg", "delay_margin_s", "motor_tau_max_s")
    for key in keys:
        assert key in back
        if back[key] is None:
            assert back["reasons"][key], f"{name}: {key} is None without a reason"
        else:
            assert isinstance(back[key], float)


def test_multiple_model_controllers_have_their_active_models_loop(design):
    for single, multi in (("l1", "mm-l1"), ("mrac", "mm-mrac")):
        a = margins.controller_margins(single, design)
        b = margins.controller_margins(multi, design)
        assert a["delay_margin_s"] == b["delay_margin_s"] and a["motor_tau_max_s"] == b["motor_tau_max_s"]


def test_a_controller_without_a_linear_model_is_reported_not_raised(design, monkeypatch):
    from quadsim.controllers.base import _REGISTRY, Controller

    class Hold(Controller):
        name = "hold"

        def reset(self, x0):
            pass

        def compute(self, t, x, r):
            return self.design.u_eq.copy()

    monkeypatch.setitem(_REGISTRY, "zz-hold", Hold)
    rep = margins.controller_margins("zz-hold", design)
    assert rep["loop"] is None and "no linear model" in rep["reasons"]["loop"]
    json.dumps(rep, allow_nan=False)


# ------------------------------------------------- margins ask the controller (issue 20 item 7)

EXAMPLE = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples" / "plugins" / "my_plugin.py"


@pytest.fixture(scope="module")
def margins_pd(tmp_path_factory):
    """The README's hover-pd (examples/plugins/my_plugin.py, its controller only) as a plugin
    file outside the repository, ``zz-margins-pd``, and subclasses that describe themselves:
    ``zz-margins-pd-lqr`` as the LQR gains' state feedback, ``zz-margins-pd-l1`` as the L1
    reference system at K = 40, ``zz-margins-pd-bad`` with a wrong shape."""
    text = EXAMPLE.read_text().split("@faults.register")[0].replace('"hover-pd"', '"zz-margins-pd"')
    text += (
        "\nfrom quadsim.controllers.linear import l1_reference_loop, lqr_loop, state_feedback\n\n\n"
        "@controllers.register('zz-margins-pd-lqr')\n"
        "class AsLQR(HoverPD):\n"
        "    def linear_loop(self):\n"
        "        return lqr_loop(self.gain * self.design.k_l)\n\n\n"
        "@controllers.register('zz-margins-pd-l1')\n"
        "class AsL1(HoverPD):\n"
        "    def linear_loop(self):\n"
        "        return l1_reference_loop(self.design.k_l, 40.0)\n\n\n"
        "@controllers.register('zz-margins-pd-bad')\n"
        "class Bad(HoverPD):\n"
        "    def linear_loop(self):\n"
        "        return state_feedback(self.design.k_l[:, :6], 'six states')\n"
    )
    from quadsim.controllers.base import _REGISTRY
    from quadsim.plugins import load_plugin_file

    path = tmp_path_factory.mktemp("margins_plugin") / "margins_pd.py"
    path.write_text(text)
    load_plugin_file(path)
    yield str(path)
    for name in ['zz-margins-pd', 'zz-margins-pd-lqr', 'zz-margins-pd-l1', 'zz-margins-pd-bad']:  # later tests check every registered controller
        _REGISTRY.pop(name, None)


def _design_check(capsys, plugin, *names):
    from quadsim.cli import app as cli

    argv = ["design-check", "--json", "--plugin", plugin]
    for name in names:
        argv += ["--controller", name]
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if code == 0 else captured.err)


def _numbers(rep):
    return {k: v for k, v in rep.items() if k != "controller"}


def test_a_plugin_controller_gets_margins_through_the_defaults(capsys, margins_pd):
    """hover-pd does not describe itself: design-check reports its margins as not available,
    with the reason, and checks only the design's baseline sampled (LQR's number)."""
    code, out = _design_check(capsys, margins_pd, "lqr", "zz-margins-pd")
    assert code == 0
    rep = out["controllers"]["zz-margins-pd"]
    assert rep["margins"] == {"controller": "zz-margins-pd", "loop": None, "reasons": {"loop": margins.NO_LINEAR_LOOP}}
    assert rep["discrete_loop"] == out["controllers"]["lqr"]["discrete_loop"]
    assert set(rep["discrete_loop"]) == {"control_period", "baseline", "stable"}


def test_a_plugin_that_describes_its_loop_gets_its_own_margins(capsys, margins_pd, design):
    """A plugin wrapping the LQR gains has LQR's margins, number for number (and its sampled
    loop the baseline's); one that describes the L1 reference system has l1's at that K."""
    code, out = _design_check(capsys, margins_pd, "lqr", "zz-margins-pd-lqr")
    assert code == 0
    lqr, mine = out["controllers"]["lqr"], out["controllers"]["zz-margins-pd-lqr"]
    assert _numbers(mine["margins"]) == _numbers(lqr["margins"])
    assert mine["margins"]["delay_margin_s"] == pytest.approx(0.0915, abs=5e-4)  # docs/controllers.md
    assert mine["discrete_loop"]["linear"] == pytest.approx(lqr["discrete_loop"]["baseline"], rel=1e-12)
    import controllers as ctl

    assert _numbers(margins.margins_of(ctl.make("zz-margins-pd-l1", design))) == \
        _numbers(margins.controller_margins("l1", design, k_filter=40.0))
    # Half the gains is another loop, with its own numbers.
    half = margins.margins_of(ctl.make("zz-margins-pd-lqr", design, gain=0.5), "zz-margins-pd-lqr")
    assert half["controller"] == "zz-margins-pd-lqr" and half["loop"] == "baseline u_p = K_l x"
    assert abs(half["delay_margin_s"] - mine["margins"]["delay_margin_s"]) > 1e-3


def test_a_description_of_the_wrong_shape_is_one_line_naming_it(capsys, margins_pd):
    code, err = _design_check(capsys, margins_pd, "zz-margins-pd-bad")
    assert code == 2
    (line,) = err.strip().splitlines()
    assert "zz-margins-pd-bad" in line and "linear_loop()" in line and "b_x has shape (0, 6), expected (0, 12)" in line
