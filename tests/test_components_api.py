"""Components and fault kinds of a user's own, at every hook, from files outside the repository:
the registration path (``quadsim.components.register``, ``quadsim.faults.register``), settings
keys a component owns, kernel signatures checked before flight, and the docs' signatures."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from quadsim.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
HOOK_PLUGINS = Path(__file__).parent / "plugins"


@pytest.fixture(scope="module")
def elsewhere(tmp_path_factory):
    """The example plugins copied outside the repository, loaded once (a second load of a
    kind or a key would be refused as taken)."""
    from quadsim.plugins import load_plugin_file

    d = tmp_path_factory.mktemp("user_plugins")
    out = {}
    for name in ("baro_bias", "minimal_fault", "actuator_lag"):
        dst = d / f"{name}.py"
        shutil.copy(HOOK_PLUGINS / f"{name}.py", dst)
        load_plugin_file(dst)
        out[name] = dst
    return out


def _json(capsys, *argv):
    status = main(list(argv))
    captured = capsys.readouterr()
    assert status == 0, captured.err
    return json.loads(captured.out)


def test_a_component_with_its_own_sensors_key_and_a_sensing_kernel_flies(elsewhere, tmp_path, capsys):
    """[sensors] baro_bias = 0.2: the measured altitude reads 0.2 m high, the controller holds the
    measured altitude, so the vehicle settles 0.2 m low (NED z 0.2 m larger), on the compiled loop."""
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import load_scenario

    scenario = tmp_path / "biased.toml"
    scenario.write_text(f'plugins = ["{elsewhere["baro_bias"]}"]\ncontroller = "lqr"\nduration = 12.0\n'
                        "[sensors]\nbaro_bias = 0.2\n")
    out = _json(capsys, "run", str(scenario), "--json")
    assert out["diverged"] is False
    assert out["final_position_error"] == pytest.approx(0.2, abs=2e-3)
    rollout = Rollout(load_scenario(scenario))
    path, what = rollout.loop_path()
    assert path == "compiled" and "biased" in what
    res = rollout.run()
    assert res.x[-1, 8] - res.ref[-1, 2] == pytest.approx(0.2, abs=2e-3)  # NED z: 0.2 m below the reference


def test_a_key_nobody_claims_is_refused_by_name(elsewhere):
    from quadsim.errors import ConfigError
    from quadsim.scenario import Scenario

    with pytest.raises(ConfigError, match="unknown sensor setting 'baro_bais'.*baro_bias"):
        Scenario(sensor_params={"baro_bais": 0.2})
    with pytest.raises(ConfigError, match="baro_bias must be a number within"):
        Scenario(sensor_params={"baro_bias": 1e9})  # the component's own check, before any flight


def test_a_minimal_fault_kind_without_an_example_flies_and_halves_its_rotor(elsewhere):
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    res = Rollout(Scenario(controller="lqr", faults=("half:rotor=1@0.5",), duration=1.0)).run()
    k_f = 1.0  # the ideal plant: thrust = gear_z * ctrl, so thrust / ctrl is the gear
    ratio = res.thrust[:, 0] / res.u[:, 0]
    before, after = ratio[(res.t > 0.1) & (res.t < 0.49)], ratio[(res.t > 0.51) & (res.t < 0.99)]
    assert np.allclose(after, 0.5 * before[0] * k_f, rtol=1e-12) and np.allclose(before, before[0], rtol=1e-12)


def test_an_actuator_hook_fault_lags_its_rotor_by_the_closed_form(elsewhere):
    """slow:rotor=1,tau=0.05: from the onset, rotor 1's control is s_k = s_{k-1} + a (u_k - s_{k-1})
    with a = 1 - exp(-dt/tau); the thrust MuJoCo applies is the gear times s_k."""
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    ro = Rollout(Scenario(controller="lqr", faults=("slow:rotor=1,tau=0.05@0.5",), duration=1.5, climb_start=0.3,
                          climb_time=1.0))  # the climb moves the commands while the rotor lags
    path, why = ro.loop_path()
    assert path == "generic" and "SlowRotor" in why
    res = ro.run()
    gear = ro.vehicle.params.thrust_coefficients[0]
    a = 1.0 - np.exp(-ro.dt / 0.05)
    k0 = int(round(0.5 / ro.dt))
    s = res.u[k0 - 1, 0]
    for k in range(k0, k0 + 400):
        s = s + a * (res.u[k, 0] - s)
        assert res.thrust[k, 0] == pytest.approx(gear * s, rel=1e-9)
    assert not np.allclose(res.thrust[k0:k0 + 400, 0], gear * res.u[k0:k0 + 400, 0])  # it does lag


def test_a_kernel_of_the_wrong_arity_is_one_line_before_flight(tmp_path, capsys):
    plugin = tmp_path / "bad_kernel.py"
    plugin.write_text(
        "import numpy as np\nfrom numba import njit\nfrom quadsim import components\n\n"
        "@njit\ndef shift(k, x, p):\n    return x + p[0]\n\n"
        "class Shift(components.Component):\n    hook = 'sensing'\n"
        "    def kernel(self):\n        return components.Kernel(__name__ + ':shift', np.zeros(1))\n\n"
        "@components.register(plant=['shift_by'])\ndef build(ctx):\n"
        "    return [Shift()] if ctx.setting('shift_by') else []\n")
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'plugins = ["{plugin}"]\nduration = 0.2\n[plant]\nshift_by = 1.0\n')
    assert main(["run", str(scenario), "--json", "--export", str(tmp_path / "f.csv")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "takes (k, x, p)" in lines[0] and "(k, x, sd, p) -> x_measured" in lines[0]
    assert captured.out == "" and not (tmp_path / "f.csv").exists()


def test_registration_and_the_schedule_accept_the_same_hooks():
    from quadsim import faults
    from quadsim.faults.base import FAULT_HOOKS
    from quadsim.loop.hooks import HOOKS

    assert FAULT_HOOKS == HOOKS[:-1]  # every hook but the recorder
    with pytest.raises(ValueError, match="hook 'recorder' is not one of"):
        @faults.register
        class Recorder(faults.Fault):
            kind = "recorder-fault"
            hook = "recorder"
    with pytest.raises(ValueError, match="example 'other:x=1@1' is not a spec of the kind"):
        @faults.register
        class Mislabelled(faults.Fault):
            kind = "mislabelled"
            example = "other:x=1@1"


def test_every_built_in_fault_kind_still_shows_an_example():
    from quadsim.faults import fault_class, kinds

    for kind in ("loe", "invert", "invert-torque", "kf", "com", "mass", "stuck", "wind", "gust"):
        assert kind in kinds() and fault_class(kind).example.startswith(kind)


def test_components_register_refuses_a_taken_or_malformed_key(elsewhere):
    from quadsim import components

    with pytest.raises(ValueError, match="'baro_bias' is already claimed"):
        components.register(sensors=["baro_bias"])
    with pytest.raises(ValueError, match="must be a name"):
        components.register(plant=["not a key"])


def test_the_docs_state_each_hooks_kernel_signature_as_the_code_checks_it():
    from quadsim.loop.hooks import KERNEL_PARAMETERS, KERNEL_SIGNATURES

    text = (ROOT / "docs" / "plugins.md").read_text()
    for hook, signature in KERNEL_SIGNATURES.items():
        assert f"`{signature}`" in text, hook
        assert signature.startswith("(" + ", ".join(KERNEL_PARAMETERS[hook]) + ")")
    # No other kernel signature is stated there (the old, wrong "(k, x, p)" among them).
    stated = set(re.findall(r"`(\(k, [^)]*\))", text))
    assert stated <= {"(" + ", ".join(p) + ")" for p in KERNEL_PARAMETERS.values()}, stated
