"""What the exporters share: their errors, number formatting and checks of a decoded file (no dependence on any one format).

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


def _require_keys(doc, keys, not_a_map: str, lacks: str) -> None:
    """Refuse a decoded document that is not a dict holding every one of ``keys``.

    Parameters
    ----------
    doc : object
        The decoded file (or one entry of it).
    keys : iterable of str
        The keys it must have, checked in this order.
    not_a_map : str
        The message when ``doc`` is not a dict.
    lacks : str
        The start of the message for a missing key (``"{lacks} 'key'"``).

    Raises
    ------
    FileFormatError
    """
    if not isinstance(doc, dict):
        raise FileFormatError(not_a_map)
    for key in keys:
        if key not in doc:
            raise FileFormatError(f"{lacks} '{key}'")


def _numbers(v, key, where, n=None, sequence=(list, tuple)) -> list[float]:
    """The numbers of a decoded list, as floats.

    Parameters
    ----------
    v : object
        The decoded value.
    key : str
        Its key, for messages.
    where : str
        The file (and entry), for messages.
    n : int, optional
        How many numbers it must hold.
    sequence : type or tuple of type
        What ``v`` may be (a YAML reader gives lists; a Python literal also tuples).

    Returns
    -------
    list of float

    Raises
    ------
    FileFormatError
        Not a sequence of numbers (booleans are not numbers), or not ``n`` of them.
    """
    if not isinstance(v, sequence) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise FileFormatError(f"{where}: '{key}' must be a list of numbers, got {v!r:.80}")
    if n is not None and len(v) != n:
        raise FileFormatError(f"{where}: '{key}' must have {n} numbers, got {len(v)}")
    return [float(x) for x in v]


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


def _release_with_provenance(fs) -> str:
    """Write the ``provenance`` map (software, command, time) into an OpenCV FileStorage, release it, and return
    the text (the memory-backed ``cv2.FileStorage`` of the OpenCV YAML writers)."""
    import cv2

    p = provenance()
    fs.startWriteStruct("provenance", cv2.FileNode_MAP)
    for k in ("software", "command", "time"):
        fs.write(k, str(p.get(k, "")))
    fs.endWriteStruct()
    return fs.releaseAndGetString()
