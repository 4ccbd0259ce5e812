"""The stereo / multi-device calibration file ``sightline.stereo/1`` and its exports.

Layout (what :meth:`sightline.calibrate.stereo.StereoCalibration.to_dict` gives, plus schema and
provenance)::

    {"schema": "sightline.stereo/1",
     "devices": [{"name": "left", "model": "opencv5", "image_size": [640, 480],
                  "parameters": {...}, "std": {...}, "fixed": [...], "rms_px": 0.17, ...}, ...],
     "poses": [{"name": "left", "R": [[...]], "t": [...], "rvec": [...], "std": [6 numbers]}, ...],
     "rms_px": 0.18, "views": [...], ...,
     "covariance": {"names": ["left.fx", ..., "right.pose.rx", ...], "matrix": [[...], ...]},
     "provenance": {...}}

``covariance`` (optional; files written before it existed, or whose solve gave a non-finite
covariance, lack it) is the joint solve's covariance of every device's free intrinsics
(``"<device>.<parameter>"``) and relative pose (``"<device>.pose.<rx|ry|rz|tx|ty|tz>"``, the rotation
vector and translation of ``poses[i]``), scaled by the fit's σ̂; parameters held fixed are absent.

``poses[i]`` is ``device_i_from_first`` (``x_i = R x_first + t``; for two cameras OpenCV's
``stereoCalibrate`` ``R, T``), translation in the board's unit.

Exports (:func:`export_stereo`, formats :data:`STEREO_FORMATS`): ``opencv-stereo`` — one OpenCV
FileStorage YAML with ``K1 D1 K2 D2 R T E F`` and, from ``cv2.stereoRectify``, ``R1 R2 P1 P2 Q``;
``ros-stereo`` — ``left.yaml`` and ``right.yaml`` camera_info files (in the folder given) with the
rectification matrices ``R1``/``R2`` and projection matrices ``P1``/``P2``. Every file is written
atomically.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sightline.errors import FileFormatError, SightlineError
from sightline.geometry import Pose
from sightline.io._interop import _release_with_provenance
from sightline.io._jsonfile import load_json
from sightline.io.atomic import atomic_write_json, atomic_write_text, provenance
from sightline.io.exports import ExportError, _check_exportable, _num, _PLAIN_NAME, _provenance_line
from sightline.models import CameraModel

SCHEMA = "sightline.stereo/1"
STEREO_FORMATS = ("opencv-stereo", "ros-stereo")


@dataclass(frozen=True)
class StereoFile:
    """A read ``sightline.stereo/1`` file.

    Parameters
    ----------
    names : device names.
    models : their :class:`CameraModel`.
    std : per device, parameter -> std.
    poses : per device, ``device_from_first`` (:class:`Pose`).
    pose_std : (D, 6) standard deviations of the poses' (rvec, t).
    rms : overall rms, px.
    document : the whole JSON document.
    covariance_names : names of the parameters of ``covariance`` (empty when the file has none).
    covariance : (P, P) the joint calibration covariance, or None.
    """

    names: tuple
    models: tuple
    std: tuple
    poses: tuple
    pose_std: np.ndarray
    rms: float
    document: dict
    covariance_names: tuple = ()
    covariance: np.ndarray | None = None


def write_stereo(path, result: dict) -> Path:
    """Write a stereo calibration (``StereoCalibration.to_dict()``) as ``sightline.stereo/1``, atomically.

    Parameters
    ----------
    path : the JSON file.
    result : the result's dict.

    Returns
    -------
    Path : the file written.
    """
    doc = {"schema": SCHEMA}
    doc.update({k: v for k, v in result.items() if k not in ("schema", "provenance")})
    doc["provenance"] = provenance()
    return atomic_write_json(path, doc)


def stereo_from_document(d: dict, path="<stereo>") -> StereoFile:
    """A :class:`StereoFile` from a parsed document.

    Parameters
    ----------
    d : dict
        The decoded JSON of a ``sightline.stereo/1`` file (``schema``, ``devices``, ``poses``[, ``rms_px``]).
    path : str or os.PathLike, default ``"<stereo>"``
        Where the document came from; used only to name it in error messages.

    Returns
    -------
    StereoFile
        One entry per device (at least two), poses as ``device_from_first``; ``rms`` NaN if the file has none.

    Raises
    ------
    FileFormatError : wrong schema or malformed entries.
    """
    if not isinstance(d, dict) or d.get("schema") != SCHEMA:
        got = d.get("schema") if isinstance(d, dict) else type(d).__name__
        raise FileFormatError(f"{path}: not a {SCHEMA} file (schema: {got!r})")
    try:
        devs = d["devices"]
        poses = {p["name"]: p for p in d["poses"]}
        names, models, stds, ps, pstd = [], [], [], [], []
        for dv in devs:
            m = CameraModel.create(dv["model"], dv["image_size"], **dv["parameters"])
            p = poses[dv["name"]]
            names.append(dv["name"])
            models.append(m)
            stds.append({k: float(v) if v is not None else float("nan") for k, v in dv.get("std", {}).items()})
            ps.append(Pose(np.asarray(p["R"], float), np.asarray(p["t"], float)))
            pstd.append(np.asarray(p.get("std", [0.0] * 6), float).reshape(6))
    except KeyError as exc:
        raise FileFormatError(f"{path}: malformed stereo file: missing key {exc}") from None
    except (TypeError, ValueError, SightlineError) as exc:
        raise FileFormatError(f"{path}: malformed stereo file: {exc}") from None
    if len(names) < 2:
        raise FileFormatError(f"{path}: a stereo file needs at least 2 devices, has {len(names)}")
    cov_names, cov = _covariance_entry(d.get("covariance"), path)
    return StereoFile(tuple(names), tuple(models), tuple(stds), tuple(ps), np.array(pstd),
                      float(d.get("rms_px", float("nan"))), d, cov_names, cov)


def _covariance_entry(entry, path):
    """``(names, matrix)`` of a stereo file's optional ``covariance`` entry (``((), None)`` without one)."""
    if entry is None:
        return (), None
    if not isinstance(entry, dict):
        raise FileFormatError(f"{path}: \"covariance\" must be an object {{names, matrix}}, got {type(entry).__name__}")
    names = entry.get("names")
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)
            and len(set(names)) == len(names)):
        raise FileFormatError(f"{path}: covariance.names must be a non-empty list of distinct strings")
    try:
        C = np.array(entry.get("matrix"), float)
    except (TypeError, ValueError):
        raise FileFormatError(f"{path}: covariance.matrix must be a {len(names)}x{len(names)} list of numbers") from None
    if C.shape != (len(names), len(names)) or not np.all(np.isfinite(C)):
        raise FileFormatError(f"{path}: covariance.matrix must be {len(names)}x{len(names)} finite numbers, "
                              f"got shape {C.shape}")
    if np.abs(C - C.T).max() > 1e-9 * max(np.abs(C).max(), 1e-300) or np.any(np.diag(C) < 0):
        raise FileFormatError(f"{path}: covariance.matrix is not a covariance (not symmetric, or a negative variance)")
    return tuple(names), C


