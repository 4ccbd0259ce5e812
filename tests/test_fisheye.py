"""The wide-angle models: ``fisheye`` (OpenCV's Kannala–Brandt) and ``ds`` (Usenko et al.'s double sphere).

References: ``cv2.fisheye.projectPoints`` / ``undistortPoints`` for the fisheye, and the double sphere's
equations written out here one scalar at a time (paper eq. 40–50), independent of the vectorized stage.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sightline.geometry import matrix_from_rotvec
from sightline.models import CameraModel
from sightline.models.fisheye import DoubleSphere, KannalaBrandtDistortion

SIZE = (1280, 1024)
FISHEYE = dict(fx=330.0, fy=331.5, cx=641.3, cy=509.8)


def rays_at_angles(rng, n, theta_max, theta_min=0.0):
    """Unit rays at angles from the optical axis uniform in [theta_min, theta_max], random azimuth."""
    th = rng.uniform(theta_min, theta_max, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)


def fisheye_model(rng, skew=0.0):
    k = [rng.uniform(-0.1, 0.1), rng.uniform(-0.03, 0.03), rng.uniform(-0.01, 0.01), rng.uniform(-0.003, 0.003)]
    return CameraModel.create("fisheye", SIZE, **FISHEYE, skew=skew, k1=k[0], k2=k[1], k3=k[2], k4=k[3])


def central_difference(f, x, h):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h[i]
        cols.append((f(x + e) - f(x - e)) / (2 * h[i]))
    return np.stack(cols, -1)


def rel_err(J, J_fd, whole=False):
    """Largest column-wise error relative to the column's largest entry (``whole``: to the largest entry)."""
    J = J.reshape(-1, J.shape[-1])
    J_fd = J_fd.reshape(-1, J_fd.shape[-1])
    scale = np.abs(J_fd).max() if whole else np.abs(J_fd).max(0)
    return float((np.abs(J - J_fd).max(0) / np.maximum(scale, 1e-12)).max())


# ---------------------------------------------------------------------------------------------- fisheye
@pytest.mark.parametrize("seed", range(6))
def test_fisheye_equals_cv2_fisheye_project_points(seed):
    rng = np.random.default_rng(seed)
    m = fisheye_model(rng, skew=rng.uniform(-1, 1))
    theta_max = min(KannalaBrandtDistortion.max_angle(m.params[5:]), np.radians(89.9))
    rvec = rng.normal(size=3) * 0.3
    tvec = rng.uniform(-0.2, 0.2, 3)
    R = matrix_from_rotvec(rvec)
    q = rays_at_angles(rng, 500, theta_max) * rng.uniform(0.5, 5, (500, 1))
    P = (q - tvec) @ R                                           # world points whose camera points are q
    ours, J = m.project(P, rvec, tvec, jacobians=True)
    K = np.array([[m.get("fx"), 0, m.get("cx")], [0, m.get("fy"), m.get("cy")], [0, 0, 1.0]])
    alpha = m.get("skew") / m.get("fx")
    ref, Jcv = cv2.fisheye.projectPoints(P.reshape(-1, 1, 3), rvec, tvec, K, m.opencv_distortion(), alpha=alpha)
    assert np.abs(ours - ref.reshape(-1, 2)).max() < 1e-9
    # OpenCV's own Jacobian, columns (fx, fy, cx, cy, k1..k4, rvec, tvec, alpha): a second, independent check
    Jcv = Jcv.reshape(-1, 2, 15)
    names = m.param_names
    for j, n in enumerate(("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")):
        col = J.intrinsics[..., names.index(n)]
        if n == "fx":            # OpenCV's alpha is skew / fx: d/dfx at fixed alpha adds alpha * d/dskew
            col = col + alpha * J.intrinsics[..., names.index("skew")]
        assert rel_err(col[..., None], Jcv[..., [j]]) < 1e-6, n
    assert rel_err(J.pose, Jcv[..., 8:14]) < 1e-6


