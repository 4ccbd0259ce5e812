"""Every public function and class of models, calibrate, measure, detect and io has a numpydoc docstring.

The check reads the source with :mod:`ast` (nothing is imported but :mod:`sightline._docs`: a docstring of a
definition decorated with its ``@fill`` is checked as ``fill`` makes it, its ``%(name)s`` fragment lines expanded;
a test compares that text with the ``__doc__`` the imported module holds). In each public module of a package (a
module whose name does not start with ``_``, ``__init__`` included):

- a public module-level function (name not starting with ``_``) has a docstring; a ``Parameters`` section
  naming each of its parameters if it takes any; a ``Returns`` (or ``Yields``) section if its body returns a value
  (``return <value>`` other than ``None``) or it is a stub (``...`` / ``raise NotImplementedError``) annotated to
  return something other than ``None``;
- a public class has a docstring and, if its constructor takes arguments (the parameters of an ``__init__`` it
  defines, else the fields of a dataclass or NamedTuple), a ``Parameters`` section naming each of them;
- a public method of a public class has a docstring; one taking parameters besides ``self`` / ``cls`` is checked
  like a function (``Parameters`` and ``Returns``); a property needs only its docstring;
- except that a method implementing a documented base method needs only a (one-line) docstring: the class names
  the base among its bases (resolved through the module's own classes and its ``from sightline... import``
  lines, also through the bases' bases, e.g. a protocol of :mod:`sightline.models.protocols`), the base class
  defines a method of the same name whose docstring passes the full check, and both take the same number of
  parameters, all positional-or-keyword without defaults (names may differ: a protocol method is called
  positionally). A method with extra or optional parameters documents them itself, in full. Likewise a
  dataclass field that such a base declares (annotated in its body) and names in its ``Attributes`` section
  (a protocol's ``names``) need not be listed again in the class's ``Parameters``.

A docstring that names a fragment (``%(name)s``) without ``@fill`` is a fault: its ``__doc__`` would keep the
placeholder.

A parameter counts as named when an entry line of the section (a line at the section's indentation) lists it
before its `` : `` (``x, y : float`` names both; ``*args`` may be written with or without the stars).
"""

from __future__ import annotations

import ast
import inspect
import re
import sys
from pathlib import Path

import pytest

from sightline import _docs

SRC = Path(__file__).resolve().parent.parent / "src" / "sightline"
PACKAGES = ("models", "calibrate", "measure", "detect", "io", "geometry")

_SECTION = re.compile(r"^(?P<name>[A-Z][A-Za-z ]*)\n-{3,}\s*$", re.MULTILINE)
_PROPERTY_DECORATORS = {"property", "cached_property"}


def _sections(doc: str) -> dict[str, str]:
    """The numpydoc sections of a docstring.

    Parameters
    ----------
    doc : str
        The docstring, already passed through :func:`inspect.cleandoc`.

    Returns
    -------
    dict of str to str
        Section title (``"Parameters"``, ``"Returns"`` ...) to the text below its underline, up to the next section.
    """
    heads = list(_SECTION.finditer(doc))
    out = {}
    for i, m in enumerate(heads):
        end = heads[i + 1].start() if i + 1 < len(heads) else len(doc)
        out[m.group("name").strip()] = doc[m.end():end]
    return out


def _documented_names(section: str) -> set[str]:
    """The parameter names a ``Parameters`` section lists.

    Parameters
    ----------
    section : str
        The text of the section (below its underline).

    Returns
    -------
    set of str
        Every name listed on an entry line (one that does not start with white space), stars stripped.
    """
    names = set()
    for line in section.splitlines():
        if not line.strip() or line[0].isspace():
            continue
        head = line.split(" : ", 1)[0] if " : " in line else line.split(":", 1)[0]
        for name in head.split(","):
            names.add(name.strip().lstrip("*").strip())
    return names


def _decorator_names(node) -> set[str]:
    """The bare names of a definition's decorators (``dataclasses.dataclass(frozen=True)`` -> ``dataclass``).

    Parameters
    ----------
    node : ast.FunctionDef or ast.ClassDef
        The definition.

    Returns
    -------
    set of str
        The last dotted component of each decorator, calls unwrapped.
    """
    out = set()
    for d in node.decorator_list:
        if isinstance(d, ast.Call):
            d = d.func
        if isinstance(d, ast.Attribute):
            out.add(d.attr)
        elif isinstance(d, ast.Name):
            out.add(d.id)
    return out


