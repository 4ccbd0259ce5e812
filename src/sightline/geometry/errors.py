"""Exceptions raised by the geometry layer (the base of the hierarchy in :mod:`sightline.errors`)."""


class SightlineError(ValueError):
    """Base of every error sightline raises for bad input; a ``ValueError``."""


class ShapeError(SightlineError):
    """An array came with the wrong shape."""


class DegenerateGeometryError(SightlineError):
    """The data do not determine the quantity asked for (parallel lines, coplanar points, ...)."""
