"""The compiled kernels of :mod:`quadsim.controllers.kernels` against closed forms (python-control style).

Every check here calls the compiled code itself (through the public constructors and buffers,
or the kernel directly) and compares it with an equation, never with a numpy twin of the same
arithmetic:

- ``bounded_update``: the projection operator's defining properties (Pomet & Praly; Lavretsky &
  Wise, Def. 11.3, as documented in :mod:`quadsim.controllers.projection`) and its discrete analogue;
- the state predictor (Eq. 14/23): one step is the exact zero-order hold, ``expm`` of the
  augmented block [[A_m, B, B_u], [0, 0, 0]] dt, and n steps are the continuous solution;
- the L1 filter (Eqs. 16-17, D(s) = 1/s): the first-order step response 1 - exp(-omega K t);
- Eq. (27): the switching cost under a constant prediction error;
- ``lqr_command``: Eq. (10) with u = K_g r, and its saturation;
- for every registered controller: trim at a hover equilibrium, and commands inside the limits.

Each closed-form check also shows that a plausible wrong closed form (Euler instead of the
exact hold, an off-by-one step, a missing 1/c3, ...) would fail it by a wide margin, so the
tolerance is not what makes it pass.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from quadsim import controllers
from quadsim.controllers import kernels
from quadsim.controllers.adaptive import SwitchingRule
from quadsim.controllers.predictor import AdaptationBounds, PredictorBank
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.vehicle.model import load_vehicle

DT = 1e-3  # control period [s]
EPS = kernels.PROJECTION_EPS


@pytest.fixture(scope="module")
def design():
    return controllers.make_design(AnalyticModel(load_vehicle().params), DT)


def hover_state(position, psi):
    """A hover equilibrium of Eq. (8): NED position [m] and yaw [rad], all rates and tilts zero."""
    x = np.zeros(12)
    x[6:9] = position
    x[11] = psi
    return x


# ------------------------------------------------------------------- projection (bounded_update)


def _sweep(rng, n, lo, hi):
    """n (theta, rate, dt) triples: theta anywhere in [lo, hi] (bounds included), rates and
    periods over many decades with both signs."""
    theta = rng.uniform(lo, hi, size=n)
    theta[: n // 10] = lo
    theta[n // 10 : n // 5] = hi
    rate = rng.choice([-1.0, 1.0], size=n) * 10.0 ** rng.uniform(-6, 12, size=n)
    dt = 10.0 ** rng.uniform(-6, 1, size=n)
    return theta, rate, dt


@pytest.mark.parametrize("lo, hi", [(0.25, 1.25), (-25.0, 25.0), (-30.0, 30.0)])
def test_bounded_update_never_leaves_the_box_for_any_rate_and_period(lo, hi):
    rng = np.random.default_rng(11)
    theta, rate, dt = _sweep(rng, 20000, lo, hi)
    out = np.array([kernels.bounded_update(t, r, h, lo, hi, EPS) for t, r, h in zip(theta, rate, dt)])
    assert np.all((out >= lo) & (out <= hi)), f"left [{lo}, {hi}]: {out[(out < lo) | (out > hi)][:5]}"
    # Infinite rates (an overflowing gradient) end on a bound, not outside it, from the centre
    # and inward from a bound. (Outward from a bound, inf * (1 - f) = inf * 0 is NaN, and NaN
    # passes the clip: that case is not a property of the kernel, so it is not asserted here.)
    for t, r in ((0.5 * (lo + hi), math.inf), (0.5 * (lo + hi), -math.inf), (lo, math.inf), (hi, -math.inf)):
        assert lo <= kernels.bounded_update(t, r, DT, lo, hi, EPS) <= hi
    # The sweep reaches the bounds, so the check above is not vacuous.
    assert np.any(out == lo) and np.any(out == hi)


def test_bounded_update_inside_the_inner_box_moves_exactly_by_rate_dt():
    """Inside |theta - c| <= (1 - eps) h, Proj(theta, y) = y: the step is rate * dt, bit for bit."""
    lo, hi = -25.0, 25.0
    rng = np.random.default_rng(12)
    theta = rng.uniform(-(1 - EPS) * 25.0, (1 - EPS) * 25.0, size=5000)
    rate = rng.normal(size=5000) * 100.0
    out = np.array([kernels.bounded_update(t, r, DT, lo, hi, EPS) for t, r in zip(theta, rate)])
    np.testing.assert_array_equal(out, theta + DT * rate)
    # Inward rates are never scaled either, wherever theta is (here: in the boundary layer).
    theta = rng.uniform(0.9 * 25.0, 25.0, size=1000)
    rate = -np.abs(rng.normal(size=1000)) * 100.0
    out = np.array([kernels.bounded_update(t, r, DT, lo, hi, EPS) for t, r in zip(theta, rate)])
    np.testing.assert_array_equal(out, theta + DT * rate)


def test_bounded_update_in_the_boundary_layer_scales_the_outward_rate_by_one_minus_f():
    """Closed form of the projection: with s = (theta - c)/h in (1 - eps, 1],
    f = (s^2 - (1-eps)^2) / (1 - (1-eps)^2) and an outward rate y, the step is y (1 - f) dt."""
    lo, hi = 0.25, 1.25
    c, h = 0.75, 0.5
    s = np.linspace(1 - EPS + 1e-6, 1.0, 401)
    inner = (1 - EPS) ** 2
    f = (s**2 - inner) / (1 - inner)
    y, dt = 3.0, 1e-4
    for side in (1.0, -1.0):
        theta = c + side * h * s
        step = np.array([kernels.bounded_update(t, side * y, dt, lo, hi, EPS) for t in theta]) - theta
        expected = side * y * (1 - f) * dt
        np.testing.assert_allclose(step, np.clip(theta + expected, lo, hi) - theta, rtol=1e-9, atol=1e-15)
        # The layer really scales: the unprojected step, y dt, is off by up to 100 % there.
        assert np.max(np.abs(step - side * y * dt)) > 0.99 * y * dt
    # On the bound itself f = 1: an outward rate does nothing, an inward one moves by rate * dt.
    for rate in (1.0, 1e3, 1e9):
        assert kernels.bounded_update(hi, rate, DT, lo, hi, EPS) == hi
        assert kernels.bounded_update(lo, -rate, DT, lo, hi, EPS) == lo
    assert kernels.bounded_update(hi, -2.0, DT, lo, hi, EPS) == hi - 2.0 * DT
    assert kernels.bounded_update(lo, 2.0, DT, lo, hi, EPS) == lo + 2.0 * DT


def test_bounded_update_never_reverses_or_amplifies_the_rate():
    """0 <= (theta_new - theta) / (rate dt) <= 1: Proj only shortens the step (and the clip
    only stops it at the bound), so an estimate never moves against its gradient."""
    lo, hi = -30.0, 30.0
    rng = np.random.default_rng(13)
    theta, rate, dt = _sweep(rng, 20000, lo, hi)
    out = np.array([kernels.bounded_update(t, r, h, lo, hi, EPS) for t, r, h in zip(theta, rate, dt)])
    step, full = out - theta, rate * dt
    ulp = np.spacing(np.abs(theta)) + np.spacing(np.abs(out))  # rounding of theta + step
    assert np.all(step * np.sign(full) >= -ulp), "an update moved against its rate"
    assert np.all(np.abs(step) <= np.abs(full) + ulp), "an update moved further than rate * dt"
    assert np.mean(np.abs(step) < 0.5 * np.abs(full)) > 0.2  # shortened often: not vacuous


def test_bounded_update_is_never_farther_from_an_admissible_parameter_than_the_euler_step():
    """The discrete form of the projection's Lyapunov property: for every theta* in the inner
    box {f <= 0}, |theta_new - theta*| <= |theta + rate dt - theta*|. (The continuous property
    (theta - theta*)(Proj(theta, y) - y) <= 0 holds for the same theta*.)"""
    lo, hi = 0.25, 1.25
    c, h = 0.75, 0.5
    rng = np.random.default_rng(14)
    theta, rate, dt = _sweep(rng, 5000, lo, hi)
    rate = rate * 1e-8  # steps of the order of the box, not only jumps to a bound
    star = c + rng.uniform(-(1 - EPS), 1 - EPS, size=(5000, 1)) * h * np.ones((1, 8))
    star[:, 0] = c - (1 - EPS) * h  # the inner box's own corners are admissible too
    star[:, 1] = c + (1 - EPS) * h
    out = np.array([kernels.bounded_update(t, r, d, lo, hi, EPS) for t, r, d in zip(theta, rate, dt)])
    euler = theta + rate * dt
    assert np.all(np.abs(out[:, None] - star) <= np.abs(euler[:, None] - star) + 1e-12)
    # Not vacuous: for many samples the bounded update is strictly closer than Euler.
    assert np.mean(np.abs(out - star[:, 0]) < np.abs(euler - star[:, 0]) - 1e-6) > 0.1


def test_the_compiled_and_the_documented_boundary_layer_are_the_same():
    """kernels.PROJECTION_EPS is quadsim.controllers.projection.proj's default eps (its documented
    operator), and the compiled update applies it (a different eps moves the layer)."""
    import inspect

    from quadsim.controllers.projection import proj

    assert inspect.signature(proj).parameters["eps"].default == EPS
    theta = 1.25 - 0.5 * 0.5 * EPS  # half-way through the layer of eps = 0.1
    with_eps = kernels.bounded_update(theta, 1.0, 1e-3, 0.25, 1.25, EPS)
    with_wider = kernels.bounded_update(theta, 1.0, 1e-3, 0.25, 1.25, 2 * EPS)
    assert with_eps != with_wider


# ---------------------------------------------------------------------- predictor (Eq. 14/23)


def _exact_hold(design, dt):
    """expm of [[A_m, B, B_u], [0, 0, 0]] dt (24 x 24): the exact zero-order hold of Eq. (14)."""
    aug = np.zeros((24, 24))
    aug[:12, :12] = design.a_m
    aug[:12, 12:16] = design.b
    aug[:12, 16:24] = design.b_u
    return scipy.linalg.expm(aug * dt)


def test_predictor_step_at_zero_error_is_the_exact_zero_order_hold(design):
    """xhat = x, omega = 1, theta = sigma = sigma_u = 0: one predict step is
    [x+; v] = expm([[A_m, B], [0, 0]] dt) [x; v]."""
    rng = np.random.default_rng(21)
    bank = PredictorBank(design, 3, 1000.0, AdaptationBounds())
    x = rng.normal(size=12) * 0.3
    v = rng.normal(size=(3, 4)) * 20.0
    bank.reset(x)
    bank.predict(x, v)
    aug = np.zeros((16, 16))
    aug[:12, :12] = design.a_m
    aug[:12, 12:] = design.b
    e = scipy.linalg.expm(aug * DT)
    expected = np.array([(e @ np.concatenate([x, v[i]]))[:12] for i in range(3)])
    scale = np.max(np.abs(expected - x))
    np.testing.assert_allclose(bank.xhat, expected, rtol=0, atol=1e-12 * max(1.0, scale))
    # Forward Euler, the wrong discretisation, misses by a margin far above that tolerance.
    euler = x + DT * (design.a_m @ x + (design.b @ v.T).T)
    assert np.max(np.abs(euler - expected)) > 1e5 * 1e-12 * max(1.0, scale)


def _row_sums(mat, vec):
    """mat @ vec as the plain row-by-row loop: each row's sum from 0.0, its terms in the order
    k = 0, 1, ... (Python floats: IEEE doubles, no fused multiply-add)."""
    out = []
    for row in mat.tolist():
        s = 0.0
        for a, b in zip(row, vec.tolist()):
            s += a * b
        out.append(s)
    return out


def _bank_with_estimates(design, m: int, seed: int):
    """A bank of m models at a random state x (12,) with predictions near it and random
    estimates; returns (rng, bank, x), the generator to draw the rest of a test's inputs from."""
    rng = np.random.default_rng(seed)
    bank = PredictorBank(design, m, 1000.0, AdaptationBounds())
    x = rng.normal(size=12) * 0.2
    bank.reset(x)
    bank.xhat[:] = x + rng.normal(size=(m, 12)) * 0.05
    bank.omega[:] = rng.uniform(0.25, 1.25, size=(m, 4))
    bank.theta[:] = rng.uniform(-2.0, 2.0, size=(m, 4, 12))
    bank.sigma[:] = rng.uniform(-5.0, 5.0, size=(m, 4))
    bank.sigma_u[:] = rng.uniform(-5.0, 5.0, size=(m, 8))
    return rng, bank, x


