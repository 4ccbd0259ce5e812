"""Reproductions of the papers' tables, each a function returning a result object.

:data:`EXPERIMENTS` maps a name (``sightline reproduce NAME``) to ``"module:function"``; the function
takes ``trials``, ``seed`` and ``progress`` (a callback ``(done, total, label)`` or None: ``done`` of
the ``total`` steps are finished and ``label`` names the step now running; the first call, with
``done = 0``, gives the true total) and returns an object with ``to_dict()``; the module may also define ``format_table(result) -> str`` for the
console. Add a paper by adding its module and one entry here (imports stay lazy so ``--help`` is fast).
"""

from __future__ import annotations

from importlib import import_module

EXPERIMENTS = {
    "echigo": "sightline.experiments.echigo:reproduce",
    "liu": "sightline.experiments.liu:reproduce",
    "fringe": "sightline.experiments.fringe:reproduce",
    "tomasi-zhang": "sightline.experiments.tomasi_zhang:reproduce",
    "scheimpflug": "sightline.experiments.scheimpflug:reproduce",
}

#: experiments whose progress callback names the step just finished (none now: every one names the step running)
FINISHED_LABELS = frozenset()


def get_experiment(name: str):
    """(run function, module) of a registered experiment; SightlineError for an unknown name."""
    from sightline.errors import ArgumentError, SightlineError

    if not isinstance(name, str):
        raise ArgumentError(f"name must be an experiment name (str), got {type(name).__name__} {name!r:.40}")
    try:
        target = EXPERIMENTS[name]
    except KeyError:
        raise SightlineError(f"unknown experiment {name!r}; known: {', '.join(sorted(EXPERIMENTS))}") from None
    mod_name, fn = target.split(":")
    mod = import_module(mod_name)
    return getattr(mod, fn), mod


__all__ = ["EXPERIMENTS", "get_experiment"]
