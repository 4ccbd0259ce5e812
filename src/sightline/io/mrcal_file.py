"""mrcal ``.cameramodel`` files: write and read.

A ``.cameramodel`` file is one Python dict literal (``#`` comments allowed), read here with
:func:`ast.literal_eval` (never ``eval``). The keys sightline uses::

    {'lensmodel':  'LENSMODEL_OPENCV8',
     'intrinsics': [fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6],
     'extrinsics': [rx, ry, rz, tx, ty, tz],       # rt_cam_ref; sightline writes zeros
     'imagersize': [width, height]}

mrcal's pixel convention is OpenCV's (the center of the top-left pixel is (0, 0)) and its
``LENSMODEL_OPENCVn`` models are OpenCV's ``projectPoints`` with the first ``n`` coefficients,
so the mapping is exact with no shift:

========================  ==============================  ==========================================
mrcal                     sightline (read)                sightline (written as)
========================  ==============================  ==========================================
``LENSMODEL_PINHOLE``     ``pinhole``                     ``pinhole``
``LENSMODEL_OPENCV4``     ``radtan4`` (k1 k2 p1 p2)       ``radial1``, ``radial2``, ``radtan4``
``LENSMODEL_OPENCV5``     ``opencv5``                     ``opencv5``
``LENSMODEL_OPENCV8``     ``opencv8``                     ``opencv8``
========================  ==============================  ==========================================

mrcal has no skew: a model with ``skew != 0`` is refused, as are the models mrcal cannot
represent (``scheimpflug``, ``opencv-tilted``, ``fisheye``, ``ds``) — :class:`~sightline.io.exports.ExportError`.
A file with another lens model (``LENSMODEL_CAHVOR``, ``LENSMODEL_SPLINED_STEREOGRAPHIC_...``,
``LENSMODEL_OPENCV12``, ...) raises :class:`~sightline.io.exports.UnsupportedLensModelError`;
missing or malformed keys raise :class:`~sightline.errors.FileFormatError`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from sightline._docs import fill
from sightline.errors import FileFormatError
from sightline.io._jsonfile import read_text
from sightline.io.atomic import atomic_write_text
from sightline.io._interop import (ExportError, UnsupportedLensModelError, _camera_model, _num, _numbers,
                                   _provenance_line, _require_keys)
from sightline.models import CameraModel

#: mrcal lens model -> (sightline model, the distortion coefficients in mrcal's intrinsics order)
MRCAL_TO_SIGHTLINE = {
    "LENSMODEL_PINHOLE": ("pinhole", ()),
    "LENSMODEL_OPENCV4": ("radtan4", ("k1", "k2", "p1", "p2")),
    "LENSMODEL_OPENCV5": ("opencv5", ("k1", "k2", "p1", "p2", "k3")),
    "LENSMODEL_OPENCV8": ("opencv8", ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")),
}

#: sightline model -> the mrcal lens model it is written as
SIGHTLINE_TO_MRCAL = {"pinhole": "LENSMODEL_PINHOLE", "radial1": "LENSMODEL_OPENCV4",
                      "radial2": "LENSMODEL_OPENCV4", "radtan4": "LENSMODEL_OPENCV4",
                      "opencv5": "LENSMODEL_OPENCV5", "opencv8": "LENSMODEL_OPENCV8"}


def mrcal_lensmodel(model: CameraModel) -> tuple[str, list[float]]:
    """The mrcal lens model name and intrinsics vector of ``model``.

    Parameters
    ----------
    model : CameraModel
        ``pinhole``, ``radial1``, ``radial2``, ``radtan4``, ``opencv5`` or ``opencv8``, with skew 0.

    Returns
    -------
    lensmodel : str
        e.g. ``"LENSMODEL_OPENCV8"``.
    intrinsics : list of float
        ``fx fy cx cy`` then the distortion coefficients in OpenCV's order.

    Raises
    ------
    ExportError
        mrcal cannot represent the model (tilt, fisheye, double sphere, Scheimpflug, skew).
    """
    model = _camera_model(model)
    lens = SIGHTLINE_TO_MRCAL.get(model.name)
    if lens is None:
        raise ExportError(f"model {model.name} cannot be written as an mrcal .cameramodel: mrcal has no such lens "
                          f"model (it takes {', '.join(SIGHTLINE_TO_MRCAL)})")
    skew = model.get("skew")
    if skew != 0.0:
        raise ExportError(f"model has skew = {skew:g}, which mrcal cannot express; calibrate with skew fixed at 0")
    d = model.as_dict()
    coeffs = MRCAL_TO_SIGHTLINE[lens][1]
    return lens, [d["fx"], d["fy"], d["cx"], d["cy"]] + [d.get(k, 0.0) for k in coeffs]


def mrcal_text(model: CameraModel) -> str:
    """The ``.cameramodel`` text of ``model`` (identity extrinsics; floats written exactly).

    Parameters
    ----------
    model : CameraModel
        A model :func:`mrcal_lensmodel` accepts.

    Returns
    -------
    str
        A Python dict literal with comments, as mrcal writes it.
    """
    model = _camera_model(model)
    lens, intr = mrcal_lensmodel(model)
    w, h = model.image_size
    return (f"# {_provenance_line()}\n"
            f"# sightline model: {model.name}\n"
            "{\n"
            f"    'lensmodel':  '{lens}',\n"
            "    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....\n"
            f"    'intrinsics': [ {', '.join(_num(v) for v in intr)},],\n"
            "    # extrinsics are rt_fromref\n"
            "    'extrinsics': [ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,],\n"
            f"    'imagersize': [ {int(w)}, {int(h)},],\n"
            "}\n")


@fill
def write_mrcal(path, model: CameraModel) -> Path:
    """Write ``model`` as an mrcal ``.cameramodel`` file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Where to write.
    model : CameraModel
        A model :func:`mrcal_lensmodel` accepts.

    %(returns_path_written)s
    """
    return atomic_write_text(path, mrcal_text(model))


def mrcal_from_document(d, path="<cameramodel>") -> CameraModel:
    """The camera model of a decoded ``.cameramodel`` dict.

    Parameters
    ----------
    d : dict
        The literal of the file.
    path : str
        The file name for messages.

    Returns
    -------
    CameraModel

    Raises
    ------
    UnsupportedLensModelError
        The lens model is not one of :data:`MRCAL_TO_SIGHTLINE`.
    FileFormatError
        A key is missing or malformed.
    """
    _require_keys(d, ("lensmodel", "intrinsics", "imagersize"),
                  f"{path} is not an mrcal .cameramodel (not a dict literal)", f"{path}: mrcal .cameramodel lacks")
    lens = d["lensmodel"]
    if not isinstance(lens, str):
        raise FileFormatError(f"{path}: 'lensmodel' must be a string such as 'LENSMODEL_OPENCV8', got {lens!r}")
    if lens not in MRCAL_TO_SIGHTLINE:
        raise UnsupportedLensModelError(f"{path}: mrcal lens model {lens!r} has no sightline equivalent; sightline "
                                        f"reads {', '.join(MRCAL_TO_SIGHTLINE)}")
    name, coeffs = MRCAL_TO_SIGHTLINE[lens]
    intr = _numbers(d["intrinsics"], "intrinsics", path, 4 + len(coeffs))
    size = d["imagersize"]
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)):
        raise FileFormatError(f"{path}: 'imagersize' must be [width, height] in pixels, got {size!r}")
    if "extrinsics" in d:
        _numbers(d["extrinsics"], "extrinsics", path, 6)
    if not (intr[0] > 0 and intr[1] > 0):
        raise FileFormatError(f"{path}: fx and fy must be positive, got {intr[0]:g}, {intr[1]:g}")
    values = dict(zip(("fx", "fy", "cx", "cy") + coeffs, intr))
    values["skew"] = 0.0
    from sightline.models import MODELS

    try:
        return CameraModel(name, np.array([values[n] for n in MODELS[name].param_names]), (size[0], size[1]))
    except Exception as exc:            # a ModelError (non-finite value): the file's fault
        raise FileFormatError(f"{path}: {exc}") from None


@fill
def read_mrcal_document(path) -> dict:
    """The dict literal of a ``.cameramodel`` file, parsed with :func:`ast.literal_eval`.

    %(path_in)s

    Returns
    -------
    dict

    Raises
    ------
    FileFormatError
        Missing, unreadable, or not a Python literal.
    """
    text = read_text(path, "mrcal camera model")
    try:
        d = ast.literal_eval(text.strip())
    except (ValueError, SyntaxError, MemoryError, RecursionError) as exc:
        raise FileFormatError(f"{path} is not an mrcal .cameramodel (not a Python dict literal: "
                              f"{type(exc).__name__})") from None
    if not isinstance(d, dict):
        raise FileFormatError(f"{path} is not an mrcal .cameramodel (not a dict literal)")
    return d


@fill
def read_mrcal(path) -> CameraModel:
    """Read an mrcal ``.cameramodel`` file.

    %(path_in)s

    Returns
    -------
    CameraModel
        See the module docs for the lens-model mapping.
    """
    return mrcal_from_document(read_mrcal_document(path), path)
