"""The shape of the house: start-up imports, the import graph and the layering table.

Run as a script (``python tests/test_architecture.py``) to print every cycle and every layering
violation of ``src/sightline``.

* ``sightline --help`` / ``--version`` import neither numpy nor scipy (checked in a subprocess).
* The import graph of ``src/sightline`` has no cycle. Every ``import`` and ``from ... import``
  counts, at module level or inside a function (a lazy import is still an edge);
  ``from sightline.a import b`` is an edge to the module ``sightline.a.b`` when that is a module,
  else to ``sightline.a``; importing ``sightline.a.b`` is not counted as importing the package
  ``sightline.a``'s ``__init__`` (Python runs it, but it is not a dependency the code states).
* The layering table of the design notes holds for every module of every package.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "sightline"

#: the design notes' table: a package never imports those on its row (``cli`` may import anything).
#: ``observations`` (the data between detect and calibrate) is not in the table; it sits beside
#: ``targets`` (it imports targets, and detect, io and calibrate import it).
LOWER_NEVER_IMPORTS: dict[str, set[str]] = {
    "geometry": {"models", "targets", "synth", "detect", "calibrate", "measure", "stage", "io", "report",
                 "experiments", "cli", "observations"},
    "models": {"targets", "synth", "detect", "calibrate", "measure", "stage", "io", "report", "experiments", "cli",
               "observations"},
    "targets": {"synth", "detect", "calibrate", "measure", "stage", "io", "report", "experiments", "cli",
                "observations"},
    "observations": {"synth", "detect", "calibrate", "measure", "stage", "io", "report", "experiments", "cli"},
    "detect": {"synth", "calibrate", "measure", "stage", "report", "experiments", "cli"},
    "calibrate": {"synth", "io", "report", "experiments", "cli"},
    "measure": {"synth", "report", "experiments", "cli"},
    "synth": {"detect", "calibrate", "measure", "report", "experiments", "cli"},
    "io": {"synth", "detect", "report", "experiments", "cli"},
    "stage": {"synth", "report", "experiments", "cli"},
    "report": {"cli"},
    "experiments": {"cli"},
    "cli": set(),
    "_docs": {"geometry", "models", "targets", "synth", "detect", "calibrate", "measure", "stage", "io", "report",
              "experiments", "cli", "observations", "errors"},
    "_lazy": {"geometry", "models", "targets", "synth", "detect", "calibrate", "measure", "stage", "io", "report",
              "experiments", "cli", "observations", "errors", "_docs"},
    "errors": {"geometry", "models", "targets", "synth", "detect", "calibrate", "measure", "stage", "io", "report",
               "experiments", "cli", "observations"},
}
#: importable from anywhere
ALWAYS_ALLOWED = {"sightline", "sightline.errors", "sightline._docs", "sightline._lazy"}


# ---------------------------------------------------------------------------------------- the graph
def module_files(root: Path = PKG) -> dict[str, Path]:
    """Every module under ``root`` by dotted name (a package by its own name, for its ``__init__``)."""
    out = {}
    for f in sorted(root.rglob("*.py")):
        parts = list(f.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest known module that ``name`` is or lies in (None outside sightline)."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in modules:
            return cand
        parts.pop()
    return None


def imports_of(mod: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, int]]:
    """The sightline modules ``mod`` imports anywhere in its file, as (module, line)."""
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "sightline":
                    out.append((_resolve(a.name, modules), node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:                                   # relative: from the module's own package
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] != "sightline":
                continue
            for a in node.names:
                sub = f"{name}.{a.name}"
                out.append((sub if sub in modules else _resolve(name, modules), node.lineno))
    return [(m, ln) for m, ln in out if m is not None and m != mod]


def import_graph(root: Path = PKG) -> dict[str, dict[str, int]]:
    """``{module: {imported module: first line}}`` over every module of the package."""
    modules = module_files(root)
    graph = {}
    for mod, path in modules.items():
        edges: dict[str, int] = {}
        for m, ln in imports_of(mod, path, modules):
            edges.setdefault(m, ln)
        graph[mod] = edges
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _cycle_path(graph, comp: list[str]) -> list[str]:
    """One closed path through a component, for the message: a -> b -> ... -> a."""
    members = set(comp)
    start = comp[0]
    prev = {start: None}
    queue = [start]
    while queue:                                            # breadth-first back to start
        v = queue.pop(0)
        for w in graph[v]:
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return [start] + path[::-1][1:] + [start] if len(path) > 1 else [start, v, start]
            if w in members and w not in prev:
                prev[w] = v
                queue.append(w)
    return comp


def layer_of(mod: str) -> str | None:
    """The row of the table a module belongs to (``sightline.__main__`` is the CLI's)."""
    parts = mod.split(".")
    if len(parts) == 1:
        return None
    return "cli" if parts[1] == "__main__" else parts[1]


def layering_violations(graph: dict[str, dict[str, int]]) -> list[str]:
    """``"a.b:LINE imports c.d (layer x never imports y)"`` for each edge the table forbids."""
    out = []
    for mod, edges in sorted(graph.items()):
        src = layer_of(mod)
        if src is None:
            continue
        forbidden = LOWER_NEVER_IMPORTS.get(src)
        assert forbidden is not None, f"{mod}: layer {src!r} is not in the layering table; add its row"
        for dst_mod, ln in sorted(edges.items()):
            if dst_mod in ALWAYS_ALLOWED and src != "errors":
                continue
            dst = layer_of(dst_mod)
            if dst != src and dst in forbidden:
                out.append(f"{mod}:{ln} imports {dst_mod} ({src} never imports {dst})")
    return out


# ---------------------------------------------------------------------------------------- tests
def _python(*args, check=True, **env):
    """``python ARGS`` in a fresh interpreter that sees this tree's ``src`` (plus ``env``); its result."""
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin", **env}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, check=check)


@pytest.mark.parametrize("flag", ["--help", "--version"])
def test_help_and_version_import_neither_numpy_nor_scipy(flag):
    code = ("import sys\n"
            "from sightline.cli import main\n"
            f"rc = main([{flag!r}])\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'cv2', 'matplotlib') if m in sys.modules)\n"
            "print('RC', rc, 'HEAVY', ','.join(heavy) or '-')\n")
    proc = _python("-c", code)
    last = proc.stdout.strip().splitlines()[-1]
    assert last == "RC 0 HEAVY -", proc.stdout + proc.stderr
    assert ("Usage: sightline" in proc.stdout) if flag == "--help" else ("sightline, version" in proc.stdout)


def test_the_layers_below_calibrate_load_scipy_only_when_used():
    # `sightline detect` and `export` need numpy and OpenCV, not scipy (docs/benchmarks.md, "Start-up")
    code = ("import sys\n"
            "import sightline.geometry, sightline.models, sightline.targets, sightline.io, sightline.detect\n"
            "from sightline.geometry import matrix_from_rotvec\n"
            "print(sorted(m for m in ('scipy', 'matplotlib') if m in sys.modules))\n"
            "matrix_from_rotvec([0.1, 0.2, 0.3])\n"
            "from sightline.geometry import rotvec_from_matrix\n"
            "rotvec_from_matrix([[0., -1, 0], [1, 0, 0], [0, 0, 1]])\n"
            "print('scipy.spatial.transform' in sys.modules)\n"
            "from sightline.geometry import matrix_from_euler\n"
            "matrix_from_euler([0.1, 0.2, 0.3], 'tsai')\n"
            "print('scipy.spatial.transform' in sys.modules)\n")
    out = _python("-c", code).stdout
    # rotation vectors <-> matrices are numpy (the calibration path); scipy's Rotation comes with the Euler angles
    assert out.split("\n")[:3] == ["[]", "False", "True"], out


def test_python_m_sightline_cli_runs():
    for argv in (["-m", "sightline.cli", "--version"], ["-m", "sightline", "--version"]):
        proc = _python(*argv, check=False)
        assert proc.returncode == 0 and proc.stdout.startswith("sightline, version"), proc.stderr


def test_ctrl_c_while_the_cli_loads_is_one_line_and_exit_130():
    code = ("import builtins\n"
            "real = builtins.__import__\n"
            "def fake(name, *a, **k):\n"
            "    if name == 'click':\n"
            "        raise KeyboardInterrupt\n"
            "    return real(name, *a, **k)\n"
            "builtins.__import__ = fake\n"
            "from sightline.cli import main\n")
    proc = _python("-c", code, check=False)
    assert (proc.returncode, proc.stderr, proc.stdout) == (130, "error: interrupted\n", "")


def test_ctrl_c_during_a_verb_is_one_line_and_exit_130(monkeypatch, capsys):
    import sightline.experiments
    from sightline.cli import main

    def interrupted(name):
        raise KeyboardInterrupt

    monkeypatch.setattr(sightline.experiments, "get_experiment", interrupted)
    assert main(["reproduce", "echigo"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "error: interrupted" and err.count("\n") <= 2  # click closes the ^C echo first


def test_the_graph_sees_lazy_relative_and_submodule_imports(tmp_path):
    pkg = tmp_path / "sightline"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("from sightline.a.x import f\n")
    (pkg / "a" / "x.py").write_text("def f():\n    from . import y\n")
    (pkg / "a" / "y.py").write_text("from sightline.a import x\nimport sightline.b.z as z\n")
    (pkg / "b").mkdir()
    (pkg / "b" / "__init__.py").write_text("")
    (pkg / "b" / "z.py").write_text("def g():\n    from sightline.a import f\n")
    g = import_graph(pkg)
    assert g["sightline.a"] == {"sightline.a.x": 1}
    assert g["sightline.a.x"] == {"sightline.a.y": 2}
    assert g["sightline.a.y"] == {"sightline.a.x": 1, "sightline.b.z": 2}
    assert g["sightline.b.z"] == {"sightline.a": 2}
    found = cycles(g)
    assert found == [["sightline.a", "sightline.a.x", "sightline.a.y", "sightline.b.z"]]


def test_import_graph_has_no_cycles():
    g = import_graph()
    assert len(g) > 50 and "sightline.cli" in g
    found = cycles(g)
    assert not found, "import cycles:\n" + "\n".join(" -> ".join(_cycle_path(g, c)) for c in found)


def test_layering_table_holds_for_every_module():
    bad = layering_violations(import_graph())
    assert not bad, "layering violations:\n" + "\n".join(bad)


def test_verb_modules_import_only_click_and_stdlib_at_module_level():
    stdlib = set(sys.stdlib_module_names)
    for f in sorted((PKG / "cli").glob("*.py")):
        tree = ast.parse(f.read_text(encoding="utf-8"))
        top = [n for stmt in tree.body for n in ast.walk(stmt)
               if not isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
        for node in top:                                    # module level only: verbs import the library lazily
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [("." if node.level else "") + (node.module or "")]
            for n in names:
                top = n.split(".")[0]
                ok = (top in stdlib or top in ("click", "__future__") or n.startswith(".")
                      or n in ("sightline", "sightline.cli") or n.startswith("sightline.cli."))
                assert ok, f"{f.name}:{node.lineno} imports {n} at module level"


if __name__ == "__main__":                                  # pragma: no cover
    G = import_graph()
    C = cycles(G)
    print(f"{len(G)} modules, {sum(len(e) for e in G.values())} edges, {len(C)} cycles")
    for c in C:
        print("cycle:", " -> ".join(_cycle_path(G, c)), f"  ({len(c)} modules: {', '.join(c)})")
    V = layering_violations(G)
    print(f"{len(V)} layering violations")
    for v in V:
        print("  ", v)


def test_calibrate_loads_numpy_with_one_blas_thread():
    # the calibrate verb starts OpenBLAS on one thread (its spinning threads cost ~10 % of a whole
    # calibration's CPU), for numpy's import only (child processes keep their default), and leaves
    # a thread count the user set alone
    code = ("import os, sys\n"
            "from sightline.cli import calibration\n"
            "from sightline.cli._helpers import load_numpy_with_one_blas_thread\n"
            "assert calibration.calibrate.callback.one_blas_thread\n"
            "print(load_numpy_with_one_blas_thread(), 'OPENBLAS_NUM_THREADS' in os.environ)\n"
            "from threadpoolctl import threadpool_info\n"
            "print(sorted({i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'}))\n"
            "print(load_numpy_with_one_blas_thread())\n")
    out = _python("-c", code).stdout
    assert out.split("\n")[:3] == ["True False", "[1]", "False"], out
    out = _python("-c", code, OMP_NUM_THREADS="2").stdout
    assert out.split("\n")[0] == "False False", out
