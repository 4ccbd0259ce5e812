"""What the exporters share: their errors and number formatting (no dependence on any one format).

:mod:`sightline.io.exports`, :mod:`sightline.io.mrcal_file` and :mod:`sightline.io.kalibr_file`
import from here, so that none of them imports another at module level.
"""

from __future__ import annotations

from sightline.errors import FileFormatError, SightlineError
from sightline.io.atomic import provenance
from sightline.models import CameraModel


class ExportError(SightlineError):
    """A camera model cannot be written in the format asked for (or the format is unknown)."""


class UnsupportedLensModelError(FileFormatError):
    """A camera file of another tool names a lens model sightline has no equivalent of (or a misspelt one)."""


def _camera_model(model) -> CameraModel:
    # a CameraFile (from read_camera) is accepted for convenience
    inner = getattr(model, "model", None)
    if isinstance(inner, CameraModel):
        model = inner
    if not isinstance(model, CameraModel):
        raise ExportError(f"expected a CameraModel, got {type(model).__name__}")
    return model


def _num(x: float) -> str:
    """Shortest exact decimal of a float, as both YAML 1.1 (PyYAML) and YAML 1.2 read it.

    PyYAML reads ``1e-05`` as a *string*: its floats need a dot and a signed exponent
    (``1.0e-05``), which every other reader also accepts.
    """
    r = repr(float(x))
    if r in ("nan", "inf", "-inf"):
        raise ExportError(f"cannot export a non-finite value {r}")
    if "e" in r:
        mant, exp = r.split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":
            exp = "+" + exp
        return f"{mant}e{exp}"
    return r if "." in r else r + ".0"


def _provenance_line() -> str:
    p = provenance()
    cmd = f", command: {p['command']}" if p.get("command") else ""
    return f"written by {p['software']} at {p['time']}{cmd}".replace("\n", " ")
