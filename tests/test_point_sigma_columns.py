"""Per-point std of column-only one-camera scans (issue 16 item 4): camera ray ∩ projector column surface, the
column's noise and the joint camera–projector covariance carried to each point, against central differences of
the whole intersection and against re-calibrations with fresh noise."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.geometry import Pose
from sightline.measure.triangulate import POSE_COMPONENTS, column_surface_covariance, column_surface_points
from sightline.models import PosedCamera
from sightline.synth.procam import ProcamUnit

from test_point_sigma_calibration import _calibrate, _corners, _devices

POINTS = np.array([[0.0, 0.0, 480.0], [40.0, -30.0, 450.0], [-50.0, 40.0, 520.0], [60.0, 45.0, 560.0]])


@pytest.fixture(scope="module")
def unit_and_corners():
    unit = ProcamUnit()
    return unit, _corners(unit, 6, 1)


def _moved(dev, par, h):
    if par.startswith("pose."):
        v = dev.cam_from_world.vector.copy()
        v[POSE_COMPONENTS.index(par[5:])] += h
        return dev.with_pose(Pose.from_vector(v))
    return dev.with_model(dev.model.replace(**{par: dev.model.as_dict()[par] + h}))


def test_column_jacobian_matches_central_differences(unit_and_corners):
    unit, corners = unit_and_corners
    res = _calibrate(unit, corners, np.random.default_rng(0))
    cam, prj = _devices(res)
    pix, col = cam.project(POINTS), prj.project(POINTS)[:, 0]
    X = column_surface_points(cam, prj, pix, col, iterations=12)
    assert np.allclose(X, POINTS, atol=1e-6)
    names = res.covariance_names
    P = len(names)
    A = np.random.default_rng(3).standard_normal((P, P))
    C = A @ A.T / P
    s_col = 0.3
    pcov, ccov = column_surface_covariance(cam, prj, pix, X, s_col, names, C)
    J = np.empty((len(X), 3, P))
    for j, n in enumerate(names):
        dev, par = n.split(".", 1)
        d0 = {"camera": cam, "projector": prj}[dev]
        h = 1e-6 * max(1.0, abs(d0.model.as_dict().get(par, 1.0)))
        Xs = []
        for s in (1, -1):
            m = _moved(d0, par, s * h)
            c2, p2 = (m, prj) if dev == "camera" else (cam, m)
            Xs.append(column_surface_points(c2, p2, pix, col, iterations=12))
        J[:, :, j] = (Xs[0] - Xs[1]) / (2 * h)
    assert np.allclose(ccov, J @ C @ np.swapaxes(J, 1, 2), rtol=1e-5, atol=1e-12)
    h = 1e-4                                                           # the column's own derivative
    Jc = (column_surface_points(cam, prj, pix, col + h, iterations=12)
          - column_surface_points(cam, prj, pix, col - h, iterations=12)) / (2 * h)
    assert np.allclose(pcov, s_col ** 2 * Jc[:, :, None] * Jc[:, None, :], rtol=1e-6, atol=1e-12)
    assert column_surface_covariance(cam, prj, pix, X, s_col)[1] is None
    # batches of 3 points give the same figures as one batch (the docstring's claim)
    small = column_surface_covariance(cam, prj, pix, X, s_col, names, C, chunk=3)
    assert len(X) > 3 and np.allclose(small[0], pcov, rtol=1e-12, atol=0) and np.allclose(small[1], ccov, rtol=1e-12, atol=0)


def test_column_sigma_matches_recalibrations(unit_and_corners):
    unit, corners = unit_and_corners
    truth = (PosedCamera(unit.camera, Pose.identity(), "camera"),
             PosedCamera(unit.projector, unit.projector_from_camera, "projector"))
    pix, col = truth[0].project(POINTS), truth[1].project(POINTS)[:, 0]
    s_col = 0.3                                                        # the decoded column's noise, projector px
    first = _calibrate(unit, corners, np.random.default_rng(100))
    cam, prj = _devices(first)
    X = column_surface_points(cam, prj, pix, col)
    pc, cc = column_surface_covariance(cam, prj, pix, X, s_col, first.covariance_names, first.covariance)
    sig = np.sqrt(np.trace(pc + cc, axis1=1, axis2=2))
    sig_pix = np.sqrt(np.trace(pc, axis1=1, axis2=2))
    T = 50
    rng = np.random.default_rng(7)
    Xs = []
    for k in range(T):
        c, p = _devices(_calibrate(unit, corners, np.random.default_rng(1000 + k)))
        Xs.append(column_surface_points(c, p, pix, col + s_col * rng.standard_normal(col.shape)))
    Xs = np.array(Xs)
    mc = np.sqrt(((Xs - Xs.mean(0)) ** 2).sum(-1).mean(0))
    ratio = mc / sig
    print(ratio, mc / sig_pix)
    assert abs(np.sqrt(np.mean(ratio ** 2)) - 1) < 0.15, ratio        # 50 trials: ~10 % sampling error per point
    assert np.all(np.abs(ratio - 1) < 0.3), ratio
    assert np.all(mc / sig_pix > 1.5)                                  # the column's noise alone is far too small


def test_column_std_estimate_and_the_scan_helper():
    from sightline.cli.fringe import _column_sigma
    from sightline.measure.triangulate import estimate_column_std, procam_cloud

    from test_procam_scan import _plane_maps, _unit

    cam, proj = _unit()
    u, v, _ = _plane_maps(cam, proj)
    noisy = u + 0.05 * np.random.default_rng(4).standard_normal(u.shape)
    s, how = estimate_column_std(noisy)
    assert how == "second differences" and abs(s / 0.05 - 1) < 0.05, s          # a plane: curvature ≈ 0
    s, how = estimate_column_std(np.floor(u + 0.5))
    assert how == "quantisation" and np.isclose(s, 12 ** -0.5)
    assert np.isnan(estimate_column_std(np.full((4, 5), np.nan))[0])
    cloud, corr = procam_cloud((noisy, None), cam, proj)
    assert len(cloud) == len(corr) > 1000
    col, sig, cal, pix = _column_sigma(cloud, corr, noisy, cam, proj, None)
    assert cal is None and np.array_equal(sig, pix) and np.all(np.isfinite(sig)) and col["how"] == "second differences"
    # depth per projector px here ≈ z² / (f_p b) ≈ 6.9 mm: 0.05 px of column noise is ≈ 0.35 mm along the ray
    assert 0.2 < np.median(sig) < 0.6, np.median(sig)
    # --pixel-sigma (camera px) → the column error of that camera shift across the stripe: σ |∇c|
    gx, gy = (u[3:-3, 6:] - u[3:-3, :-6]) / 6, (u[6:, 3:-3] - u[:-6, 3:-3]) / 6
    g = np.nanmedian(np.hypot(gx, gy))
    col2, sig2, _, _ = _column_sigma(cloud, corr, u, cam, proj, 0.2)
    assert np.isclose(col2["median"], 0.2 * g, rtol=0.05) and np.isclose(np.median(sig2) / np.median(sig),
                                                                          0.2 * g / col["median"], rtol=0.1)
    names = ("camera.fx", "camera.fy")                       # a covariance that does not name the projector
    assert _column_sigma(cloud, corr, noisy, cam, proj, None, (names, np.eye(2)))[2] is None
    names = ("camera.fx", "projector.fx")
    _, sig3, cal3, pix3 = _column_sigma(cloud, corr, noisy, cam, proj, None, (names, np.diag([1.0, 4.0])))
    assert np.all(cal3 > 0) and np.allclose(sig3 ** 2, cal3 ** 2 + pix3 ** 2)