def test_predictor_and_gradient_sums_round_as_the_row_by_row_products(design):
    """The kernels sum the 12 rows side by side from transposed copies of zoh and gradient; every
    bit must be the plain row-by-row product's, non-finite inputs included (one model carries an
    inf and a NaN: 0 * inf is NaN there as in the plain loop)."""
    m = 3
    rng, bank, x = _bank_with_estimates(design, m, 23)
    bank.xhat[2, 3], bank.xhat[2, 7] = np.inf, np.nan
    zoh = bank.packed.views["zoh"]
    gradient = bank.packed.views["gradient"]
    xhat0, omega, theta, sigma, sigma_u = (a.copy() for a in (bank.xhat, bank.omega, bank.theta,
                                                              bank.sigma, bank.sigma_u))
    v = rng.normal(size=(m, 4)) * 20.0
    bank.predict(x, v)
    for i in range(m):
        drive = np.array([omega[i, j] * v[i, j] + (_row_sums(theta[i], x)[j] + sigma[i, j])
                          for j in range(4)])
        a, b, c = (_row_sums(zoh[:, :12], xhat0[i]), _row_sums(zoh[:, 12:16], drive),
                   _row_sums(zoh[:, 16:], sigma_u[i]))
        expected = np.array([a[j] + b[j] + c[j] for j in range(12)])
        assert bank.xhat[i].tobytes() == expected.tobytes(), i
    # The adaptation gradients B^T P xtilde_i (the bank's g scratch after adapt), bit for bit.
    xt = bank.error(x + 0.01).copy()
    bank.adapt(x + 0.01, v)
    g = bank.packed.views["g"]
    for i in range(m):
        assert g[i].tobytes() == np.array(_row_sums(gradient[:4], xt[i])).tobytes(), i


