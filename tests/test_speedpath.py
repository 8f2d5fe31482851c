"""The compiled speed path gives the same flights as plain numpy and as the generic loop.

* Every built-in controller on the compiled path is flown against a plain-numpy statement of
  the same equations (the pre-numba implementation, kept here as the reference), itself flown as
  a user's own Python controller on the generic path: 3 s, faults at 1 s. States, commands,
  signals and costs agree to floating-point reassociation (1e-9 relative); switch times and
  divergence are identical.
* The same controller on the compiled and on the generic loop (``Rollout.run(compiled=False)``)
  is the same to the last bit: both call the same kernels; this checks the compiled loop's
  bookkeeping (recording, divergence, fault schedule, sensor noise, the on_step observer).
* The kernels' pieces against their numpy counterparts: projection, frame conversion, predictor
  bank methods, the reference table.

No timing assertions: speed is measured by ``quadsim bench``.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from quadsim import controllers
from quadsim.controllers import kernels
from quadsim.controllers.adaptive import AdaptiveController, SwitchingRule
from quadsim.controllers.base import Controller
from quadsim.controllers.predictor import AdaptationBounds, PredictorBank
from quadsim.controllers.models import ModelHypothesis, pairs_set, paper_set
from quadsim.controllers.projection import bounded_step, proj
from quadsim import frames
from quadsim.vehicle.analytic import AnalyticModel
from quadsim.analysis.metrics import summarise
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout, climb_reference, climb_reference_table
from quadsim.vehicle.model import load_vehicle

CONTROLLERS = ["lqr", "l1", "mrac", "mm-l1", "mm-mrac"]
FAULTS = {"none": (), "loe": ("loe:rotor=1,factor=0.5@1",), "invert": ("invert:rotor=1,factor=0.5@1",)}
DURATION = 3.0
RTOL, ATOL = 1e-9, 1e-12


# ------------------------------------------------------------------ plain-numpy reference


class NumpyLQR(Controller):
    """Eq. (10) with u = K_g r, in numpy."""

    def __init__(self, design):
        super().__init__(design)

    def reset(self, x0):
        pass

    def compute(self, t, x, r):
        d = self.design
        return np.clip(d.u_eq + d.k_l @ x + d.k_g @ r, d.u_min, d.u_max)


class NumpyAdaptive(Controller):
    """The adaptive controllers' equations in numpy, as they were before the compiled kernels:
    predictor Eq. (14)/(23), adaptation Eq. (15)/(24) with quadsim.controllers.projection, switching
    Eq. (27), the L1 law Eqs. (16)-(17)/(25)-(26) or certainty equivalence."""

    def __init__(self, design, models, law, gamma, k_filter=160.0, bounds=None, switching=None,
                 unmatched="none"):
        super().__init__(design)
        d = design
        self.models, self.law, self.gamma, self.k_filter = list(models), law, gamma, k_filter
        self.bounds, self.rule = bounds or AdaptationBounds(), switching or SwitchingRule()
        self.unmatched = unmatched
        m = len(self.models)
        self.beta = np.stack([h.beta for h in self.models])
        self.beta_inv_t = np.stack([np.linalg.inv(h.beta).T for h in self.models])
        cam_inv = np.linalg.solve(d.a_m, np.eye(12))
        self.unmatched_gain = np.linalg.solve(d.c @ cam_inv @ d.b, d.c @ cam_inv @ d.b_u)
        self.pb, self.pbu = d.p @ d.b, d.p @ d.b_u
        self.phi_t, self.gb_t, self.gbu_t = d.phi.T, (d.gam @ d.b).T, (d.gam @ d.b_u).T
        self.decay = math.exp(-self.rule.c3 * d.dt)
        self.u, self.v = np.zeros((m, 4)), np.zeros((m, 4))
        self.cost_int, self.cost = np.zeros(m), np.zeros(m)

    @property
    def n_models(self):
        return len(self.models) if len(self.models) > 1 else 0

    @property
    def active_model(self):
        return self.active if len(self.models) > 1 else None

    def reset(self, x0):
        d, m = self.design, len(self.models)
        self.xhat = np.tile(x0, (m, 1))
        self.omega, self.theta = np.ones((m, 4)), np.zeros((m, 4, 12))
        self.sigma, self.sigma_u, self.xtilde = np.zeros((m, 4)), np.zeros((m, 8)), np.zeros((m, 12))
        base = d.u_eq + d.k_l @ x0
        self.v = d.u_eq @ self.beta_inv_t - base
        self.u = self.v.copy()
        self.cost_int[:] = 0.0
        self.cost[:] = 0.0
        self.active, self.last_switch = 0, -math.inf  # the first switch may come at any time

    def for_reference(self, paper_climb):
        self.rule = self.rule.resolved(paper_climb)  # settle = "auto": off on the climb

    def compute(self, t, x, r):
        d, b, gam, dt = self.design, self.bounds, self.gamma, self.design.dt
        self.xtilde = self.xhat - x
        g = self.xtilde @ self.pb
        bounded_step(self.omega, -gam * g * self.v, dt, b.omega[0], b.omega[1])
        bounded_step(self.theta, -gam * g[:, :, None] * x[None, None, :], dt, -b.theta, b.theta)
        bounded_step(self.sigma, -gam * g, dt, -b.sigma, b.sigma)
        bounded_step(self.sigma_u, -gam * (self.xtilde @ self.pbu), dt, -b.sigma_u, b.sigma_u)
        if len(self.models) > 1:
            e2 = np.einsum("ij,ij->i", self.xtilde, self.xtilde)
            added = dt * e2
            if self.rule.settle is True and self.rule.reset_estimates and t - self.last_switch < self.rule.dwell:
                added[self.active] = 0.0  # the model switched to settles: its integral only decays
            self.cost_int = self.cost_int * self.decay + added
            self.cost = self.rule.c1 * e2 + self.rule.c2 * self.cost_int
            best = int(np.argmin(self.cost))
            if (best != self.active and t - self.last_switch >= self.rule.dwell
                    and self.cost[best] < self.rule.hysteresis * self.cost[self.active]
                    and self.cost[self.active] > self.rule.floor):
                self.active, self.last_switch = best, t
                self.xhat[best] = x
                self.omega[best], self.theta[best], self.sigma[best], self.sigma_u[best] = 1.0, 0.0, 0.0, 0.0
        a = self.active
        target = d.k_g @ r - (self.theta[a] @ x + self.sigma[a])
        if self.unmatched == "dc":
            target = target - self.unmatched_gain @ self.sigma_u[a]
        w = self.omega[a]
        if self.law == "l1":
            decay = np.exp(-self.k_filter * w * dt)
            self.u[a] = decay * self.u[a] + (1.0 - decay) * (target / w)
        else:
            self.u[a] = target / w
        base = d.u_eq + d.k_l @ x
        cmd = np.clip(self.beta[a] @ (base + self.u[a]), d.u_min, d.u_max)
        self.v = cmd @ self.beta_inv_t - base
        active_u = self.u[a].copy()
        self.u[:] = self.v
        self.u[a] = active_u
        drive = self.omega * self.v + (self.theta @ x + self.sigma)
        self.xhat = self.xhat @ self.phi_t + drive @ self.gb_t + self.sigma_u @ self.gbu_t
        return cmd

    def signals(self):
        a = self.active
        out = {"prediction_error": np.array([np.linalg.norm(self.xtilde[a])]),
               "omega_hat": self.omega[a].copy(), "sigma_hat": self.sigma[a].copy()}
        if len(self.models) > 1:
            out["J"] = self.cost.copy()
        return out


def numpy_reference(name, design, models=None, unmatched="none"):
    """The numpy twin of a registered controller, with the registry's parameters."""
    if name == "lqr":
        return NumpyLQR(design)
    built = controllers.make(name, design, **({"models": models} if models else {}), unmatched=unmatched)
    return NumpyAdaptive(design, built.models, built.law, built.bank.gamma, built.k_filter, built.bank.bounds,
                         built.switching, unmatched)


