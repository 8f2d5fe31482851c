"""The air (quadsim.plant.air, quadsim.plant.dryden, the gust fault) against closed forms.

Closed forms written out here, independently of the modules:

* rotor drag of a level vehicle moving at v relative to still air, every rotor at hover speed:
  each hub feels -k_d v_plane, so the total is -4 k_d v_plane and, the hubs being symmetric about
  the CoM, no moment; a yaw rate r moves each hub at r l tangentially: total moment -4 k_d l^2 r;
  a rotor at u = 4 u_hover spins twice as fast: twice the force;
* Dryden (MIL-F-8785C) at 10 ft: L_w = 10 ft, L_u = 10 / (0.177 + 0.00823)^1.2 ft,
  sigma_w = 0.1 W20, sigma_u = sigma_w / (0.177 + 0.00823)^0.4; PSDs
  S_u(f) = 2 pi sigma_u^2 (2 L_u / (pi V)) / (1 + (2 pi f L_u / V)^2) (one-sided, per Hz), etc.;
* MuJoCo's fluid forces (qfrc_passive) against the analytic body-drag term on the same states.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re

import mujoco
import numpy as np
import pytest
import scipy.signal

from quadsim.faults import parse_fault
from quadsim.plant import air, dryden
from quadsim import frames
from quadsim.cli.app import main
from quadsim.errors import ConfigError, SpecError
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout
from quadsim.vehicle.model import DEFAULT_MODEL, load_vehicle

AIR = (("density", air.AIR_DENSITY), ("rotor_drag", air.XPRO_ROTOR_DRAG))
NORTH_WIND = "wind:vx=-3,vy=0,vz=0@0"  # 3 m/s *from* the north: the air moves south


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


# --- settings and the unchanged plant ----------------------------------------------------------


def test_no_air_key_builds_nothing_and_a_wind_fault_flies_as_before():
    """Without an air key nothing of the air is built: a wind fault is today's model edit."""
    from quadsim.loop.components import scenario_components

    v = load_vehicle()
    plain = Scenario(controller="l1", faults=("wind:vx=-3,vy=0,vz=0@1",), duration=1.0)
    assert not [c for c in scenario_components(plain, v, 0.001, 0.001) if type(c).__module__ == "quadsim.plant.air"]
    with_air = Scenario(controller="l1", faults=("wind:vx=-3,vy=0,vz=0@1",), duration=1.0, plant_params=AIR)
    kinds = [type(c).__name__ for c in scenario_components(with_air, v, 0.001, 0.001)]
    assert {"AirProbe", "AirWind", "AirLoads"} <= set(kinds)


def test_the_asset_fit_changes_no_flight_bit_for_bit(tmp_path):
    """The X-pro's custom text (its ellipsoid fit) is inert: the reference flight (3 s mm-l1,
    rotor 1 inverted at half thrust at 1 s) is the same bit for bit without it."""
    xml = (DEFAULT_MODEL.parent / "xpro.xml").read_text()
    stripped = re.sub(r"<custom>.*?</custom>", "", xml, flags=re.S)
    assert stripped != xml and air.FIT_TEXT not in stripped
    (tmp_path / "xpro.xml").write_text(stripped)
    (tmp_path / "scene.xml").write_text((DEFAULT_MODEL.parent / "scene.xml").read_text())

    def digest(model):
        res = Rollout(Scenario(controller="mm-l1", faults=("invert:rotor=1,factor=0.5@1",), duration=3.0,
                               model=model)).run()
        return hashlib.sha256(res.x.tobytes() + res.u.tobytes()).hexdigest()

    assert digest(str(tmp_path / "scene.xml")) == digest(None)


def test_fit_is_set_only_when_the_air_is_on(vehicle):
    names = air.fit_geoms(vehicle.model)
    assert names == ("hub", "arm_front", "arm_right", "arm_rear", "arm_left")
    assert not np.any(vehicle.model.geom_fluid[:, 0])  # as loaded: MuJoCo's inertia box
    model = load_vehicle().model
    assert air.configure_fluid(model, vehicle) == "ellipsoid fit"
    on = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
          for g in np.flatnonzero(model.geom_fluid[:, 0])]
    assert tuple(on) == names


