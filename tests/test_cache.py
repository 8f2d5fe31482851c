"""The compiled-step cache is hit across processes, heals a damaged entry, and stays out of the
working directory; the design's LQR and Lyapunov solutions are python-control's, bit for bit.

The processes share a temporary cache for the generated steps (``QUADSIM_CACHE_DIR``); the
kernels' own numba cache stays where the suite keeps it. No test measures a time.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HANG_GUARD_S = 900  # a cold compile on a loaded 2-core machine takes a minute; a hang, forever

#: Flies one short lqr flight (the library path, no CLI, the fused loop: the generated module's
#: ``step`` and ``fly``) and prints what the step cache did.
FLY = """
import json, sys
from quadsim.scenario import Scenario
from quadsim.loop.rollout import Rollout
Rollout(Scenario(controller="lqr", duration=0.05)).run(fused=True)
steps = {n: m for n, m in sys.modules.items() if n.startswith("quadsim_step_")}
stats = [f.stats for m in steps.values() for f in (m.step, m.fly)]
print(json.dumps({"modules": sorted(steps),
                  "hits": sum(sum(s.cache_hits.values()) for s in stats),
                  "misses": sum(sum(s.cache_misses.values()) for s in stats)}))
"""


def _env(cache: Path, seed: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("QUADSIM_CACHE_DIR", "PYTHONHASHSEED", "PYTHONPATH")}
    env.update(QUADSIM_CACHE_DIR=str(cache), PYTHONHASHSEED=seed, PYTHONPATH=str(ROOT), MUJOCO_GL="disable")
    return env


def _fly(cache: Path, seed: str, cwd: Path) -> tuple[dict, str]:
    proc = subprocess.run([sys.executable, "-c", FLY], env=_env(cache, seed), cwd=cwd, capture_output=True,
                          text=True, timeout=HANG_GUARD_S, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def _files(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A step cache filled by one process under PYTHONHASHSEED=1: (cache dir, its report)."""
    cache = tmp_path_factory.mktemp("step-cache")
    report, _ = _fly(cache, "1", cache.parent)
    return cache, report


def test_two_processes_with_different_hash_seeds_share_one_cached_step(filled, tmp_path):
    cache, first = filled
    assert len(first["modules"]) == 1 and first["misses"] == 2  # step and fly, compiled into an empty cache
    before = _files(cache)
    second, _ = _fly(cache, "2", tmp_path)
    assert second["modules"] == first["modules"]  # the same digest, whatever the hash seed
    assert second["hits"] >= 2 and second["misses"] == 0  # numba loaded the machine code of both
    assert _files(cache) == before  # and wrote nothing: one entry for both processes
    assert list(tmp_path.iterdir()) == []


def test_the_digest_reads_only_the_projects_files():
    """Nothing of the standard library or site-packages (tokenize.PseudoToken, built from a set,
    differs between processes), and constants only from the project's modules."""
    import quadsim.controllers.kernels as kernels
    from quadsim.loop import kernels as loop_kernels
    from quadsim.loop.stepgen import dependencies

    files, constants = dependencies([loop_kernels, kernels.adaptive_command, kernels.lqr_step, kernels])
    roots = [ROOT / "quadsim", ROOT / "controllers", ROOT / "faults"]
    assert files and all(any(r in Path(f).parents for r in roots) for f in files), files
    assert str(ROOT / "controllers" / "kernels.py") in files and str(ROOT / "quadsim" / "loop" / "kernels.py") in files
    assert constants and all(k.split(".")[0] in ("quadsim", "controllers", "faults") for k in constants), constants


def test_a_plugin_files_kernel_is_part_of_the_digest(tmp_path):
    """The user's plugin file is read (an edit gives a new step), not only the project's."""
    from quadsim.plugins import load_plugin_file
    from quadsim.loop.stepgen import dependencies, dependency_digest

    def load(body: str):
        path = tmp_path / f"kern{len(list(tmp_path.iterdir()))}.py"
        path.write_text("from numba import njit\n\n@njit\ndef helper(x):\n    return " + body + "\n\n"
                        "@njit\ndef kern(x):\n    return helper(x)\n")
        return sys.modules[load_plugin_file(path)], path

    one, path_one = load("2.0 * x")
    files, _ = dependencies([one.kern])
    assert files == [str(path_one)]
    two, _ = load("3.0 * x")
    assert dependency_digest([one.kern]) != dependency_digest([two.kern])


