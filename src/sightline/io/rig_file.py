"""Rig files (``sightline.rig/1``): every camera of a unit with its model and its pose in the world frame.

Layout (JSON)::

    {"schema": "sightline.rig/1", "provenance": {...}, "world": "...", "target": "dots:5x5:5:2.5mm",
     "cameras": [{"name": "cam1", "camera": {model, image_size, parameters},
                  "R_cam_world": [[...]], "t_cam_world": [...], "R_world_cam": [[...]], "center_world": [...],
                  "center_std": [...], "rms_px": ...}, ...],
     "projector": {"camera": {...}, "R_proj_world": [[...]], "t_proj_world": [...], "center_world": [...]},
     "covariance": {"names": ["cam1.fx", ..., "cam1.pose.rx", ...], "matrix": [[...]]}}

``R_cam_world``, ``t_cam_world`` map world points into the camera (docs/conventions.md);
``R_world_cam`` and ``center_world`` are the camera-to-world transform (redundant, for readers).
The optional ``projector`` entry (added by ``calibrate-projector`` and ``synth fringe``) holds the
projector ← world pose under ``R_proj_world``, ``t_proj_world``; files written before that key
existed hold it under ``R_cam_world``, ``t_cam_world``, which is still read.
The optional ``covariance`` entry (``calibrate-rig`` with camera files that hold one, ``refine-rig`` of
such a file; older files have none; ``calibrate-projector`` of a file with one adds the projector's
parameters) is the joint covariance of every camera's free intrinsics and pose
``cam_from_world`` (rotation vector of ``R_cam_world`` and ``t_cam_world``), for the calibration share
of a scan's per-point sigma (:func:`read_scan_covariance`, docs/uncertainty.md).
"""

from __future__ import annotations

import numpy as np

from sightline.errors import FileFormatError, ModelError, SightlineError
from sightline.geometry.pose import Pose
from sightline.io._jsonfile import load_json
from sightline.io.atomic import atomic_write_json, provenance
from sightline.models import CameraModel, PosedCamera

SCHEMA = "sightline.rig/1"


def _pose_entry(pc: PosedCamera, rkey: str, tkey: str) -> dict:
    R = np.asarray(pc.cam_from_world.R, float)
    t = np.asarray(pc.cam_from_world.t, float)
    return {rkey: R.tolist(), tkey: t.tolist()}


def write_rig(path, rig, extra: dict | None = None, *, projector: PosedCamera | None = None):
    """Write a rig file atomically, with provenance.

    Parameters
    ----------
    path : output file.
    rig : a :class:`sightline.calibrate.rig.RigCalibration` (its per-camera ``center_std`` and ``rms``
        are written too), anything with ``cameras`` (and optionally ``target``), or a sequence of
        :class:`sightline.models.PosedCamera`.
    extra : more top-level entries.
    projector : a calibrated (or true) projector, written as the top-level ``projector`` entry
        (``R_proj_world``, ``t_proj_world``).

    Returns
    -------
    pathlib.Path : the written file.
    """
    cameras = list(getattr(rig, "cameras", rig))
    covariance = getattr(rig, "covariance", None)
    center_std = tuple(getattr(rig, "center_std", ()) or ())
    rms = tuple(getattr(rig, "rms", ()) or ())
    cams = []
    for i, c in enumerate(cameras):
        if not isinstance(c, PosedCamera):
            raise SightlineError(f"write_rig: camera {i} is a {type(c).__name__}, not a PosedCamera")
        R = np.asarray(c.cam_from_world.R, float)
        d = {"name": c.name, "camera": c.model.to_dict(), **_pose_entry(c, "R_cam_world", "t_cam_world"),
             "R_world_cam": R.T.tolist(), "center_world": c.center.tolist()}
        if i < len(center_std):
            d["center_std"] = list(map(float, center_std[i]))
        if i < len(rms):
            d["rms_px"] = float(rms[i])
        cams.append(d)
    target = getattr(rig, "target", None)
    doc = {"schema": SCHEMA, "provenance": provenance(), "world": "target frame of the simultaneous view",
           "target": target.spec() if target is not None else None, "cameras": cams}
    if covariance is not None:
        cn, cm = covariance
        cm = np.asarray(cm, float)
        if not np.all(np.isfinite(cm)) or cm.shape != (len(cn), len(cn)):
            raise SightlineError(f"write_rig: the covariance must be a finite {len(cn)}x{len(cn)} matrix for its "
                                 f"names, got shape {cm.shape}")
        doc["covariance"] = {"names": [str(n) for n in cn], "matrix": cm.tolist()}
    if extra:
        doc.update(extra)
    if projector is not None:
        doc["projector"] = {"camera": projector.model.to_dict(),
                            **_pose_entry(projector, "R_proj_world", "t_proj_world"),
                            "center_world": projector.center.tolist(),
                            "note": "the projector as an inverse camera (pose projector <- world)"}
    return atomic_write_json(path, doc)