# ------------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def design():
    return controllers.make_design(AnalyticModel(load_vehicle().params), 1e-3)


def assert_same_flight(a, b, exact=False):
    """Two RolloutResults are the same flight (to the last bit if exact)."""
    check = np.testing.assert_array_equal if exact else (
        lambda x, y, err_msg="": np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=err_msg))
    assert len(a.t) == len(b.t)
    assert (a.diverged, a.diverged_at, a.diverged_reason) == (b.diverged, b.diverged_at, b.diverged_reason)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.ref, b.ref)
    check(a.x, b.x, err_msg="states")
    check(a.u, b.u, err_msg="commands")
    check(a.thrust, b.thrust, err_msg="thrusts")
    check(a.measured, b.measured, err_msg="measured states")
    assert (a.active_model is None) == (b.active_model is None)
    if a.active_model is not None:
        np.testing.assert_array_equal(a.active_model, b.active_model)  # identical switch times
        check(a.costs, b.costs, err_msg="costs")
    assert sorted(a.signals) == sorted(b.signals)
    for name in a.signals:
        check(a.signals[name], b.signals[name], err_msg=name)
    assert a.fault_events == b.fault_events
    assert a.hover.feasible == b.hover.feasible
    check(np.array([a.hover.margin]), np.array([b.hover.margin]), err_msg="hover margin")
    sa, sb = summarise(a), summarise(b)
    for key in sa:
        if key == "wall_time":
            continue
        if isinstance(sa[key], float) and isinstance(sb[key], float) and not exact:
            assert sa[key] == pytest.approx(sb[key], rel=RTOL, abs=ATOL), key
        else:
            assert sa[key] == sb[key], key


