"""Fault plugins measured on the MuJoCo plant: each kind changes the wrench exactly as the
paper's equations say, and reverting restores the model bit for bit."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from quadsim.faults import FaultSchedule, fault_class, kinds, parse_fault
from quadsim.errors import SpecError
from quadsim.frames import T_FLIP
from quadsim.vehicle.model import load_vehicle

KF, KTAU, ARM = 0.11, 0.052, 0.5


def rotor_wrenches(vehicle) -> np.ndarray:
    """(6, 4) wrench per unit command of each rotor measured by MuJoCo, body FRD, about the CoM.

    Each column: one rotor at u = 1, the others at 0, vehicle level at the origin; MuJoCo's
    free-joint generalised force is the world force (translation dofs) and the torque about the
    body origin in body axes (rotation dofs); the moment is moved to the CoM (data.xipos)."""
    m = vehicle.model
    d = mujoco.MjData(m)
    adr, dof = vehicle.qpos_adr, vehicle.qvel_adr
    out = np.zeros((6, 4))
    for i, a in enumerate(vehicle.actuator_ids):
        d.qpos[adr:adr + 7] = [0, 0, 0, 1, 0, 0, 0]
        d.ctrl[:] = 0.0
        d.ctrl[a] = 1.0
        mujoco.mj_forward(m, d)
        force = d.qfrc_actuator[dof:dof + 3].copy()  # world = body axes here (level, unrotated)
        torque_origin = d.qfrc_actuator[dof + 3:dof + 6].copy()
        com = d.xipos[vehicle.body_id] - d.xpos[vehicle.body_id]
        torque_com = torque_origin - np.cross(com, force)
        out[0:3, i] = T_FLIP @ force
        out[3:6, i] = T_FLIP @ torque_com
    return out


def mixing(w: np.ndarray) -> np.ndarray:
    """[T, L, M, N] rows (Eq. 6) from a (6, 4) FRD wrench."""
    return np.vstack([-w[2], w[3:6]])


def eq19(dx: float, dy: float) -> np.ndarray:
    """Eq. (19) with thrusts T_i = k_f u_i and d = k_tau / k_f, completed.

    Eq. (19) as printed changes only the arms l -+ delta of the rotors on each axis and leaves
    the other entries 0. The rigid-body moments about the shifted CoM also give the rotors on
    the other axis an arm of delta: L_i = (delta_y - y_i) T_i, M_i = (x_i - delta_x) T_i. The
    entries Eq. (19) prints are matched exactly; the completed ones are what MuJoCo computes.
    """
    d = KTAU / KF
    return KF * np.array([
        [1, 1, 1, 1],
        [dy, -ARM + dy, dy, ARM + dy],
        [ARM - dx, -dx, -ARM - dx, -dx],
        [-d, d, -d, d],
    ])


@pytest.fixture
def vehicle():
    return load_vehicle()


def apply(vehicle, spec: str, t: float = 1.0) -> FaultSchedule:
    sched = FaultSchedule([parse_fault(spec)], vehicle)
    sched.update(t)
    return sched


def test_nominal_wrench_is_eq6(vehicle):
    np.testing.assert_allclose(mixing(rotor_wrenches(vehicle)), eq19(0.0, 0.0), atol=1e-15)


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_invert_negates_exactly_one_column(vehicle, rotor):
    before = rotor_wrenches(vehicle)
    apply(vehicle, f"invert:rotor={rotor}@0")
    after = rotor_wrenches(vehicle)
    expected = before.copy()
    expected[:, rotor - 1] *= -1
    np.testing.assert_array_equal(after, expected)


def test_invert_with_factor_and_loe_scale_the_column(vehicle):
    before = rotor_wrenches(vehicle)
    apply(vehicle, "invert:rotor=1,factor=0.5@0")
    np.testing.assert_allclose(rotor_wrenches(vehicle)[:, 0], -0.5 * before[:, 0], rtol=0, atol=1e-16)
    v2 = load_vehicle()
    apply(v2, "loe:rotor=3,factor=0.25@0")
    after = rotor_wrenches(v2)
    np.testing.assert_allclose(after[:, 2], 0.25 * before[:, 2], atol=1e-16)
    np.testing.assert_array_equal(after[:, [0, 1, 3]], before[:, [0, 1, 3]])


def test_invert_torque_changes_only_the_yaw_entry(vehicle):
    before = rotor_wrenches(vehicle)
    apply(vehicle, "invert-torque:rotor=2@0")
    after = rotor_wrenches(vehicle)
    diff = after != before
    assert diff.sum() == 1 and diff[5, 1]
    assert after[5, 1] == -before[5, 1]


def test_kf_changes_thrust_and_its_moment_but_not_the_reaction_torque(vehicle):
    before = rotor_wrenches(vehicle)
    apply(vehicle, "kf:rotor=1,factor=-0.3@0")
    after = rotor_wrenches(vehicle)
    np.testing.assert_allclose(-after[2, 0], -0.3 * KF, atol=1e-16)  # thrust
    np.testing.assert_allclose(after[4, 0], -0.3 * KF * ARM, atol=1e-16)  # pitch moment l T_1
    assert after[5, 0] == before[5, 0]  # reaction torque untouched
    np.testing.assert_array_equal(after[:, 1:], before[:, 1:])


@pytest.mark.parametrize("dx,dy", [(0.05, 0.0), (0.0, -0.03), (0.04, 0.02)])
def test_com_shift_gives_the_moment_arms_of_eq19(vehicle, dx, dy):
    apply(vehicle, f"com:dx={dx},dy={dy}@0")
    np.testing.assert_allclose(mixing(rotor_wrenches(vehicle)), eq19(dx, dy), atol=1e-14)


def test_com_shift_moves_xipos_in_flight(vehicle):
    from quadsim.plant.physics import Plant

    plant = Plant(vehicle)
    plant.reset()
    sched = FaultSchedule([parse_fault("com:dx=0.05,dy=0.02,dz=0.01@0.1")], vehicle)
    for k in range(200):
        sched.update(k * plant.dt)
        plant.step(vehicle.params.hover_command())
    d = plant.data
    rot = d.xmat[vehicle.body_id].reshape(3, 3)
    com_body_flu = rot.T @ (d.xipos[vehicle.body_id] - d.xpos[vehicle.body_id])
    np.testing.assert_allclose(T_FLIP @ com_body_flu, [0.05, 0.02, 0.01], atol=1e-12)


def test_mass_fault_changes_hover_thrust_by_the_factor(vehicle):
    """With mass x1.2 the old trim accelerates the vehicle down; 1.2 x trim holds it."""
    m = vehicle.model
    d = mujoco.MjData(m)
    u_eq = vehicle.params.hover_command()
    apply(vehicle, "mass:factor=1.2@0")
    d.qpos[vehicle.qpos_adr:vehicle.qpos_adr + 7] = [0, 0, 2, 1, 0, 0, 0]
    d.ctrl[vehicle.actuator_ids] = 1.2 * u_eq
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc[vehicle.qvel_adr:vehicle.qvel_adr + 6], 0.0, atol=1e-12)
    d.ctrl[vehicle.actuator_ids] = u_eq
    mujoco.mj_forward(m, d)
    expected = (4 * KF * u_eq[0]) / (1.2 * 2.356) - 9.81
    assert d.qacc[vehicle.qvel_adr + 2] == pytest.approx(expected, abs=1e-12)
    assert float(m.body_subtreemass[vehicle.body_id]) == pytest.approx(1.2 * 2.356, rel=1e-15)


FIELDS = ("actuator_gear", "body_ipos", "body_mass", "body_inertia", "body_subtreemass", "body_invweight0",
          "dof_invweight0")


@pytest.mark.parametrize("spec", ["invert:rotor=1,factor=0.5@1-2", "com:dx=0.1,dy=-0.05@1-2",
                                  "mass:factor=1.5@1-2", "kf:rotor=2,factor=-1@1-2",
                                  "invert-torque:rotor=4@1-2", "loe:rotor=3,factor=0,ramp=0.5@1-2"])
def test_revert_restores_the_model_bit_exactly(vehicle, spec):
    m = vehicle.model
    pristine = {f: getattr(m, f).copy() for f in FIELDS}
    sched = FaultSchedule([parse_fault(spec)], vehicle)
    changed = False
    for t in np.arange(0.0, 3.0, 0.01):
        sched.update(float(t))
        if 1.0 <= t < 2.0:
            changed |= any(not np.array_equal(getattr(m, f), pristine[f]) for f in FIELDS)
    assert changed
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(m, f), pristine[f], err_msg=f)


def test_faults_on_one_rotor_compose_by_multiplication(vehicle):
    before = rotor_wrenches(vehicle)
    sched = FaultSchedule([parse_fault("loe:rotor=1,factor=0.5@1"), parse_fault("invert:rotor=1@2-3")], vehicle)
    sched.update(1.5)
    np.testing.assert_allclose(rotor_wrenches(vehicle)[:, 0], 0.5 * before[:, 0], atol=1e-16)
    sched.update(2.5)
    np.testing.assert_allclose(rotor_wrenches(vehicle)[:, 0], -0.5 * before[:, 0], atol=1e-16)
    sched.update(3.5)
    np.testing.assert_allclose(rotor_wrenches(vehicle)[:, 0], 0.5 * before[:, 0], atol=1e-16)


def test_ramp_reaches_half_effect_halfway(vehicle):
    before = rotor_wrenches(vehicle)
    sched = FaultSchedule([parse_fault("loe:rotor=2,factor=0,ramp=2@1")], vehicle)
    sched.update(2.0)
    np.testing.assert_allclose(rotor_wrenches(vehicle)[:, 1], 0.5 * before[:, 1], atol=1e-16)
    sched.update(3.5)
    np.testing.assert_allclose(rotor_wrenches(vehicle)[:, 1], 0.0, atol=1e-16)


def test_stuck_freezes_the_command_at_its_value_at_start(vehicle):
    sched = FaultSchedule([parse_fault("stuck:rotor=3@1-2")], vehicle)
    assert sched.apply_command(0.5, np.array([1.0, 2.0, 3.0, 4.0]))[2] == 3.0
    assert sched.apply_command(1.0, np.array([1.0, 2.0, 7.0, 4.0]))[2] == 7.0
    frozen = sched.apply_command(1.5, np.array([9.0, 9.0, 9.0, 9.0]))
    np.testing.assert_array_equal(frozen, [9.0, 9.0, 7.0, 9.0])
    assert sched.apply_command(2.0, np.array([9.0, 9.0, 9.0, 9.0]))[2] == 9.0


@pytest.mark.parametrize("spec,needle", [
    ("wobble:rotor=1@3", "unknown fault kind"),
    ("loe:rotor=0,factor=0.5@3", "rotor=0"),
    ("loe:rotor=5,factor=0.5@3", "rotor=5"),
    ("loe:rotor=1,factor=nan@3", "finite"),
    ("loe:rotor=1,factor=0.5@5-3", "after start"),
    ("loe:factor=0.5@3", "missing key 'rotor'"),
    ("loe:rotor=1,factor=0.5,speed=2@3", "unknown key 'speed'"),
    ("loe:rotor=1,factor=1.5@3", "factor=1.5"),
    ("loe:rotor=1,factor=0.5", "missing '@START'"),
    ("invert:rotor=1,factor=-1@3", "factor=-1"),
    ("stuck:rotor=1,ramp=1@3", "ramp"),
    ("mass:factor=0@2", "factor=0"),
])
def test_malformed_specs_are_rejected_with_the_problem_named(spec, needle):
    with pytest.raises(SpecError) as err:
        parse_fault(spec)
    message = str(err.value)
    assert needle in message and "\n" not in message


@pytest.mark.parametrize("kind", kinds())
def test_every_registered_kind_round_trips_through_the_grammar(kind):
    f = parse_fault(fault_class(kind).example)
    g = parse_fault(f.spec())
    assert f.kind == kind
    assert (g.kind, g.values, g.start, g.end, g.ramp) == (f.kind, f.values, f.start, f.end, f.ramp)
    assert math.isfinite(f.start)


@pytest.mark.parametrize("kind", kinds())
def test_every_registered_kind_flies_the_same_on_both_loops(kind):
    """Each kind's example, moved to 0.5 s, in a 1.5 s l1 flight: the compiled and the generic
    loop agree bit for bit, and the fault changes the flight (it acts on the plant)."""
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    spec = fault_class(kind).example.rsplit("@", 1)[0] + "@0.5"
    ro = Rollout(Scenario(controller="l1", faults=(spec,), duration=1.5, climb_start=0.2, climb_time=1.0))
    a, b = ro.run(), ro.run(compiled=False)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    clean = Rollout(Scenario(controller="l1", duration=1.5, climb_start=0.2, climb_time=1.0)).run()
    assert not np.array_equal(a.u, clean.u)


def test_lqr_with_a_shifted_com_settles_level_at_the_predicted_offset():
    """A CoM shift in flight: LQR (no integral action) must settle level (phi = theta = 0, or
    the vehicle would accelerate sideways) with the position/yaw offset p that makes the
    shifted-CoM mixing balance: mix' (u_eq + K_l x_ss + K_g r) = [m g, 0, 0, 0]."""
    from quadsim import controllers
    from quadsim.vehicle.analytic import AnalyticModel
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    ro = Rollout(Scenario(controller="lqr", faults=("com:dx=0.03,dy=-0.02@3",), duration=25.0, climb=0.0))
    res = ro.run()
    v = ro.vehicle
    faulted = read_params_now(v)
    d = controllers.make_design(AnalyticModel(load_vehicle().params), ro.dt)
    idx = [6, 7, 8, 11]  # X, Y, Z, psi
    r = res.ref[-1]
    mix = faulted.mixing
    lhs = mix @ d.k_l[:, idx]
    rhs = np.array([faulted.weight, 0, 0, 0]) - mix @ (d.u_eq + d.k_g @ r)
    p = np.linalg.solve(lhs, rhs)
    x_end = res.x[-1]
    np.testing.assert_allclose(x_end[idx], p, atol=1e-4)
    assert abs(x_end[9]) < 1e-5 and abs(x_end[10]) < 1e-5
    assert np.max(np.abs(p[:2])) > 1e-3  # the offset is real, not trivially zero


def read_params_now(vehicle):
    from quadsim.vehicle.model import read_params

    return read_params(vehicle.model, vehicle.body_id, vehicle.actuator_ids, vehicle.site_ids,
                       vehicle.rotor_direction)


@pytest.mark.parametrize("spec", ["loe:rotor=1,factor=0.5@1", "kf:rotor=2,factor=-1,ramp=0.7@0.5-2.2",
                                  "com:dx=0.1,ramp=0.25@1.5-1.75"])
def test_vectorised_levels_equal_the_scalar_level(spec):
    f = parse_fault(spec)
    t = np.arange(0.0, 3.0, 0.001)
    np.testing.assert_array_equal(f.levels(t), [f.level(float(s)) for s in t])
