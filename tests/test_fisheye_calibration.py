"""Calibrating the ``fisheye`` model: from rendered images within 3σ, and beside ``cv2.fisheye.calibrate``.

The comparison runs both calibrations on the same observations (projected board corners plus
Gaussian noise) over 20 seeds, in a benign setting and a hard one (a wider lens, five strongly
tilted views filling the image), and counts how often each converges to within 3σ of the truth
(σ: sightline's standard deviations of that seed).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.detect import detect_chessboard
from sightline.models import CameraModel
from sightline.observations import Observations
from sightline.synth import synthetic_observations
from sightline.synth.render import render_target
from sightline.synth.views import random_views
from sightline.targets import Checkerboard

NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
BOARD = Checkerboard(9, 6, 30.0)


def fisheye(size, f):
    w, h = size
    return CameraModel.create("fisheye", size, fx=f, fy=f + 1, cx=(w - 1) / 2 + 2, cy=(h - 1) / 2 - 1.3, k1=0.04,
                              k2=-0.012, k3=0.003, k4=-0.0004)


def test_fisheye_calibration_from_renders_is_within_3_sigma():
    cam = fisheye((480, 360), 172.0)
    views = []
    for i, (r, t) in enumerate(random_views(cam, BOARD, 9, seed=7)):
        img = render_target(cam, r, t, BOARD, supersample=3, blur=0.7, noise=1.0, seed=i)
        try:
            views.append(detect_chessboard(img, BOARD).to_view(f"v{i}"))
        except Exception:                     # a view the finder misses is skipped, as detect does
            continue
    assert len(views) >= 7
    cal = calibrate_camera(Observations(BOARD, cam.image_size, tuple(views)), "fisheye")
    z = {n: (cal.model.get(n) - cam.get(n)) / cal.std[n] for n in NAMES}
    print(f"renders: {len(views)} views, rms {cal.rms:.4f} px; z = " + " ".join(f"{n} {v:+.2f}" for n, v in z.items()))
    assert cal.converged and cal.rms < 0.05
    assert max(abs(v) for v in z.values()) < 3


def _compare(cam, n_views, noise, tilt, fill, seeds=range(20)):
    out = {"sightline": [], "opencv": []}
    for seed in seeds:
        views = random_views(cam, BOARD, n_views, seed=100 + seed, tilt_range_deg=tilt, fill=fill)
        obs, _ = synthetic_observations(cam, BOARD, views, noise=noise, seed=100 + seed)
        cal = calibrate_camera(obs, "fisheye")
        std = np.array([cal.std[n] for n in NAMES])
        out["sightline"].append(np.array([cal.model.get(n) - cam.get(n) for n in NAMES]) / std)
        obj = [BOARD.points(v.ids).reshape(1, -1, 3).astype(np.float64) for v in obs.views]
        img = [v.pixels.reshape(1, -1, 2).astype(np.float64) for v in obs.views]
        try:
            _, K, D, _, _ = cv2.fisheye.calibrate(
                obj, img, cam.image_size, np.zeros((3, 3)), np.zeros((4, 1)),
                flags=cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW,
                criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12))
            got = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D.ravel()])
            out["opencv"].append((got - np.array([cam.get(n) for n in NAMES])) / std)
        except cv2.error:                     # OpenCV gives up (ill-conditioned extrinsics, ...)
            out["opencv"].append(None)
    return out


def _summary(zs):
    ran = [z for z in zs if z is not None]
    within = sum(bool(np.all(np.abs(z) < 3)) for z in ran)
    fx = [abs(z[0]) for z in ran]
    return len(ran), within, (float(np.median(fx)) if fx else float("nan"))


@pytest.mark.parametrize("setting", ["benign", "hard"])
def test_fisheye_beside_cv2_fisheye_calibrate(setting):
    if setting == "benign":
        cam, args = fisheye((640, 480), 230.0), dict(n_views=12, noise=0.2, tilt=(10.0, 45.0), fill=(0.3, 0.8))
    else:
        cam, args = fisheye((640, 480), 160.0), dict(n_views=5, noise=0.3, tilt=(40.0, 65.0), fill=(0.6, 0.95))
    out = _compare(cam, **args)
    for who, zs in out.items():
        ran, within, fx = _summary(zs)
        print(f"{setting} {who}: returned {ran}/20, all 8 parameters within 3 sigma in {within}/20, "
              f"median |fx error| {fx:.3g} sigma")
    z = np.array(out["sightline"])
    assert len(z) == 20
    # sightline: the error over its std is standard normal (coverage of ±3σ per parameter ≥ 97 %)
    assert np.mean(np.abs(z) < 3) >= 0.97
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.4
    ran, within, _ = _summary(out["opencv"])
    if setting == "hard":
        assert within < 20                   # OpenCV's fisheye calibration does fail here


def test_renders_past_90_degrees():
    """A ~200° fisheye sees a board 100-115° off its axis: rendered, and its corners are true_pixels."""
    from sightline.geometry import Pose
    from sightline.synth.render import true_pixels

    cam = CameraModel.create("fisheye", (480, 480), fx=70, fy=70)
    board = Checkerboard(6, 4, 30.0)
    ang = np.radians(115)
    c = 300 * np.array([np.sin(ang), 0, np.cos(ang)])
    z = c / np.linalg.norm(c)                                   # board normal away from the camera
    x = np.cross([0, 1, 0], z)
    x /= np.linalg.norm(x)
    pose = Pose(np.stack([x, np.cross(z, x), z], 1), c - np.stack([x, np.cross(z, x), z], 1) @ [75.0, 45.0, 0])
    q = pose.apply(board.points())
    assert np.degrees(np.arccos(q[:, 2] / np.linalg.norm(q, axis=1))).min() > 100
    ids, px = true_pixels(cam, pose.rvec, pose.t, board)
    assert len(ids) == board.n_features
    img = render_target(cam, pose.rvec, pose.t, board, supersample=3, dtype=np.float32)
    # square centers: dark where the pattern is black, bright where white
    s = board.square
    cx, cy = np.meshgrid(np.arange(-0.5, board.cols) * s, np.arange(-0.5, board.rows) * s)
    centers = np.c_[cx.ravel(), cy.ravel(), np.zeros(cx.size)]
    uv = cam.project(pose.apply(centers))
    grey = img[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    black = board.color(centers[:, 0], centers[:, 1]) < 0.5
    assert black.any() and (~black).any()
    assert grey[black].max() < 0.35 * 255 and grey[~black].min() > 0.65 * 255
