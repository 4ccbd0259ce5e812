"""Kalibr camchain YAML (``camchain.yaml``, ``camchain-imucam.yaml``): write and read.

A camchain is a map ``cam0``, ``cam1``, … of cameras::

    cam0:
      camera_model: pinhole              # pinhole | ds (| omni | eucm: not read)
      intrinsics: [fu, fv, pu, pv]       # ds: [xi, alpha, fu, fv, pu, pv]
      distortion_model: radtan           # radtan | equidistant | none (| fov: not read)
      distortion_coeffs: [k1, k2, r1, r2]
      resolution: [width, height]
      rostopic: /cam0/image_raw
    cam1:
      T_cn_cnm1:                         # 4x4, cam1_from_cam0, translation in metres
      - [r11, r12, r13, t1]
      ...

Kalibr's pixel convention is OpenCV's (it detects with OpenCV), and its models are sightline's:

=====================  ==========================================  ============================
Kalibr                 sightline                                   parameters
=====================  ==========================================  ============================
``pinhole-none``       ``pinhole``                                 fu fv pu pv = fx fy cx cy
``pinhole-radtan``     ``radtan4`` (also written from radial1/2)   k1 k2 r1 r2 = k1 k2 p1 p2
``pinhole-equidistant````fisheye`` (OpenCV's Kannala–Brandt)        k1 k2 k3 k4
``ds-none``            ``ds``                                      xi alpha fu fv pu pv
=====================  ==========================================  ============================

Kalibr has no skew (a model with ``skew != 0`` is refused on export) and states translations in
metres; sightline's poses use the target unit (mm by default), so :func:`read_kalibr_camchain`
and :func:`write_kalibr_camchain` scale by ``unit_per_metre`` (1000). An unknown camera or
distortion model raises :class:`~sightline.io.exports.UnsupportedLensModelError`; missing keys a
:class:`~sightline.errors.FileFormatError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sightline._docs import fill
from sightline.errors import FileFormatError
from sightline.geometry import Pose
from sightline.io._jsonfile import read_text
from sightline.io._yaml_subset import loads
from sightline.io.atomic import atomic_write_text
from sightline.io._interop import (ExportError, UnsupportedLensModelError, _camera_model, _num, _numbers,
                                   _provenance_line, _require_keys)
from sightline.models import MODELS, CameraModel

#: (camera_model, distortion_model) -> sightline model, the intrinsics names, the distortion names
KALIBR_MODELS = {
    ("pinhole", "none"): ("pinhole", ("fx", "fy", "cx", "cy"), ()),
    ("pinhole", "radtan"): ("radtan4", ("fx", "fy", "cx", "cy"), ("k1", "k2", "p1", "p2")),
    ("pinhole", "equidistant"): ("fisheye", ("fx", "fy", "cx", "cy"), ("k1", "k2", "k3", "k4")),
    ("ds", "none"): ("ds", ("xi", "alpha", "fx", "fy", "cx", "cy"), ()),
}

#: sightline model -> the Kalibr (camera_model, distortion_model) it is written as
SIGHTLINE_TO_KALIBR = {"pinhole": ("pinhole", "none"), "radial1": ("pinhole", "radtan"),
                       "radial2": ("pinhole", "radtan"), "radtan4": ("pinhole", "radtan"),
                       "fisheye": ("pinhole", "equidistant"), "ds": ("ds", "none")}

#: Kalibr translations are in metres; sightline poses in mm
UNIT_PER_METRE = 1000.0


@dataclass(frozen=True)
class KalibrCamera:
    """One camera of a camchain.

    Parameters
    ----------
    name : str
        ``cam0``, ``cam1``, ...
    model : CameraModel
        Its model.
    T_cn_cnm1 : Pose or None
        ``cam_n_from_cam_n-1`` (translation in sightline units, mm), None for ``cam0``.
    rostopic : str or None
        The camera's topic, if the file names it.
    """

    name: str
    model: CameraModel
    T_cn_cnm1: Pose | None = None
    rostopic: str | None = None


def kalibr_entry(model: CameraModel) -> dict:
    """The camchain entry (camera_model, intrinsics, distortion, resolution) of ``model``.

    Parameters
    ----------
    model : CameraModel
        ``pinhole``, ``radial1``, ``radial2``, ``radtan4``, ``opencv5`` with ``k3 = 0``, ``fisheye`` or ``ds``;
        with skew 0.

    Returns
    -------
    dict
        ``camera_model``, ``intrinsics``, ``distortion_model``, ``distortion_coeffs``, ``resolution``.

    Raises
    ------
    ExportError
        Kalibr cannot express the model (opencv5 with k3 != 0, opencv8, tilt, Scheimpflug, skew).
    """
    model = _camera_model(model)
    d = model.as_dict()
    name = model.name
    skew = d["skew"]
    if skew != 0.0:
        raise ExportError(f"model has skew = {skew:g}, which Kalibr cannot express; calibrate with skew fixed at 0")
    if name == "opencv5" and d["k3"] == 0.0:
        name = "radtan4"                             # exact: Kalibr's radtan is k1 k2 p1 p2
    if name not in SIGHTLINE_TO_KALIBR:
        raise ExportError(f"model {model.name} cannot be written as a Kalibr camchain: Kalibr reads pinhole-none, "
                          f"pinhole-radtan (k1 k2 p1 p2), pinhole-equidistant and ds-none (sightline "
                          f"{', '.join(SIGHTLINE_TO_KALIBR)}; opencv5 only with k3 = 0)")
    cam, dist = SIGHTLINE_TO_KALIBR[name]
    _, inames, dnames = KALIBR_MODELS[(cam, dist)]
    return {"camera_model": cam, "intrinsics": [d[k] for k in inames], "distortion_model": dist,
            "distortion_coeffs": [d.get(k, 0.0) for k in dnames], "resolution": list(model.image_size)}


def kalibr_text(cameras, *, rostopics=None, unit_per_metre: float = UNIT_PER_METRE) -> str:
    """The camchain YAML of one or more cameras.

    Parameters
    ----------
    cameras : CameraModel or sequence of (CameraModel, Pose or None)
        One model (written as ``cam0``), or a chain: each camera with ``cam_n_from_cam_n-1`` (None
        for the first), translations in sightline units.
    rostopics : sequence of str, optional
        The ``rostopic`` of each camera (default ``/camN/image_raw``).
    unit_per_metre : float, default 1000
        Sightline length units per metre (1000 for mm).

    Returns
    -------
    str
    """
    if not isinstance(cameras, (list, tuple)):
        cameras = [(cameras, None)]
    out = [f"# {_provenance_line()}\n"]
    for i, (model, pose) in enumerate(cameras):
        e = kalibr_entry(model)
        out.append(f"cam{i}:\n")
        if i > 0:
            if pose is None:
                raise ExportError(f"cam{i} of a Kalibr camchain needs its pose T_cn_cnm1")
            T = np.eye(4)
            T[:3, :3] = pose.R
            T[:3, 3] = np.asarray(pose.t, float) / unit_per_metre
            out.append("  T_cn_cnm1:\n" + "".join(f"  - [{', '.join(_num(v) for v in row)}]\n" for row in T))
            out.append(f"  cam_overlaps: [{i - 1}]\n")
        else:
            out.append(f"  cam_overlaps: [{', '.join(str(j) for j in range(1, len(cameras)))}]\n")
        out.append(f"  camera_model: {e['camera_model']}\n")
        out.append(f"  distortion_coeffs: [{', '.join(_num(v) for v in e['distortion_coeffs'])}]\n")
        out.append(f"  distortion_model: {e['distortion_model']}\n")
        out.append(f"  intrinsics: [{', '.join(_num(v) for v in e['intrinsics'])}]\n")
        out.append(f"  resolution: [{e['resolution'][0]}, {e['resolution'][1]}]\n")
        topic = rostopics[i] if rostopics else f"/cam{i}/image_raw"
        out.append(f"  rostopic: {topic}\n")
    return "".join(out)


def write_kalibr_camchain(path, cameras, **kwargs) -> Path:
    """Write a camchain YAML atomically (see :func:`kalibr_text` for the arguments).

    Parameters
    ----------
    path : str or os.PathLike
        Where to write.
    cameras : CameraModel or sequence of (CameraModel, Pose or None)
        The camera(s).
    **kwargs
        ``rostopics``, ``unit_per_metre``.

    Returns
    -------
    Path
    """
    return atomic_write_text(path, kalibr_text(cameras, **kwargs))


@fill
def is_kalibr_document(doc) -> bool:
    """Whether a decoded YAML document looks like a camchain (a ``cam0`` map with ``camera_model``).

    %(yaml_document_test)s
    """
    return isinstance(doc, dict) and isinstance(doc.get("cam0"), dict) and "camera_model" in doc["cam0"]


def kalibr_camera_from(entry, where: str) -> CameraModel:
    """The camera model of one camchain entry.

    Parameters
    ----------
    entry : dict
        The ``camN`` map.
    where : str
        ``FILE: camN`` for messages.

    Returns
    -------
    CameraModel
        The camera, its image size the entry's ``resolution``.

    Raises
    ------
    UnsupportedLensModelError
        The camera/distortion model pair is not in :data:`KALIBR_MODELS`.
    FileFormatError
        A key is missing or malformed.
    """
    _require_keys(entry, ("camera_model", "intrinsics", "distortion_model", "distortion_coeffs", "resolution"),
                  f"{where} must be a map of camera_model, intrinsics, ...", f"{where} lacks")
    pair = (entry["camera_model"], entry["distortion_model"])
    if pair not in KALIBR_MODELS:
        raise UnsupportedLensModelError(
            f"{where}: Kalibr model {pair[0]}-{pair[1]} has no sightline equivalent; sightline reads "
            f"{', '.join(f'{a}-{b}' for a, b in KALIBR_MODELS)}")
    name, inames, dnames = KALIBR_MODELS[pair]
    intr = _numbers(entry["intrinsics"], "intrinsics", where, len(inames), list)
    dist = _numbers(entry["distortion_coeffs"], "distortion_coeffs", where, len(dnames), list)
    res = entry["resolution"]
    if (not isinstance(res, list) or len(res) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in res)):
        raise FileFormatError(f"{where}: 'resolution' must be [width, height] in pixels, got {res!r}")
    values = dict(zip(inames + dnames, intr + dist))
    if not (values["fx"] > 0 and values["fy"] > 0):
        raise FileFormatError(f"{where}: fu and fv must be positive focal lengths")
    try:
        return CameraModel(name, np.array([values.get(n, 0.0) for n in MODELS[name].param_names]),
                           (res[0], res[1]))
    except Exception as exc:                       # ModelError (non-finite values): the file's fault
        raise FileFormatError(f"{where}: {exc}") from None


@fill
def kalibr_from_document(doc, path="<camchain>", unit_per_metre: float = UNIT_PER_METRE) -> list[KalibrCamera]:
    """The cameras of a decoded camchain, in chain order.

    %(yaml_document_path)s
    unit_per_metre : float, default 1000
        Sightline length units per metre.

    Returns
    -------
    list of KalibrCamera
    """
    if not is_kalibr_document(doc):
        raise FileFormatError(f"{path} is not a Kalibr camchain (no cam0 with camera_model)")
    out = []
    i = 0
    while f"cam{i}" in doc:
        where = f"{path}: cam{i}"
        entry = doc[f"cam{i}"]
        model = kalibr_camera_from(entry, where)
        pose = None
        if i > 0:
            if "T_cn_cnm1" not in entry:
                raise FileFormatError(f"{where} lacks 'T_cn_cnm1' (its pose from cam{i - 1})")
            T = entry["T_cn_cnm1"]
            if not isinstance(T, list) or len(T) != 4:
                raise FileFormatError(f"{where}: 'T_cn_cnm1' must be 4 rows of 4 numbers")
            T = np.array([_numbers(row, "T_cn_cnm1", where, 4, list) for row in T])
            if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
                raise FileFormatError(f"{where}: 'T_cn_cnm1' is not a rigid transform")
            try:
                pose = Pose(T[:3, :3], T[:3, 3] * unit_per_metre)
            except Exception as exc:
                raise FileFormatError(f"{where}: 'T_cn_cnm1': {exc}") from None
        topic = entry.get("rostopic")
        out.append(KalibrCamera(f"cam{i}", model, pose, topic if isinstance(topic, str) else None))
        i += 1
    return out


def read_kalibr_camchain(path, unit_per_metre: float = UNIT_PER_METRE) -> list[KalibrCamera]:
    """Read every camera of a Kalibr camchain YAML.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    unit_per_metre : float, default 1000
        Sightline length units per metre (translations are scaled by it).

    Returns
    -------
    list of KalibrCamera
        ``cam0``, ``cam1``, ... with their poses relative to the previous camera.
    """
    return kalibr_from_document(loads(read_text(path, "Kalibr camchain"), str(path)), path, unit_per_metre)