def test_a_subpackage_installed_outside_its_parents_folder_is_read(tmp_path, monkeypatch):
    """Decided by path under the package roots, subpackages included wherever they live (an
    editable install maps ``quadsim.controllers`` to the checkout's ``controllers/``)."""
    import importlib.util

    from quadsim.loop.stepgen import dependencies

    (tmp_path / "a" / "digtop").mkdir(parents=True)
    (tmp_path / "b" / "sub").mkdir(parents=True)
    (tmp_path / "a" / "digtop" / "__init__.py").write_text("")
    (tmp_path / "b" / "sub" / "__init__.py").write_text("")
    (tmp_path / "b" / "sub" / "helper.py").write_text("from numba import njit\n\n@njit\ndef twice(x):\n"
                                                      "    return 2.0 * x\n")
    (tmp_path / "a" / "digtop" / "kern.py").write_text("from numba import njit\nfrom digtop.sub import helper\n\n"
                                                       "@njit\ndef kern(x):\n    return helper.twice(x)\n")
    monkeypatch.syspath_prepend(str(tmp_path / "a"))
    for name in [m for m in sys.modules if m.startswith("digtop")]:
        monkeypatch.delitem(sys.modules, name)
    spec = importlib.util.spec_from_file_location("digtop.sub", tmp_path / "b" / "sub" / "__init__.py",
                                                  submodule_search_locations=[str(tmp_path / "b" / "sub")])
    import digtop

    sub = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "digtop.sub", sub)
    spec.loader.exec_module(sub)
    digtop.sub = sub
    import digtop.kern

    files, _ = dependencies([digtop.kern.kern])
    assert files == sorted([str(tmp_path / "a" / "digtop" / "kern.py"), str(tmp_path / "b" / "sub" / "helper.py")])
    for name in [m for m in sys.modules if m.startswith("digtop")]:
        monkeypatch.delitem(sys.modules, name)