# ---------------------------------------------------- compiled path vs the numpy equations


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("name", CONTROLLERS)
def test_compiled_path_matches_the_numpy_equations(design, name, fault):
    scenario = Scenario(controller=name, faults=FAULTS[fault], duration=DURATION)
    fast = Rollout(scenario)
    kernel = "quadsim.controllers.kernels:" + ("lqr_step" if name == "lqr" else "adaptive_command")
    assert fast.loop_path() == ("compiled", f"{kernel}, fused loop")
    slow = Rollout(scenario)
    slow.controller = numpy_reference(name, slow.design)
    assert slow.loop_path()[0] == "generic"  # a user's own Python controller
    a, b = fast.run(), slow.run()
    assert_same_flight(a, b)
    if name.startswith("mm-") and fault == "invert":
        assert [int(m) for m in np.unique(a.active_model)] == [0, 1]  # it did switch, to model 1


def test_eleven_models_and_dc_unmatched_match_the_numpy_equations(design):
    for name, options in (("mm-l1", {"models": pairs_set()}), ("l1", {"unmatched": "dc"})):
        scenario = Scenario(controller=name, faults=FAULTS["invert"], duration=DURATION,
                            unmatched=options.get("unmatched", "none"))
        fast = Rollout(scenario, **{k: v for k, v in options.items() if k == "models"})
        slow = Rollout(scenario)
        slow.controller = numpy_reference(name, slow.design, options.get("models"), scenario.unmatched)
        assert_same_flight(fast.run(), slow.run())


# --------------------------------------------------------- compiled loop vs generic loop


