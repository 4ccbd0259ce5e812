"""Lazy package namespaces (sightline._lazy): the names load what they did, and only on first use."""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sightline._lazy import attach

SRC = Path(__file__).resolve().parents[1] / "src" / "sightline"
LAZY_PACKAGES = sorted(
    ".".join(("sightline",) + p.parent.relative_to(SRC).parts)
    for p in SRC.rglob("__init__.py") if "attach(__name__" in p.read_text(encoding="utf-8"))


def _type_checking_imports(package: str) -> dict[str, tuple[str, str]]:
    """Public name -> (module, attribute) of the package's ``if TYPE_CHECKING:`` imports."""
    tree = ast.parse((SRC.joinpath(*package.split(".")[1:]) / "__init__.py").read_text(encoding="utf-8"))
    out = {}
    for node in tree.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom), f"{package}: only 'from … import' in TYPE_CHECKING"
                for alias in imp.names:
                    out[alias.asname or alias.name] = (imp.module, alias.name)
    return out


def test_the_lazy_packages_are_found():
    assert {"sightline.io", "sightline.detect"} <= set(LAZY_PACKAGES)


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_static_imports_and_lazy_names_agree(package):
    mod = importlib.import_module(package)
    static = _type_checking_imports(package)
    assert sorted(static) == sorted(mod.__all__)
    for name, (module, attribute) in static.items():
        assert getattr(mod, name) is getattr(importlib.import_module(module), attribute), name
        assert name in dir(mod)
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        getattr(mod, "not_a_name")


def test_a_submodule_import_loads_no_sibling():
    # a detection worker imports sightline.detect.each; the package must not pull in the chessboard
    # fit, ChArUco or the whole io package with it
    code = ("import sys, sightline.detect.each, sightline.io.quiet; "
            "print(sorted(m for m in sys.modules if m.startswith(('sightline.detect.', 'sightline.io.'))))")
    env = dict(os.environ, PYTHONPATH=str(SRC.parent))             # this tree's sightline, not an installed one
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert eval(out) == ["sightline.detect.each", "sightline.io.quiet"]


def test_attach_aliases_and_caches(tmp_path, monkeypatch):
    pkg = tmp_path / "lazypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from sightline._lazy import attach\n"
        "__getattr__, __dir__, __all__ = attach(__name__, {'f': 'sub', 'g': 'sub:f', 'CONST': 'other:VALUE'})\n")
    (pkg / "sub.py").write_text("def f():\n    return 1\n")
    (pkg / "other.py").write_text("VALUE = 42\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    lp = importlib.import_module("lazypkg")
    try:
        assert lp.__all__ == ["f", "g", "CONST"]
        assert "lazypkg.sub" not in sys.modules
        assert lp.g is lp.f and lp.f() == 1 and lp.CONST == 42
        assert "f" in vars(lp)                      # cached: the next lookup is a plain attribute
        from lazypkg import CONST
        assert CONST == 42
    finally:
        for m in ("lazypkg", "lazypkg.sub", "lazypkg.other"):
            sys.modules.pop(m, None)


def test_attach_returns_its_names_in_order():
    _, _, names = attach("sightline", {"b": "x", "a": "y:z"})
    assert names == ["b", "a"]
