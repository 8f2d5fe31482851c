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
                        ["mixing matrix has rank 3", "roll and yaw cannot be set independently"]),
    "zero gear": (lambda tmp: FIXTURES / "zero_gear.xml", ["rotor 3 ('thrust3') has a zero gear"]),
    "body wrench": (lambda tmp: FIXTURES / "body_wrench.xml",
                    ["body wrench, not four rotors", "rotor 2 ('x_moment')", "site 'imu'"]),
    "same spin": (lambda tmp: variant(tmp, "same_spin", _gears([1, 1, 1, 1])),
                  ["yaw authority is zero: rotors 1-4 spin the same way"]),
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
    assert len(v.warnings) == 2, v.warnings  # this one and the file's air density
    assert any(DENSITY in w for w in v.warnings)
    (warning,) = [w for w in v.warnings if DENSITY not in w]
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
