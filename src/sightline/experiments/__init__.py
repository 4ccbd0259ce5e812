"""Reproductions of the papers' tables, each a function returning a result object.

:data:`EXPERIMENTS` maps a name (``sightline reproduce NAME``) to ``"module:function"``; the function
takes ``trials``, ``seed`` and ``progress`` (a callback ``(i, n, label)`` or None) and returns an
object with ``to_dict()``; the module may also define ``format_table(result) -> str`` for the
console. Add a paper by adding its module and one entry here (imports stay lazy so ``--help`` is fast).
"""

from __future__ import annotations

from importlib import import_module
from sightline.geometry.arrays import checked

EXPERIMENTS = {
    "echigo": "sightline.experiments.echigo:reproduce",
    "liu": "sightline.experiments.liu:reproduce",
    "fringe": "sightline.experiments.fringe:reproduce",
    "tomasi-zhang": "sightline.experiments.tomasi_zhang:reproduce",
    "scheimpflug": "sightline.experiments.scheimpflug:reproduce",
}


@checked(name="str")
def get_experiment(name: str):
    """(run function, module) of a registered experiment; SightlineError for an unknown name."""
    from sightline.errors import SightlineError

    try:
        target = EXPERIMENTS[name]
    except KeyError:
        raise SightlineError(f"unknown experiment {name!r}; known: {', '.join(sorted(EXPERIMENTS))}") from None
    mod_name, fn = target.split(":")
    mod = import_module(mod_name)
    return getattr(mod, fn), mod


__all__ = ["EXPERIMENTS", "get_experiment"]