@pytest.mark.parametrize("suffix", [".nbi", ".nbc"])
def test_a_truncated_cache_entry_is_discarded_and_rebuilt_with_one_note(filled, tmp_path, suffix):
    cache = tmp_path / "cache"
    shutil.copytree(filled[0], cache)  # copy2: numba's stamps (the source's mtime) survive
    (damaged,) = [p for p in cache.rglob(f"*.step-*{suffix}")]  # the step's (fly has its own entry)
    whole = damaged.read_bytes()
    damaged.write_bytes(whole[: len(whole) // 2])
    env = _env(cache, "3")
    proc = subprocess.run([sys.executable, "-m", "quadsim", "run", "--controller", "lqr", "--duration", "0.05",
                           "--json"], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=HANG_GUARD_S,
                          check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout)["controller"] == "lqr"
    notes = proc.stderr.strip().splitlines()
    assert len(notes) == 1 and "unreadable compiled-code cache entry" in notes[0] and damaged.name in notes[0], notes
    # Rebuilt: numba wrote a whole entry again, which the next process loads without a note.
    assert damaged.stat().st_size > len(whole) // 2
    if suffix == ".nbi":  # (a data file unpickles only where its step module is importable)
        with open(damaged, "rb") as fh:
            pickle.load(fh)
            pickle.loads(fh.read())
    report, stderr = _fly(cache, "4", tmp_path)
    assert report["misses"] == 0 and report["hits"] >= 1 and stderr == ""


def test_a_relative_xdg_cache_home_is_ignored(tmp_path, monkeypatch):
    """The XDG spec: a relative XDG_CACHE_HOME is invalid and must be ignored (it would make a
    folder in whatever the working directory is)."""
    from quadsim.loop.numba_cache import candidates, user_cache_home
    from quadsim.loop.stepgen import cache_dir

    work, home = tmp_path / "work", tmp_path / "home"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.delenv("QUADSIM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "relative-cache")
    monkeypatch.setenv("HOME", str(home))
    assert cache_dir() == home / ".cache" / "quadsim" / "steps"
    assert candidates({"XDG_CACHE_HOME": "relative-cache", "HOME": str(home)})[0] == home / ".cache" / "quadsim" / "numba"
    assert list(work.iterdir()) == []
    assert user_cache_home({"XDG_CACHE_HOME": str(tmp_path / "x"), "HOME": str(home)}) == tmp_path / "x"


def test_lqr_and_lyapunov_are_python_controls_bit_for_bit():
    """The design solves its Riccati and Lyapunov equations with the SciPy calls python-control
    makes (so start-up need not import python-control): the same bytes, for the shipped vehicles
    and other weights."""
    import control

    from quadsim.controllers import design
    from quadsim.vehicle.analytic import AnalyticModel
    from quadsim.vehicle.model import load_vehicle

    checked = 0
    for vehicle in (load_vehicle(), load_vehicle(ROOT / "assets" / "crazyflie2" / "scene.xml"),
                    load_vehicle(payload=0.3)):
        model = AnalyticModel(vehicle.params)
        a, b = model.linearise()
        for q, r in ((design.LQR_Q, design.input_weight(model)), (np.diag(np.arange(1.0, 13.0)), 0.02 * np.eye(4))):
            want, _, _ = control.lqr(a, b, q, r)
            got = design.lqr(a, b, q, r)
            assert np.asarray(want).tobytes() == got.tobytes()
            a_m = a - b @ got
            for q_lyap in (np.eye(12), np.diag(np.linspace(0.5, 4.0, 12))):
                assert np.asarray(control.lyap(a_m.T, q_lyap)).tobytes() == design.lyap(a_m.T, q_lyap).tobytes()
                checked += 1
    assert checked == 12


def test_a_run_does_not_import_python_control_matplotlib_or_dask(tmp_path):
    """Nor scipy.optimize once the flight's hover LPs are in the cache (quadsim.analysis.lp):
    the same flight flown here first leaves them there."""
    from quadsim.loop.rollout import Rollout
    from quadsim.scenario import Scenario

    Rollout(Scenario(controller="mm-l1", duration=0.05)).run()
    code = ("import sys\nfrom quadsim.cli.app import main\nrc = main(['run', '--controller', 'mm-l1', '--duration', '0.05',"
            " '--json'])\nheavy = [m for m in ('control', 'matplotlib', 'dask', 'distributed', 'rerun', 'scipy.signal',"
            " 'scipy.optimize') if m in sys.modules]\nprint('HEAVY', heavy, file=sys.stderr)\nsys.exit(rc)\n")
    proc = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=tmp_path,
                          capture_output=True, text=True, timeout=HANG_GUARD_S, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "HEAVY []" in proc.stderr, proc.stderr[-2000:]


def test_a_design_is_made_once_per_process_and_handed_out_as_copies():
    from quadsim.controllers import design as d
    from quadsim.controllers import discrete
    from quadsim.vehicle.analytic import AnalyticModel
    from quadsim.vehicle.model import load_vehicle

    model = AnalyticModel(load_vehicle().params)
    d._DESIGNS.clear()
    fresh = d.make_design(model, 1e-3)
    again = d.make_design(model, 1e-3)  # from the process's memory
    for name, value in vars(fresh).items():
        if isinstance(value, np.ndarray):
            assert value.tobytes() == getattr(again, name).tobytes(), name
            assert value is not getattr(again, name), name
    again.k_l[:] = 0.0  # one caller's edit is not the next design's
    assert d.make_design(model, 1e-3).k_l.tobytes() == fresh.k_l.tobytes()
    assert d.make_design(model, 2e-3).phi.tobytes() != fresh.phi.tobytes()  # another period, another design
    a, b = discrete.zoh(fresh.a_m, fresh.b, 1e-3)
    a[:] = 0.0
    assert discrete.zoh(fresh.a_m, fresh.b, 1e-3)[0].tobytes() != a.tobytes()
