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
    for i, pose in enumerate(random_views(cam, BOARD, 9, seed=7)):
        img = render_target(cam, pose, BOARD, supersample=3, blur=0.7, noise=1.0, seed=i)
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
    ids, px = true_pixels(cam, pose, board)
    assert len(ids) == board.n_features
    img = render_target(cam, pose, board, supersample=3, dtype=np.float32)
    # square centers: dark where the pattern is black, bright where white
    s = board.square
    cx, cy = np.meshgrid(np.arange(-0.5, board.cols) * s, np.arange(-0.5, board.rows) * s)
    centers = np.c_[cx.ravel(), cy.ravel(), np.zeros(cx.size)]
    uv = cam.project(pose.apply(centers))
    grey = img[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    black = board.color(centers[:, 0], centers[:, 1]) < 0.5
    assert black.any() and (~black).any()
    assert grey[black].max() < 0.35 * 255 and grey[~black].min() > 0.65 * 255


# ---------------------------------------------------------------- > 200° lenses: the wide-angle closed-form start
from sightline.calibrate.camera import initial_model  # noqa: E402
from sightline.detect.images import detect_images  # noqa: E402
from sightline.synth.render import true_pixels  # noqa: E402

WIDE_SIZE = (640, 480)
WIDE_BOARD = Checkerboard(9, 6, 25.0)
WIDE_TRUTH = {
    # f = 210 px on 640×480: the image corners are 109° off the axis (a 218° diagonal field)
    "fisheye": dict(fx=210.0, fy=211.0, cx=322.0, cy=238.0, k1=-0.02, k2=0.004, k3=-0.001, k4=0.0002),
    "ds": dict(fx=150.0, fy=151.0, cx=322.0, cy=238.0, xi=-0.1, alpha=0.58),
}


def wide_truth(name):
    return CameraModel.create(name, WIDE_SIZE, **WIDE_TRUTH[name])


@pytest.mark.parametrize("name", ["fisheye", "ds"])
def test_closed_form_start_finds_the_focal_length(name):
    m = wide_truth(name)
    obs, _ = synthetic_observations(m, WIDE_BOARD, random_views(m, WIDE_BOARD, 10, seed=4), noise=0.2, seed=5)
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
    m = wide_truth(name)
    views = random_views(m, WIDE_BOARD, 14, seed=1, fill=(0.2, 0.5), tilt_range_deg=(10, 50))
    paths = []
    for i, pose in enumerate(views):
        p = tmp_path / f"v{i:02d}.png"
        cv2.imwrite(str(p), render_target(m, pose, WIDE_BOARD, supersample=3, blur=0.7, noise=1.0, seed=i))
        paths.append(p)
    widest = max(np.degrees(np.arccos(m.unproject(true_pixels(m, pose, WIDE_BOARD)[1])[:, 2])).max()
                 for pose in views)
    assert widest > 60
    obs = detect_images(paths, WIDE_BOARD)
    assert len(obs.views) >= 7                   # the chessboard finder misses some strongly distorted views
    cal = calibrate_camera(obs, name)
    assert cal.converged and cal.rms < 0.1
    for k in m.param_names:
        if cal.std[k] > 0:
            assert abs(cal.model.get(k) - m.get(k)) <= 3 * cal.std[k], (k, cal.model.get(k), m.get(k), cal.std[k])


def test_boards_near_90_degrees_start_on_the_right_side():
    """Boards whose middle is 60–100° off the axis, some with their origin corner behind the camera, calibrate."""
    from sightline.geometry import Pose, matrix_from_rotvec, rotvec_from_matrix

    m = wide_truth("fisheye")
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
        pose = Pose.from_rvec(rotvec_from_matrix(R), c - R @ mid)
        if (len(poses) % 3 or pose.t[2] < 0) and len(true_pixels(m, pose, WIDE_BOARD, margin=8)[0]) == WIDE_BOARD.n_features:
            poses.append(pose)                           # every third view: the board origin beyond 90°
    obs, _ = synthetic_observations(m, WIDE_BOARD, poses, noise=0.1, seed=8)
    cal = calibrate_camera(obs, "fisheye")
    assert cal.converged and cal.rms < 0.2
    assert abs(cal.model.get("fx") - m.get("fx")) <= 3 * cal.std["fx"] + 1e-9
