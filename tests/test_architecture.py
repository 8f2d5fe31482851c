"""The shape of the code that the design promises: import arrows, and a compiled-step cache that
cannot go stale."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_controllers_import_without_mujoco():
    """controllers/ know only the analytic model: importing every controller with MuJoCo made
    unimportable works."""
    code = textwrap.dedent("""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name == "mujoco" or name.startswith("mujoco."):
                    raise ImportError("mujoco is blocked")
        sys.meta_path.insert(0, Block())
        import controllers
        assert "mujoco" not in sys.modules
        print(",".join(controllers.registered()))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    # Every built-in controller, as a fresh interpreter with MuJoCo importable registers them
    # (this process may hold plugin controllers that an earlier test registered).
    plain = subprocess.run([sys.executable, "-c", "import controllers; print(','.join(controllers.registered()))"],
                           capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert plain.returncode == 0, plain.stderr
    assert out.stdout.strip() == plain.stdout.strip() and "mm-l1" in out.stdout.split(",")


def test_the_loop_names_no_controller_or_fault():
    """sim.py dispatches on nothing by name: no controller or fault kind appears in its code."""
    import controllers
    import faults

    text = (ROOT / "quadsim" / "sim.py").read_text()
    code = "\n".join(line.split("#")[0] for line in text.splitlines() if not line.strip().startswith(("#", '"')))
    for name in (*controllers.registered(), *faults.kinds()):
        assert f'"{name}"' not in code and f"'{name}'" not in code, name
    for internal in ("controllers.kernels", "controllers.adaptive", "controllers.lqr", "AdaptiveController", "LQR"):
        assert internal not in code, internal


def test_the_step_digest_follows_every_file_its_kernels_reach(tmp_path, monkeypatch):
    """The generated step's name carries a digest of every module its kernels reach through their
    globals: editing a helper in another file, or moving it to a third file, gives a new digest
    (numba alone would keep the stale machine code)."""
    from quadsim.stepgen import dependency_digest

    pkg = tmp_path / "digestpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text("from numba import njit\n\n@njit\ndef twice(x):\n    return 2.0 * x\n")
    (pkg / "kern.py").write_text("from numba import njit\nfrom digestpkg import helper\n\n"
                                 "@njit\ndef kern(x):\n    return helper.twice(x) + 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    def digest():
        for name in [m for m in sys.modules if m.startswith("digestpkg")]:
            del sys.modules[name]
        import digestpkg.kern

        return dependency_digest([digestpkg.kern.kern])

    first = digest()
    assert digest() == first  # deterministic
    (pkg / "helper.py").write_text("from numba import njit\n\n@njit\ndef twice(x):\n    return 2.0 * x + 0.0\n")
    second = digest()
    assert second != first  # a change in the callee's file
    (pkg / "other.py").write_text("from numba import njit\n\n@njit\ndef twice(x):\n    return 3.0 * x\n")
    (pkg / "helper.py").write_text("from digestpkg.other import twice  # noqa: F401\n")
    assert digest() not in (first, second)  # the helper moved to a third file: followed there