@pytest.mark.parametrize("name,faults,keys", [
    ("lqr", ("loe:rotor=2,factor=0.3,ramp=0.5@1",), {}),
    ("mm-l1", ("invert:rotor=3@0.8-2.2", "com:dx=0.01,dy=0,dz=0@1.5"), {}),
    ("l1", ("mass:factor=1.2@1",), {"sensor_noise": 1e-3, "seed": 3}),
    ("mm-mrac", ("invert:rotor=1,factor=0.5@1",), {"sensor_noise": 1e-3}),
    ("mrac", (), {"control_rate": 500.0}),
])
def test_compiled_loop_is_the_generic_loop_bit_for_bit(name, faults, keys):
    scenario = Scenario(controller=name, faults=faults, duration=DURATION, **keys)
    ro = Rollout(scenario)
    assert ro.loop_path()[0] == "compiled"
    assert_same_flight(ro.run(), ro.run(compiled=False), exact=True)


def test_on_step_observer_sees_the_same_flight_on_both_loops():
    ro = Rollout(Scenario(controller="mm-l1", faults=FAULTS["invert"], duration=1.5))
    seen = {True: [], False: []}
    for compiled in (True, False):
        def observe(k, t, x, r, u, ctrl, log=seen[compiled]):
            log.append((k, float(t), x.copy(), r.copy(), u.copy(), ctrl.active_model,
                        ctrl.signals()["omega_hat"]))
        ro.run(on_step=observe, compiled=compiled)
    assert len(seen[True]) == len(seen[False]) == 1500
    for a, b in zip(seen[True], seen[False]):
        assert a[:2] == b[:2] and a[5] == b[5]
        for p, q in zip(a[2:5] + a[6:], b[2:5] + b[6:]):
            np.testing.assert_array_equal(p, q)


def test_stuck_rotors_fly_compiled_and_overridden_controllers_take_the_generic_path(design):
    ro = Rollout(Scenario(controller="l1", faults=("stuck:rotor=2@1-1.8",), duration=DURATION))
    assert ro.loop_path() == ("compiled", "quadsim.controllers.kernels:adaptive_command + quadsim.faults.kernels:hold, fused loop")
    result = ro.run()
    assert result.u[1799, 1] == result.u[1000, 1]  # frozen from the onset to the end
    assert len(np.unique(result.u[1000:1800, 1])) == 1 and result.u[1800, 1] != result.u[1000, 1]
    assert_same_flight(result, ro.run(compiled=False), exact=True)

    class Scaled(AdaptiveController):
        def compute(self, t, x, r):
            return super().compute(t, x, r)

    ro = Rollout(Scenario(controller="l1", duration=0.5))
    ro.controller = Scaled(ro.design, paper_set()[:1], law="l1", gamma=1000.0)
    assert ro.loop_path()[0] == "generic"
    plain = Rollout(Scenario(controller="l1", duration=0.5))
    assert_same_flight(ro.run(), plain.run(), exact=True)


# ------------------------------------------------------------------------- kernel pieces


def test_projection_kernel_is_the_projection_operator():
    assert kernels.PROJECTION_EPS == inspect.signature(proj).parameters["eps"].default
    rng = np.random.default_rng(0)
    for lo, hi in ((0.25, 1.25), (-25.0, 25.0), (-30.0, 30.0)):
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        theta = c + h * rng.uniform(-1.0, 1.0, 4000)
        theta[:1000] = c + h * rng.uniform(0.85, 1.0, 1000) * rng.choice([-1.0, 1.0], 1000)  # boundary layer
        theta[:20] = np.repeat([lo, hi], 10)
        rate = rng.normal(0.0, 1e4, theta.size)
        expected = theta.copy()
        bounded_step(expected, rate, 1e-3, lo, hi)
        got = np.array([kernels.bounded_update(th, y, 1e-3, lo, hi, kernels.PROJECTION_EPS)
                        for th, y in zip(theta, rate)])
        np.testing.assert_array_equal(got, expected)