@pytest.mark.parametrize("params,needle", [
    ((("density", -1.0),), "density must be a finite number >= 0"),
    ((("density", math.nan),), "density must be a finite number >= 0"),
    ((("rotor_drag", math.inf),), "rotor_drag must be a finite number >= 0"),
    ((("rotor_drag", "high"),), "rotor_drag must be a number"),
    ((("viscosity", 1.0),), "unknown plant setting 'viscosity'"),
    ((("density", 1e300),), "density must be <= 100 kg/m^3"),
    ((("density", 10**400),), "density must be a finite number, got an integer beyond a float's range"),
    ((("rotor_drag", 1e3),), "rotor_drag must be <= 100 N per m/s"),
])
def test_bad_air_settings_are_one_line_errors(params, needle):
    with pytest.raises(ConfigError, match=re.escape(needle)):
        Scenario(plant_params=params)


def test_air_keys_sit_beside_the_motor_keys():
    sc = Scenario(plant_params=(("density", 1.0), ("motor_tau", 0.02)))
    assert air.air_settings(sc.plant_params) == air.AirSettings(1.0, 0.0)


@pytest.mark.parametrize("spec,needle", [
    ("gust:intensity=-1@0", "intensity=-1"),
    ("gust:intensity=0@0", "intensity=0"),
    ("gust:intensity=15,altitude=1@0", "altitude=1"),
    ("gust:intensity=15,speed=-2@0", "speed=-2"),
    ("gust:intensity=nan@0", "finite"),
    ("gust:speed=3@0", "missing key 'intensity'"),
    ("gust:intensity=15,sigma=1@0", "unknown key 'sigma'"),
    # Below Dryden's floor: 1e-300 overflowed 1/tau^2, 1e-100 silently gave no turbulence.
    ("gust:intensity=15.4,speed=1e-300@0", "speed=1e-300 is not a convection speed in [1, 100] m/s"),
    ("gust:intensity=15.4,speed=1e-100@0", "speed=1e-100"),
    ("gust:intensity=15.4,speed=0.5@0", "speed=0.5"),
    ("gust:intensity=15.4,density=1e300@0", "is not a density in (0, 100] kg/m^3"),
    ("wind:vx=1,vy=0,vz=0,density=101@0", "density=101"),
])
def test_bad_gust_specs_are_refused(spec, needle):
    with pytest.raises(SpecError, match=re.escape(needle)):
        parse_fault(spec)