@pytest.mark.parametrize("seed", range(4))
def test_fisheye_unproject_equals_cv2_fisheye_undistort_points(seed):
    rng = np.random.default_rng(10 + seed)
    m = fisheye_model(rng)
    theta_max = min(KannalaBrandtDistortion.max_angle(m.params[5:]), np.radians(85))
    q = rays_at_angles(rng, 400, theta_max)
    uv = m.project(q)
    ours = m.undistort_points(uv)
    ref = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), m.K, m.opencv_distortion(),
                                      criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15))
    ref = ref.reshape(-1, 2)
    np.testing.assert_allclose(ours, q[:, :2] / q[:, 2:], rtol=1e-10, atol=1e-12)
    # cv2 clamps theta_d to pi/2 and marks points it gives up on with -1e6: compare where it is defined
    xd = (uv - m.params[2:4]) / m.params[:2]
    both = (np.linalg.norm(xd, axis=1) < np.pi / 2) & (ref != -1e6).all(1)
    assert both.sum() >= 0.5 * len(q)
    np.testing.assert_allclose(ours[both], ref[both], rtol=1e-8, atol=1e-9)


def test_fisheye_hand_formula_beyond_90_degrees():
    """theta = atan2(rho, z), theta_d = theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8), u = fx theta_d cos(phi) + cx."""
    k = (0.02, -0.004, 0.0006, -0.00005)
    m = CameraModel.create("fisheye", SIZE, **FISHEYE, k1=k[0], k2=k[1], k3=k[2], k4=k[3])
    assert KannalaBrandtDistortion.max_angle(k) > np.radians(120)
    rng = np.random.default_rng(4)
    q = rays_at_angles(rng, 200, np.radians(120), np.radians(60)) * 3.0
    uv = m.project(q)
    for (x, y, z), (u, v) in zip(q, uv):
        t = math.atan2(math.hypot(x, y), z)
        td = t * (1 + k[0] * t**2 + k[1] * t**4 + k[2] * t**6 + k[3] * t**8)
        ph = math.atan2(y, x)
        assert abs(u - (FISHEYE["fx"] * td * math.cos(ph) + FISHEYE["cx"])) < 1e-9
        assert abs(v - (FISHEYE["fy"] * td * math.sin(ph) + FISHEYE["cy"])) < 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_fisheye_round_trip_over_the_monotonic_range(seed):
    """Project then unproject recovers the rays up to theta_max, beyond 90 degrees too (rays with z < 0)."""
    rng = np.random.default_rng(20 + seed)
    m = fisheye_model(rng, skew=rng.uniform(-1, 1))
    t_max = KannalaBrandtDistortion.max_angle(m.params[5:])
    q = rays_at_angles(rng, 2000, 0.999 * min(t_max, np.radians(150)))
    rays = m.unproject(m.project(q * 2.5))
    assert np.all(np.isfinite(rays))
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-14)
    assert np.abs(rays - q).max() < 1e-10
    assert (q[:, 2] < 0).any() == (t_max > np.pi / 2)


def test_fisheye_unproject_is_nan_past_the_monotonic_angle():
    k1 = -0.3                                   # d theta_d / d theta = 1 - 0.9 theta^2: theta_max = 1/sqrt(0.9)
    m = CameraModel.create("fisheye", SIZE, **FISHEYE, k1=k1)
    t_max = KannalaBrandtDistortion.max_angle(m.params[5:])
    assert t_max == pytest.approx(1 / np.sqrt(0.9), rel=1e-12)
    td_max = t_max * (1 + k1 * t_max**2)
    cx, cy, fx = m.get("cx"), m.get("cy"), m.get("fx")
    inside = m.unproject([[cx + fx * 0.99 * td_max, cy], [cx, cy - m.get("fy") * 0.5 * td_max]])
    assert np.all(np.isfinite(inside))
    outside = m.unproject([[cx + fx * 1.01 * td_max, cy], [cx - fx * 2.0 * td_max, cy]])
    assert np.all(np.isnan(outside))
    # the equidistant fisheye (k = 0) sees up to 180 degrees and no further
    m0 = CameraModel.create("fisheye", SIZE, **FISHEYE)
    ok = m0.unproject([[cx + fx * 0.999 * np.pi, cy]])
    assert np.isfinite(ok).all() and ok[0, 2] < -0.99
    assert np.isnan(m0.unproject([[cx + fx * 1.001 * np.pi, cy]])).all()