def test_predictor_step_with_estimates_is_the_exact_hold_of_the_driven_predictor(design):
    """With any estimates the drive of Eq. (14) is omega v + theta x + sigma on B and sigma_u on
    B_u, held over dt; xhat need not equal x (theta multiplies the measured x)."""
    m = 2
    rng, bank, x = _bank_with_estimates(design, m, 22)
    xhat0 = bank.xhat.copy()
    omega, theta = bank.omega.copy(), bank.theta.copy()
    sigma, sigma_u = bank.sigma.copy(), bank.sigma_u.copy()
    v = rng.normal(size=(m, 4)) * 20.0
    bank.predict(x, v)
    e = _exact_hold(design, DT)
    for i in range(m):
        drive = omega[i] * v[i] + theta[i] @ x + sigma[i]
        expected = (e @ np.concatenate([xhat0[i], drive, sigma_u[i]]))[:12]
        np.testing.assert_allclose(bank.xhat[i], expected, rtol=0, atol=1e-12)
    # predict does not adapt: the estimates are unchanged.
    np.testing.assert_array_equal(bank.omega, omega)
    np.testing.assert_array_equal(bank.sigma_u, sigma_u)


def test_n_predictor_steps_are_the_continuous_solution_under_a_constant_input(design):
    """x(t) = e^(A_m t) x0 + A_m^-1 (e^(A_m t) - I) B v at t = n dt: the hold is exact, so the
    steps compose without discretisation error (only rounding accumulates)."""
    rng = np.random.default_rng(23)
    bank = PredictorBank(design, 1, 1000.0, AdaptationBounds())
    x0 = rng.normal(size=12) * 0.3
    v = rng.normal(size=(1, 4)) * 10.0
    bank.reset(x0)
    n = 500
    for _ in range(n):
        bank.predict(x0, v)  # theta = 0, so the measured state does not enter
    t = n * DT
    phi = scipy.linalg.expm(design.a_m * t)
    expected = phi @ x0 + np.linalg.solve(design.a_m, (phi - np.eye(12)) @ design.b @ v[0])
    np.testing.assert_allclose(bank.xhat[0], expected, rtol=0, atol=1e-10)
    # A one-step-late solution (t - dt), the signature of an ordering bug, is far off.
    phi_late = scipy.linalg.expm(design.a_m * (t - DT))
    late = phi_late @ x0 + np.linalg.solve(design.a_m, (phi_late - np.eye(12)) @ design.b @ v[0])
    assert np.max(np.abs(late - expected)) > 1e4 * 1e-10


