"""``undistort`` and ``rectify``: maps from each model's own projection, for every kind of model.

The acceptance test renders a plate of straight lines through a distorting camera (opencv5,
Scheimpflug, fisheye, double sphere), undistorts it, and measures each drawn line's centre along
its normal (profiles of the Gaussian-smoothed image, so that the sampled centroid is unbiased):
every line must be straight within 0.1 px, while the same lines in the source image are not.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from sightline.cli import main
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.io import write_camera
from sightline.measure.rectify import (optimal_pinhole, read_stereo, remap_tables, stereo_rectify, undistortion)
from sightline.measure.rectify import _blend, _normalized_grid, _rectangles
from sightline.models import CameraModel
from sightline.synth.render import render_target

WHITE = 0.9 * 255


@dataclass(frozen=True)
class LinePlate:
    """A white plate with ``n`` dark lines along x and ``n`` along y, ``width`` wide, every ``pitch`` mm."""

    pitch: float = 25.0
    n: int = 8
    width: float = 5.0

    def color(self, x, y):
        size, p = self.pitch * (self.n + 1), self.pitch
        inner = (x > p / 2) & (x < size - p / 2) & (y > p / 2) & (y < size - p / 2)
        dx = np.abs((x + p / 2) % p - p / 2)
        dy = np.abs((y + p / 2) % p - p / 2)
        return np.where(inner & ((dx < self.width / 2) | (dy < self.width / 2)), 0.0, 1.0)

    def lines(self):
        for k in range(1, self.n + 1):
            yield np.array([0.0, k * self.pitch, 0.0]), np.array([1.0, 0.0, 0.0])
            yield np.array([k * self.pitch, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])


def line_deviation(img, plate, rvec, tvec, to_px, hw=6.0, sigma=1.2):
    """The largest distance (px) of a measured line centre from its line's straight fit, and the lines measured.

    Each line is sampled between the crossing lines; at each sample the centroid of darkness along
    the line's normal (bicubic profile of the image smoothed with a Gaussian of ``sigma`` px) gives
    the centre.
    """
    R = matrix_from_rotvec(rvec)
    img = cv2.GaussianBlur(np.asarray(img, np.float32), (0, 0), sigma)
    h, w = img.shape
    off = np.arange(-hw, hw + 1e-9, 0.25)
    worst, n, p = 0.0, 0, plate.pitch
    for p0, d in plate.lines():
        s = (np.arange(1.5 * p, plate.n * p, p)[:, None] + np.linspace(-0.12, 0.12, 5) * p).ravel()
        uv = to_px((p0 + s[:, None] * d) @ R.T + tvec)
        tang = to_px((p0 + (s[:, None] + 0.01) * d) @ R.T + tvec) - uv
        tang /= np.linalg.norm(tang, axis=1, keepdims=True)
        nrm = np.stack([-tang[:, 1], tang[:, 0]], 1)
        ok = np.isfinite(uv).all(1) & (uv.min(1) > hw + 4) & (uv[:, 0] < w - hw - 5) & (uv[:, 1] < h - hw - 5)
        uv, nrm = uv[ok], nrm[ok]
        if len(uv) < 10:
            continue
        q = uv[:, None, :] + off[None, :, None] * nrm[:, None, :]
        prof = cv2.remap(img, q[..., 0].astype(np.float32), q[..., 1].astype(np.float32), cv2.INTER_CUBIC)
        wt = np.clip(WHITE - prof, 0, None)
        pts = uv + ((wt * off).sum(1) / wt.sum(1))[:, None] * nrm
        m = pts.mean(0)
        _, _, vt = np.linalg.svd(pts - m)
        worst, n = max(worst, float(np.abs((pts - m) @ vt[1]).max())), n + 1
    return worst, n


CAMERAS = {
    "opencv5": (CameraModel.create("opencv5", (480, 360), fx=330, fy=331, cx=241, cy=178, k1=-0.3, k2=0.1,
                                   p1=1e-3, p2=-5e-4), 330.0),
    "scheimpflug": (CameraModel.create("scheimpflug", (480, 360), fx=900, fy=900, cx=236, cy=183, alpha_s=0.05,
                                       beta_s=-0.04, k1=0.6), 900.0),
    "fisheye": (CameraModel.create("fisheye", (800, 600), fx=250, fy=250, cx=400.5, cy=299.5, k1=0.05, k2=-0.01,
                                   k3=0.002, k4=-0.0005), 250.0),
    "ds": (CameraModel.create("ds", (800, 600), fx=233, fy=233, cx=400.5, cy=299.5, xi=-0.2, alpha=0.6), 250.0),
}


@pytest.mark.parametrize("name", list(CAMERAS))
def test_undistorted_lines_are_straight(name):
    m, z = CAMERAS[name]
    plate = LinePlate()
    rvec, tvec = np.array([0.2, -0.25, 0.1]), np.array([-100.0, -100.0, z])
    img = render_target(m, Pose.from_rvec(rvec, tvec), plate, supersample=4, dtype=np.float32)
    u = undistortion(m, alpha=0.0)
    K = u.K
    out = u.apply(img)
    assert out.shape == img.shape and out.dtype == img.dtype

    def ideal(P):
        return (P[:, :2] / P[:, 2:]) @ K[:2, :2].T + K[:2, 2]

    dev, n = line_deviation(out, plate, rvec, tvec, ideal)
    raw, n_raw = line_deviation(img, plate, rvec, tvec, m.project)
    print(f"{name}: max line deviation {raw:.3f} px before, {dev:.4f} px after undistortion ({n} lines)")
    assert n == 16 and n_raw == 16
    assert dev <= 0.1
    assert raw > 2 * dev                                   # the measurement sees curvature


@pytest.mark.parametrize("name", list(CAMERAS))
def test_maps_are_the_models_projection(name):
    m, z = CAMERAS[name]
    u = undistortion(m, alpha=0.5)
    rng = np.random.default_rng(1)
    w, h = m.image_size
    ideal = rng.uniform([0, 0], [w - 1, h - 1], (300, 2))
    P = np.c_[ideal, np.ones(300)] @ np.linalg.inv(u.K).T * z
    src = m.project(P)
    inside = np.isfinite(src).all(1)
    np.testing.assert_allclose(u.points(src), ideal, atol=1e-8)
    f = ideal[inside].astype(np.float32).reshape(1, -1, 2)
    mx = cv2.remap(u.map_x, f[..., 0], f[..., 1], cv2.INTER_LINEAR)[0]
    my = cv2.remap(u.map_y, f[..., 0], f[..., 1], cv2.INTER_LINEAR)[0]
    assert inside.sum() > 100
    assert np.abs(np.stack([mx, my], -1) - src[inside]).max() < 0.01    # float32 tables, bilinear


def test_opencv_models_use_getoptimalnewcameramatrix_and_the_ray_route_agrees():
    m = CAMERAS["opencv5"][0]
    for alpha in (0.0, 0.3, 1.0):
        K = optimal_pinhole(m, alpha)
        ref, _ = cv2.getOptimalNewCameraMatrix(m.K, m.opencv_distortion(), m.image_size, alpha)
        np.testing.assert_array_equal(K, ref)
        inner, outer = _rectangles(_normalized_grid(m, fov_deg=179.9))
        # OpenCV undistorts the grid iteratively (approximately): agreement to 0.05 %
        np.testing.assert_allclose(_blend(inner, outer, m.image_size, alpha), ref, rtol=5e-4)
    # alpha = 1 keeps every source pixel: the source corners map inside the ideal image
    u = undistortion(m, 1.0)
    corners = u.points(np.array([[0, 0], [479, 0], [0, 359], [479, 359]], float))
    assert (corners >= -1).all() and (corners[:, 0] <= 480).all() and (corners[:, 1] <= 360).all()


def test_fisheye_field_is_bounded():
    m = CameraModel.create("fisheye", (640, 480), fx=120, fy=120, k1=0.02)    # ~220° across the diagonal
    for fov in (90.0, 150.0):
        K = optimal_pinhole(m, 1.0, fov_deg=fov)
        half = np.degrees(np.arctan((640 - 1) / 2 / K[0, 0])) * 2
        assert half <= fov + 1e-6
    mx, _ = remap_tables(m, optimal_pinhole(m, 0.0))
    assert np.isfinite(mx).all()


# -------------------------------------------------------------------------------------------- stereo
def _pair(name):
    if name == "opencv":
        left = CameraModel.create("opencv5", (480, 360), fx=400, fy=401, cx=238, cy=181, k1=-0.2, k2=0.05)
        right = CameraModel.create("opencv5", (480, 360), fx=405, fy=404, cx=244, cy=176, k1=-0.18, k2=0.04,
                                   p1=1e-3)
    else:
        left = CameraModel.create("fisheye", (480, 360), fx=200, fy=200, cx=241, cy=178, k1=0.04, k2=-0.01)
        right = CameraModel.create("ds", (480, 360), fx=180, fy=181, cx=238, cy=183, xi=-0.15, alpha=0.58)
    right_from_left = Pose.from_rvec([0.02, -0.05, 0.015], [-120.0, 3.0, -2.0])
    return left, right, right_from_left


@pytest.mark.parametrize("kind", ["opencv", "rays"])
def test_rectified_corners_share_rows(kind):
    left, right, rl = _pair(kind)
    rect = stereo_rectify(left, right, rl, alpha=0.0)
    assert rect.route == kind
    rng = np.random.default_rng(2)
    X = np.c_[rng.uniform(-200, 200, (200, 2)), rng.uniform(400, 1500, 200)]     # left camera frame, mm
    pl, pr = left.project(X), right.project(rl.apply(X))
    ok = np.isfinite(pl).all(1) & np.isfinite(pr).all(1)
    a, b = rect.points(pl[ok], pr[ok])
    assert np.abs(a[:, 1] - b[:, 1]).max() < 1e-6
    # the disparity gives the depth back through Q
    disp = a[:, 0] - b[:, 0]
    h = np.c_[a, disp, np.ones(len(a))] @ rect.Q.T
    depth = h[:, 2] / h[:, 3]
    Xr = X[ok] @ rect.R1.T
    np.testing.assert_allclose(depth, Xr[:, 2], rtol=1e-6)


@pytest.mark.parametrize("kind", ["opencv", "rays"])
def test_rectified_images_share_rows(kind):
    from sightline.detect import detect_chessboard
    from sightline.targets import Checkerboard

    left, right, rl = _pair(kind)
    board = Checkerboard(9, 6, 25.0)
    cam_from_board = Pose.from_rvec([0.15, 0.3, 0.05], [-40.0, -60.0, 450.0])        # left camera
    right_from_board = rl @ cam_from_board
    li = render_target(left, cam_from_board, board, supersample=3)
    ri = render_target(right, right_from_board, board, supersample=3)
    rect = stereo_rectify(left, right, rl, alpha=0.0)
    lo, ro = rect.apply(li, ri)
    dl, dr = detect_chessboard(lo, board), detect_chessboard(ro, board)
    assert np.array_equal(dl.ids, dr.ids)
    dv = np.abs(dl.pixels[:, 1] - dr.pixels[:, 1])
    print(f"{kind}: rectified corner rows differ by median {np.median(dv):.3f} px, max {dv.max():.3f} px")
    assert np.median(dv) < 0.1 and dv.max() < 0.3
    # before rectification they do not
    raw = np.abs(left.project(cam_from_board.apply(board.points()))[:, 1]
                 - right.project(right_from_board.apply(board.points()))[:, 1])
    assert raw.max() > 2


def _stereo_doc(left, right, rl):
    return {"devices": [{"name": "left", **left.to_dict()}, {"name": "right", **right.to_dict()}],
            "poses": [{"name": "right", "R": rl.R.tolist(), "t": rl.t.tolist()}]}


def test_read_stereo(tmp_path):
    left, right, rl = _pair("rays")
    p = tmp_path / "stereo.json"
    p.write_text(json.dumps(_stereo_doc(left, right, rl)))
    lm, rm, pose, names = read_stereo(p)
    assert lm == left and rm == right and pose.allclose(rl, 1e-12) and names == ("left", "right")
    # both devices posed in a rig frame
    rig_from_left = Pose.from_rvec([0.1, 0.2, 0.3], [5.0, 6.0, 7.0])
    doc = _stereo_doc(left, right, rl)
    left_from_rig = rig_from_left.inverse()
    doc["poses"] = [{"name": "left", "R": left_from_rig.rvec.tolist(), "t": left_from_rig.t.tolist()},
                    {"name": "right", "R": (rl @ left_from_rig).R.tolist(), "t": (rl @ left_from_rig).t.tolist()}]
    p.write_text(json.dumps(doc))
    assert read_stereo(p)[2].allclose(rl, 1e-9)


def test_cli_undistort_and_rectify(tmp_path, capsys):
    m, z = CAMERAS["opencv5"]
    write_camera(tmp_path / "cam.json", m)
    img = render_target(m, Pose.from_rvec([0.2, -0.25, 0.1], [-100.0, -100.0, z]), LinePlate(), supersample=2)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    rc = main(["undistort", str(tmp_path / "cam.json"), str(tmp_path / "a.png"), "--out", str(tmp_path / "u"),
               "--alpha", "0.5"])
    assert rc == 0
    out = cv2.imread(str(tmp_path / "u" / "a.png"), cv2.IMREAD_UNCHANGED)
    assert out.shape == img.shape
    np.testing.assert_array_equal(out, undistortion(m, 0.5).apply(img))
    left, right, rl = _pair("opencv")
    (tmp_path / "stereo.json").write_text(json.dumps(_stereo_doc(left, right, rl)))
    li = np.full((360, 480), 128, np.uint8)
    cv2.imwrite(str(tmp_path / "l.png"), li)
    cv2.imwrite(str(tmp_path / "r.png"), li)
    rc = main(["rectify", str(tmp_path / "stereo.json"), str(tmp_path / "l.png"), str(tmp_path / "r.png"),
               "--out", str(tmp_path / "r")])
    assert rc == 0 and (tmp_path / "r" / "l.png").exists() and (tmp_path / "r" / "rectification.json").exists()
    capsys.readouterr()
    # bad input: one error line, exit 2
    (tmp_path / "bad.json").write_text(json.dumps({"devices": [left.to_dict()]}))
    rc = main(["rectify", str(tmp_path / "bad.json"), str(tmp_path / "l.png"), str(tmp_path / "r.png"),
               "--out", str(tmp_path / "r2")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and "two cameras" in err[0]
    rc = main(["undistort", str(tmp_path / "cam.json"), str(tmp_path / "l.png"), "--out", str(tmp_path / "u")])
    assert rc == 0
    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((10, 10), np.uint8))
    rc = main(["undistort", str(tmp_path / "cam.json"), str(tmp_path / "small.png"), "--out", str(tmp_path / "u")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith("error: ") and "10x10" in err[-1]


def test_models_with_an_image_circle_undistort():
    """Pixels outside a model's valid circle (a fisheye polynomial that folds back) are left out, not fatal."""
    m = CameraModel.create("fisheye", (640, 480), fx=150, fy=150, k1=-0.12)   # theta_d peaks at 1.11 rad: 167 px
    assert np.isnan(m.unproject(np.array([[319.5, 0.0], [0.0, 0.0]]))).all()
    for alpha in (0.0, 1.0):
        u = undistortion(m, alpha)
        assert np.isfinite(u.K).all() and u.K[0, 0] > 0 and u.K[1, 1] > 0
        c = u.points(np.array([[319.5, 239.5]]))
        np.testing.assert_allclose(c[0], u.K[:2, 2], atol=1e-9)           # the axis lands on the principal point
    mx, my = u.map_x, u.map_y
    center = (int(round(u.K[1, 2])), int(round(u.K[0, 2])))
    assert abs(mx[center] - 319.5) < 1 and abs(my[center] - 239.5) < 1


def test_cli_image_errors_are_one_line(tmp_path, capsys):
    write_camera(tmp_path / "cam.json", CAMERAS["opencv5"][0])
    (tmp_path / "bad.png").write_text("not an image")
    for name, msg in (("missing.png", "file not found"), ("bad.png", "unreadable or corrupt image")):
        rc = main(["undistort", str(tmp_path / "cam.json"), str(tmp_path / name), "--out", str(tmp_path / "u")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and msg in err[0], err
