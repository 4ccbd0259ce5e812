"""Rig files (``sightline.rig/1``): every camera of a unit with its model and its pose in the world frame.

Layout (JSON)::

    {"schema": "sightline.rig/1", "provenance": {...}, "world": "...", "target": "dots:5x5:5:2.5mm",
     "cameras": [{"name": "cam1", "camera": {model, image_size, parameters},
                  "R_cam_world": [[...]], "t_cam_world": [...], "R_world_cam": [[...]], "center_world": [...],
                  "center_std": [...], "rms_px": ...}, ...]}

``R_cam_world``, ``t_cam_world`` map world points into the camera (docs/conventions.md);
``R_world_cam`` and ``center_world`` are the camera-to-world transform (redundant, for readers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import FileFormatError, ModelError
from sightline.io._jsonfile import load_json
from sightline.io.atomic import atomic_write_json, provenance
from sightline.models import CameraModel

SCHEMA = "sightline.rig/1"


@dataclass(frozen=True)
class RigFileCamera:
    name: str
    model: CameraModel
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray

    @property
    def center(self) -> np.ndarray:
        return -self.R_cam_world.T @ self.t_cam_world


def write_rig(path, rig, extra: dict | None = None):
    """Write a :class:`sightline.calibrate.rig.RigCalibration` (or anything with ``cameras`` of
    ``name, model, R_cam_world, tvec``) atomically, with provenance."""
    cams = []
    for c in rig.cameras:
        R = np.asarray(c.R_cam_world, float)
        t = np.asarray(getattr(c, "tvec", getattr(c, "t_cam_world", None)), float)
        d = {"name": c.name, "camera": c.model.to_dict(), "R_cam_world": R.tolist(), "t_cam_world": t.tolist(),
             "R_world_cam": R.T.tolist(), "center_world": (-R.T @ t).tolist()}
        if hasattr(c, "center_std"):
            d["center_std"] = list(map(float, c.center_std))
        if hasattr(c, "rms"):
            d["rms_px"] = float(c.rms)
        cams.append(d)
    target = getattr(rig, "target", None)
    doc = {"schema": SCHEMA, "provenance": provenance(), "world": "target frame of the simultaneous view",
           "target": target.spec() if target is not None else None, "cameras": cams}
    if extra:
        doc.update(extra)
    return atomic_write_json(path, doc)


def read_rig(path) -> list[RigFileCamera]:
    """Read a rig file → cameras (name, model, R_cam_world, t_cam_world).

    Raises
    ------
    FileFormatError : not a sightline.rig/1 file, or malformed.
    """
    doc = load_json(path, "rig file")
    if doc.get("schema") != SCHEMA:
        raise FileFormatError(f"{path}: not a {SCHEMA} file (schema {doc.get('schema')!r})")
    out = []
    try:
        for c in doc["cameras"]:
            R = np.array(c["R_cam_world"], float).reshape(3, 3)
            t = np.array(c["t_cam_world"], float).reshape(3)
            if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
                raise FileFormatError(f"{path}: camera {c.get('name')!r} has a non-finite pose")
            if abs(np.linalg.det(R) - 1) > 1e-6 or np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
                raise FileFormatError(f"{path}: camera {c.get('name')!r}: R_cam_world is not a rotation")
            out.append(RigFileCamera(str(c["name"]), CameraModel.from_dict(c["camera"]), R, t))
    except (KeyError, TypeError, ValueError, ModelError) as exc:
        if isinstance(exc, FileFormatError):
            raise
        raise FileFormatError(f"{path}: malformed rig file ({exc})") from None
    return out
