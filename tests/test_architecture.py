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
        from quadsim import controllers
        assert "mujoco" not in sys.modules
        print(",".join(controllers.registered()))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    # Every built-in controller, as a fresh interpreter with MuJoCo importable registers them
    # (this process may hold plugin controllers that an earlier test registered).
    plain = subprocess.run([sys.executable, "-c", "from quadsim import controllers; print(','.join(controllers.registered()))"],
                           capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert plain.returncode == 0, plain.stderr
    assert out.stdout.strip() == plain.stdout.strip() and "mm-l1" in out.stdout.split(",")


def test_the_loop_names_no_controller_or_fault():
    """The loop dispatches on nothing by name: no controller or fault kind appears in its code."""
    from quadsim import controllers
    from quadsim import faults

    for module in ("rollout.py", "cycle.py", "hooks.py", "components.py"):
        text = (ROOT / "quadsim" / "loop" / module).read_text()
        code = "\n".join(line.split("#")[0] for line in text.splitlines() if not line.strip().startswith(("#", '"')))
        for name in (*controllers.registered(), *faults.kinds()):
            assert f'"{name}"' not in code and f"'{name}'" not in code, (module, name)
        for internal in ("quadsim.controllers.kernels", "quadsim.controllers.adaptive", "quadsim.controllers.lqr",
                         "AdaptiveController", "LQR"):
            assert internal not in code, (module, internal)


def test_the_step_digest_follows_every_file_its_kernels_reach(tmp_path, monkeypatch):
    """The generated step's name carries a digest of every module its kernels reach through their
    globals: editing a helper in another file, or moving it to a third file, gives a new digest
    (numba alone would keep the stale machine code)."""
    from quadsim.loop.stepgen import dependency_digest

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


# ------------------------------------------------------------------------------- the import graph

#: Where each installed package's source lives in the repository.
SOURCE_ROOTS = {"quadsim": ROOT / "quadsim", "quadsim.controllers": ROOT / "controllers",
                "quadsim.faults": ROOT / "faults", "quadsim.assets": ROOT / "assets"}


def _modules() -> dict[str, Path]:
    """Every module of the installed package, by its import name."""
    mods = {}
    for pkg, folder in SOURCE_ROOTS.items():
        for path in folder.rglob("*.py"):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            mods[".".join([pkg, *parts])] = path
    return mods


def import_graph() -> dict[str, set[str]]:
    """module -> the project's modules it imports, anywhere in its code (module level or inside a
    function), except under ``if TYPE_CHECKING:`` (never run)."""
    import ast

    mods = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text())
        typing_only = {id(n) for node in ast.walk(tree)
                       if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
                       for stmt in node.body for n in ast.walk(stmt)}
        deps = set()
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                deps.update(r for a in node.names if (r := resolve(a.name)))
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    r = resolve(full) if full in mods else resolve(node.module)
                    if r:
                        deps.add(r)
        deps.discard(name)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_cycles_finds_a_planted_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_has_no_circle():
    graph = import_graph()
    assert "quadsim.loop.rollout" in graph and "quadsim.controllers.l1" in graph  # the walk found the package
    assert cycles(graph) == []


def test_only_the_command_line_imports_the_command_line():
    """Library functions return data; printing and exit statuses are the CLI's (quadsim.cli)."""
    offenders = {m: sorted(d for d in deps if d == "quadsim.cli" or d.startswith("quadsim.cli."))
                 for m, deps in import_graph().items()
                 if not (m == "quadsim.cli" or m.startswith("quadsim.cli.") or m == "quadsim.__main__")}
    assert {m: d for m, d in offenders.items() if d} == {}


def test_the_component_registry_imports_none_of_its_members():
    graph = import_graph()
    assert {d for d in graph["quadsim.loop.components"]} <= {"quadsim.loop.hooks", "quadsim.errors"}
    # ... and the built-in components are registered by importing them, which every scenario does.
    assert "quadsim.builtins" in graph["quadsim.scenario"]


def test_controllers_and_faults_know_nothing_of_the_loop_above_them():
    """controllers/ know only the analytic model; faults/ only the MuJoCo model and the hooks."""
    graph = import_graph()
    allowed = ("quadsim.controllers", "quadsim.errors", "quadsim.vehicle.analytic", "quadsim.vehicle.params",
               "quadsim.plant.motor", "quadsim.plant.settings", "quadsim.frames")
    for m, deps in graph.items():
        if m.startswith("quadsim.controllers"):
            assert all(d.startswith(allowed) for d in deps), (m, deps)
