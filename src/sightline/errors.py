"""The named exceptions of sightline.

Every error for bad input subclasses :class:`SightlineError`, itself a ``ValueError``; the
command line turns them into one ``error: ...`` line and exit code 2.

This module imports nothing (``sightline --help`` and every layer may import it at no cost);
:mod:`sightline.geometry.errors` re-exports the geometry layer's three.
"""


class SightlineError(ValueError):
    """Base of every error sightline raises for bad input; a ``ValueError``."""


class ShapeError(SightlineError):
    """An array came with the wrong shape."""


class DegenerateGeometryError(SightlineError):
    """The data do not determine the quantity asked for (parallel lines, coplanar points, ...)."""


class TargetSpecError(SightlineError):
    """A target spec string could not be parsed."""


class ImageReadError(SightlineError):
    """An image file is missing, unreadable or corrupt."""


class TargetNotFoundError(SightlineError):
    """The calibration target was not found in an image."""


class FileFormatError(SightlineError):
    """A sightline file (camera, observations, ...) is malformed or of an unknown schema."""


class TooFewViewsError(SightlineError):
    """Fewer usable views than the method needs."""


class ModelError(SightlineError):
    """Unknown camera model, parameter name, or inconsistent parameter vector."""


class ArgumentError(SightlineError, TypeError):
    """A public function got an argument of the wrong kind (None, a string, complex numbers, another object).

    Also a ``TypeError``, what Python raises for such calls.
    """


class OutputWriteError(SightlineError, OSError):
    """An output file or folder cannot be written (missing permission, read-only place, a file in the way).

    Also an ``OSError``, so code that caught the underlying error keeps working.
    """


class OutputIsInputError(SightlineError):
    """An output path resolves to one of the command's inputs (it would destroy it)."""


__all__ = [
    "SightlineError",
    "ShapeError",
    "DegenerateGeometryError",
    "TargetSpecError",
    "ImageReadError",
    "TargetNotFoundError",
    "FileFormatError",
    "TooFewViewsError",
    "ModelError",
    "ArgumentError",
    "OutputWriteError",
    "OutputIsInputError",
]