@pytest.mark.parametrize("toml,needle", [
    ("[plant]\ndensity = -1.0\n", "density must be a finite number >= 0"),
    ("[plant]\ndensity = nan\n", "density must be a finite number >= 0"),
    ("[plant]\nrotor_drag = -0.1\n", "rotor_drag must be a finite number >= 0"),
    ("[plant]\nairspeed = 1.0\n", "unknown plant setting 'airspeed'"),
    ('faults = ["gust:intensity=999@0"]\n', "intensity=999"),
    ('faults = ["wind:vx=inf,vy=0,vz=0@0"]\n', "finite"),
    ("[plant]\ndensity = 1" + "0" * 320 + "\n", "density must be a finite number, got an integer beyond"),
    ("[plant]\ndensity = 1e300\n", "density must be <= 100 kg/m^3"),
    ('faults = ["gust:intensity=15.4,speed=1e-300@0"]\n', "speed=1e-300"),
])
def test_bad_air_input_exits_2_with_one_line(tmp_path, capsys, toml, needle):
    path = tmp_path / "air.toml"
    path.write_text(toml)
    assert main(["run", str(path), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("argv,needle", [
    (["--density", "-1"], "--density must be a finite number >= 0"),
    (["--rotor-drag", "nan"], "--rotor-drag must be a finite number >= 0"),
    (["--air", "--wind", "1,2"], "--wind must be three finite numbers"),
    (["--air", "--wind", "a,b,c"], "--wind must be three numbers"),
    (["--wind", "1,0,0"], "needs --density or --rotor-drag"),
    (["--air", "--density", "1e300"], "--density must be <= 100 kg/m^3"),  # was a ZeroDivisionError
    (["--air", "--rotor-drag", "1e6"], "--rotor-drag must be <= 100 N per m/s"),  # was minutes without end
])
def test_bad_compare_air_flags_exit_2(capsys, argv, needle):
    assert main(["compare", "--duration", "0.01", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert len(err.strip().splitlines()) == 1, err


# --- body drag: MuJoCo's fluid model = the analytic term ----------------------------------------


@pytest.mark.parametrize("fit", [True, False], ids=["ellipsoid fit", "inertia box"])
def test_mujoco_body_drag_matches_the_analytic_term(fit):
    """On random attitudes, velocities, rates and winds, MuJoCo's qfrc_passive (world force,
    body torque) equals the analytic body-drag wrench (body FRD) to 1e-9 relative (the
    requirement is 1e-3; both evaluate the same closed form, so only rounding separates them)."""
    v = load_vehicle()
    model = v.model
    if fit:
        assert air.configure_fluid(model, v) == "ellipsoid fit"
    model.opt.density = air.AIR_DENSITY
    fluid = air.BodyFluid.of(model, v.body_id)
    assert fluid.kind == ("ellipsoid" if fit else "inertia box")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.normal(size=4)
        data.qpos[0:7] = [0.0, 0.0, 2.0, *(q / np.linalg.norm(q))]
        data.qvel[:] = rng.normal(size=6) * [4, 4, 4, 3, 3, 3]
        wind_zup = rng.normal(size=3) * 3
        model.opt.wind[:] = wind_zup
        mujoco.mj_forward(model, data)
        x = frames.mujoco_to_paper(data.qpos, data.qvel, np.zeros(12))
        r_ned = frames.euler_to_rotation_ned(*x[frames.EULER])
        mj = np.concatenate([r_ned.T @ (frames.T_FLIP @ data.qfrc_passive[0:3]),
                             frames.T_FLIP @ data.qfrc_passive[3:6]])
        ours = air.body_drag(x, frames.T_FLIP @ wind_zup, fluid, air.AIR_DENSITY)
        assert np.abs(mj).max() > 1e-3
        np.testing.assert_allclose(ours, mj, rtol=0, atol=1e-9 * np.abs(mj).max())


def test_ellipsoid_term_matches_mujoco_down_to_small_speeds():
    """A lone ellipsoid at speeds from 1 to 1e-8 m/s (and rates alike): MuJoCo 4.0.1 applies its
    Kutta lift without the old mjMINVAL floor; the analytic term follows it at every scale (a
    floored version is 10x off on an X-pro arm at ~2 cm/s)."""
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><option density="1.204" viscosity="2e-5" gravity="0 0 0"/><worldbody><body><freejoint/>'
        '<geom type="ellipsoid" size="0.012 0.05 0.237" fluidshape="ellipsoid" mass="1"/></body>'
        "</worldbody></mujoco>")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    for scale in 10.0 ** -np.arange(9):
        v, w = rng.normal(size=3) * scale, rng.normal(size=3) * scale
        data.qvel[:] = [*v, *w]  # the body sits at the origin, unrotated: world = body = geom axes
        mujoco.mj_forward(model, data)
        torque, force = air._ellipsoid_local(w, v, 1.204, 2e-5, model.geom_size[0], model.geom_fluid[0])
        mj = data.qfrc_passive
        np.testing.assert_allclose(np.concatenate([force, torque]), mj, rtol=0, atol=1e-12 * np.abs(mj).max())


# --- rotor drag: closed forms --------------------------------------------------------------------


def _kernel_wrench(x, u, wind_ned, rotors, k_d):
    """The actuator kernel's contribution (world force z-up, body torque FLU) as a body-FRD wrench."""
    p = air.rotor_buffer(rotors, k_d)
    air.set_state(p, x, frames.T_FLIP @ np.asarray(wind_ned, dtype=float))
    qfrc = np.zeros(6)
    air.rotor_drag_kernel(0, 0.0, np.asarray(u, dtype=float).copy(), np.zeros(6), qfrc, p)
    r_ned = frames.euler_to_rotation_ned(*x[frames.EULER])
    return np.concatenate([r_ned.T @ (frames.T_FLIP @ qfrc[0:3]), frames.T_FLIP @ qfrc[3:6]])


def _state(u=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0)):
    x = np.zeros(12)
    x[frames.VELOCITY], x[frames.RATES], x[frames.EULER] = u, rates, euler
    x[frames.Z] = -2.0
    return x


def test_rotor_drag_closed_forms(vehicle):
    rotors = air.RotorGeometry.of(vehicle)
    kd = air.XPRO_ROTOR_DRAG
    hover = vehicle.params.hover_command()
    arm = float(np.mean(vehicle.params.arm_lengths))
    cases = [
        # (state, commands, wind NED, expected body-FRD wrench)
        (_state(u=(2.0, 0, 0)), hover, (0, 0, 0), [-4 * kd * 2.0, 0, 0, 0, 0, 0]),  # flying north
        (_state(), hover, (-3.0, 0, 0), [-4 * kd * 3.0, 0, 0, 0, 0, 0]),  # wind from the north: pushed south
        (_state(u=(0, 0, 1.5)), hover, (0, 0, 0), [0, 0, 0, 0, 0, 0]),  # axial: no in-plane part
        (_state(rates=(0, 0, 0.8)), hover, (0, 0, 0), [0, 0, 0, 0, 0, -4 * kd * arm**2 * 0.8]),  # yaw
        (_state(u=(0, 1.0, 0)), 4 * hover, (0, 0, 0), [0, -4 * kd * 2 * 1.0, 0, 0, 0, 0]),  # twice the speed
    ]
    for x, u, wind, expected in cases:
        for got in (air.rotor_drag(x, u, wind, rotors, kd), _kernel_wrench(x, u, wind, rotors, kd)):
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_rotor_drag_acts_in_the_rotor_plane_of_a_tilted_vehicle(vehicle):
    """Rolled by phi, at rest, in air moving west at 2 m/s: the relative velocity is 2 m/s east,
    in body FRD (0, 2 cos phi, -2 sin phi); the rotor planes are normal to body z, so each hub
    feels -k_d (0, 2 cos phi, 0): no axial part, and no moment (symmetric hubs)."""
    rotors = air.RotorGeometry.of(vehicle)
    kd = air.XPRO_ROTOR_DRAG
    phi = 0.3
    wind = np.array([0.0, -2.0, 0.0])  # air moving west: relative velocity +2 east
    x = _state(euler=(phi, 0.0, 0.0))
    v_rel_body = frames.euler_to_rotation_ned(phi, 0, 0).T @ -wind
    expected_f = -4 * kd * np.array([0.0, v_rel_body[1], 0.0])  # body z component removed
    got = air.rotor_drag(x, vehicle.params.hover_command(), wind, rotors, kd)
    np.testing.assert_allclose(got[0:3], expected_f, atol=1e-12)
    np.testing.assert_allclose(got[3:6], 0.0, atol=1e-12)
    kernel = _kernel_wrench(x, vehicle.params.hover_command(), wind, rotors, kd)
    np.testing.assert_allclose(kernel, got, atol=1e-12)


def test_rotor_drag_kernel_applies_forces_at_the_hubs(vehicle):
    """The kernel's generalised force equals MuJoCo's mj_applyFT of the four hub forces at the
    hubs' world positions, on a random state (its r x F and frame changes are right)."""
    model = vehicle.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    data.qpos[0:7] = [1.0, -2.0, 3.0, *(q / np.linalg.norm(q))]
    data.qvel[:] = rng.normal(size=6)
    mujoco.mj_forward(model, data)
    x = frames.mujoco_to_paper(data.qpos, data.qvel, np.zeros(12))
    u = vehicle.params.hover_command() * rng.uniform(0.5, 2.0, 4)
    wind = rng.normal(size=3)
    rotors = air.RotorGeometry.of(vehicle)
    kd = air.XPRO_ROTOR_DRAG
    p = air.rotor_buffer(rotors, kd)
    air.set_state(p, x, frames.T_FLIP @ wind)
    qfrc = np.zeros(6)
    air.rotor_drag_kernel(0, 0.0, u.copy(), data.qvel[0:6], qfrc, p)
    expected = np.zeros(model.nv)
    r_ned = frames.euler_to_rotation_ned(*x[frames.EULER])
    for i, site in enumerate(vehicle.site_ids):
        one = slice(i, i + 1)
        single = air.RotorGeometry(rotors.positions[one], rotors.axes[one], rotors.sqrt_hover[one],
                                   rotors.ctrl_range[one])
        f_frd = air.rotor_drag(x, u[i:i + 1], wind, single, kd)[0:3]
        f_world = frames.T_FLIP @ (r_ned @ f_frd)
        mujoco.mj_applyFT(model, data, f_world, np.zeros(3), data.site_xpos[site], vehicle.body_id, expected)
    np.testing.assert_allclose(qfrc, expected[0:6], atol=1e-12)


# --- Dryden turbulence ---------------------------------------------------------------------------


def test_dryden_low_altitude_parameters_at_10_ft():
    p = dryden.low_altitude(dryden.INTENSITY["moderate"], 10 * 0.3048, 3.0)
    d = 0.177 + 0.000823 * 10
    assert p.length == pytest.approx((10 / d**1.2 * 0.3048, 10 / d**1.2 * 0.3048, 3.048), rel=1e-12)
    sigma_w = 0.1 * 30 * 0.514444
    assert p.sigma == pytest.approx((sigma_w / d**0.4, sigma_w / d**0.4, sigma_w), rel=1e-12)
    with pytest.raises(ConfigError, match="outside the low-altitude model"):
        dryden.low_altitude(15.0, 1.0, 3.0)


def test_dryden_sampled_filter_has_the_stationary_variance():
    """C P C^T of the exact discretisation is sigma^2 (P solves the continuous Lyapunov equation;
    the integral of Phi over omega is sigma^2 in closed form)."""
    p = dryden.low_altitude(15.4, 3.048, 3.0)
    d = dryden.DiscreteDryden.of(p, 0.001)
    np.testing.assert_allclose(d.variance(), np.square(p.sigma), rtol=1e-9)


def test_dryden_spectrum_matches_its_transfer_function():
    """Welch PSD of a seeded realisation against the closed forms.

    2^19 samples at 100 Hz, Hann segments of 2^13 with half overlap: 127 segments, so a PSD bin
    has a relative standard deviation of about 1/sqrt(127 x 0.95) = 9 %; averaged over the
    bins of a band (>= 7 bins, mostly hundreds) the ratio to the closed form is within 10 % (at
    least 3 standard deviations in the smallest band, far more elsewhere). Against the
    continuous MIL-F-8785C PSD only up to f_s / 20, where folding adds < 1 %; against the
    sampled process's exact PSD (the folded one) up to 40 Hz (Welch's Hann leakage at 8k-point
    segments is negligible for these smooth spectra)."""
    params = dryden.low_altitude(dryden.INTENSITY["moderate"], 3.048, 10.0)
    fs = 100.0
    d = dryden.DiscreteDryden.of(params, 1 / fs)
    y = d.generate(np.random.default_rng(2026), 2**19)
    f, s = scipy.signal.welch(y.T, fs=fs, nperseg=2**13)
    continuous, sampled = dryden.psd(params, f), d.psd(f)
    for lo, hi in ((0.02, 0.1), (0.1, 0.5), (0.5, 2.0), (2.0, 5.0)):
        band = (f >= lo) & (f < hi)
        ratio = (s[:, band] / continuous[:, band]).mean(axis=1)
        np.testing.assert_allclose(ratio, 1.0, atol=0.1, err_msg=f"{lo}-{hi} Hz vs the continuous PSD")
    for lo, hi in ((5.0, 20.0), (20.0, 40.0)):
        band = (f >= lo) & (f < hi)
        np.testing.assert_allclose((s[:, band] / sampled[:, band]).mean(axis=1), 1.0, atol=0.1)
    # A wrong filter fails: the u-axis spectrum is not the w-axis one.
    band = (f >= 0.1) & (f < 0.5)
    assert not np.allclose((s[0, band] / continuous[2, band]).mean(), 1.0, atol=0.3)


# --- flights ------------------------------------------------------------------------------------

GUSTY = Scenario(controller="mm-l1", faults=(NORTH_WIND, "gust:intensity=15.4@0.5"), duration=2.0,
                 climb=0.0, plant_params=(*AIR, ("motor_tau", 0.02)), seed=11, sensor_noise=1e-4)


def test_air_stays_on_the_compiled_path_and_both_loops_agree():
    ro = Rollout(GUSTY)
    path, what = ro.loop_path()
    assert path == "compiled" and "quadsim.plant.air:rotor_drag_kernel" in what and "quadsim.plant.air:wind_step" in what
    a, b = ro.run(), ro.run(compiled=False)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


def test_probe_is_the_first_sensing_component_and_the_loads_follow_the_motor():
    kinds = [(c.hook, type(c).__name__) for c in Rollout(GUSTY).components]
    sensing = [n for h, n in kinds if h == "sensing"]
    actuator = [n for h, n in kinds if h == "actuator"]
    assert sensing[0] == "AirProbe" and "SensorNoise" in sensing
    assert actuator == ["Motor", "AirLoads"]


def test_same_seed_same_bytes_and_the_gust_is_recorded():
    def fly(seed):
        ro = Rollout(dataclasses.replace(GUSTY, seed=seed))
        res = ro.run()
        return res, air.flight_wind(ro, res)

    (a, wa), (b, wb), (_, wc) = fly(11), fly(11), fly(12)
    assert a.x.tobytes() == b.x.tobytes() and a.u.tobytes() == b.u.tobytes() and wa.tobytes() == wb.tobytes()
    assert not np.array_equal(wa, wc)
    k = int(np.searchsorted(a.t, 0.5))
    np.testing.assert_array_equal(wa[:k], np.tile([-3.0, 0.0, 0.0], (k, 1)))  # steady before the gust
    assert np.all(np.std(wa[k:], axis=0) > 0)


def test_the_air_density_holds_through_wind_events():
    """A wind fault's own density (1.204 by default) is the vacuum plant's; with the air on the
    [plant] density holds for the whole flight."""
    seen = []
    ro = Rollout(Scenario(controller="lqr", faults=("wind:vx=1,vy=0,vz=0,ramp=0.2@0.3-0.8",), duration=1.0,
                          climb=0.0, plant_params=(("density", 0.5),)))
    ro.run(on_step=lambda k, t, *a: seen.append(ro.plant.model.opt.density))
    assert set(seen) == {0.5}


def test_hovering_l1_holds_position_in_a_north_wind_and_leans_into_it():
    """3 m/s wind from the north (NED vx = -3): drag pushes the vehicle south (-X). To hold
    position the thrust must tilt north. In NED/FRD the thrust is along -z_body; pitching by
    theta rotates it to a north component -T sin(theta) (R_ned[0, 2] = cos(phi) sin(theta) cos(psi)
    times -T), so a northward lean needs theta < 0 (nose down, forward). The balance is
    tan(theta) = -F_drag / (m g).

    L1 here realises the unmatched term with its DC gain (``unmatched = "dc"``): a horizontal
    force does not enter the input directions B, so with the term dropped (the default) L1 is
    the LQR baseline against it and keeps a steady offset (docs/air.md)."""
    sc = Scenario(controller="l1", faults=(NORTH_WIND,), duration=15.0, climb=0.0, unmatched="dc",
                  plant_params=AIR)
    res = Rollout(sc).run()
    assert not res.diverged
    final = float(res.position_error[res.t >= res.t[-1] - 2.0].mean())
    assert final < 0.05
    theta = res.x[-1, frames.THETA]
    assert theta < 0
    # The lean balances the drag the analytic terms predict at rest in this wind.
    v = load_vehicle()
    terms = air.AnalyticAir.of(v, air.AirSettings(*[val for _, val in AIR]))
    x = res.x[-1].copy()
    drag = air.air_wrench(x, res.u[-2], np.array([-3.0, 0.0, 0.0]), terms)
    r_ned = frames.euler_to_rotation_ned(*x[frames.EULER])
    assert math.tan(-theta) == pytest.approx(-(r_ned @ drag[0:3])[0] / v.params.weight, rel=0.02)


def test_the_papers_l1_keeps_the_closed_form_offset_downwind():
    """With the unmatched term dropped (the default), L1 cancels only the matched part of the
    drag: split the drag acceleration f (12, paper state) as f = B s_m + B_u s_u (B_u spans
    null(B^T)); the loop settles where A_m dx + B_u s_u = 0, so dx = -A_m^-1 B_u s_u. In a 3 m/s
    wind from the north that is about 0.24 m south (X < 0), leaning north (theta < 0): the
    issue's "holds position within 0.05 m" needs ``unmatched = "dc"`` (test above)."""
    sc = Scenario(controller="l1", faults=(NORTH_WIND,), duration=20.0, climb=0.0, plant_params=AIR)
    ro = Rollout(sc)
    res = ro.run()
    assert not res.diverged
    d, v = ro.controller.design, load_vehicle()
    x = res.x[-1]
    terms = air.AnalyticAir.of(v, air.AirSettings(*[val for _, val in AIR]))
    wrench = air.air_wrench(x, res.u[-2], np.array([-3.0, 0.0, 0.0]), terms)  # body FRD [N, N m]
    f = np.zeros(12)
    f[0:3] = wrench[0:3] / v.params.mass
    f[3:6] = np.linalg.solve(v.params.inertia, wrench[3:6])
    s = np.linalg.solve(np.hstack([d.b, d.b_u]), f)
    dx = -np.linalg.solve(d.a_m, d.b_u @ s[4:])
    offset = x[frames.POSITION] - res.ref[-1, 0:3]
    assert offset[0] < -0.2 and dx[frames.X] < -0.2  # pushed south
    assert offset[0] == pytest.approx(dx[frames.X], rel=0.02)
    assert x[frames.THETA] == pytest.approx(dx[frames.THETA], rel=0.02)
    assert abs(offset[1]) < 1e-6 and abs(offset[2]) < 1e-3


# --- compare and rerun ---------------------------------------------------------------------------


def test_compare_reports_each_effect_smaller_with_the_drag_terms(vehicle):
    from quadsim.analysis.compare import AirCase, compare

    out = compare(vehicle, duration=0.3, air=AirCase(air.AIR_DENSITY, air.XPRO_ROTOR_DRAG, (-3.0, 0.0, 0.0)))
    effects = out["air"]["effects"]
    assert set(effects) == {"body_drag", "rotor_drag", "wind"}
    assert out["air"]["fluid_model"] == "ellipsoid fit"
    for name, e in effects.items():
        modelled = e["drag_terms"]["max_velocity_difference"]
        unmodelled = e["drag_free"]["max_velocity_difference"]
        assert e["max_drag_force"] > 0
        assert modelled < 0.01 * unmodelled, name


def test_saved_recording_draws_the_wind_at_the_vehicle(tmp_path):
    from rerun.chunk import RrdReader

    from quadsim.viz.log import WIND_SCALE, save_rrd

    ro = Rollout(Scenario(controller="lqr", faults=(NORTH_WIND, "gust:intensity=7.7@0.2"), duration=0.5,
                          climb=0.0, plant_params=AIR))
    res = ro.run()
    wind = air.flight_wind(ro, res)

    def arrows(path):
        store = RrdReader(path).store()
        batches = [c.to_record_batch() for c in store.stream() if c.entity_path == "/world/wind"]
        cols = [b.column(name) for b in batches for name in b.schema.names
                if name.endswith("Arrows3D:vectors")]
        return np.concatenate([np.asarray(c.flatten().flatten().to_numpy(zero_copy_only=False)) for c in cols]
                              ).reshape(-1, 3) if cols else np.zeros((0, 3))

    save_rrd(res, ro.vehicle, tmp_path / "full.rrd", wind_ned=wind)
    np.testing.assert_allclose(arrows(tmp_path / "full.rrd"), WIND_SCALE * wind * np.diag(frames.T_FLIP))
    save_rrd(res, ro.vehicle, tmp_path / "recorded.rrd")  # none passed: the flight's own record, gusts included
    np.testing.assert_allclose(arrows(tmp_path / "recorded.rrd"), WIND_SCALE * wind * np.diag(frames.T_FLIP))
    assert np.std(wind[res.t > 0.25, 0]) > 0  # the gusts are in it, not only the steady -3 m/s
    calm = Rollout(Scenario(controller="lqr", duration=0.2, climb=0.0)).run()
    save_rrd(calm, ro.vehicle, tmp_path / "calm.rrd")
    assert len(arrows(tmp_path / "calm.rrd")) == 0


def test_after_the_fault_means_after_the_vehicle_fault_and_wind_only_flights_measure_from_the_wind():
    from quadsim.analysis.metrics import fault_onset, summarise

    both = Rollout(Scenario(controller="l1", faults=("wind:vx=-3,vy=0,vz=0@0.2", "loe:rotor=1,factor=0.5@0.6"),
                            duration=1.0, climb=0.0, plant_params=AIR)).run()
    assert fault_onset(both) == pytest.approx(0.6)
    assert summarise(both)["max_position_error_after_fault"] == float(both.position_error[both.t >= 0.6].max())
    wind = Rollout(Scenario(controller="l1", faults=("wind:vx=-3,vy=0,vz=0@0.2",), duration=1.0, climb=0.0,
                            plant_params=AIR)).run()
    assert fault_onset(wind) == pytest.approx(0.2)
    assert fault_onset(Rollout(Scenario(controller="l1", duration=0.1)).run()) is None
