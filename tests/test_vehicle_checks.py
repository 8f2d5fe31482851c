"""A user's own quadrotor MJCF: refused in one line when it cannot be flown, warned about when
it is odd, and honoured as written (issue 16).

Fixtures are project-written MJCF files in ``tests/fixtures`` (an X-configuration quadrotor at
100 Hz with one-way limits, and three models that must be refused), and variants of the X model
built here with MuJoCo's spec API, one edit each.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from quadsim.cli import app as cli
from quadsim.errors import ModelError
from quadsim.vehicle.model import CONDITION_WARNING, describe, load_vehicle, mixing_rank

FIXTURES = Path(__file__).resolve().parent / "fixtures"
X_QUAD = FIXTURES / "x_quad_100hz.xml"
K_TAU = 0.0201  # the X fixture's reaction-torque gear [N m per N]


def variant(tmp_path: Path, name: str, edit) -> Path:
    """The X fixture with one edit (a function of the MjSpec), saved as MJCF."""
    spec = mujoco.MjSpec.from_file(str(X_QUAD))
    edit(spec)
    path = tmp_path / f"{name}.xml"
    path.write_text(spec.to_xml())
    return path


def _gears(signs):
    def edit(spec):
        for i, s in enumerate(signs):
            spec.actuator(f"thrust{i + 1}").gear = [0, 0, 1, 0, 0, K_TAU * s]
    return edit


def _set(kind: str, name: str, **attrs):
    def edit(spec):
        obj = getattr(spec, kind)(name)
        for k, v in attrs.items():
            setattr(obj, k, v)
    return edit


def _limits(ctrlrange):
    def edit(spec):
        for i in range(1, 5):
            spec.actuator(f"thrust{i}").ctrlrange = ctrlrange
    return edit


def _extra_rotor(spec):
    body = spec.body("quad")
    body.add_site(name="thrust5", pos=[0.0, 0.0, 0.05])
    spec.add_actuator(name="thrust5", target="thrust5", trntype=mujoco.mjtTrn.mjTRN_SITE,
                      gear=[0, 0, 1, 0, 0, 0], ctrlrange=[0, 13], ctrllimited=True)


def _joint_actuator(spec):
    gimbal = spec.body("quad").add_body(name="gimbal", pos=[0, 0, -0.05])
    gimbal.add_geom(size=[0.01, 0, 0], mass=0.001, contype=0, conaffinity=0)
    gimbal.add_joint(name="pan", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    spec.add_actuator(name="pan_motor", target="pan", trntype=mujoco.mjtTrn.mjTRN_JOINT, ctrlrange=[-1, 1],
                      ctrllimited=True)


#: name -> (model builder, words the one-line refusal must contain)
REFUSED = {
    "rank-3 yaw sign": (lambda tmp: FIXTURES / "rank3_yaw_sign.xml",
                        ["mixing matrix has rank 3", "roll and yaw cannot be set independently",
                         "rotor 1 ('thrust1') at x +0.14, y +0.18 m and rotor 3 ('thrust3') at x -0.14, y -0.18 m "
                         "must spin the same way", "gear[5] as written, rotors 1-4: +,+,-,-",
                         "flip 'thrust1': gear[5] 0.0201 -> -0.0201; 'thrust4': gear[5] -0.0201 -> 0.0201 "
                         "(or instead flip 'thrust2', 'thrust3')"]),
    "zero gear": (lambda tmp: FIXTURES / "zero_gear.xml", ["rotor 3 ('thrust3') has a zero gear"]),
    "body wrench": (lambda tmp: FIXTURES / "body_wrench.xml",
                    ["body wrench, not four rotors", "actuator 'x_moment' is a pure moment", "site 'imu'"]),
    "same spin": (lambda tmp: variant(tmp, "same_spin", _gears([1, 1, 1, 1])),
                  ["yaw authority is zero: rotors 1-4 spin the same way",
                   "flip 'thrust1': gear[5] 0.0201 -> -0.0201; 'thrust3': gear[5] 0.0201 -> -0.0201 "
                   "(or instead flip 'thrust2', 'thrust4')"]),
    "no yaw gears": (lambda tmp: variant(tmp, "no_yaw", _gears([0, 0, 0, 0])),
                     ["yaw authority is zero: no rotor has a reaction torque"]),
    "five rotors": (lambda tmp: variant(tmp, "five", _extra_rotor), ["5 site actuators; a quadrotor needs 4"]),
    "joint actuator": (lambda tmp: variant(tmp, "joint", _joint_actuator),
                       ["actuator 'pan_motor' acts on a joint, not a rotor site"]),
    "rotor at the CoM": (lambda tmp: variant(tmp, "at_com", _set("site", "thrust2", pos=[0, 0, 0.05])),
                         ["rotor 2 ('thrust2') is at the centre of mass"]),
    "two rotors at one point": (lambda tmp: variant(tmp, "one_point", _set("site", "thrust2", pos=[0.14, 0.18, 0.05])),
                                ["rotors 1 and 2 are at one point"]),
    "two rotors on one site": (lambda tmp: variant(tmp, "one_site", _set("actuator", "thrust2", target="thrust1")),
                               ["rotors 1 and 2 act on one site 'thrust1'"]),
    "no thrust axis": (lambda tmp: variant(tmp, "no_axis", _set("actuator", "thrust4", gear=[0, 0, 0, 0, 0, K_TAU])),
                       ["rotor 4 ('thrust4') has no thrust axis"]),
    "thrust down": (lambda tmp: variant(tmp, "down", _set("actuator", "thrust1", gear=[0, 0, -1, 0, 0, K_TAU])),
                    ["rotor 1 ('thrust1') gives no upward thrust"]),
    "no hover": (lambda tmp: variant(tmp, "weak", _limits([0, 3.0])),  # 4 x 3 N < 1.3 kg x g
                 ["no hover within the command limits", "most thrust 12 N, weight 12.8 N"]),
    "mixed limits": (lambda tmp: variant(tmp, "mixed", _set("actuator", "thrust1", ctrlrange=[-13, 13])),
                     ["rotors 2, 3, 4 have one-way command limits and the others two-way"]),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_unflyable_model_refused_in_one_line(tmp_path, case):
    build, words = REFUSED[case]
    path = build(tmp_path)
    with pytest.raises(ModelError) as err:
        load_vehicle(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message
    for w in words:
        assert w in message, message


def test_non_finite_gear_refused(tmp_path):
    path = tmp_path / "inf_gear.xml"
    path.write_text(X_QUAD.read_text().replace('name="thrust1" class="rotor" site="thrust1" gear="0 0 1 0 0 0.0201"',
                                               'name="thrust1" class="rotor" site="thrust1" gear="0 0 inf 0 0 0.0201"'))
    with pytest.raises(ModelError, match=r"rotor 1 \('thrust1'\) has a non-finite gear \[0\.0, 0\.0, inf"):
        load_vehicle(path)


@pytest.mark.parametrize("fixture", ["rank3_yaw_sign", "zero_gear", "body_wrench"])
@pytest.mark.parametrize("command", ["run", "compare", "design-check", "vehicle"])
def test_refused_models_exit_2_with_one_line_from_every_command(fixture, command, capsys):
    path = str(FIXTURES / f"{fixture}.xml")
    args = [command, path] if command == "vehicle" else [command, "--model", path]
    status = cli.main(args)
    captured = capsys.readouterr()
    assert status == 2
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"quadsim {command}: error: model {path}: ")
    assert "Traceback" not in captured.err and "LinAlgError" not in captured.err


def test_rank_3_layout_is_rank_3_and_its_yaw_row_is_the_roll_row():
    """What the refusal says is true: with the yaw-sign error the yaw row of the mixing matrix is
    the roll row scaled (rotors 1, 2 on the left share a sign), so rank 3; the correct X has rank 4."""
    spec = mujoco.MjSpec.from_file(str(FIXTURES / "rank3_yaw_sign.xml"))
    model = spec.compile()
    gears = np.array([model.actuator(f"thrust{i}").gear for i in range(1, 5)])
    ys = np.array([model.site(f"thrust{i}").pos[1] for i in range(1, 5)])  # FLU y: left > 0
    np.testing.assert_allclose(gears[:, 5] / K_TAU, np.sign(ys))  # yaw gear sign = side
    mix = np.vstack([gears[:, 2], ys * gears[:, 2], gears[:, 5]])  # T, roll (about x, FLU), yaw
    assert np.linalg.matrix_rank(mix) == 2
    assert mixing_rank(load_vehicle(X_QUAD).params)[0] == 4


# ------------------------------------------------------------------------------- warnings


def _ill_conditioned(spec):
    _gears([1, 1.02, -1, -1])(spec)  # the yaw-sign error, 2 % off: rank 4, barely
    for i in range(1, 5):
        spec.actuator(f"thrust{i}").ctrlrange = [-13, 13]


#: name -> (model builder, rotor direction, words of the one warning expected besides density)
WARNED = {
    "ill-conditioned": (lambda tmp: variant(tmp, "ill", _ill_conditioned), None,
                        "mixing matrix is ill-conditioned: condition number"),
    "hover margin": (lambda tmp: variant(tmp, "heavy", _limits([0, 3.4])), None,  # hover 3.19 of 3.4
                     "hover margin 6.2 % of the command range (below 10 %)"),
    "CoM offset": (lambda tmp: variant(tmp, "com", _set("body", "quad", ipos=[0.01, 0.0, -0.02])), None,
                   "centre of mass is 10 mm from the rotors' centre"),
    "two-way on one-way motors": (lambda tmp: X_QUAD, "bidirectional",
                                  "rotor_direction bidirectional on a file with one-way limits: commands widened "
                                  "from [0, 13] to [-13, 13]"),
}
DENSITY = "air density 1.225 kg/m^3 and viscosity 1.8e-05 Pa s set in the file"


@pytest.mark.parametrize("case", list(WARNED))
def test_odd_but_flyable_model_warned(tmp_path, case):
    build, direction, words = WARNED[case]
    v = load_vehicle(build(tmp_path), direction)
    warnings = list(v.warnings)
    if case == "hover margin":  # hover at 94 % of the range is also a thrust-to-weight of 1.07
        (tw,) = [w for w in warnings if w.startswith("thrust-to-weight 1.07")]
        warnings.remove(tw)
    assert len(warnings) == 2, warnings  # this one and the file's air density
    assert any(DENSITY in w for w in warnings)
    (warning,) = [w for w in warnings if DENSITY not in w]
    assert words in warning and "\n" not in warning
    if case == "ill-conditioned":
        assert mixing_rank(v.params)[1] > CONDITION_WARNING


def test_the_x_pro_has_no_warning():
    assert load_vehicle().warnings == ()


def test_warnings_on_stderr_one_line_each_and_the_command_goes_on(tmp_path, capsys):
    path = WARNED["CoM offset"][0](tmp_path)
    assert cli.main(["vehicle", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    lines = captured.err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("quadsim vehicle: warning: ") for line in lines)
    assert [line.removeprefix("quadsim vehicle: warning: ") for line in lines] == report["warnings"]


# ------------------------------------------------------------------- honoured as written


def test_one_way_limits_stay_one_way_and_are_reported_as_one_way(capsys):
    v = load_vehicle(X_QUAD)
    assert v.rotor_direction == v.file_rotor_direction == "unidirectional"
    np.testing.assert_array_equal(v.model.actuator_ctrlrange[v.actuator_ids], np.tile([0.0, 13.0], (4, 1)))
    assert cli.main(["vehicle", str(X_QUAD), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["one_way"] is True and d["rotor_direction"] == "unidirectional"
    assert all(r["one_way"] and r["ctrl_range"] == [0.0, 13.0] for r in d["rotors"])
    # The file's physics options, as written.
    assert d["physics"] == {"timestep": 0.01, "integrator": "euler", "density": 1.225, "viscosity": 1.8e-5,
                            "wind": [0.0, 0.0, 0.0]}


def test_x_layout_read_from_the_file():
    """Rotor positions, spin directions and the X mixing matrix, in body FRD about the CoM: the
    fixture's rotors sit at (+-0.14, +-0.18, 0.05) FLU with the CoM 2 cm below the origin."""
    d = describe(load_vehicle(X_QUAD))
    assert d["mass"] == pytest.approx(1.3) and d["com"] == pytest.approx([0.0, 0.0, 0.02])
    frd = np.array([[0.14, -0.18, -0.05], [-0.14, -0.18, -0.05], [-0.14, 0.18, -0.05], [0.14, 0.18, -0.05]])
    np.testing.assert_allclose([r["position"] for r in d["rotors"]], frd, atol=1e-12)
    assert [r["spin"] for r in d["rotors"]] == ["cw", "ccw", "cw", "ccw"]  # gear +, -, +, - about +z up
    mix = np.array([[1, 1, 1, 1], -frd[:, 1], frd[:, 0], K_TAU * np.array([-1, 1, -1, 1])])
    np.testing.assert_allclose(d["mixing"], mix, atol=1e-12)
    assert d["mixing_rank"] == 4 and d["mixing_condition"] == pytest.approx(1.0)
    np.testing.assert_allclose(d["hover_command"], 1.3 * 9.81 / 4, rtol=1e-12)
    assert d["hover_margin"] == pytest.approx(1.3 * 9.81 / 4)  # to the lower limit 0
    # Authority at hover: with the weight W carried and no pitch or yaw moment, the most roll is
    # the left pair (1, 2) at W/2 each and the right pair at the lower limit 0: L = 0.18 W.
    roll = d["authority"]["roll"]
    assert roll[1] == pytest.approx(0.18 * 1.3 * 9.81) and roll[0] == pytest.approx(-roll[1])