@pytest.mark.parametrize("seed", range(3))
def test_fisheye_jacobians_at_wide_angles(seed):
    rng = np.random.default_rng(30 + seed)
    m = fisheye_model(rng, skew=0.4)
    t_max = KannalaBrandtDistortion.max_angle(m.params[5:])
    q = rays_at_angles(rng, 40, 0.98 * min(t_max, np.radians(150))) * 2.0
    q[0] = [0.0, 0.0, 2.0]                           # on the optical axis (the projection's limit values)
    q[1] = [1e-9, -2e-9, 2.0]
    _, J = m.project(q, jacobians=True)
    worst = 0.0
    for i in range(len(q)):
        fd = central_difference(lambda x: m.project(x), q[i], np.full(3, 1e-6))
        worst = max(worst, rel_err(J.points[i], fd, whole=True))   # near the axis du/dz ~ 1e-7: no own scale
    steps = np.r_[1e-4 * m.params[:4], np.full(5, 1e-6)]
    fd = central_difference(lambda p: m.replace(p).project(q), m.params.copy(), steps)
    worst = max(worst, rel_err(J.intrinsics, fd))
    assert worst < 1e-6


# ---------------------------------------------------------------------------------------------- double sphere
def ds_hand(q, fx, fy, cx, cy, xi, alpha):
    """Usenko et al. eq. 40-45, one point at a time; None where not visible."""
    x, y, z = q
    d1 = math.sqrt(x * x + y * y + z * z)
    w1 = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha
    w2 = (w1 + xi) / math.sqrt(2 * w1 * xi + xi * xi + 1)
    if not z > -w2 * d1:
        return None
    d2 = math.sqrt(x * x + y * y + (xi * d1 + z) ** 2)
    den = alpha * d2 + (1 - alpha) * (xi * d1 + z)
    return fx * x / den + cx, fy * y / den + cy


DS_CASES = [(-0.17, 0.59), (0.0, 0.5), (0.3, 0.65), (-0.25, 0.45), (0.6, 0.3), (0.0, 0.0)]


@pytest.mark.parametrize("xi,alpha", DS_CASES)
def test_ds_equals_the_papers_equations(xi, alpha):
    m = CameraModel.create("ds", SIZE, fx=350.0, fy=352.0, cx=640.0, cy=511.0, xi=xi, alpha=alpha)
    rng = np.random.default_rng(5)
    q = rays_at_angles(rng, 300, np.radians(179)) * rng.uniform(0.5, 3, (300, 1))
    uv = m.project(q)
    n_seen = 0
    for qi, ui in zip(q, uv):
        ref = ds_hand(qi, 350.0, 352.0, 640.0, 511.0, xi, alpha)
        if ref is None:
            assert np.isnan(ui).all()
        else:
            n_seen += 1
            assert np.abs(ui - ref).max() < 1e-9
    assert n_seen >= 100


