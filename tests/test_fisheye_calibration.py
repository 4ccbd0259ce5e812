"""Calibration of wide-angle cameras (``fisheye``, ``ds``): the closed-form start and rendered images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sightline.calibrate.camera import calibrate_camera, initial_model
from sightline.detect.images import detect_images
from sightline.models import CameraModel
from sightline.synth.dataset import synthetic_observations
from sightline.synth.render import render_target, true_pixels
from sightline.synth.views import random_views
from sightline.targets.planar import Checkerboard

SIZE = (640, 480)
TARGET = Checkerboard(9, 6, 25.0)
TRUTH = {
    # f = 210 px on 640×480: the image corners are 109° off the axis (a 218° diagonal field)
    "fisheye": dict(fx=210.0, fy=211.0, cx=322.0, cy=238.0, k1=-0.02, k2=0.004, k3=-0.001, k4=0.0002),
    "ds": dict(fx=150.0, fy=151.0, cx=322.0, cy=238.0, xi=-0.1, alpha=0.58),
}


def truth(name):
    return CameraModel.create(name, SIZE, **TRUTH[name])


@pytest.mark.parametrize("name", ["fisheye", "ds"])
def test_closed_form_start_finds_the_focal_length(name):
    m = truth(name)
    obs, _ = synthetic_observations(m, TARGET, random_views(m, TARGET, 10, seed=4), noise=0.2, seed=5)
    cam, rvecs, tvecs = initial_model(obs, name)
    assert cam.name == name
    assert abs(cam.get("fx") / m.get("fx") - 1) < 0.1
    assert np.all(tvecs[:, 2] > 0)
    cal = calibrate_camera(obs, name)
    assert cal.converged and cal.rms < 0.4
    z = [(cal.model.get(k) - m.get(k)) / cal.std[k] for k in m.param_names if cal.std[k] > 0]
    assert np.max(np.abs(z)) < 4.0


@pytest.mark.parametrize("name", ["fisheye", "ds"])
def test_calibration_from_rendered_wide_images_recovers_truth(name, tmp_path):
    """Checkerboards rendered through a > 200° lens, detected by detect_images, calibrated within 3σ."""
    m = truth(name)
    views = random_views(m, TARGET, 14, seed=1, fill=(0.2, 0.5), tilt_range_deg=(10, 50))
    paths = []
    for i, (rv, tv) in enumerate(views):
        p = tmp_path / f"v{i:02d}.png"
        cv2.imwrite(str(p), render_target(m, rv, tv, TARGET, supersample=3, blur=0.7, noise=1.0, seed=i))
        paths.append(p)
    widest = max(np.degrees(np.arccos(m.unproject(true_pixels(m, rv, tv, TARGET)[1])[:, 2])).max()
                 for rv, tv in views)
    assert widest > 60
    obs = detect_images(paths, TARGET)
    assert len(obs.views) >= 7                   # the chessboard finder misses some strongly distorted views
    cal = calibrate_camera(obs, name)
    assert cal.converged and cal.rms < 0.1
    for k in m.param_names:
        if cal.std[k] > 0:
            assert abs(cal.model.get(k) - m.get(k)) <= 3 * cal.std[k], (k, cal.model.get(k), m.get(k), cal.std[k])


def test_boards_near_90_degrees_start_on_the_right_side():
    """Boards whose middle is 60–100° off the axis, some with their origin corner behind the camera, calibrate."""
    from sightline.geometry import matrix_from_rotvec, rotvec_from_matrix

    m = truth("fisheye")
    rng = np.random.default_rng(7)
    mid = np.array([100.0, 62.5, 0.0])
    poses = []
    while len(poses) < 12:
        a, phi = np.deg2rad(rng.uniform(60, 100)), rng.uniform(0, 2 * np.pi)
        c = rng.uniform(200, 350) * np.array([np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), np.cos(a)])
        z = c / np.linalg.norm(c)
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], 1) @ matrix_from_rotvec(np.array([0, 0, rng.uniform(-np.pi, np.pi)]))
        rv, tv = rotvec_from_matrix(R), c - R @ mid
        if (len(poses) % 3 or tv[2] < 0) and len(true_pixels(m, rv, tv, TARGET, margin=8)[0]) == TARGET.n_features:
            poses.append((rv, tv))                           # every third view: the board origin beyond 90°
    obs, _ = synthetic_observations(m, TARGET, poses, noise=0.1, seed=8)
    cal = calibrate_camera(obs, "fisheye")
    assert cal.converged and cal.rms < 0.2
    assert abs(cal.model.get("fx") - m.get("fx")) <= 3 * cal.std["fx"] + 1e-9
