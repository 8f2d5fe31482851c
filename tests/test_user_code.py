"""A user's own code that raises or returns the wrong thing stops the flight with one line naming
the plugin (registered name and file), the method, the flight time and what was expected, then
the frames of the user's own file only (quadsim.loop.usercode); the RL environment refuses a
bad action before the physics moves.

The hostile plugins are written to a temporary folder, as a user's file would be, and flown
through the CLI in-process (``quadsim.cli.app.main``); one subprocess checks stderr's exact shape.
"""

from __future__ import annotations

import re
import sqlite3
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from quadsim.cli.app import main

#: Every way a plugin here goes wrong does so at t >= FAIL_AT [s] (0.5 s: step 500 at 1 kHz), so
#: the line's time is the flight's, not the start's.
HOSTILE = textwrap.dedent('''
    """Hostile plugin: controllers and fault kinds that raise or return the wrong thing."""
    import numpy as np

    from quadsim import controllers, faults
    from quadsim.faults.base import Key

    FAIL_AT = 0.5


    def broken_helper(t):
        return 1.0 / (float(t) - float(t))  # ZeroDivisionError, one frame deeper in the user's file


    class Hostile(controllers.Controller):
        mode = ""

        def reset(self, x0):
            if self.mode == "reset-raises":
                raise RuntimeError("reset went wrong")

        def compute(self, t, x, r):
            u = self.design.u_eq.copy()
            if t < FAIL_AT:
                return u
            if self.mode == "three":
                return u[:3]
            if self.mode == "strings":
                return ("1", "2", "3", "4")
            if self.mode == "none":
                return None
            if self.mode == "nan":
                return np.full(4, np.nan)
            if self.mode == "object":
                return object()
            if self.mode == "raises":
                return u * broken_helper(t)
            return u

        def signals(self):
            t_ok = not getattr(self, "_late", False)
            if self.mode == "signals-text" and not t_ok:
                return {"gain": "high"}
            if self.mode == "signals-list":
                return [1.0, 2.0]
            if self.mode == "signals-raises" and not t_ok:
                raise KeyError("gain")
            if self.mode == "signals-size":
                return {"gain": np.zeros(3 if t_ok else 2)}
            return {"gain": np.zeros(3)}


    def _late_compute(cls):
        """compute() that marks the controller late from FAIL_AT on (its signals then go wrong)."""
        inner = cls.compute

        def compute(self, t, x, r):
            self._late = t >= FAIL_AT
            return inner(self, t, x, r)

        cls.compute = compute
        return cls


    MODES = ("three", "strings", "none", "nan", "object", "raises", "reset-raises",
             "signals-text", "signals-list", "signals-raises", "signals-size")
    for _mode in MODES:
        _cls = _late_compute(type("Hostile_" + _mode.replace("-", "_"), (Hostile,), {"mode": _mode}))
        controllers.register("hostile-" + _mode)(_cls)


    class HostileFault(faults.Fault):
        keys = {"dx": Key(lambda d: abs(d) <= 10, "a number within +-10")}
        mode = ""

        def edit(self, edit, level):
            if self.mode == "edit-raises":
                broken_helper(level)
            if self.mode == "edit-shape":
                edit.gear = np.ones(3)

        def sense(self, k, t, x):
            if t >= FAIL_AT and self.mode == "sense-raises":
                raise ValueError("sensor on fire")
            if t >= FAIL_AT and self.mode == "sense-shape":
                return x[:3]
            if t >= FAIL_AT and self.mode == "sense-strings":
                return ["x"] * 12
            return x

        def filter(self, k, t, u):
            if t >= FAIL_AT and self.mode == "filter-raises":
                u[7] = 0.0  # IndexError
            if t >= FAIL_AT and self.mode == "filter-shape":
                return u[:2]


    for _mode, _hook in (("edit-raises", "model"), ("edit-shape", "model"), ("sense-raises", "sensing"),
                         ("sense-shape", "sensing"), ("sense-strings", "sensing"),
                         ("filter-raises", "command"), ("filter-shape", "command")):
        faults.register(type("Fault_" + _mode.replace("-", "_"), (HostileFault,),
                             {"kind": "hostile-" + _mode, "hook": _hook, "mode": _mode,
                              "example": f"hostile-{_mode}:dx=1@0.5"}))
''')