def _paper_state_python(qpos, qvel):
    """The pre-numba mujoco_to_paper (scalar maths on Python floats)."""
    px, py, pz, qw, qx, qy, qz = qpos.tolist()
    vx, vy, vz, wx, wy, wz = qvel.tolist()
    r00, r01, r02 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)
    r10, r11, r12 = 2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)
    r20, r21, r22 = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)
    return np.array([r00 * vx + r10 * vy + r20 * vz, -(r01 * vx + r11 * vy + r21 * vz),
                     -(r02 * vx + r12 * vy + r22 * vz), wx, -wy, -wz, px, -py, -pz,
                     math.atan2(r21, r22), math.asin(max(-1.0, min(1.0, r20))), math.atan2(-r10, r00)])


def test_frame_kernel_is_the_scalar_formula():
    rng = np.random.default_rng(1)
    for _ in range(500):
        q = rng.normal(size=4)
        qpos = np.concatenate([rng.normal(size=3), q / np.linalg.norm(q)])
        qvel = rng.normal(size=6)
        np.testing.assert_array_equal(frames.mujoco_to_paper(qpos, qvel), _paper_state_python(qpos, qvel))
    # Gimbal lock (|r20| rounds past 1) and NaN go through the same clamp.
    lock = np.array([0.0, 0.0, 0.0, np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0])
    nan = np.full(7, np.nan)
    for qpos in (lock, nan):
        np.testing.assert_array_equal(frames.mujoco_to_paper(qpos, np.zeros(6)), _paper_state_python(qpos, np.zeros(6)))