def _docstring(node) -> str | None:
    """The docstring of a definition as its ``__doc__`` reads at run time (cleaned).

    Parameters
    ----------
    node : ast.FunctionDef or ast.AsyncFunctionDef or ast.ClassDef
        The definition.

    Returns
    -------
    str or None
        :func:`ast.get_docstring`, with the fragments expanded (:func:`sightline._docs.expand`) when the
        definition is decorated with ``fill``.
    """
    doc = ast.get_docstring(node)
    if doc and "fill" in _decorator_names(node):
        doc = _docs.expand(doc)
    return doc


def _unfilled(node, where: str) -> list[str]:
    """A fault if a docstring names a fragment but its definition lacks ``@fill``.

    Parameters
    ----------
    node : ast.FunctionDef or ast.AsyncFunctionDef or ast.ClassDef
        The definition.
    where : str
        ``file:line name`` prefix of the fault.

    Returns
    -------
    list of str
        One fault or none.
    """
    if "fill" not in _decorator_names(node) and _docs.has_placeholders(ast.get_docstring(node)):
        return [f"{where}: names a docstring fragment (%(...)s) but is not decorated with @fill"]
    return []


def _arg_names(fn, method: bool) -> list[str]:
    """The parameters a function's docstring must name.

    Parameters
    ----------
    fn : ast.FunctionDef or ast.AsyncFunctionDef
        The function.
    method : bool
        True for a method: its first positional parameter (``self`` / ``cls``) is not listed, unless it is a
        static method.

    Returns
    -------
    list of str
        Positional-only, positional, ``*args``, keyword-only and ``**kwargs`` names, in that order.
    """
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args]
    if method and "staticmethod" not in _decorator_names(fn) and names:
        names = names[1:]
    if a.vararg:
        names.append(a.vararg.arg)
    names += [x.arg for x in a.kwonlyargs]
    if a.kwarg:
        names.append(a.kwarg.arg)
    return [n for n in names if not n.startswith("_")]


def _own_nodes(body):
    """The nodes of a function body, not descending into nested functions, lambdas or classes.

    Parameters
    ----------
    body : list of ast.stmt
        The function's statements.

    Yields
    ------
    ast.AST
        Each node that belongs to the function itself.
    """
    stack = list(body)
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                stack.append(child)


def _is_stub(fn) -> bool:
    """Whether a function body only declares (docstring, ``...``, ``pass``, ``raise NotImplementedError``).

    Parameters
    ----------
    fn : ast.FunctionDef or ast.AsyncFunctionDef
        The function.

    Returns
    -------
    bool
        True for a protocol / abstract declaration.
    """
    for stmt in fn.body:
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue
        if isinstance(stmt, ast.Pass):
            continue
        if isinstance(stmt, ast.Raise):
            exc = stmt.exc.func if isinstance(stmt.exc, ast.Call) else stmt.exc
            if isinstance(exc, ast.Name) and exc.id == "NotImplementedError":
                continue
        return False
    return True


def _returns_value(fn) -> bool:
    """Whether a function gives back a value (so its docstring needs a ``Returns`` / ``Yields`` section).

    Parameters
    ----------
    fn : ast.FunctionDef or ast.AsyncFunctionDef
        The function.

    Returns
    -------
    bool
        True if it has a ``return <value>`` (not ``None``), a ``yield``, or is a stub annotated to return
        something other than ``None``.
    """
    for node in _own_nodes(fn.body):
        if isinstance(node, ast.Return) and node.value is not None:
            if not (isinstance(node.value, ast.Constant) and node.value.value is None):
                return True
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
    if _is_stub(fn) and fn.returns is not None:
        r = fn.returns
        return not (isinstance(r, ast.Constant) and r.value in (None, "None"))
    return False


def _check_function(fn, where: str, method: bool) -> list[str]:
    """The docstring faults of one function or method.

    Parameters
    ----------
    fn : ast.FunctionDef or ast.AsyncFunctionDef
        The function.
    where : str
        ``file:line name`` prefix of each fault.
    method : bool
        True for a method of a class.

    Returns
    -------
    list of str
        One line a fault; empty if the docstring is complete.
    """
    doc = _docstring(fn)
    if not doc:
        return [f"{where}: no docstring"]
    if _unfilled(fn, where):
        return _unfilled(fn, where)
    if method and _decorator_names(fn) & _PROPERTY_DECORATORS:
        return []
    args = _arg_names(fn, method)
    if method and not args:
        return []
    sections = _sections(inspect.cleandoc(doc))
    faults = []
    if args:
        if "Parameters" not in sections:
            faults.append(f"{where}: no Parameters section (takes {', '.join(args)})")
        else:
            missing = [a for a in args if a not in _documented_names(sections["Parameters"])]
            if missing:
                faults.append(f"{where}: Parameters does not name {', '.join(missing)}")
    if _returns_value(fn) and "Returns" not in sections and "Yields" not in sections:
        faults.append(f"{where}: no Returns section")
    return faults