# ----------------------------------------------- plausibility checks and refusals (issue 22)

CF2 = Path(__file__).resolve().parents[1] / "assets" / "crazyflie2" / "cf2.xml"
XPRO = Path(__file__).resolve().parents[1] / "assets" / "draganfly_xpro" / "xpro.xml"


def asset_variant(tmp_path: Path, asset: Path, name: str, edit) -> Path:
    """A built-in asset with one MjSpec edit, saved as MJCF."""
    spec = mujoco.MjSpec.from_file(str(asset))
    edit(spec)
    path = tmp_path / f"{name}.xml"
    path.write_text(spec.to_xml())
    return path


def _cf2_yaw_gear(scale):
    def edit(spec):
        for i in range(1, 5):
            gear = list(spec.actuator(f"rotor{i}").gear)
            spec.actuator(f"rotor{i}").gear = gear[:5] + [gear[5] * scale]
    return edit


def _cf2_thrust_to_weight(tw):
    def edit(spec):  # u_max = tw m g / (4 k_f)
        for i in range(1, 5):
            spec.actuator(f"rotor{i}").ctrlrange = [0, tw * 0.027 * 9.81 / (4 * 3.16e-4)]
    return edit


def _cf2_start(height):
    def edit(spec):  # the landing box's bottom is 18 mm below the body origin
        spec.key("hover").qpos = [0, 0, height + 0.018, 1, 0, 0, 0]
    return edit