def _same_bits(a, b):
    """Equal to the bit where not NaN (a NaN's sign and payload follow the order in which the
    compiler puts an operation's operands, which no result depends on), NaN where NaN."""
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    nan = np.isnan(a)
    return bool(np.array_equal(nan, np.isnan(b)) and a[~nan].tobytes() == b[~nan].tobytes())


def test_vectorised_adaptation_is_bounded_update_estimate_by_estimate(design):
    """kernels.adapt computes the rates, then projects each estimate field in one branch-free
    loop (vectorised; theta, stored column by column and padded to whole vectors, together with
    theta_i x): each estimate must get exactly the scalar ``bounded_update`` of its own rate,
    Eq. (15)/(24), bit for bit -- estimates inside the box, in the boundary layer pushed outward
    and inward, on and beyond the bounds, and inf and NaN among estimates, state and error -- and
    the bank's ``drive`` must then hold theta_i x + sigma_i of the new estimates as the plain
    row-by-row sum (from 0.0, k = 0, 1, ...) plus sigma_i, for banks whose rows need padding
    (M = 5, 3, 1) or not (M = 2)."""
    rng = np.random.default_rng(31)
    gam = 1000.0
    bounds = AdaptationBounds()
    boxes = {"omega": bounds.omega, "theta": (-bounds.theta, bounds.theta),
             "sigma": (-bounds.sigma, bounds.sigma), "sigma_u": (-bounds.sigma_u, bounds.sigma_u)}
    layer = 0
    for m, trials in ((5, 12), (3, 3), (2, 3), (1, 3)):
        bank = PredictorBank(design, m, gam, bounds)
        gradient = bank.packed.views["gradient"]
        for trial in range(trials):
            x = rng.normal(size=12) * rng.choice([1e-3, 0.3, 30.0], size=12)
            bank.reset(x)
            for name, (lo, hi) in boxes.items():
                est = getattr(bank, name)
                c, h = 0.5 * (hi + lo), 0.5 * (hi - lo)
                # Anywhere from 10 % inside to 5 % beyond the box edges, some exactly on a bound.
                u = rng.uniform(0.9, 1.05, size=est.shape) * rng.choice([-1.0, 1.0], size=est.shape)
                u[rng.random(est.shape) < 0.3] = rng.uniform(-0.8, 0.8)
                u[rng.random(est.shape) < 0.05] = rng.choice([-1.0, 1.0])
                est[...] = c + h * u
            bank.xhat[:] = x + rng.normal(size=(m, 12)) * rng.choice([1e-4, 1e-2, 1.0], size=(m, 12))
            v = rng.normal(size=(m, 4)) * 20.0
            if trial % 3 == 2:  # non-finite numbers where a flight that is being lost has them
                i1, i2, i3 = 1 % m, 2 % m, 3 % m
                bank.theta[i1, 2, 3], bank.omega[i2, 1], bank.sigma_u[i3, 5] = np.nan, np.inf, -np.inf
                x[4], v[0, 2] = np.inf, np.nan
                bank.xhat[m - 1, 7] = np.nan
            xt = bank.error(x).copy()
            before = {name: getattr(bank, name).copy() for name in boxes}
            bank.adapt(x, v)
            for i in range(m):
                g = _row_sums(gradient[:4], xt[i])
                s = _row_sums(gradient[4:], xt[i])
                rates = {"omega": [(-gam * g[j]) * v[i, j] for j in range(4)],
                         "theta": [[(-gam * g[j]) * x[k] for k in range(12)] for j in range(4)],
                         "sigma": [-gam * g[j] for j in range(4)],
                         "sigma_u": [-gam * s[k] for k in range(8)]}
                for name, (lo, hi) in boxes.items():
                    old, rate = before[name][i].ravel(), np.ravel(rates[name])
                    expected = [kernels.bounded_update(o, r, DT, lo, hi, EPS) for o, r in zip(old, rate)]
                    assert _same_bits(getattr(bank, name)[i], expected), (m, trial, name, i)
                    # Count estimates whose outward rate the boundary layer scaled (neither the
                    # Euler step nor the clip): the test must reach that case.
                    for o, r, e in zip(old, rate, expected):
                        layer += bool(lo < e < hi and e != o + DT * r)
                matched = [row + bank.sigma[i, j] for j, row in enumerate(_row_sums(bank.theta[i], x))]
                assert _same_bits(bank.packed.views["drive"][i], matched), (m, trial, i)
    assert layer > 50