def _constructor_args(cls) -> list[str]:
    """The arguments a class's constructor takes, as far as its own body says.

    Parameters
    ----------
    cls : ast.ClassDef
        The class.

    Returns
    -------
    list of str
        The parameters of the ``__init__`` it defines; else the init fields of a dataclass or NamedTuple;
        else none.
    """
    for stmt in cls.body:
        if isinstance(stmt, ast.FunctionDef) and stmt.name == "__init__":
            return _arg_names(stmt, method=True)
    bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in cls.bases}
    if "dataclass" not in _decorator_names(cls) and "NamedTuple" not in bases:
        return []
    fields = []
    for stmt in cls.body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        if "ClassVar" in ast.unparse(stmt.annotation):
            continue
        v = stmt.value
        if isinstance(v, ast.Call) and any(
            k.arg == "init" and isinstance(k.value, ast.Constant) and k.value.value is False for k in v.keywords
        ):
            continue
        if not stmt.target.id.startswith("_"):
            fields.append(stmt.target.id)
    return fields


def _plain_arity(fn) -> int | None:
    """The number of parameters besides ``self`` when all are positional-or-keyword without defaults.

    Parameters
    ----------
    fn : ast.FunctionDef or ast.AsyncFunctionDef
        A method.

    Returns
    -------
    int or None
        None for a method with defaults, ``*args``, keyword-only, positional-only or ``**kwargs`` parameters, or
        a static / class method.
    """
    a = fn.args
    if a.posonlyargs or a.vararg or a.kwonlyargs or a.kwarg or a.defaults or not a.args:
        return None
    if _decorator_names(fn) & {"staticmethod", "classmethod"}:
        return None
    return len(a.args) - 1


def _module_tree(module: str):
    """The parsed source of a ``sightline`` module, or None if it is not a file below :data:`SRC`.

    Parameters
    ----------
    module : str
        Dotted module name (``"sightline.models.protocols"``).

    Returns
    -------
    ast.Module or None
    """
    parts = module.split(".")
    if parts[0] != "sightline":
        return None
    path = SRC.joinpath(*parts[1:]).with_suffix(".py")
    if not path.is_file():
        path = SRC.joinpath(*parts[1:], "__init__.py")
    if not path.is_file():
        return None
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _base_classes(cls, tree):
    """The base classes of a class that can be found in ``sightline``'s source, with the module holding each.

    Parameters
    ----------
    cls : ast.ClassDef
        The class.
    tree : ast.Module
        The module that defines it.

    Yields
    ------
    (ast.ClassDef, ast.Module)
        Each base (defined in ``tree`` or imported into it with ``from sightline... import``), then its bases.
    """
    for b in cls.bases:
        if not isinstance(b, ast.Name):
            continue
        found = None
        for node in tree.body:
            if isinstance(node, ast.ClassDef) and node.name == b.id and node is not cls:
                found = (node, tree)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for alias in node.names:
                    if (alias.asname or alias.name) == b.id:
                        other = _module_tree(node.module)
                        if other is not None:
                            for c in other.body:
                                if isinstance(c, ast.ClassDef) and c.name == alias.name:
                                    found = (c, other)
        if found is not None:
            yield found
            yield from _base_classes(*found)


def _documented_in_base(fn, cls, tree) -> bool:
    """Whether a method implements a base-class method whose docstring passes the full check (module docstring).

    Parameters
    ----------
    fn : ast.FunctionDef or ast.AsyncFunctionDef
        The method.
    cls : ast.ClassDef
        Its class.
    tree : ast.Module
        The module that defines the class.

    Returns
    -------
    bool
    """
    arity = _plain_arity(fn)
    if arity is None or tree is None:
        return False
    for base, _ in _base_classes(cls, tree):
        for stmt in base.body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef)) and stmt.name == fn.name:
                if _plain_arity(stmt) == arity and not _check_function(stmt, "", method=True):
                    return True
    return False