def _cf2_overlap(spec):
    for i in range(1, 5):
        spec.geom(f"prop{i}").size = [0.045, 0.0005, 0]  # axes 56 mm apart: discs of 90 mm overlap


def _only(warnings, word):
    return [w for w in warnings if word in w]


def test_built_in_assets_raise_no_plausibility_warning(capsys):
    assert cli.main(["vehicle", "crazyflie2"]) == 0
    out = capsys.readouterr()
    assert out.err == ""
    assert "k_tau/k_f [m]: 0.02513 (usual 0.005-0.05 m; propeller Q/T" in out.out and " ok" in out.out
    assert "accel      at hover [rad/s^2]: roll 531.1, pitch 531.1, yaw 306.7" in out.out
    for path in (None, "crazyflie2"):
        v = load_vehicle(path)
        assert v.warnings == ()
        checks = {c["key"]: c for c in describe(v)["checks"]}
        assert all(c["status"] in ("ok", "accepted") for c in checks.values()), checks
        assert checks["rotor_overlap"]["value"] > 0  # radii from the prop/disc geoms
    # The X-pro's paper k_tau/k_f (0.47 m) is outside the usual range, and the file says why.
    k = {c["key"]: c for c in describe(load_vehicle())["checks"]}["k_tau_ratio"]
    assert k["status"] == "accepted" and k["value"] == pytest.approx(0.052 / 0.11)
    assert "Souanef et al. 2023" in k["note"]


