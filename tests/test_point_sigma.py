"""Per-point std of fringe scans and laser profiles (issue 16 item 4): first-order propagation vs Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.geometry import Pose
from sightline.measure.correspondences import Correspondences
from sightline.measure.triangulate import cloud_sigma, estimate_pixel_std, point_covariance, triangulate
from sightline.models import CameraModel, PosedCamera


def _rig():
    cams = []
    for i, (x, ry) in enumerate(((-150.0, -0.2), (150.0, 0.2), (0.0, 0.0))):
        m = CameraModel.create("opencv5", (640, 480), fx=800 + 40 * i, fy=800 + 40 * i, cx=320, cy=240, k1=-0.05)
        R = Pose.from_rvec([0.0, ry, 0.0], [0, 0, 0]).R
        cams.append(PosedCamera(m, Pose(R, -R @ np.array([x, 20.0 * i, 0.0])), f"cam{i}"))
    return cams


def _points(rng, n):
    return np.c_[rng.uniform(-80, 80, n), rng.uniform(-60, 60, n), rng.uniform(550, 800, n)]


@pytest.mark.parametrize("k", [2, 3])
def test_fringe_point_sigma_matches_monte_carlo(k):
    rng = np.random.default_rng(4)
    cams = _rig()[:k]
    X = _points(rng, 60)
    pix = np.stack([c.project(X) for c in cams], 1)                        # (M, K, 2)
    sigma_px, T = 0.3, 400
    noisy = pix[None] + sigma_px * rng.standard_normal((T,) + pix.shape)
    M = len(X)
    corr = Correspondences(np.arange(T * M), np.zeros((T * M, 2)), noisy.reshape(T * M, k, 2),
                           np.ones((T * M, k), np.int32), 1.0)
    cloud = triangulate(corr, cams)                                        # the production (table) kernel
    assert len(cloud) == T * M
    err = cloud.points.reshape(T, M, 3) - X[None]
    mc = np.sqrt((err ** 2).sum(-1).mean(0))                               # (M,) Monte Carlo rms 3D error
    exact = triangulate(Correspondences(np.arange(M), np.zeros((M, 2)), pix, np.ones((M, k), np.int32), 1.0), cams)
    sig, cov = cloud_sigma(exact, cams, sigma_px)
    ratio = mc / sig
    assert np.all(np.abs(ratio - 1) < 0.15), (ratio.min(), ratio.max())    # each point within ±15 %
    assert abs(np.mean(ratio) - 1) < 0.03
    # the largest principal std too (depth), pooled over points
    ev = np.linalg.eigh(cov)[1][:, :, -1]
    along = np.einsum("tmi,mi->tm", err, ev)
    assert abs(np.sqrt(np.mean(along ** 2 / np.linalg.eigvalsh(cov)[None, :, -1])) - 1) < 0.05
    # the pixel std from the scan's own residuals
    if k >= 2:
        assert estimate_pixel_std(cloud, cams) == pytest.approx(sigma_px, rel=0.05)


def test_point_covariance_weighted_is_the_inverse_information():
    rng = np.random.default_rng(1)
    D = rng.standard_normal((5, 3, 3))
    s = rng.uniform(0.1, 1.0, (5, 3))
    D /= np.linalg.norm(D, axis=-1, keepdims=True)
    cov = point_covariance(np.zeros((5, 3)), np.zeros((3, 3)), D, s, weights=1 / s ** 2)
    A = np.eye(3) - D[..., :, None] * D[..., None, :]
    info = np.einsum("mk,mkij->mij", 1 / s ** 2, A)
    assert np.allclose(cov, np.linalg.inv(info))
    one = point_covariance(np.zeros((1, 3)), np.zeros((3, 3)), D[:1, :1], s[:1, :1])
    assert np.isnan(one).all()                                             # one ray: undetermined


def test_laser_point_sigma_matches_monte_carlo():
    from sightline.measure.laser import point_sigma
    from sightline.models.laser import LaserSensor

    m = CameraModel.create("opencv5", (640, 480), fx=900, fy=900, cx=320, cy=240, k1=-0.08)
    n = np.array([0.6, 0.0, 0.3])
    n /= np.linalg.norm(n)
    sensor = LaserSensor(m, n, -n @ np.array([0.0, 0.0, 300.0]))
    rng = np.random.default_rng(2)
    px = np.c_[rng.uniform(50, 590, 40), rng.uniform(40, 440, 40)]
    X = sensor.points(px)
    assert np.isfinite(X).all()
    sig, _ = point_sigma(sensor, X, 0.25)
    T = 2000
    noisy = px[None] + 0.25 * rng.standard_normal((T,) + px.shape)
    Xn = sensor.points(noisy.reshape(-1, 2)).reshape(T, len(px), 3)
    mc = np.sqrt(((Xn - X[None]) ** 2).sum(-1).mean(0))
    ratio = mc / sig
    assert np.all(np.abs(ratio - 1) < 0.15), (ratio.min(), ratio.max())