def test_one_step_residuals_are_the_row_by_row_differences(design):
    """The motor controller's switching residuals r_i = x - Phi x_prev - Gamma_d B vm_i share the
    Phi part between models and run it in vector lanes; each row must still be x_j minus the
    terms zoh[j, k] x_prev,k (k = 0..11) and then zoh[j, 12 + k] vm_i,k (k = 0..3), subtracted
    one by one in that order, bit for bit (inf and NaN included)."""
    from quadsim.controllers import motor_kernels

    rng = np.random.default_rng(32)
    m = 5
    bank = PredictorBank(design, m, 1000.0, AdaptationBounds())
    zoh, zoh_t = bank.packed.views["zoh"], bank.packed.views["zoh_t"]
    for trial in range(3):
        x, xprev = rng.normal(size=12) * 0.3, rng.normal(size=12) * 0.3
        vm = rng.normal(size=(m, 4)) * 20.0
        if trial == 2:
            xprev[5], vm[3, 1], x[2] = np.inf, np.nan, -np.inf
        resid = np.empty((m, 12))
        motor_kernels.one_step_residuals(x, xprev, vm, zoh_t.ravel(), np.empty(kernels.LANES), resid)
        for i in range(m):
            expected = []
            for j in range(12):
                r = float(x[j])
                for k in range(12):
                    r -= float(zoh[j, k]) * float(xprev[k])
                for k in range(4):
                    r -= float(zoh[j, 12 + k]) * float(vm[i, k])
                expected.append(r)
            assert _same_bits(resid[i], expected), (trial, i)