@pytest.mark.parametrize("xi,alpha", DS_CASES[:5])
def test_ds_round_trip_over_180_degrees(xi, alpha):
    m = CameraModel.create("ds", SIZE, fx=350.0, fy=352.0, cx=640.0, cy=511.0, xi=xi, alpha=alpha, skew=0.3)
    w2 = DoubleSphere._w2(xi, alpha)
    t_lim = np.arccos(-w2)                          # the visible cone's half-angle
    assert 2 * t_lim > np.pi                          # each case sees more than a half-space
    rng = np.random.default_rng(6)
    q = rays_at_angles(rng, 3000, 0.999 * t_lim)
    rays = m.unproject(m.project(q * 3.0))
    assert np.all(np.isfinite(rays))
    assert np.abs(rays - q).max() < 1e-9
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-14)
    # just outside the cone: not seen (xi = 0, alpha = 1/2 sees everything but the negative axis)
    if t_lim < 0.99 * np.pi:
        beyond = rays_at_angles(rng, 50, min(np.pi, 1.02 * t_lim), 1.001 * t_lim)
        assert np.isnan(m.project(beyond)).all()


def test_ds_unproject_outside_the_image_of_the_projection_is_nan():
    xi, alpha = 0.1, 0.7                              # alpha > 1/2: pixels need r^2 <= 1 / (2 alpha - 1)
    m = CameraModel.create("ds", SIZE, fx=300.0, fy=300.0, cx=640.0, cy=512.0, xi=xi, alpha=alpha)
    r_lim = 1 / np.sqrt(2 * alpha - 1)
    px = [[640.0 + 300 * 1.05 * r_lim, 512.0], [640.0, 512.0 + 300 * 2 * r_lim]]
    assert np.isnan(m.unproject(px)).all()
    assert np.isfinite(m.unproject([[640.0 + 300 * 0.5 * r_lim, 512.0]])).all()


@pytest.mark.parametrize("xi,alpha", DS_CASES)
def test_ds_jacobians_at_wide_angles(xi, alpha):
    m = CameraModel.create("ds", SIZE, fx=350.0, fy=352.0, cx=640.0, cy=511.0, xi=xi, alpha=alpha, skew=0.3)
    t_lim = np.arccos(-DoubleSphere._w2(xi, alpha))
    rng = np.random.default_rng(7)
    q = rays_at_angles(rng, 40, 0.97 * t_lim) * 2.0
    q[0] = [0.0, 0.0, 2.0]
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([0.01, 0.02, -0.03])
    P = (q - tvec) @ matrix_from_rotvec(rvec)
    _, J = m.project(P, rvec, tvec, jacobians=True)
    worst = 0.0
    for i in range(len(P)):
        fd = central_difference(lambda x: m.project(x, rvec, tvec), P[i], np.full(3, 1e-6))
        worst = max(worst, rel_err(J.points[i], fd, whole=True))
    fd = central_difference(lambda p: m.project(P, p[:3], p[3:]), np.r_[rvec, tvec], np.full(6, 1e-7))
    worst = max(worst, rel_err(J.pose, fd))
    steps = np.r_[1e-4 * m.params[:4], np.full(3, 1e-6)]
    fd = central_difference(lambda p: m.replace(p).project(P, rvec, tvec), m.params.copy(), steps)
    worst = max(worst, rel_err(J.intrinsics, fd))
    assert worst < 1e-6


# ---------------------------------------------------------------------------------------------- conversions
def test_pinhole_converts_to_ds_exactly_and_to_fisheye_to_first_order():
    pin = CameraModel.create("pinhole", SIZE, fx=800.0, fy=810.0, cx=650.0, cy=500.0)
    q = rays_at_angles(np.random.default_rng(8), 200, np.radians(60))
    np.testing.assert_allclose(pin.convert("ds").project(q), pin.project(q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(pin.convert("ds").unproject(pin.project(q)), q, atol=1e-12)
    fe = pin.convert("fisheye")
    assert fe.as_dict() == {**pin.as_dict(), "k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0}
    axis = np.array([[0.0, 0.0, 1.0]])
    _, Jp = pin.project(axis, jacobians=True)
    _, Jf = fe.project(axis, jacobians=True)
    np.testing.assert_allclose(Jf.points, Jp.points, atol=1e-12)   # same pixels and slopes at the axis
    with pytest.raises(Exception, match="distortion models differ"):
        fe.replace(k1=0.01).convert("opencv8")