def test_predictor_bank_methods_match_numpy(design):
    rng = np.random.default_rng(2)
    bank = PredictorBank(design, 3, 1000.0, AdaptationBounds())
    ref = NumpyAdaptive(design, [ModelHypothesis(str(i), np.eye(4)) for i in range(3)], "l1", 1000.0)
    x0 = rng.normal(0.0, 0.1, 12)
    bank.reset(x0)
    ref.reset(x0)
    for _ in range(50):
        x, v = rng.normal(0.0, 0.1, 12), rng.normal(0.0, 5.0, (3, 4))
        np.testing.assert_array_equal(bank.error(x), ref.xhat - x)
        ref.xtilde = ref.xhat - x
        bank.adapt(x, v)
        g = ref.xtilde @ ref.pb
        b = ref.bounds
        bounded_step(ref.omega, -1000.0 * g * v, design.dt, b.omega[0], b.omega[1])
        bounded_step(ref.theta, -1000.0 * g[:, :, None] * x[None, None, :], design.dt, -b.theta, b.theta)
        bounded_step(ref.sigma, -1000.0 * g, design.dt, -b.sigma, b.sigma)
        bounded_step(ref.sigma_u, -1000.0 * (ref.xtilde @ ref.pbu), design.dt, -b.sigma_u, b.sigma_u)
        for got, want in ((bank.omega, ref.omega), (bank.theta, ref.theta), (bank.sigma, ref.sigma),
                          (bank.sigma_u, ref.sigma_u)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(bank.matched(x), ref.theta @ x + ref.sigma, rtol=1e-12, atol=1e-14)
        bank.predict(x, v)
        drive = ref.omega * v + (ref.theta @ x + ref.sigma)
        ref.xhat = ref.xhat @ ref.phi_t + drive @ ref.gb_t + ref.sigma_u @ ref.gbu_t
        np.testing.assert_allclose(bank.xhat, ref.xhat, rtol=1e-12, atol=1e-14)
        # Keep both on exactly the same estimates, so differences cannot accumulate.
        for arr, want in ((bank.xhat, ref.xhat), (bank.omega, ref.omega), (bank.theta, ref.theta),
                          (bank.sigma, ref.sigma), (bank.sigma_u, ref.sigma_u)):
            arr[:] = want
    bank.reset_model(1)
    assert np.all(bank.omega[1] == 1.0) and not np.any(bank.theta[1]) and not np.any(bank.sigma_u[1])


def test_public_arrays_are_views_of_the_kernel_state(design):
    ctrl = controllers.make("mm-l1", design)
    ctrl.reset(np.zeros(12))
    ctrl.bank.xhat[2, 6] = 0.5  # what a user writes is what the kernel reads
    ctrl.compute(0.0, np.zeros(12), np.zeros(4))
    assert ctrl.bank.xtilde[2, 6] == 0.5
    assert ctrl.active_model == 0 and ctrl.n_models == 5
    assert set(ctrl.signals()) == {"prediction_error", "omega_hat", "sigma_hat", "J"}


def test_reference_table_is_the_reference_function():
    sc = Scenario(climb=1.5, climb_start=0.7, climb_time=2.3)
    x0 = np.arange(12.0) * 0.1
    t = np.arange(5001) * 1e-3
    ref = climb_reference(sc, x0)
    np.testing.assert_array_equal(climb_reference_table(sc, x0, t), np.array([ref(ti).copy() for ti in t]))


def test_bench_reports_every_entry_as_a_ratio():
    from quadsim import controllers
    from quadsim.analysis.bench import measure

    # The built-ins: an earlier test in this process may have registered a plugin controller
    # that raises on purpose (quadsim bench --plugin F benches F's, tests/test_plugins.py).
    every = controllers.builtin()
    fig = measure(steps=200, rounds=1, rerun=False, campaign=False, batched=False, vector_env=False,
                  controller_names=every)
    names = {*every, *(c + "+fault" for c in every), "mm-l1-11models", "l1-generic-loop", "mm-l1+realistic", "mm-l1+mocap+air",
             "mm-l1+realistic+mocap", "mm-l1-motor+realistic+mocap", "mm-l1+per-step-loop"}
    assert set(fig["ratios"]) == names
    assert fig["loops"]["mm-l1"] == "fused" and fig["loops"]["mm-l1+per-step-loop"] == "per-step"
    assert fig["loops"]["l1-generic-loop"] == "generic"
    assert {"mm-l1 <= 1.15x floor (fused loop)", "mm-l1+realistic+mocap <= 1.25x floor (fused loop)",
            "mm-l1-motor+realistic+mocap <= 1.25x floor (fused loop)"} <= set(fig["targets"])
    assert fig["loops"]["mm-l1+realistic+mocap"] == "fused"
    for key in ("ratios", "us_per_step", "steps_per_second", "real_time_factor"):
        assert all(np.isfinite(v) and v > 0 for v in fig[key].values()), key
    assert fig["floor_us_per_step"] > 0 and fig["machine"]["cpus"] >= 1
    assert set(fig["targets"].values()) <= {True, False}  # reported, not asserted: no timing in tests
    assert "batched" not in fig and "vector_env" not in fig


def test_bench_reports_batched_and_vector_env_drone_steps():
    """The batched figures (the default path, the compiled group and one flight after another)
    and the vector environment's (compiled lockstep and each vehicle's own step), on small
    sizes: lqr flights (the kernels test_batch.py compiles) and a 3-vehicle Hover-v0."""
    from quadsim.analysis.bench import batched_throughput, vector_env_throughput
    from quadsim.batch import DEFAULT_PATH

    b = batched_throughput(sizes=(1, 3), steps=100, rounds=1, controller="lqr")
    assert b["sizes"] == [1, 3] and set(b["drone_steps_per_second"]) == {"1", "3"} and b["path"] == DEFAULT_PATH
    for key in ("drone_steps_per_second", "ratio", "sequential_drone_steps_per_second", "sequential_ratio",
                "compiled_drone_steps_per_second", "compiled_ratio"):
        assert all(np.isfinite(v) and v > 0 for v in b[key].values()), key
    v = vector_env_throughput(num_envs=3, physics_steps=30, rounds=1)
    assert v["num_envs"] == 3 and v["env"] == "quadsim/Hover-v0" and v["physics_steps_per_step"] == 10
    for key in ("drone_steps_per_second", "ratio", "python_drone_steps_per_second", "python_ratio"):
        assert np.isfinite(v[key]) and v[key] > 0, key


def test_bench_reports_the_cost_of_saving_a_recording():
    """The rerun entry: each round times a flight and then its save, and the overhead is the
    median of save time / flight time over the rounds."""
    import statistics

    from quadsim.analysis.bench import SAVE_OVERHEAD_TARGET, measure

    from quadsim import controllers

    fig = measure(steps=200, rounds=1, campaign=False, rerun_duration=0.5, rerun_rounds=3, batched=False,
                  controller_names=controllers.builtin())
    r = fig["rerun"]
    assert r["rounds"] == 3 and len(r["save_overhead_by_round"]) == 3 and r["steps"] == 500
    assert r["save_overhead"] == statistics.median(r["save_overhead_by_round"])
    key = f"saving a flight to .rrd <= +{SAVE_OVERHEAD_TARGET:.0%} wall time"
    assert fig["targets"][key] == (r["save_overhead"] <= SAVE_OVERHEAD_TARGET)


def test_bench_rejects_a_too_short_run(capsys):
    from quadsim.cli.app import main

    assert main(["bench", "--steps", "10"]) == 2
    assert "bench needs --steps >= 100" in capsys.readouterr().err


@pytest.mark.parametrize("compiled", [True, False])
def test_recorded_thrusts_are_what_mujoco_applied(compiled):
    """The thrust record is gear_z x actuator force: at the hover trim the four thrusts carry the
    weight (sum = m g), before the fault each is k_f u of its applied command, and after
    inverting rotor 1 at half strength its thrust is -0.5 k_f u1."""
    ro = Rollout(Scenario(controller="l1", faults=("invert:rotor=1,factor=0.5@1",), duration=1.5, climb=0.0))
    res = ro.run(compiled=compiled)
    p = ro.vehicle.params
    assert res.thrust[10].sum() == pytest.approx(p.weight, rel=1e-9)
    np.testing.assert_allclose(res.thrust[:999], res.u[:999] * p.thrust_coefficients, rtol=1e-12)
    kf = p.thrust_coefficients
    np.testing.assert_allclose(res.thrust[1000:-1, 0], -0.5 * kf[0] * res.u[1000:-1, 0], rtol=1e-12)
    np.testing.assert_allclose(res.thrust[1000:-1, 1:], kf[1:] * res.u[1000:-1, 1:], rtol=1e-12)


def test_a_rollout_flown_twice_is_the_same_flight():
    """The second flight starts from the pristine model (the fault schedule restores it before
    the plant's reset computes the first sensor readings), so it repeats the first bit for bit,
    measurements included."""
    ro = Rollout(Scenario(controller="mm-l1", faults=("invert:rotor=2,factor=0.5@0.5",), duration=1.0,
                          sensors="mocap", seed=2))
    a, b = ro.run(), ro.run()
    for name in ("x", "u", "thrust", "measured"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_bench_times_no_crash_for_a_target():
    """``lost_entries`` names the flights that ended before their duration (the bench then counts
    their targets as not met), and the ``mm-l1+realistic+mocap`` entry's settings (the switching
    warm-up) fly the whole flight."""
    from types import SimpleNamespace

    from quadsim.analysis.bench import MOCAP_SWITCHING, lost_entries
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    dt = 1e-3
    whole, short, single = (SimpleNamespace(t=np.arange(n + 1) * dt) for n in (1000, 560, 0))
    assert lost_entries({"whole": whole, "short": short, "single": single}, 1.0, dt) == {"short": 0.56, "single": 0.0}
    warmed = Rollout(Scenario(controller="mm-l1", duration=1.0, plant="realistic", sensors="mocap",
                              controller_params=MOCAP_SWITCHING)).run()
    assert lost_entries({"warm-up": warmed}, 1.0, dt) == {} and not warmed.diverged