def read_stereo(path) -> StereoFile:
    """Read a ``sightline.stereo/1`` file.

    Parameters
    ----------
    path : str or os.PathLike
        The JSON file written by :func:`write_stereo`.

    Returns
    -------
    StereoFile
        The devices' models, their std, the poses relative to the first device and the whole document.

    Raises
    ------
    FileFormatError : missing, unreadable or malformed file.
    """
    return stereo_from_document(load_json(path, "stereo file"), path)


def rectify(model1: CameraModel, model2: CameraModel, second_from_first: Pose, alpha: float = -1.0) -> dict:
    """The OpenCV stereo matrices of a calibrated pair.

    Parameters
    ----------
    model1, model2 : OpenCV-compatible models (pinhole … opencv8) of the two devices. ``cv2.stereoRectify``
        takes one image size: the first device's is used (for a camera and a projector of different sizes the
        rectified views are laid out for the camera's image).
    second_from_first : the second camera's pose relative to the first (``x2 = R x1 + T``).
    alpha : ``cv2.stereoRectify``'s free scaling (−1: OpenCV's default).

    Returns
    -------
    dict with ``K1 D1 K2 D2 R T E F R1 R2 P1 P2 Q`` (float64 arrays) and ``image_size``.

    Raises
    ------
    ExportError : a model OpenCV cannot express.
    """
    import cv2

    for m in (model1, model2):
        _check_exportable(m, "opencv-stereo")
    K1, K2 = np.array(model1.K, float), np.array(model2.K, float)
    D1, D2 = model1.opencv_distortion().reshape(1, -1), model2.opencv_distortion().reshape(1, -1)
    R = np.array(second_from_first.R, float)
    T = np.array(second_from_first.t, float).reshape(3, 1)
    Tx = np.array([[0, -T[2, 0], T[1, 0]], [T[2, 0], 0, -T[0, 0]], [-T[1, 0], T[0, 0], 0]])
    E = Tx @ R
    F = np.linalg.inv(K2).T @ E @ np.linalg.inv(K1)
    F = F / F[2, 2] if abs(F[2, 2]) > 1e-300 else F
    size = (int(model1.image_size[0]), int(model1.image_size[1]))
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, size, R, T, alpha=alpha)
    return {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": R, "T": T, "E": E, "F": F, "R1": R1, "R2": R2,
            "P1": P1, "P2": P2, "Q": Q, "image_size": size,
            "image_size2": (int(model2.image_size[0]), int(model2.image_size[1]))}


