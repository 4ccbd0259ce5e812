"""Lazy package namespaces: a package's public names load their submodule on first use (PEP 562).

A package ``__init__`` that re-exports names from its submodules imports all of them as soon as any
one submodule is imported (``import sightline.io.quiet`` runs ``sightline/io/__init__.py`` first). For
the command line and for spawned worker processes that costs start-up time for modules they never
use. :func:`attach` gives the package a module-level ``__getattr__`` that imports the submodule
holding a name when the name is first looked up, and caches it in the package's namespace, so
``from sightline.io import read_camera`` and ``sightline.io.read_camera`` work as before.
(scikit-image's ``lazy_loader`` works the same way.) Static tools see the names through the
package's ``if TYPE_CHECKING:`` block of real imports, which must list the same names (a test
compares them).

This module imports only :mod:`importlib`.
"""

from __future__ import annotations

import importlib


def attach(package: str, names: dict[str, str]):
    """A package's ``__getattr__``, ``__dir__`` and ``__all__`` that load submodules on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : dict
        Public name → ``"submodule"`` (the name is an attribute of that submodule of ``package``) or
        ``"submodule:attribute"`` (the name is another name for ``attribute`` there).

    Returns
    -------
    getattr : callable
        The package's ``__getattr__(name)``: imports the submodule, stores the value in the
        package's namespace (so the next lookup does not come back here) and returns it; raises
        :class:`AttributeError` for a name not in ``names``.
    dir : callable
        The package's ``__dir__()``: the package's own names and ``names``.
    all : list of str
        ``names``' keys, in their order.
    """
    table = {name: (where.partition(":")[0], where.partition(":")[2] or name) for name, where in names.items()}

    def __getattr__(name: str):
        try:
            submodule, attribute = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(f"{package}.{submodule}"), attribute)
        setattr(importlib.import_module(package), name, value)
        return value

    def __dir__():
        return sorted(set(vars(importlib.import_module(package))) | set(table))

    return __getattr__, __dir__, list(names)