def _field_documented_in_base(name: str, cls, tree) -> bool:
    """Whether a base of a class declares a field and names it in its docstring's ``Attributes`` section.

    Parameters
    ----------
    name : str
        The dataclass field.
    cls : ast.ClassDef
        The class.
    tree : ast.Module or None
        The module that defines the class (None: no base is found).

    Returns
    -------
    bool
    """
    if tree is None:
        return False
    for base, _ in _base_classes(cls, tree):
        declared = any(isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name) and st.target.id == name
                       for st in base.body)
        doc = _docstring(base)
        if declared and doc:
            attributes = _sections(inspect.cleandoc(doc)).get("Attributes", "")
            if name in _documented_names(attributes):
                return True
    return False


def _check_class(cls, rel: str, tree=None) -> list[str]:
    """The docstring faults of a class and its public methods.

    Parameters
    ----------
    cls : ast.ClassDef
        The class.
    rel : str
        The module's path relative to ``src/``.
    tree : ast.Module, optional
        The module that defines the class, to find documented base methods (without it none are).

    Returns
    -------
    list of str
        One line a fault.
    """
    where = f"{rel}:{cls.lineno} {cls.name}"
    doc = _docstring(cls)
    faults = _unfilled(cls, where)
    if not doc:
        faults.append(f"{where}: no docstring")
    else:
        args = _constructor_args(cls)
        if args and not any(isinstance(st, ast.FunctionDef) and st.name == "__init__" for st in cls.body):
            args = [a for a in args if not _field_documented_in_base(a, cls, tree)]
        if args:
            sections = _sections(inspect.cleandoc(doc))
            if "Parameters" not in sections:
                faults.append(f"{where}: no Parameters section (constructor takes {', '.join(args)})")
            else:
                missing = [a for a in args if a not in _documented_names(sections["Parameters"])]
                if missing:
                    faults.append(f"{where}: Parameters does not name {', '.join(missing)}")
    for stmt in cls.body:
        if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef)) and not stmt.name.startswith("_"):
            if "overload" in _decorator_names(stmt) or "setter" in _decorator_names(stmt):
                continue
            where_m = f"{rel}:{stmt.lineno} {cls.name}.{stmt.name}"
            if _docstring(stmt) and not _unfilled(stmt, where_m) and _documented_in_base(stmt, cls, tree):
                continue
            faults += _check_function(stmt, where_m, method=True)
    return faults


def offenders(package: str) -> list[str]:
    """Every docstring fault in one package of ``sightline``.

    Parameters
    ----------
    package : str
        The sub-package's name (``"models"``, ``"io"`` ...).

    Returns
    -------
    list of str
        ``path:line name: fault`` lines, in file order.
    """
    faults = []
    root = SRC / package
    for path in sorted(root.rglob("*.py")):
        if path.stem.startswith("_") and path.stem != "__init__":
            continue
        rel = str(path.relative_to(SRC.parent))
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in tree.body:
            if node.__class__.__name__ in ("FunctionDef", "AsyncFunctionDef") and not node.name.startswith("_"):
                if "overload" in _decorator_names(node):
                    continue
                faults += _check_function(node, f"{rel}:{node.lineno} {node.name}", method=False)
            elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                faults += _check_class(node, rel, tree)
    return faults


@pytest.mark.parametrize("package", PACKAGES)
def test_public_api_has_numpydoc_docstrings(package):
    faults = offenders(package)
    assert not faults, f"{len(faults)} docstring faults in sightline.{package}:\n" + "\n".join(faults)