def _pair(sf: StereoFile, first: int, second: int):
    if not (0 <= first < len(sf.names) and 0 <= second < len(sf.names)) or first == second:
        raise ExportError(f"devices {first}, {second}: need two different devices of {len(sf.names)}")
    rel = sf.poses[second] @ sf.poses[first].inverse()
    return rectify(sf.models[first], sf.models[second], rel)


def opencv_stereo_yaml_text(sf: StereoFile, first: int = 0, second: int = 1) -> str:
    """OpenCV FileStorage YAML with ``image_width image_height K1 D1 K2 D2 R T E F R1 R2 P1 P2 Q`` (written
    through ``cv2.FileStorage``, so OpenCV reads it by construction) and the device names.

    Parameters
    ----------
    sf : the stereo file.
    first, second : the devices of the pair (default the first two).

    Returns
    -------
    str : the YAML document.
    """
    import cv2

    m = _pair(sf, first, second)
    fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", m["image_size"][0])
    fs.write("image_height", m["image_size"][1])
    for k in ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
        fs.write(k, np.ascontiguousarray(m[k], np.float64))
    if m["image_size2"] != m["image_size"]:
        fs.write("image_width2", m["image_size2"][0])
        fs.write("image_height2", m["image_size2"][1])
    fs.write("name1", str(sf.names[first]))
    fs.write("name2", str(sf.names[second]))
    return _release_with_provenance(fs)


def ros_stereo_texts(sf: StereoFile, first: int = 0, second: int = 1) -> tuple[str, str]:
    """ROS ``camera_info`` YAML of the left (``first``) and right (``second``) camera, with the rectification
    (``R1``/``R2``) and projection (``P1``/``P2``, the right one holding ``−fx·baseline``) matrices.

    Parameters
    ----------
    sf : the stereo file.
    first, second : the devices of the pair.

    Returns
    -------
    (left, right) : the two YAML documents.
    """
    m = _pair(sf, first, second)

    def doc(i, K, D, R, P):
        name = sf.names[i]
        size = tuple(int(s) for s in sf.models[i].image_size)
        name = name if _PLAIN_NAME.match(name) else '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'

        def matrix(key, a):
            a = np.atleast_2d(a)
            return f"{key}:\n  rows: {a.shape[0]}\n  cols: {a.shape[1]}\n  data: [{', '.join(_num(v) for v in a.ravel())}]\n"

        D = np.asarray(D).reshape(1, -1)
        return (f"# {_provenance_line()}\n"
                f"image_width: {size[0]}\nimage_height: {size[1]}\ncamera_name: {name}\n"
                + matrix("camera_matrix", K)
                + f"distortion_model: {'plumb_bob' if D.size <= 5 else 'rational_polynomial'}\n"
                + matrix("distortion_coefficients", D) + matrix("rectification_matrix", R)
                + matrix("projection_matrix", P))

    return (doc(first, m["K1"], m["D1"], m["R1"], m["P1"]), doc(second, m["K2"], m["D2"], m["R2"], m["P2"]))


def export_stereo(sf: StereoFile, fmt: str, path) -> list[Path]:
    """Export the first two devices of a stereo file.

    Parameters
    ----------
    sf : the stereo file.
    fmt : ``opencv-stereo`` (``path`` is the YAML file) or ``ros-stereo`` (``path`` is a folder that receives
        ``left.yaml`` and ``right.yaml``).
    path : where to write.

    Returns
    -------
    list of Path : the files written.

    Raises
    ------
    ExportError : unknown format, or models OpenCV cannot express.
    """
    if fmt == "opencv-stereo":
        return [atomic_write_text(path, opencv_stereo_yaml_text(sf))]
    if fmt == "ros-stereo":
        left, right = ros_stereo_texts(sf)
        folder = Path(path)
        if folder.exists() and not folder.is_dir():
            raise ExportError(f"ros-stereo writes left.yaml and right.yaml into a folder; {folder} is a file")
        return [atomic_write_text(folder / "left.yaml", left), atomic_write_text(folder / "right.yaml", right)]
    raise ExportError(f"unknown stereo export format {fmt!r}; known: {', '.join(STEREO_FORMATS)}")