def _read_pose(path, entry: dict, what: str, keys) -> Pose:
    rk, tk = next(((r, t) for r, t in keys if r in entry), keys[0])
    R = np.array(entry[rk], float).reshape(3, 3)
    t = np.array(entry[tk], float).reshape(3)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise FileFormatError(f"{path}: {what} has a non-finite pose")
    if abs(np.linalg.det(R) - 1) > 1e-6 or np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
        raise FileFormatError(f"{path}: {what}: {rk} is not a rotation")
    return Pose(R, t)


def read_rig(path) -> list[PosedCamera]:
    """Read the cameras of a rig file.

    Parameters
    ----------
    path : a ``sightline.rig/1`` file.

    Returns
    -------
    list of :class:`sightline.models.PosedCamera` (named; pose ``cam_from_world``).

    Raises
    ------
    FileFormatError : not a sightline.rig/1 file, or malformed.
    """
    doc = load_json(path, "rig file")
    if doc.get("schema") != SCHEMA:
        raise FileFormatError(f"{path}: not a {SCHEMA} file (schema {doc.get('schema')!r})")
    out = []
    cams = doc.get("cameras")
    if not isinstance(cams, list) or not cams:
        raise FileFormatError(f"{path}: \"cameras\" must be a non-empty list of cameras, got {cams!r:.60}")
    seen = set()
    for i, c in enumerate(cams):
        if not isinstance(c, dict):
            raise FileFormatError(f"{path}: cameras[{i}] must be an object, got {type(c).__name__}")
        name = c.get("name")
        if not isinstance(name, str) or not name:
            raise FileFormatError(f"{path}: cameras[{i}].name must be a non-empty string, got {name!r}")
        if name in seen:
            raise FileFormatError(f"{path}: camera name {name!r} appears twice; names must be unique")
        seen.add(name)
        try:
            pose = _read_pose(path, c, f"camera {name!r}", (("R_cam_world", "t_cam_world"),))
            out.append(PosedCamera(CameraModel.from_dict(c["camera"]), pose, name))
        except (KeyError, TypeError, ValueError, ModelError, SightlineError) as exc:
            if isinstance(exc, FileFormatError):
                raise
            raise FileFormatError(f"{path}: camera {name!r}: malformed entry ({exc})") from None
    return out


def read_projector(path) -> PosedCamera | None:
    """Read the optional projector entry of a rig file.

    Parameters
    ----------
    path : a ``sightline.rig/1`` file.

    Returns
    -------
    :class:`sightline.models.PosedCamera` named ``"projector"`` (pose projector ← world, read from
    ``R_proj_world``/``t_proj_world`` or, in older files, ``R_cam_world``/``t_cam_world``), or None.

    Raises
    ------
    FileFormatError : a malformed projector entry.
    """
    doc = load_json(path, "rig file")
    p = doc.get("projector")
    if not p:
        return None
    try:
        pose = _read_pose(path, p, "the projector", (("R_proj_world", "t_proj_world"), ("R_cam_world", "t_cam_world")))
        return PosedCamera(CameraModel.from_dict(p["camera"]), pose, "projector")
    except (KeyError, TypeError, ValueError, ModelError, SightlineError) as exc:
        if isinstance(exc, FileFormatError):
            raise
        raise FileFormatError(f"{path}: malformed projector entry ({exc})") from None