@pytest.fixture(scope="session")
def hostile(tmp_path_factory):
    """The hostile plugin file, in a folder of the user's (written once: its names register once)."""
    path = tmp_path_factory.mktemp("user") / "hostile.py"
    path.write_text(HOSTILE)
    return path


FILE_LINE = re.compile(r'^  File "(?P<file>[^"]+)", line \d+, in \S+$')


def _frames(lines: list[str]) -> list[str]:
    """The files the traceback frame lines name."""
    return [m["file"] for m in map(FILE_LINE.match, lines) if m]


def _fails(capsys, hostile, *argv) -> tuple[str, list[str]]:
    """Run ``quadsim run`` with the hostile plugin; exit 2; (the error line, the lines after it)."""
    capsys.readouterr()
    assert main(["run", "--plugin", str(hostile), "--duration", "1", *argv]) == 2
    err = capsys.readouterr().err
    first, *rest = err.splitlines()
    return first, rest


# (argv, the line after "quadsim run: error: plugin ... (FILE): ", whether user frames follow)
CONTROLLER_CASES = {
    "three values": ("three", "compute() at t = 0.5 s returned an array of shape (3,) and dtype float64", False),
    "a tuple of strings": ("strings", "compute() at t = 0.5 s returned a tuple ('1', '2', '3', '4')", False),
    "None": ("none", "compute() at t = 0.5 s returned None", False),
    "NaN": ("nan", "compute() at t = 0.5 s returned non-finite values in an array of shape (4,)", False),
    "an object": ("object", "compute() at t = 0.5 s returned an object <object object", False),
    "raises": ("raises", "compute() at t = 0.5 s raised ZeroDivisionError: float division by zero", True),
    "reset raises": ("reset-raises", "reset() at t = 0 s raised RuntimeError: reset went wrong", True),
    "signals as text": ("signals-text", "signals() at t = 0.5 s returned, among its signals, a dict {'gain': 'high'}",
                        False),
    "signals as a list": ("signals-list", "signals() at t = 0 s returned a list [1.0, 2.0]", False),
    "signals raise": ("signals-raises", "signals() at t = 0.5 s raised KeyError: 'gain'", True),
    "signals change size": ("signals-size", "signals() at t = 0.5 s returned for 'gain' an array of shape (2,)",
                            False),
}


@pytest.mark.parametrize("case", list(CONTROLLER_CASES))
def test_a_plugin_controller_that_fails_is_one_line_naming_it_then_its_own_frames(case, hostile, capsys):
    mode, said, has_frames = CONTROLLER_CASES[case]
    first, rest = _fails(capsys, hostile, "--controller", f"hostile-{mode}")
    head = f"quadsim run: error: plugin controller 'hostile-{mode}' ({hostile}): "
    assert first.startswith(head + said), first
    if mode not in ("raises", "reset-raises", "signals-raises"):
        assert "expected" in first  # what the loop needed
    if "compute() at t = 0.5 s returned" in said:
        assert "expected the rotor commands u: 4 finite numbers [V^2], shape (4,)" in first
    # Then the user's frames, and only theirs: no quadsim, numpy or traceback header.
    files = _frames(rest)
    assert set(files) == ({str(hostile)} if has_frames else set()), rest
    assert all(FILE_LINE.match(line) or line.startswith("    ") for line in rest), rest
    if mode == "raises":  # all of the user's frames (the wrapper, compute, the helper), the helper's last
        assert len(files) == 3 and "in broken_helper" in [r for r in rest if FILE_LINE.match(r)][-1]