@pytest.mark.parametrize("case", ["yaw gear 1000x too small", "thrust-to-weight 1.05", "start 13 mm",
                                  "discs overlap"])
def test_implausible_variants_of_the_crazyflie_are_warned_with_value_range_and_source(tmp_path, case):
    edit, words = {
        "yaw gear 1000x too small": (_cf2_yaw_gear(1e-3), ["k_tau/k_f = 2.51e-05 m on all four rotors",
                                                          "usual 0.005-0.05 m", "Foerster 2015", "too small"]),
        "thrust-to-weight 1.05": (_cf2_thrust_to_weight(1.05), ["thrust-to-weight 1.05", "usual 1.67-5",
                                                                "ArduPilot", "MOT_THST_HOVER"]),
        "start 13 mm": (_cf2_start(0.013), ["start height 13 mm", "'landing_box'", "usual >= 5 cm"]),
        "discs overlap": (_cf2_overlap, ["rotor discs overlap: rotor 1 ('rotor1') and rotor 2 ('rotor2')",
                                         "radii 0.045 m"]),
    }[case]
    asset = CF2.with_name("scene.xml") if case == "start 13 mm" else CF2  # the floor is the scene's
    v = load_vehicle(asset_variant(tmp_path, asset, case.replace(" ", "_"), edit))
    hits = [w for w in v.warnings if all(word in w for word in words)]
    assert len(hits) == 1 and "\n" not in hits[0], v.warnings
    if case == "yaw gear 1000x too small":  # the yaw authority check sees it too
        (yaw,) = _only(v.warnings, "yaw authority at hover")
        assert "below the usual >= 0.005" in yaw