def read_scan_rig(path):
    """The cameras and projector of a rig file or of a ``sightline.stereo/1`` file (``calibrate-stereo`` /
    ``calibrate-procam`` output), as a rig.

    A stereo file's devices become posed cameras in the first device's frame (its ``poses`` are
    ``device_from_first``); a device named ``projector`` (``calibrate-procam`` names its devices
    ``camera`` and ``projector``) is the projector, the others are cameras. World units are the
    board's (the target's square size).

    Parameters
    ----------
    path : a ``sightline.rig/1`` or ``sightline.stereo/1`` file.

    Returns
    -------
    names : list of camera names; cameras : list of :class:`~sightline.models.PosedCamera`;
    projector : :class:`~sightline.models.PosedCamera` named ``"projector"``, or None.

    Raises
    ------
    FileFormatError : neither schema, or malformed.
    """
    doc = load_json(path, "rig file")
    if isinstance(doc, dict) and doc.get("schema") == "sightline.stereo/1":
        from sightline.io.stereo_file import stereo_from_document

        sf = stereo_from_document(doc, path)
        cams, proj = [], None
        for name, model, pose in zip(sf.names, sf.models, sf.poses):
            pc = PosedCamera(model, pose, str(name))
            if str(name) == "projector" and proj is None:
                proj = pc
            else:
                cams.append(pc)
        if not cams:
            raise FileFormatError(f"{path}: the stereo file has no camera besides the projector")
        return [c.name for c in cams], cams, proj
    cams = read_rig(path)
    return [c.name for c in cams], cams, read_projector(path)


def read_scan_covariance(path):
    """The calibration covariance a scan's rig file holds, for the per-point sigma of ``scan``.

    A ``sightline.stereo/1`` file (``calibrate-procam`` / ``calibrate-stereo``) written since the
    ``covariance`` entry exists holds the joint covariance of every device's intrinsics and pose
    (:mod:`sightline.io.stereo_file`); its names are ``"<device>.<parameter>"`` and
    ``"<device>.pose.<component>"``, the devices named as :func:`read_scan_rig` names them. A rig file
    (``sightline.rig/1``) holds one when ``calibrate-rig`` had camera files with a covariance: every
    camera's intrinsics and its pose solved with them held (names as above, docs/uncertainty.md);
    ``refine-rig`` carries it through its re-solve; ``calibrate-projector`` adds the projector's
    parameters (:func:`sightline.calibrate.projector.projector_covariance`); older rig files hold none.

    Parameters
    ----------
    path : a ``sightline.rig/1`` or ``sightline.stereo/1`` file.

    Returns
    -------
    ``(names, matrix)`` or None (no covariance in the file).

    Raises
    ------
    FileFormatError : a malformed file or covariance entry.
    """
    doc = load_json(path, "rig file")
    if isinstance(doc, dict) and doc.get("schema") == "sightline.stereo/1":
        from sightline.io.stereo_file import stereo_from_document

        sf = stereo_from_document(doc, path)
        return None if sf.covariance is None else (sf.covariance_names, sf.covariance)
    c = doc.get("covariance") if isinstance(doc, dict) else None
    if c is None:
        return None
    try:
        if not isinstance(c["names"], list):
            raise TypeError("names must be a list")
        names = tuple(c["names"])
        mat = np.array(c["matrix"], dtype=float) if names else np.zeros((0, 0))
        if not all(isinstance(n, str) for n in names):
            raise TypeError("names must be strings")
        if mat.shape != (len(names), len(names)):
            raise ValueError(f"the matrix is {'x'.join(map(str, mat.shape))}")
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: \"covariance\" must be {{\"names\": [...], \"matrix\": [[...]]}}, an "
                              f"n x n matrix of numbers for its n names ({exc})") from None
    scale = max(1.0, float(np.abs(mat).max(initial=0.0)))
    if not np.all(np.isfinite(mat)) or np.abs(mat - mat.T).max(initial=0.0) > 1e-9 * scale:
        raise FileFormatError(f"{path}: the covariance matrix must be finite and symmetric")
    return names, mat
