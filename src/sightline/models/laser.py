"""The line-laser sensor model: a calibrated camera and a light plane in its frame.

A stripe pixel's 3D point is the intersection of its camera ray with the light plane
``n · X + d = 0`` (camera frame, mm). Calibration is :mod:`sightline.calibrate.light_plane`;
measuring (marks, profiles) is :mod:`sightline.measure.laser`; the file is
:mod:`sightline.io.laser_file`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.geometry.rays import ray_plane_intersection


@dataclass(frozen=True)
class LaserSensor:
    """A calibrated line-laser sensor: camera model + light plane (camera frame).

    Parameters
    ----------
    camera : the :class:`~sightline.models.CameraModel`.
    normal : (3,) unit light-plane normal (camera frame).
    offset : ``d`` (mm) of the plane ``n · X + d = 0``.
    camera_std : standard deviations of the camera parameters (name -> std).
    plane_std : ``{"normal": (3,), "normal_deg": float, "offset": float}``.
    method : how the plane was calibrated.
    """

    camera: object                      #: CameraModel
    normal: np.ndarray                  #: (3,) unit light-plane normal
    offset: float                       #: d (mm): n · X + d = 0
    camera_std: dict = field(default_factory=dict)
    plane_std: dict = field(default_factory=dict)   #: {"normal": (3,), "normal_deg": float, "offset": float}
    method: str = "vanishing"

    def points(self, pixels) -> np.ndarray:
        """3D points of stripe pixels: camera ray ∩ light plane.

        Parameters
        ----------
        pixels : (n, 2) pixels (any shape reshapable to it).

        Returns
        -------
        (n, 3) points, camera frame (mm); NaN where the ray is parallel to the plane or meets it behind.
        """
        px = np.asarray(pixels, float).reshape(-1, 2)
        rays = self.camera.unproject(px)
        X, s = ray_plane_intersection(np.zeros(3), rays, self.normal, self.offset)
        X[~(s > 0)] = np.nan
        return X


__all__ = ["LaserSensor"]
