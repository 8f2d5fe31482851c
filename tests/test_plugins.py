"""Users' own code: plugin files and installed packages, at every hook, through every command.

The example plugins in tests/plugins/ (one per hook) and examples/plugins/my_plugin.py (the
README's) are loaded as a user would load them, from a copy outside the repository.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadsim.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
HOOK_PLUGINS = Path(__file__).parent / "plugins"


@pytest.fixture(scope="session")
def my_plugin(tmp_path_factory):
    """The README's example plugin, copied outside the repository (once: a second copy is a
    second file, and registering its names again is refused)."""
    dst = tmp_path_factory.mktemp("user") / "elsewhere" / "my_plugin.py"
    dst.parent.mkdir()
    shutil.copy(ROOT / "examples" / "plugins" / "my_plugin.py", dst)
    return dst


def _run_json(capsys, *argv):
    assert main(list(argv)) == 0, capsys.readouterr().err
    return json.loads(capsys.readouterr().out)


def test_a_users_controller_and_fault_fly_from_their_own_file(my_plugin, capsys):
    out = _run_json(capsys, "run", "--plugin", str(my_plugin), "--controller", "hover-pd",
                    "--fault", "weak:rotor=2,factor=0.8@3", "--duration", "6", "--json")
    assert out["controller"] == "hover-pd" and out["faults"] == ["weak:rotor=2,factor=0.8@3"]
    assert not out["diverged"]
    # The weakened rotor shows: a proportional controller settles with an error it cannot null.
    assert out["max_position_error_after_fault"] > 0.05
    assert main(["design-check", "--plugin", str(my_plugin), "--controller", "hover-pd", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)["controllers"]["hover-pd"]
    assert report["a_m_hurwitz"] is True


def test_a_users_controller_is_benched(my_plugin):
    from quadsim import controllers
    from quadsim.analysis.bench import measure
    from quadsim.plugins import load_plugin_file

    load_plugin_file(my_plugin)
    assert "hover-pd" in controllers.registered() and "hover-pd" not in controllers.builtin()
    # `quadsim bench --plugin F` benches every registered controller; in this process earlier
    # tests may have registered others that fail on purpose, so the built-ins and the user's.
    fig = measure(steps=200, rounds=1, rerun=False, campaign=False, batched=False, vector_env=False,
                  controller_names=(*controllers.builtin(), "hover-pd"))
    assert fig["ratios"]["hover-pd"] > 0 and fig["ratios"]["hover-pd+fault"] > 0


def test_the_same_file_named_twice_loads_once_and_a_clash_is_one_line(my_plugin, tmp_path, capsys):
    from quadsim.plugins import load_plugin_file

    assert load_plugin_file(my_plugin) == load_plugin_file(str(my_plugin.parent / ".." / "elsewhere" / "my_plugin.py"))
    clash = tmp_path / "clash.py"
    clash.write_text("import controllers\n\n@controllers.register('l1')\ndef f(design):\n    return None\n")
    broken = tmp_path / "broken.py"
    broken.write_text("import nosuchmodule_quadsim\n")
    for path, needle in ((clash, "'l1' is already registered"), (broken, "No module named"),
                         (tmp_path / "absent.py", "no such file"), (tmp_path, "no such file")):
        assert main(["run", "--plugin", str(path), "--duration", "1"]) == 2
        err = capsys.readouterr().err
        assert needle in err or (path == tmp_path and "expected a .py file" in err), err
        assert err.count("\n") == 1 and "Traceback" not in err


def test_a_command_hook_plugin_edits_the_applied_command(capsys):
    from quadsim.plugins import load_plugin_file
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    load_plugin_file(HOOK_PLUGINS / "command_offset.py")
    ro = Rollout(Scenario(controller="lqr", faults=("offset:rotor=1,delta=5@1",), duration=1.5, climb=0.0))
    path, why = ro.loop_path()
    assert path == "generic" and "CommandOffset" in why
    u = ro.run().u
    # At the onset the controller's command is continuous; the applied one jumps by delta.
    assert u[1000, 0] - u[999, 0] == pytest.approx(5.0, abs=1e-3)
    np.testing.assert_allclose(u[1000, 1:], u[999, 1:], atol=1e-3)


def test_a_sensing_hook_plugin_is_what_the_controller_sees():
    from quadsim.frames import X
    from quadsim.plugins import load_plugin_file
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    load_plugin_file(HOOK_PLUGINS / "sensing_bias.py")
    result = Rollout(Scenario(controller="l1", faults=("xbias:dx=0.2@1",), duration=10.0, climb=0.0)).run()
    # The loop holds the measured X (truth + 0.2) on the reference X = 0: truth settles at -0.2.
    assert result.x[-1, X] == pytest.approx(-0.2, abs=5e-3)


def test_an_environment_hook_plugin_moves_the_air():
    from quadsim.frames import Z
    from quadsim.plugins import load_plugin_file
    from quadsim.scenario import Scenario
    from quadsim.loop.rollout import Rollout

    load_plugin_file(HOOK_PLUGINS / "environment_updraft.py")
    ro = Rollout(Scenario(controller="lqr", faults=("updraft:speed=4@1",), duration=6.0, climb=0.0))
    assert ro.loop_path()[0] == "compiled"  # an environment edit acts at its events only
    result = ro.run()
    # LQR has no integral action: the rising air's drag lifts it above the reference (NED: z < ref).
    assert result.x[-1, Z] - result.ref[-1, 2] < -1e-3
    assert ro.vehicle.model.opt.density == 1.204


def test_an_installed_package_registers_through_its_entry_points(tmp_path):
    pkg = tmp_path / "src"
    (pkg / "quadsim_extra").mkdir(parents=True)
    shutil.copy(ROOT / "examples" / "plugins" / "my_plugin.py", pkg / "quadsim_extra" / "__init__.py")
    (pkg / "pyproject.toml").write_text(
        '[build-system]\nrequires = ["setuptools>=61"]\nbuild-backend = "setuptools.build_meta"\n'
        '[project]\nname = "quadsim-extra"\nversion = "0.1"\n'
        '[project.entry-points."quadsim.controllers"]\nhover-pd = "quadsim_extra"\n'
        '[tool.setuptools]\npackages = ["quadsim_extra"]\n')
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "--target", str(target), str(pkg)], check=True, capture_output=True)
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-m", "quadsim", "run", "--controller", "hover-pd",
                           "--fault", "weak:rotor=1,factor=0.9@1", "--duration", "2", "--json"],
                          capture_output=True, text=True, env={**env, "QUADSIM_CACHE_DIR": str(tmp_path / "c")},
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["controller"] == "hover-pd"


def _plugin_campaign(tmp_path, my_plugin):
    """A 6-rollout spec naming the plugin by a path relative to the spec file."""
    import os

    spec = tmp_path / "spec.toml"
    rel = os.path.relpath(my_plugin, tmp_path)
    spec.write_text(f'duration = 1.2\ncontrollers = ["hover-pd"]\nplugins = ["{rel}"]\nseed = [0, 1]\n'
                    'faults = ["weak:rotor={rotor},factor=0.8@0.5"]\n[axes]\nrotor = [1, 2, 3]\n')
    return spec


def _rows(db_path):
    import sqlite3

    with sqlite3.connect(db_path) as con:
        return con.execute("select controller, status, faults, error from rollouts").fetchall()


def test_a_plugin_campaign_flies_on_two_local_workers(my_plugin, tmp_path, capsys):
    spec = _plugin_campaign(tmp_path, my_plugin)
    assert main(["campaign", str(spec), "--out", str(tmp_path / "r.sqlite"), "--workers", "2"]) == 0, \
        capsys.readouterr().err
    rows = _rows(tmp_path / "r.sqlite")
    assert len(rows) == 6 and {r[0] for r in rows} == {"hover-pd"} and {r[1] for r in rows} == {"ok"}, rows[0]
    assert {json.loads(r[2])[0] for r in rows} == {f"weak:rotor={i},factor=0.8@0.5" for i in (1, 2, 3)}


def test_a_plugin_campaign_flies_on_a_dask_cluster(my_plugin, tmp_path, capsys):
    """The Dask workers are fresh processes: they load the scenario's plugin file themselves."""
    from dask.distributed import LocalCluster

    spec = _plugin_campaign(tmp_path, my_plugin)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        code = main(["campaign", str(spec), "--out", str(tmp_path / "d.sqlite"),
                     "--executor", cluster.scheduler_address])
    assert code == 0, capsys.readouterr().err
    rows = _rows(tmp_path / "d.sqlite")
    assert len(rows) == 6 and {r[1] for r in rows} == {"ok"}, rows[0]