def test_checker_finds_faults(tmp_path, monkeypatch):
    """The checker reports a missing section, an unnamed parameter and a missing Returns; passes a good one."""
    pkg = tmp_path / "sightline" / "toy"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text(
        '"""Toy."""\n'
        "from dataclasses import dataclass\n"
        "def good(x, *, y=1):\n"
        '    """Good.\n\n    Parameters\n    ----------\n    x, y : int\n        Numbers.\n\n'
        '    Returns\n    -------\n    int\n        Their sum.\n    """\n'
        "    return x + y\n"
        "def no_params(x):\n"
        '    """Nothing."""\n'
        "def no_returns(x):\n"
        '    """Half.\n\n    Parameters\n    ----------\n    x : int\n        A number.\n    """\n'
        "    return x\n"
        "def unnamed(x, y):\n"
        '    """Half.\n\n    Parameters\n    ----------\n    x : int\n        y is mentioned only here.\n    """\n'
        "@dataclass\n"
        "class Box:\n"
        '    """A box."""\n'
        "    size: float\n"
        "    def grow(self, k):\n"
        '        """Grow."""\n'
        "    @property\n"
        "    def area(self):\n"
        '        """Area."""\n'
        "        return self.size ** 2\n"
        "def _private(x):\n"
        "    return x\n"
        "class Base:\n"
        '    """A base."""\n'
        "    def step(self, x):\n"
        '        """Step.\n\n        Parameters\n        ----------\n        x : int\n            A number.\n\n'
        '        Returns\n        -------\n        int\n        """\n'
        "class Impl(Base):\n"
        '    """An implementation."""\n'
        "    def step(self, y):\n"
        '        """Step by one (see Base.step)."""\n'
        "        return y + 1\n"
        "class Proto:\n"
        '    """A protocol.\n\n    Attributes\n    ----------\n    names : tuple\n        Names.\n    """\n'
        "    names: tuple\n"
        "@dataclass\n"
        "class Stage(Proto):\n"
        '    """A stage (names documented by Proto)."""\n'
        "    names: tuple = ()\n"
        "@dataclass\n"
        "class Stage2(Proto):\n"
        '    """A stage with a field of its own."""\n'
        "    names: tuple = ()\n"
        "    size: int = 1\n"
        "class Wider(Base):\n"
        '    """Takes more."""\n'
        "    def step(self, x, k=1):\n"
        '        """Step by k."""\n'
        "        return x + k\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path / "sightline")
    faults = offenders("toy")
    text = "\n".join(faults)
    assert "good" not in text and "area" not in text and "_private" not in text
    assert "no_params: no Parameters section" in text
    assert "no_returns: no Returns section" in text
    assert "unnamed: Parameters does not name y" in text
    assert "Box: no Parameters section (constructor takes size)" in text
    assert "Box.grow: no Parameters section" in text
    assert "Impl.step" not in text and "Base.step" not in text
    assert "Wider.step: no Parameters section" in text
    assert "Wider.step: no Returns section" in text
    assert "Stage:" not in text and "Proto" not in text
    assert "Stage2: no Parameters section (constructor takes size)" in text
    assert len(faults) == 8


def _filled_definitions():
    """Every ``@fill`` definition of ``src/sightline`` (module level, or a method of a module-level class).

    Yields
    ------
    (str, list of str, ast.AST)
        The dotted module name, the attribute path to the object (``["Class", "method"]``) and its node.
    """
    for path in sorted(SRC.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and "fill" in _decorator_names(node):
                yield module, [node.name], node
            if isinstance(node, ast.ClassDef):
                for stmt in node.body:
                    if isinstance(stmt, ast.FunctionDef) and "fill" in _decorator_names(stmt):
                        yield module, [node.name, stmt.name], stmt


def test_the_checker_sees_the_docstrings_fill_makes():
    """The static expansion of every ``@fill`` docstring equals the ``__doc__`` the imported object holds."""
    import importlib

    found = list(_filled_definitions())
    assert found, "no @fill docstring in src/sightline"
    for module, names, node in found:
        obj = importlib.import_module(module)
        for name in names:
            obj = inspect.getattr_static(obj, name)
        obj = getattr(obj, "__func__", None) or getattr(obj, "fget", None) or obj
        assert not _docs.has_placeholders(obj.__doc__), f"{module}.{'.'.join(names)}"
        assert inspect.cleandoc(obj.__doc__) == _docstring(node), f"{module}.{'.'.join(names)}"


def test_checker_expands_fragments(tmp_path, monkeypatch):
    """A ``@fill`` docstring is checked expanded; a placeholder without ``@fill`` is a fault."""
    monkeypatch.setitem(_docs.FRAGMENTS, "toy_x", "x : int\n    A number.")
    pkg = tmp_path / "sightline" / "toy"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text(
        '"""Toy."""\n'
        "from sightline._docs import fill\n"
        "@fill\n"
        "def filled(x):\n"
        '    """Filled.\n\n    Parameters\n    ----------\n    %(toy_x)s\n    """\n'
        "def unfilled(x):\n"
        '    """Unfilled.\n\n    Parameters\n    ----------\n    %(toy_x)s\n    """\n'
        "class Box:\n"
        '    """A box."""\n'
        "    @fill\n"
        "    def grow(self, x):\n"
        '        """Grow.\n\n        Parameters\n        ----------\n        %(toy_x)s\n        """\n'
    )
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path / "sightline")
    faults = offenders("toy")
    assert len(faults) == 1 and "unfilled: names a docstring fragment" in faults[0], faults
    assert _docs.expand("A.\n\n    Parameters\n    ----------\n    %(toy_x)s\n") == \
        "A.\n\n    Parameters\n    ----------\n    x : int\n        A number.\n"
    with pytest.raises(KeyError, match="no docstring fragment"):
        _docs.expand("A.\n    %(no_such_fragment)s\n")