def test_zero_prediction_error_does_not_adapt(design):
    """x = xhat gives xtilde = 0 and B^T P xtilde = 0: every estimate keeps its value exactly."""
    rng = np.random.default_rng(24)
    bank = PredictorBank(design, 2, 1000.0, AdaptationBounds())
    x = rng.normal(size=12)
    bank.reset(x)
    bank.omega[:] = 0.7
    bank.sigma[:] = 3.0
    np.testing.assert_array_equal(bank.error(x), 0.0)
    bank.adapt(x, rng.normal(size=(2, 4)) * 50.0)
    np.testing.assert_array_equal(bank.omega, 0.7)
    np.testing.assert_array_equal(bank.sigma, 3.0)
    np.testing.assert_array_equal(bank.theta, 0.0)
    # A non-zero error does adapt (sigma's rate is -Gamma B^T P xtilde, non-zero for this xtilde).
    bank.error(x - 1e-3)
    bank.adapt(x, np.zeros((2, 4)))
    assert np.max(np.abs(bank.sigma - 3.0)) > 1e-6


# ------------------------------------------------------------------ L1 filter (Eqs. 16-17)


@pytest.mark.parametrize("omega_hat", [1.0, 0.5])
def test_l1_filter_step_response_is_first_order_with_bandwidth_omega_k(design, omega_hat):
    """u' = K (K_g r - eta_hat), eta_hat = omega_hat u + theta_hat x + sigma_hat, D(s) = 1/s.

    The plant is made to follow the predictor exactly (x_k = xhat_k), so xtilde = 0, the
    estimates stay at omega_hat, 0, 0 and eta_hat = omega_hat u: a constant input K_g r into
    C(s) = omega K / (s + omega K). After n steps from u = 0,

        u_n = (1 - exp(-omega K n dt)) K_g r / omega          (exactly, to rounding):

    the kernel advances the filter by its exact zero-order hold over each period, and the input
    K_g r is constant between samples, so the discrete response equals the continuous one at
    the sampling instants; there is no O(dt) error to allow for. u is read from the public
    command: u = cmd - u_eq - K_l x (no saturation here)."""
    k = 160.0
    ctrl = controllers.make("l1", design, k_filter=k)
    x = np.zeros(12)
    ctrl.reset(x)
    ctrl.bank.omega[:] = omega_hat
    r = np.array([0.02, -0.01, -0.05, 0.03])
    target = design.k_g @ r / omega_hat
    n = 40
    u = np.empty((n, 4))
    for step in range(n):
        x = ctrl.bank.xhat[0].copy()
        cmd = ctrl.compute(step * DT, x, r)
        assert np.all((cmd > design.u_min) & (cmd < design.u_max))
        u[step] = cmd - design.u_eq - design.k_l @ x
    np.testing.assert_array_equal(ctrl.bank.omega, omega_hat)  # xtilde = 0: no adaptation
    wk = omega_hat * k
    t = DT * np.arange(1, n + 1)
    exact = (1.0 - np.exp(-wk * t))[:, None] * target
    tol = 1e-9 * np.max(np.abs(target))
    np.testing.assert_allclose(u, exact, rtol=0, atol=tol)
    # Wrong closed forms miss by far more: forward Euler of the filter, one step late, or a
    # bandwidth K instead of omega K (the last only differs when omega != 1).
    euler = (1.0 - (1.0 - wk * DT) ** np.arange(1, n + 1))[:, None] * target
    late = (1.0 - np.exp(-wk * (t - DT)))[:, None] * target
    assert np.max(np.abs(euler - exact)) > 1e5 * tol
    assert np.max(np.abs(late - exact)) > 1e5 * tol
    if omega_hat != 1.0:
        wrong_band = (1.0 - np.exp(-k * t))[:, None] * target
        assert np.max(np.abs(wrong_band - exact)) > 1e5 * tol


