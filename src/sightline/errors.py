"""The named exceptions of sightline.

Every error for bad input subclasses :class:`SightlineError`, itself a ``ValueError``; the
command line turns them into one ``error: ...`` line and exit code 2.
"""

from sightline.geometry.errors import DegenerateGeometryError, ShapeError, SightlineError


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


class OutputWriteError(SightlineError, OSError):
    """An output file or folder cannot be written (missing permission, read-only place, a file in the way).

    Also an ``OSError``, so code that caught the underlying error keeps working.
    """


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
    "OutputWriteError",
]