def test_plausibility_warnings_are_printed_before_a_flight(tmp_path, capsys):
    path = asset_variant(tmp_path, CF2, "weak", _cf2_yaw_gear(1e-3))
    assert cli.main(["run", "--model", str(path), "--controller", "lqr", "--duration", "0.2", "--json"]) == 0
    err = capsys.readouterr().err
    assert "quadsim run: warning: k_tau/k_f = 2.51e-05 m" in err


def test_the_refusal_of_a_plus_layout_yaw_sign_error_names_front_and_back(tmp_path):
    """Rotors 1 (front) and 2 (right) share a gear sign, 3 and 4 the other: rank 3. The plus
    layout needs front and back (1, 3) on one sign: the refusal says so and which gears to flip."""
    def edit(spec):
        for i, s in enumerate([1, 1, -1, -1]):
            spec.actuator(f"rotor{i + 1}").gear = [0, 0, 0.11, 0, 0, 0.052 * s]
    path = asset_variant(tmp_path, XPRO, "plus_bug", edit)
    with pytest.raises(ModelError) as err:
        load_vehicle(path)
    msg = str(err.value)
    assert "mixing matrix has rank 3" in msg and "\n" not in msg
    assert "rotor 1 ('rotor1') at x +0.5, y +0 m and rotor 3 ('rotor3') at x -0.5, y +0 m must spin the same way" in msg
    assert "flip 'rotor1': gear[5] 0.052 -> -0.052; 'rotor4': gear[5] -0.052 -> 0.052" in msg
    # The fix it names flies: flip those two gears.
    spec = mujoco.MjSpec.from_file(str(path))
    for name in ("rotor1", "rotor4"):
        gear = list(spec.actuator(name).gear)
        spec.actuator(name).gear = gear[:5] + [-gear[5]]
    fixed = tmp_path / "fixed.xml"
    fixed.write_text(spec.to_xml())
    assert mixing_rank(load_vehicle(fixed).params)[0] == 4


def _unnamed(spec):
    for a in spec.actuators:
        a.name = ""


def test_unnamed_actuators_are_read_by_index_and_named_by_it(tmp_path):
    v = load_vehicle(asset_variant(tmp_path, CF2, "unnamed", _unnamed), "unidirectional")
    named = load_vehicle(asset_variant(tmp_path, CF2, "named", lambda spec: None), "unidirectional")
    np.testing.assert_array_equal(v.params.mixing, named.params.mixing)
    np.testing.assert_array_equal(v.model.actuator_ctrlrange, named.model.actuator_ctrlrange)
    assert v.warnings == ()

    def unnamed_bug(spec):
        _cf2_yaw_gear(1e-3)(spec)
        _unnamed(spec)
    warned = load_vehicle(asset_variant(tmp_path, CF2, "unnamed_bug", unnamed_bug))
    (k,) = _only(warned.warnings, "k_tau/k_f =")
    assert "all four rotors" in k

    def unnamed_rank3(spec):
        _unnamed(spec)
        for i, s in enumerate([1, -1, -1, 1]):  # cf2: 1 FR, 2 RR, 3 RL, 4 FL; right pair one sign
            spec.actuators[i].gear = [0, 0, 3.16e-4, 0, 0, 7.94e-6 * s]
    with pytest.raises(ModelError) as err:
        load_vehicle(asset_variant(tmp_path, CF2, "unnamed_rank3", unnamed_rank3))
    assert "rotor 1 (actuator #0) at x +0.0281, y -0.0281 m and rotor 3 (actuator #2)" in str(err.value)


