"""The renderer and the ray tables through wide projections (``fisheye``, ``ds``) with fields of view ≥ 180°."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.geometry import Pose, rotvec_from_matrix
from sightline.models import CameraModel
from sightline.models.raytable import _RayField, _SplineField, camera_rays, clear_cache, ray_table
from sightline.synth.render import render_coverage, true_pixels
from sightline.targets.planar import Checkerboard

SIZE = (320, 240)


def wide(name):
    """A 320×240 camera whose left and right edges look more than 100° off the axis (> 200° field)."""
    if name == "fisheye":       # f = 80 px: the edges are 114° off the axis
        return CameraModel.create(name, SIZE, fx=80.0, fy=80.4, cx=159.7, cy=119.6, k1=-0.01, k2=0.002)
    return CameraModel.create(name, SIZE, fx=70.0, fy=70.4, cx=159.7, cy=119.6, xi=0.0, alpha=0.55)


def board_beside(angle_deg, distance=120.0):
    """A 9×6 board of 15 mm squares whose center is ``angle_deg`` off the optical axis, facing the camera."""
    t = Checkerboard(9, 6, 15.0)
    a = np.deg2rad(angle_deg)
    c = np.array([np.sin(a), 0.0, np.cos(a)]) * distance
    zb = c / np.linalg.norm(c)
    xb = np.array([0.0, 1.0, 0.0])
    R = np.stack([xb, np.cross(zb, xb), zb], 1)
    return t, Pose.from_rvec(rotvec_from_matrix(R), c - R @ np.array([60.0, 37.5, 0.0]))


@pytest.mark.parametrize("name", ["fisheye", "ds"])
def test_wide_field_has_rays_beyond_90_degrees(name):
    m = wide(name)
    f = ray_table(m).field
    assert isinstance(f, _RayField) and f.spline is not None
    x, y, z = f.grid(np.array([0.0, 159.7]), np.array([119.6]))
    assert z[0, 0] < 0 < z[0, 1]                          # the left edge looks backwards
    r = camera_rays(m, np.array([[0.0, 119.6], [300.2, 17.3]]))
    assert np.allclose(r, m.unproject(np.array([[0.0, 119.6], [300.2, 17.3]])), atol=0, rtol=0)


def test_pinhole_keeps_its_normalized_field():
    m = CameraModel.create("opencv5", SIZE, fx=300, fy=300, cx=160, cy=120, k1=-0.2)
    assert isinstance(ray_table(m).field, _SplineField)


@pytest.mark.parametrize("name", ["fisheye", "ds"])
def test_render_behind_the_image_plane_matches_exact_rays(name):
    """A board 100° off the axis renders, the spline field equals exact unprojection, corners land on the render."""
    m = wide(name)
    t, pose = board_beside(100.0)
    clear_cache()
    c = render_coverage(m, pose, t, supersample=2)
    assert (c < 0.5).mean() > 0.005                        # the board is in the picture
    f = ray_table(m).field
    f.spline, f.bad = None, None                           # force exact per-ray unprojection
    exact = render_coverage(m, pose, t, supersample=2)
    clear_cache()
    assert np.abs(c - exact).max() <= 0.01
    ids, uv = true_pixels(m, pose, t, margin=3)
    assert len(ids) >= 2
    rays = m.unproject(uv)
    assert (rays[:, 2] < 0).any()                          # some corners really are beyond 90°
    # a corner of the checkerboard is a saddle: its 4-neighbourhood holds dark and bright pixels
    for u, v in np.rint(uv).astype(int):
        patch = c[v - 2:v + 3, u - 2:u + 3]
        assert patch.min() < 0.3 and patch.max() > 0.7
