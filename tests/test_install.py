"""The package as a user installs it: a wheel holds every module and vehicle file under the one
import name ``quadsim``, and the installed commands work from a directory outside the checkout.

The wheel is built from this checkout (setuptools, no network) and installed with ``--no-deps``
into a new virtual environment; that environment sees this one's dependencies (mujoco, numba,
...) through a path entry, but not this environment's editable install of quadsim, so every
``quadsim`` import comes from the wheel.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Repository folder -> where it installs inside the wheel.
INSTALLED_AS = {"quadsim": "quadsim", "controllers": "quadsim/controllers", "faults": "quadsim/faults",
                "assets": "quadsim/assets"}


def expected_wheel_files() -> set[str]:
    """Every module of the package and every vehicle file, by its path inside the wheel."""
    out = set()
    for folder, target in INSTALLED_AS.items():
        for path in (ROOT / folder).rglob("*"):
            rel = path.relative_to(ROOT / folder)
            if "__pycache__" in rel.parts or not path.is_file():
                continue
            if path.suffix == ".py" or (folder == "assets" and (path.suffix == ".xml" or path.name == "README.md")):
                out.add(f"{target}/{rel.as_posix()}")
    return out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the checkout's sources (setuptools' build/ folder stays out
    of the checkout, and no stale file of an earlier build can reach the wheel)."""
    src = tmp_path_factory.mktemp("source") / "quadsim"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "*.pyc")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for folder in INSTALLED_AS:
        shutil.copytree(ROOT / folder, src / folder, ignore=ignore)
    out = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(src)],
        capture_output=True, text=True, env={**os.environ, "PIP_NO_INPUT": "1"}, timeout=900)
    assert build.returncode == 0, build.stderr
    wheels = list(out.glob("quadsim-*.whl"))
    assert len(wheels) == 1
    return wheels[0]


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> dict:
    """A new virtual environment with the wheel installed; returns its python and quadsim."""
    venv = tmp_path_factory.mktemp("venv") / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q",
                              str(wheel)], capture_output=True, text=True, timeout=900)
    assert install.returncode == 0, install.stderr
    purelib = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    # This environment's dependencies as a plain path entry (its .pth files, among them the
    # editable install's finder, are not processed for such an entry).
    (purelib / "zz_test_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    return {"python": python, "quadsim": venv / "bin" / "quadsim", "purelib": purelib}


def test_the_wheel_holds_every_module_and_vehicle_file_under_quadsim(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
    assert expected_wheel_files() - names == set()
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"quadsim"}  # no top-level controllers/faults
    with zipfile.ZipFile(wheel) as zf:
        entry = zf.read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "quadsim = quadsim.cli:main" in entry


def test_expected_files_cover_the_package():
    files = expected_wheel_files()
    assert "quadsim/loop/rollout.py" in files and "quadsim/controllers/l1.py" in files
    assert "quadsim/assets/draganfly_xpro/scene.xml" in files and "quadsim/assets/crazyflie2/cf2.xml" in files


def run(installed, *args, cwd, timeout=900):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(installed["quadsim"]), *args], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=timeout)


def test_the_installed_commands_work_from_another_directory(installed, tmp_path):
    python = installed["python"]
    where = subprocess.run([str(python), "-c", "import quadsim, quadsim.controllers, quadsim.faults, quadsim.assets;"
                            "print(quadsim.__file__); print(quadsim.controllers.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, check=True).stdout.split()
    assert all(Path(p).is_relative_to(installed["purelib"]) for p in where), where

    # lqr: the installed kernels compile from cold here, and the baseline's are the fewest.
    flight = run(installed, "run", "--controller", "lqr", "--duration", "0.5", "--fault",
                 "loe:rotor=1,factor=0.8@0.2", "--json", "--save", "f.rrd", cwd=tmp_path)
    assert flight.returncode == 0, flight.stderr
    result = json.loads(flight.stdout)
    assert result["diverged"] is False and result["faults"] == ["loe:rotor=1,factor=0.8@0.2"]
    assert 0 < result["max_position_error_after_fault"] < 0.05

    replay = run(installed, "replay", "f.rrd", "--summary", cwd=tmp_path)
    assert replay.returncode == 0, replay.stderr

    vehicle = run(installed, "vehicle", "crazyflie2", "--json", cwd=tmp_path)
    assert vehicle.returncode == 0, vehicle.stderr
    cf2 = installed["purelib"] / "quadsim" / "assets" / "crazyflie2" / "scene.xml"
    by_path = run(installed, "vehicle", str(cf2), "--json", cwd=tmp_path)
    assert by_path.returncode == 0, by_path.stderr
    assert json.loads(vehicle.stdout)["mass"] == json.loads(by_path.stdout)["mass"] == pytest.approx(0.027, rel=0.2)

    compare = run(installed, "compare", "--json", "--duration", "0.5", cwd=tmp_path)
    assert compare.returncode == 0, compare.stderr
    assert json.loads(compare.stdout)["max_position_difference"] < 1e-3

    design = run(installed, "design-check", "--json", cwd=tmp_path)
    assert design.returncode == 0, design.stderr

    spec = tmp_path / "tiny.toml"
    spec.write_text('duration = 0.3\ncontrollers = ["lqr"]\nfaults = ["loe:rotor={rotor},factor=0.5@0.1"]\n'
                    "[axes]\nrotor = [1, 2]\n")
    camp = run(installed, "campaign", "tiny.toml", "--out", "r.sqlite", "--workers", "1", cwd=tmp_path)
    assert camp.returncode == 0, camp.stderr
    summary = run(installed, "campaign", "--summary", "r.sqlite", cwd=tmp_path)
    assert summary.returncode == 0 and "lqr" in summary.stdout, summary.stderr

    paper = run(installed, "paper", "--help", cwd=tmp_path)
    assert paper.returncode == 0 and "--out" in paper.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.rrd", "r.sqlite", "tiny.toml"]  # nothing else written
