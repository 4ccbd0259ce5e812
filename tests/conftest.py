"""Shared test helpers: a seeded planar calibration scene (kept small on purpose).

``planar_scene`` is a factory fixture: ``planar_scene(seed, n_views=15, noise=0.2)`` projects the
corners of a 9×6, 30 mm checkerboard through a known ``opencv5`` camera in random, well-spread poses
(the whole board inside the image) and returns a :class:`Scene`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from sightline.geometry import matrix_from_rotvec
from sightline.models import CameraModel
from sightline.targets import Checkerboard

IMAGE_SIZE = (1280, 960)
TRUE_CAMERA = CameraModel.create("opencv5", IMAGE_SIZE, fx=900.0, fy=905.0, cx=645.0, cy=478.0,
                                 k1=-0.25, k2=0.08, p1=1.0e-3, p2=-5.0e-4, k3=-0.01)


@dataclass
class Scene:
    camera: CameraModel
    target: Checkerboard
    rvecs: np.ndarray        #: (V, 3) R_cam_target
    tvecs: np.ndarray        #: (V, 3) t_cam_target
    points: np.ndarray       #: (N, 3) target points of every observation
    view_index: np.ndarray   #: (N,)
    pixels: np.ndarray       #: (N, 2) noisy observations
    exact: np.ndarray        #: (N, 2) noise-free projections


def random_board_poses(camera, target, n_views, rng, tilt=0.6, in_plane=0.4, distance=(420.0, 700.0),
                       parallel=False):
    """Poses that keep the whole board in the image; ``parallel``: no tilt (fronto-parallel views)."""
    pts = target.points()
    centre = pts.mean(0)
    w, h = camera.image_size
    rvecs, tvecs = [], []
    while len(rvecs) < n_views:
        if parallel:
            rv = np.array([0.0, 0.0, rng.uniform(-in_plane, in_plane)])
        else:
            rv = np.r_[rng.uniform(-tilt, tilt, 2), rng.uniform(-in_plane, in_plane)]
        d = rng.uniform(*distance)
        c_cam = np.array([rng.uniform(-0.2, 0.2) * d, rng.uniform(-0.15, 0.15) * d, d])
        t = c_cam - matrix_from_rotvec(rv) @ centre
        uv = camera.project(pts, rv, t)
        if np.all(np.isfinite(uv)) and np.all((uv > 5) & (uv < np.array([w, h]) - 6)):
            rvecs.append(rv)
            tvecs.append(t)
    return np.array(rvecs), np.array(tvecs)


def make_scene(seed, n_views=15, noise=0.2, camera=TRUE_CAMERA, target=None, parallel=False):
    rng = np.random.default_rng(seed)
    target = target or Checkerboard(9, 6, 30.0)
    rvecs, tvecs = random_board_poses(camera, target, n_views, rng, parallel=parallel)
    P = target.points()
    view_index = np.repeat(np.arange(n_views), len(P))
    points = np.tile(P, (n_views, 1))
    exact = camera.project(points, rvecs[view_index], tvecs[view_index])
    pixels = exact + noise * rng.standard_normal(exact.shape)
    return Scene(camera, target, rvecs, tvecs, points, view_index, pixels, exact)


@pytest.fixture
def planar_scene():
    return make_scene