# --------------------------------------------------------------------- Eq. (27): switching cost


def test_switching_cost_under_a_constant_prediction_error(design):
    """J_i = c1 |xtilde_i|^2 + c2 int_0^t exp(-c3 (t - tau)) |xtilde_i|^2 dtau with |xtilde_i|^2 = e_i
    constant has the closed form

        J_i(t) = c1 e_i + c2 e_i (1 - exp(-c3 t)) / c3.

    The kernel decays the integral exactly and adds dt e_i each step (a rectangle rule with the
    newest sample weighted 1), so after n steps its integral is dt e_i (1 - q^n) / (1 - q),
    q = exp(-c3 dt), exactly; that is the closed form times c3 dt / (1 - exp(-c3 dt))
    = 1 + c3 dt / 2 + O(dt^2): first-order accurate, relative error c3 dt / 2 = 1e-3 here."""
    c1, c2, c3 = 0.7, 1.3, 2.0
    rule = SwitchingRule(c1=c1, c2=c2, c3=c3, dwell=0.0, hysteresis=1.0)
    ctrl = controllers.make("mm-l1", design, switching=rule)
    m = len(ctrl.models)
    x = np.zeros(12)
    ctrl.reset(x)
    bank, f = ctrl.bank, ctrl.packed.views
    rng = np.random.default_rng(31)
    direction = rng.normal(size=(m, 12))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    e2 = 1e-4 * (1.0 + np.arange(m))  # model 0 has the smallest error: nothing switches
    n = 3000
    for step in range(n):
        bank.xtilde[:] = direction * np.sqrt(e2)[:, None]
        kernels.switch(step * DT, x, bank.xtilde, f["cost_int"], f["cost"], f["mode"], f["params"],
                       bank.xhat, bank.omega, bank.theta, bank.sigma, bank.sigma_u)
    assert ctrl.active_model == 0
    t = n * DT
    q = math.exp(-c3 * DT)
    discrete = c1 * e2 + c2 * e2 * DT * (1 - q**n) / (1 - q)
    np.testing.assert_allclose(f["cost"], discrete, rtol=1e-12)
    continuous = c1 * e2 + c2 * e2 * (1 - math.exp(-c3 * t)) / c3
    rel = np.abs(f["cost"] - continuous) / continuous
    assert np.all(rel < c3 * DT), rel
    assert np.all(rel > 0.1 * c3 * DT)  # the rectangle rule's O(dt) bias is there, as stated
    # Wrong closed forms: no 1/c3, or the decay instead of the saturation, miss by > 30 %.
    for wrong in (c1 * e2 + c2 * e2 * (1 - math.exp(-c3 * t)),
                  c1 * e2 + c2 * e2 * math.exp(-c3 * t) / c3):
        assert np.all(np.abs(f["cost"] - wrong) / continuous > 0.3)