def test_a_com_fault_flies_on_a_body_mujoco_would_compile_simple(tmp_path, capsys):
    """Without simple="false" MuJoCo compiles the Crazyflie's body "simple" (CoM at the origin,
    diagonal inertia) and mj_setConst after a com fault dies ("sameframe no longer holds");
    loading turns the flag off through the spec."""
    def simple(spec):
        spec.body("cf2").simple = 1
    path = asset_variant(tmp_path, CF2, "simple", simple)
    assert mujoco.MjModel.from_xml_path(str(path)).body_simple[1] == 1
    v = load_vehicle(path)
    assert v.model.body_simple[v.body_id] == 0
    assert cli.main(["run", "--model", str(path), "--controller", "lqr", "--fault", "com:dx=0.01@0.5",
                     "--duration", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["diverged"] is False and report["faults"] == ["com:dx=0.01@0.5"]


def test_an_accepted_check_needs_a_known_key_and_is_not_warned(tmp_path):
    def accept(spec):
        _cf2_yaw_gear(1e-3)(spec)
        spec.add_text(name="accept_k_tau_ratio", data="a test vehicle with a tiny yaw gear")
        spec.add_text(name="accept_k_tau", data="misspelt")
    v = load_vehicle(asset_variant(tmp_path, CF2, "accepted", accept))
    assert not _only(v.warnings, "k_tau/k_f =")
    (typo,) = _only(v.warnings, "'accept_k_tau' accepts no plausibility check")
    assert "accept_k_tau_ratio" in typo
    k = {c["key"]: c for c in describe(v)["checks"]}["k_tau_ratio"]
    assert k["status"] == "accepted" and "a test vehicle with a tiny yaw gear" in k["note"]
    assert _only(v.warnings, "yaw authority at hover")  # the other check still warns


def test_every_fault_kind_flies_on_a_body_mujoco_would_compile_simple(tmp_path):
    from quadsim.faults import fault_class, kinds
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    def simple(spec):
        spec.body("cf2").simple = 1
    path = str(asset_variant(tmp_path, CF2, "simple_all", simple))
    specs = {"loe": "loe:rotor=1,factor=0.5@0.1", "invert": "invert:rotor=1,factor=0.5@0.1",
             "invert-torque": "invert-torque:rotor=1@0.1", "kf": "kf:rotor=1,factor=0.8@0.1",
             "stuck": "stuck:rotor=3@0.1", "com": "com:dx=0.01,dy=0.005@0.1", "mass": "mass:factor=1.2@0.1",
             "wind": "wind:vx=1@0.1", "gust": "gust:intensity=1@0.1"}
    built_in = {k for k in kinds() if fault_class(k).__module__.startswith("quadsim.faults.")}
    assert set(specs) == built_in  # every built-in kind (plugins loaded by other tests aside)
    for kind, fault in specs.items():
        result = Rollout(Scenario(controller="lqr", faults=(fault,), duration=0.3, model=path)).run()
        assert np.all(np.isfinite(result.x)), kind


def test_an_unnamed_body_moment_is_an_actuator_by_index_not_a_rotor(tmp_path):
    spec = mujoco.MjSpec.from_file(str(FIXTURES / "body_wrench.xml"))
    for a in spec.actuators:
        a.name = ""
    path = tmp_path / "unnamed_wrench.xml"
    path.write_text(spec.to_xml())
    with pytest.raises(ModelError, match=r"body wrench, not four rotors: actuator #1 is a pure moment on site 'imu'"):
        load_vehicle(path)
