"""Exceptions raised by the geometry layer, defined in :mod:`sightline.errors` (which imports nothing)."""

from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError

__all__ = ["SightlineError", "ShapeError", "DegenerateGeometryError"]