def test_switching_cost_prefers_the_model_with_the_smaller_error_by_the_hysteresis(design):
    """With constant errors e_1 < 0.5 e_0 the rule switches to model 1 at the first step after
    the dwell (the first switch is not held back), and the new model's predictor restarts at x."""
    rule = SwitchingRule(c1=0.0, c2=1.0, c3=2.0, dwell=1.0, hysteresis=0.5)
    ctrl = controllers.make("mm-l1", design, switching=rule)
    x = hover_state([0.1, -0.2, -2.0], 0.3)
    ctrl.reset(x)
    bank, f = ctrl.bank, ctrl.packed.views
    e = np.full(len(ctrl.models), 1e-2)
    e[1] = 0.4e-2
    bank.xhat[1] = x + 0.5
    bank.xtilde[:] = e[:, None] / np.sqrt(12.0)
    kernels.switch(0.0, x, bank.xtilde, f["cost_int"], f["cost"], f["mode"], f["params"],
                   bank.xhat, bank.omega, bank.theta, bank.sigma, bank.sigma_u)
    assert ctrl.active_model == 1
    np.testing.assert_array_equal(bank.xhat[1], x)


# ------------------------------------------------------------------------------ lqr_command


def test_lqr_command_is_trim_plus_state_feedback_plus_prefilter(design):
    """cmd = clip(u_eq + K_l x + K_g r, u_min, u_max), Eq. (10) with u = K_g r."""
    ctrl = controllers.make("lqr", design)
    ctrl.reset(np.zeros(12))
    rng = np.random.default_rng(41)
    for _ in range(200):
        x = rng.normal(size=12) * 0.05
        r = rng.normal(size=4) * 0.05
        expected = design.u_eq + design.k_l @ x + design.k_g @ r
        assert np.all((expected > design.u_min) & (expected < design.u_max))
        np.testing.assert_allclose(ctrl.compute(0.0, x, r), expected, rtol=1e-13, atol=1e-11)
        # The sign convention matters: u_eq - K_l x + K_g r differs by far more than the tolerance.
        assert np.max(np.abs(design.u_eq - design.k_l @ x + design.k_g @ r - expected)) > 1e-6
    # Far from hover the command saturates componentwise at the design's limits.
    x = np.zeros(12)
    x[10] = 3.0  # theta = 3 rad: K_l's pitch column drives rotors 1 and 3 to opposite limits
    raw = design.u_eq + design.k_l @ x
    cmd = ctrl.compute(0.0, x, np.zeros(4))
    np.testing.assert_array_equal(cmd, np.clip(raw, design.u_min, design.u_max))
    assert np.any(cmd == design.u_min) and np.any(cmd == design.u_max)


# ----------------------------------------------------------- every registered controller


@pytest.mark.parametrize("name", controllers.registered())
def test_hover_with_zero_reference_error_commands_the_trim(design, name):
    """At a hover equilibrium (any NED position and yaw, zero velocity, rates and tilt) with the
    reference at that position, r = C x, every controller commands u_eq after reset, and keeps
    doing so: for LQR K_l x + K_g C x = 0 at every equilibrium of A_m x + B K_g r (the steady
    state is unique); for the adaptive ones the predictor starts at x, sees no error and the
    filter starts at -K_l x = K_g r."""
    ctrl = controllers.make(name, design)
    x = hover_state([0.4, -0.3, -2.0], 0.2)
    r = design.c @ x
    ctrl.reset(x)
    for step in range(20):
        cmd = np.asarray(ctrl.compute(step * DT, x, r))
        assert cmd.shape == (4,), f"{name}: command shape {cmd.shape}, expected (4,)"
        np.testing.assert_allclose(cmd, design.u_eq, rtol=0, atol=1e-9 * np.max(design.u_eq),
                                   err_msg=f"{name} at step {step}")
    # Not trivially true: the same controller away from the reference does not command trim.
    ctrl.reset(x)
    off = np.asarray(ctrl.compute(0.0, x, r + np.array([0.0, 0.0, -0.5, 0.0])))
    assert np.max(np.abs(off - design.u_eq)) > 1.0, f"{name} ignores the reference"


@pytest.mark.parametrize("name", controllers.registered())
def test_commands_stay_inside_the_limits_far_from_hover(design, name):
    """Whatever the state, the command is finite and within [u_min, u_max] [V^2]."""
    ctrl = controllers.make(name, design)
    rng = np.random.default_rng(51)
    ctrl.reset(np.zeros(12))
    for step in range(50):
        x = rng.normal(size=12) * 2.0
        cmd = np.asarray(ctrl.compute(step * DT, x, rng.normal(size=4)))
        assert np.all(np.isfinite(cmd)), f"{name}: non-finite command {cmd}"
        assert np.all((cmd >= design.u_min) & (cmd <= design.u_max)), f"{name}: {cmd} outside the limits"