FAULT_CASES = {
    # a model fault's edit runs before the flight (the edit budget checks every moment), then
    # at its events, on the compiled path
    "edit raises": ("edit-raises", "lqr", "edit() at t = 0.5 s raised ZeroDivisionError", True),
    "edit leaves a gear of the wrong shape": (
        "edit-shape", "lqr", "edit() at t = 0.5 s left ModelEdit.gear as an array of shape (3,) and dtype "
        "float64 ([1, 1, 1]); expected ModelEdit.gear of real numbers, shape (4, 6)", False),
    "sense raises": ("sense-raises", "l1", "sense() at t = 0.5 s raised ValueError: sensor on fire", True),
    "sense returns 3 values": ("sense-shape", "l1", "sense() at t = 0.5 s returned an array of shape (3,)", False),
    "sense returns strings": ("sense-strings", "l1", "sense() at t = 0.5 s returned a list ['x'", False),
    "filter raises": ("filter-raises", "mrac", "filter() at t = 0.5 s raised IndexError", True),
    "filter returns a new command": ("filter-shape", "mrac", "filter() at t = 0.5 s returned an array of shape (2,)",
                                     False),
}


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_a_plugin_fault_that_fails_is_one_line_naming_it_then_its_own_frames(case, hostile, capsys):
    mode, controller, said, has_frames = FAULT_CASES[case]
    first, rest = _fails(capsys, hostile, "--controller", controller, "--fault", f"hostile-{mode}:dx=1@0.5")
    assert first.startswith(f"quadsim run: error: plugin fault 'hostile-{mode}' ({hostile}): {said}"), first
    files = _frames(rest)
    assert set(files) == ({str(hostile)} if has_frames else set()), rest
    assert all(FILE_LINE.match(line) or line.startswith("    ") for line in rest), rest


def test_a_well_behaved_plugin_and_the_built_ins_fly_as_before(hostile, capsys):
    """The checks refuse only what is wrong: the hostile file's controllers fly fine before they
    fail, and a built-in flight next to a plugin fault that behaves is a result."""
    import json

    for argv in (["--controller", "hostile-three", "--duration", "0.4"],
                 ["--controller", "lqr", "--fault", "hostile-sense-shape:dx=1@0.5", "--duration", "0.4"]):
        capsys.readouterr()
        assert main(["run", "--plugin", str(hostile), "--json", *argv]) == 0, capsys.readouterr().err
        out = json.loads(capsys.readouterr().out)
        assert out["diverged"] is False


def test_a_plugin_that_fails_in_a_campaign_is_an_error_row_whose_message_is_the_line(hostile, tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'plugins = ["{hostile}"]\nduration = 1.0\ncontrollers = ["lqr", "hostile-raises"]\n'
                    'faults = ["none"]\n')
    db = tmp_path / "r.sqlite"
    assert main(["campaign", str(spec), "--out", str(db), "--workers", "1"]) == 0, capsys.readouterr().err
    with sqlite3.connect(db) as con:
        rows = dict(con.execute("select controller, status || '|' || coalesce(error, '') from rollouts").fetchall())
    assert rows["lqr"] == "ok|"
    assert rows["hostile-raises"] == (f"error|plugin controller 'hostile-raises' ({hostile}): compute() at t = 0.5 s "
                                      "raised ZeroDivisionError: float division by zero")


