"""Command-line verbs contributed by method modules.

Each module listed in :data:`VERB_MODULES` defines ``register(cli)``, which adds its click commands
to the ``sightline`` group (and may add experiments to ``sightline.experiments.EXPERIMENTS``).
Modules import only click and the standard library at import time; the library is imported inside
the command functions, so ``sightline --help`` stays fast. Helpers shared by all verbs
(``warn``, ``progress``, ``parse_list``) live in :mod:`sightline.cli` — import them from there
inside the command functions.
"""

from __future__ import annotations

from importlib import import_module

#: modules under sightline.verbs whose ``register(cli)`` is called at start-up, in this order
VERB_MODULES: tuple[str, ...] = ("echigo", "fringe", "scheimpflug", "tomasi_zhang", "laser", "stereo")


def register_all(cli) -> None:
    for name in VERB_MODULES:
        import_module(f"sightline.verbs.{name}").register(cli)
