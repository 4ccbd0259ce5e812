"""``python -m sightline.cli``: the same as the ``sightline`` command."""

import sys

from sightline.cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