def test_stderr_is_the_line_then_only_the_plugin_files_frames(hostile, tmp_path):
    """As a user sees it: exit 2, one line, then the frames of their file and nothing else."""
    proc = subprocess.run([sys.executable, "-m", "quadsim", "run", "--plugin", str(hostile), "--controller",
                           "hostile-raises", "--duration", "1"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[0] == (f"quadsim run: error: plugin controller 'hostile-raises' ({hostile}): compute() at "
                        "t = 0.5 s raised ZeroDivisionError: float division by zero")
    frames = [m for m in map(FILE_LINE.match, lines[1:]) if m]
    assert [m["file"] for m in frames] == [str(hostile)] * 3
    # Each frame: its File line, its source line, perhaps carets under the failing expression.
    assert lines[1] == frames[0].string and "return inner(self, t, x, r)" in lines[2]
    assert frames[-1].string.endswith("in broken_helper") and "1.0 / (float(t) - float(t))" in proc.stderr
    assert all(FILE_LINE.match(line) or line.startswith("    ") for line in lines[1:]), proc.stderr
    assert "Traceback" not in proc.stderr and "quadsim/" not in proc.stderr and "numpy" not in proc.stderr


def test_the_library_raises_user_code_error_with_the_frames(hostile):
    from quadsim.loop.rollout import Rollout
    from quadsim.loop.usercode import UserCodeError
    from quadsim.plugins import load_plugin_file
    from quadsim.scenario import Scenario

    load_plugin_file(hostile)
    for compiled in (None, False):  # a model fault's events run on both paths
        ro = Rollout(Scenario(controller="lqr", duration=1.0))
        assert ro.run(compiled=compiled).t[-1] == pytest.approx(1.0)
    with pytest.raises(UserCodeError) as info:
        Rollout(Scenario(controller="hostile-raises", duration=1.0)).run()
    assert "compute() at t = 0.5 s" in info.value.line and info.value.frames.count('  File "') == 3
    import pickle

    again = pickle.loads(pickle.dumps(info.value))  # as a pool's worker hands it back
    assert (again.line, again.frames) == (info.value.line, info.value.frames)


def test_a_users_component_that_fails_is_one_line_naming_its_class_and_hook():
    from quadsim.loop.hooks import Component
    from quadsim.loop.rollout import Rollout
    from quadsim.loop.usercode import UserCodeError
    from quadsim.scenario import Scenario

    class Recorder(Component):
        hook = "recorder"

        def record(self, k, t, x, r, u, controller):
            if t >= 0.5:
                raise LookupError("no such channel")

    class Actuator(Component):
        hook = "actuator"

        def actuate(self, k, t, ctrl, qvel, qfrc):
            return ctrl[:2] if t >= 0.5 else None

    class Eventful(Component):
        hook = "environment"

        def next_change(self):
            return 0.5

        def update(self, t):
            raise RuntimeError("the weather broke")

    for component, said in ((Recorder(), "component Recorder at the recorder hook (" + __file__ + "): record() at "
                                         "t = 0.5 s raised LookupError: no such channel"),
                            (Actuator(), "component Actuator at the actuator hook (" + __file__ + "): actuate() at "
                                         "t = 0.5 s returned an array of shape (2,)"),
                            (Eventful(), "component Eventful at the environment hook (" + __file__ + "): "
                                         "next_change/update() at t = 0.5 s raised RuntimeError: the weather broke")):
        ro = Rollout(Scenario(controller="lqr", duration=1.0), components=[component])
        with pytest.raises(UserCodeError) as info:
            ro.run()
        assert info.value.line.startswith("plugin " + said), info.value.line
        files = _frames(info.value.frames.splitlines())
        assert set(files) <= {__file__} and (bool(files) == ("raised" in said)), info.value.frames


# --------------------------------------------------------------------------------- RL actions

@pytest.fixture(scope="module")
def env():
    from quadsim.rl.env import make_env

    e = make_env(random=0, time_limit=1.0)
    e.reset()
    return e


BAD_ACTIONS = {
    "three values": np.zeros(3),
    "a matrix": np.zeros((2, 2)),
    "a scalar": 1.0,
    "strings": ["1", "2", "3", "4"],
    "None": None,
    "an object": object(),
    "None among numbers": [1.0, None, 1.0, 1.0],
    "NaN": np.array([np.nan, 1.0, 1.0, 1.0]),
    "inf": np.array([1.0, np.inf, 1.0, 1.0]),
    "booleans": np.array([True, False, True, False]),
    "complex": np.ones(4, dtype=complex),
    "an integer beyond a float": [10**400, 0, 0, 0],
}


@pytest.mark.parametrize("case", list(BAD_ACTIONS))
def test_a_bad_rl_action_is_a_value_error_before_the_physics_moves(case, env):
    physics = env.physics
    qpos, qvel, time = physics.data.qpos.copy(), physics.data.qvel.copy(), physics.data.time
    with pytest.raises(ValueError) as info:
        env.step(BAD_ACTIONS[case])
    message = str(info.value)
    assert "rotor commands" in message and "shape (4,)" in message and "[V^2]" in message, message
    assert re.search(r"ctrlrange \[-?[\d.]+, [\d.]+\]", message), message
    assert physics.data.time == time
    np.testing.assert_array_equal(physics.data.qpos, qpos)
    np.testing.assert_array_equal(physics.data.qvel, qvel)
    # The environment still steps with a good action afterwards.
    step = env.step(np.asarray(physics.rotor_commands()))
    assert physics.data.time > time and np.isfinite(step.reward)


def test_good_rl_actions_of_any_real_kind_are_taken(env):
    env.reset()
    hover = env.physics.rotor_commands()
    for action in (list(hover), tuple(hover), hover.astype(np.float32), np.rint(hover).astype(int)):
        assert env.step(action).reward <= 0.0
