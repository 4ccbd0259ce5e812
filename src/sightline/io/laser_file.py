"""The line-laser sensor file, ``"schema": "sightline.laser-sensor/1"``.

::

    {"schema": "sightline.laser-sensor/1",
     "camera": CameraModel.to_dict(),            # model name, image size, named parameters
     "camera_std": {"fx": σ, ...},               # standard deviations (0 for fixed)
     "light_plane": {"normal": [nx, ny, nz], "offset": d, "normal_std": [3], "normal_std_deg": σ°,
                     "offset_std": σ_mm, "method": "vanishing" | "fit", "frame": "camera",
                     "equation": "normal . X + offset = 0, X in the camera frame (mm)"},
     "method": "vanishing" | "standard",
     "views": [{"name": ..., "rvec": [3], "tvec": [3], "kind": "target" | "stripe"}],
     ...extra keys...,
     "provenance": {...}}

The writer is atomic with provenance; the reader is tolerant of extra keys and raises
:class:`~sightline.errors.FileFormatError` naming the file and the problem.
"""

from __future__ import annotations

import numpy as np

from sightline.errors import FileFormatError, ModelError
from sightline.io._jsonfile import load_json
from sightline.io.atomic import atomic_write_json, provenance
from sightline.models.laser import LaserSensor
from sightline.models import CameraModel

SCHEMA = "sightline.laser-sensor/1"


def laser_sensor_document(sensor: LaserSensor, *, views=(), extra=None) -> dict:
    """The JSON document of a sensor (see the module docstring).

    Parameters
    ----------
    sensor : the :class:`~sightline.models.laser.LaserSensor`.
    views : per-view entries to record.
    extra : more top-level entries.

    Returns
    -------
    dict
    """
    pstd = sensor.plane_std or {}
    doc = {
        "schema": SCHEMA,
        "camera": sensor.camera.to_dict(),
        "camera_std": {k: float(v) for k, v in (sensor.camera_std or {}).items()},
        "light_plane": {"normal": [float(x) for x in sensor.normal], "offset": float(sensor.offset),
                        "normal_std": [float(x) for x in pstd.get("normal", (0.0, 0.0, 0.0))],
                        "normal_std_deg": float(pstd.get("normal_deg", 0.0)),
                        "offset_std": float(pstd.get("offset", 0.0)), "method": pstd.get("method", sensor.method),
                        "frame": "camera", "equation": "normal . X + offset = 0, X in the camera frame (mm)"},
        "method": sensor.method,
        "views": list(views),
    }
    doc.update(extra or {})
    doc["provenance"] = provenance()
    return doc


def write_laser_sensor(path, sensor: LaserSensor, *, views=(), extra=None):
    """Write a sensor as a ``sightline.laser-sensor/1`` file, atomically.

    Parameters
    ----------
    path : output file.
    sensor, views, extra : see :func:`laser_sensor_document`.

    Returns
    -------
    pathlib.Path : the written file.
    """
    return atomic_write_json(path, laser_sensor_document(sensor, views=views, extra=extra))


def read_laser_sensor(path) -> LaserSensor:
    """Read a ``sightline.laser-sensor/1`` file.

    Parameters
    ----------
    path : the file.

    Returns
    -------
    :class:`~sightline.models.laser.LaserSensor` (plane normal normalised).

    Raises
    ------
    FileFormatError : not a laser sensor file, malformed, or a degenerate plane.
    """
    d = load_json(path, "laser sensor")
    if d.get("schema") != SCHEMA:
        raise FileFormatError(f"{path}: not a laser sensor file (schema {d.get('schema')!r}, expected {SCHEMA!r})")
    try:
        cam = CameraModel.from_dict(d["camera"])
        lp = d["light_plane"]
        if not isinstance(lp, dict):
            raise TypeError(f"light_plane must be an object, got {type(lp).__name__}")
        if not (isinstance(lp["normal"], list) and all(_is_number(v) for v in lp["normal"])):
            raise TypeError(f"light_plane.normal must be 3 finite numbers, got {lp['normal']!r:.60}")
        if not _is_number(lp["offset"]):
            raise TypeError(f"light_plane.offset must be a finite number, got {lp['offset']!r:.60}")
        n = np.asarray(lp["normal"], float).reshape(3)
        off = float(lp["offset"])
    except (KeyError, TypeError, ValueError, ModelError) as e:
        raise FileFormatError(f"{path}: malformed laser sensor file: {e}") from None
    if not (np.all(np.isfinite(n)) and np.linalg.norm(n) > 0 and np.isfinite(off)):
        raise FileFormatError(f"{path}: the light plane must have a finite non-zero normal and a finite offset")
    k = np.linalg.norm(n)
    cstd = d.get("camera_std", {})
    if not isinstance(cstd, dict) or not all(_is_number(v) or v is None for v in cstd.values()):
        raise FileFormatError(f"{path}: \"camera_std\" must be an object of numbers (parameter -> std), "
                              f"got {cstd!r:.60}")
    nstd = lp.get("normal_std", [0, 0, 0])
    if not (isinstance(nstd, list) and len(nstd) == 3 and all(_is_number(v) for v in nstd)):
        raise FileFormatError(f"{path}: light_plane.normal_std must be a list of 3 numbers, got {nstd!r:.60}")
    for key in ("normal_std_deg", "offset_std"):
        if key in lp and not _is_number(lp[key]):
            raise FileFormatError(f"{path}: light_plane.{key} must be a number, got {lp[key]!r:.60}")
    return LaserSensor(cam, n / k, off / k, dict(cstd),
                       {"normal": np.asarray(nstd, float),
                        "normal_deg": float(lp.get("normal_std_deg", 0.0)),
                        "offset": float(lp.get("offset_std", 0.0)), "method": str(lp.get("method", "?"))},
                       str(d.get("method", "?")))


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
