"""Zhang's closed form (homographies, intrinsics, poses) and calibrate_camera end to end."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import IMAGE_SIZE, TRUE_CAMERA, make_scene, random_board_poses

from sightline.calibrate import calibrate_camera, homography, initial_model, pose_from_homography, zhang_intrinsics
from sightline.errors import DegenerateGeometryError, ModelError, TooFewViewsError
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.models import MODELS, CameraModel
from sightline.observations import Observations, View
from sightline.targets import Checkerboard

K_TRUE = np.array([[900.0, 1.5, 645.0], [0.0, 905.0, 478.0], [0.0, 0.0, 1.0]])
BOARD = Checkerboard(9, 6, 30.0)


def exact_homography(K, rvec, tvec):
    R = matrix_from_rotvec(rvec)
    H = K @ np.c_[R[:, 0], R[:, 1], tvec]
    return H / H[2, 2]


def project_h(H, xy):
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return p[:, :2] / p[:, 2:]


def pinhole(K):
    return CameraModel.create("pinhole", IMAGE_SIZE, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], skew=K[0, 1])


# ------------------------------------------------------------------------------------------- homography
@pytest.mark.parametrize("seed", range(5))
def test_homography_exact_on_noise_free_points(seed):
    rng = np.random.default_rng(seed)
    cam = pinhole(K_TRUE)
    rv, tv = random_board_poses(cam, BOARD, 1, rng)
    H_true = exact_homography(K_TRUE, rv[0], tv[0])
    xy = BOARD.points()[:, :2]
    uv = cam.project(BOARD.points(), rv[0], tv[0])
    np.testing.assert_allclose(project_h(H_true, xy), uv, atol=1e-9)      # the test's own premise
    H = homography(xy, uv)
    assert H[2, 2] == 1.0
    np.testing.assert_allclose(H, H_true, rtol=1e-9, atol=1e-9 * np.abs(H_true).max())
    np.testing.assert_allclose(project_h(H, xy), uv, atol=1e-8)


def test_homography_minimal_and_degenerate():
    src = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    H_true = np.array([[2.0, 0.1, 5], [-0.2, 1.5, 3], [1e-3, 2e-3, 1]])
    H = homography(src, project_h(H_true, src))
    np.testing.assert_allclose(H, H_true, atol=1e-10)
    with pytest.raises(DegenerateGeometryError, match="at least 4 points, got 3"):
        homography(src[:3], src[:3])
    line = np.c_[np.arange(6.0), 2 * np.arange(6.0)]
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        homography(line, line + 1)


# ------------------------------------------------------------------------------------------- intrinsics
@pytest.mark.parametrize("n_views", [3, 5, 12])
@pytest.mark.parametrize("zero_skew", [False, True])
def test_zhang_recovers_K_from_exact_homographies(n_views, zero_skew):
    K = K_TRUE.copy()
    if zero_skew:
        K[0, 1] = 0.0
    rng = np.random.default_rng(n_views)
    rv, tv = random_board_poses(pinhole(K), BOARD, n_views, rng)
    Hs = [exact_homography(K, r, t) * rng.uniform(0.1, 10) for r, t in zip(rv, tv)]   # arbitrary scale
    K_est = zhang_intrinsics(Hs, IMAGE_SIZE, zero_skew=zero_skew)
    np.testing.assert_allclose(K_est, K, rtol=1e-6, atol=1e-6 * K[0, 0])
    for H, r, t in zip(Hs, rv, tv):
        R, t_est = pose_from_homography(K_est, H)
        np.testing.assert_allclose(R, matrix_from_rotvec(r), atol=1e-8)
        np.testing.assert_allclose(t_est, t, rtol=1e-7)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_zhang_recovers_K_from_estimated_homographies():
    rng = np.random.default_rng(21)
    cam = pinhole(K_TRUE)
    rv, tv = random_board_poses(cam, BOARD, 4, rng)
    xy = BOARD.points()[:, :2]
    Hs = [homography(xy, cam.project(BOARD.points(), r, t)) for r, t in zip(rv, tv)]
    np.testing.assert_allclose(zhang_intrinsics(Hs, IMAGE_SIZE, zero_skew=False), K_TRUE, rtol=1e-6,
                               atol=1e-6 * 900)


def test_pose_from_homography_keeps_the_target_in_front():
    rng = np.random.default_rng(3)
    rv, tv = random_board_poses(pinhole(K_TRUE), BOARD, 1, rng)
    H = -exact_homography(K_TRUE, rv[0], tv[0])            # the sign of a homography is arbitrary
    R, t = pose_from_homography(K_TRUE, H)
    assert t[2] > 0
    np.testing.assert_allclose(t, tv[0], rtol=1e-9)


def parallel_homographies(n, rng, noise=0.0, tilted=False):
    """Target planes all parallel: in-plane rotation and translation only (fronto-parallel, or all sharing
    one tilt when ``tilted``)."""
    R0 = matrix_from_rotvec([0.5, -0.3, 0.0]) if tilted else np.eye(3)
    xy = BOARD.points()[:, :2]
    cam = pinhole(K_TRUE)
    Hs = []
    for _ in range(n):
        R = R0 @ matrix_from_rotvec([0, 0, rng.uniform(-0.6, 0.6)])
        c = np.array([rng.uniform(-80, 80), rng.uniform(-60, 60), rng.uniform(450, 700)])
        t = c - R @ BOARD.points().mean(0)
        uv = cam.project(BOARD.points(), _rotvec(R), t)
        Hs.append(homography(xy, uv + noise * rng.standard_normal(uv.shape)))
    return Hs


def _rotvec(R):
    from sightline.geometry import rotvec_from_matrix

    return rotvec_from_matrix(R)


@pytest.mark.parametrize("noise", [0.0, 0.3])
@pytest.mark.parametrize("tilted", [False, True])
@pytest.mark.parametrize("n_views", [2, 3, 8])
def test_parallel_views_are_degenerate(noise, tilted, n_views):
    rng = np.random.default_rng(n_views + 10 * tilted)
    Hs = parallel_homographies(n_views, rng, noise, tilted)
    with pytest.raises(DegenerateGeometryError, match="parallel"):
        zhang_intrinsics(Hs, IMAGE_SIZE, zero_skew=True)
    if n_views >= 3:
        with pytest.raises(DegenerateGeometryError, match="parallel"):
            zhang_intrinsics(Hs, IMAGE_SIZE, zero_skew=False)


@pytest.mark.parametrize("axis", [0, 1])
def test_two_views_tilted_about_one_axis_are_degenerate(axis):
    """Two zero-skew views both tilted about the image x (or y) axis leave a 2-D null space (V has 5 rows, rank
    4). This used to slip past the singular-value test (off by one for < 6 rows) and could return a wrong K."""
    K = K_TRUE.copy()
    K[0, 1] = 0.0
    rng = np.random.default_rng(axis)
    for _ in range(20):
        rvecs = np.zeros((2, 3))
        rvecs[:, axis] = rng.uniform(-0.8, 0.8, 2)
        Hs = [exact_homography(K, r, np.r_[rng.uniform(-100, 100, 2), rng.uniform(400, 800)]) for r in rvecs]
        with pytest.raises(DegenerateGeometryError, match="do not determine the intrinsics"):
            zhang_intrinsics(Hs, IMAGE_SIZE, zero_skew=True)


def test_too_few_views():
    rng = np.random.default_rng(0)
    rv, tv = random_board_poses(pinhole(K_TRUE), BOARD, 2, rng)
    Hs = [exact_homography(K_TRUE, r, t) for r, t in zip(rv, tv)]
    with pytest.raises(TooFewViewsError, match="at least 2 views, got 1"):
        zhang_intrinsics(Hs[:1], IMAGE_SIZE)
    with pytest.raises(TooFewViewsError, match="at least 2 views, got 0"):
        zhang_intrinsics([], IMAGE_SIZE)
    with pytest.raises(TooFewViewsError, match="at least 3 views, got 2"):
        zhang_intrinsics(Hs, IMAGE_SIZE, zero_skew=False)
    # two general views with zero skew determine K
    K0 = K_TRUE.copy()
    K0[0, 1] = 0
    Hs0 = [exact_homography(K0, r, t) for r, t in zip(rv, tv)]
    np.testing.assert_allclose(zhang_intrinsics(Hs0, IMAGE_SIZE), K0, rtol=1e-6, atol=1e-6 * 900)


# ------------------------------------------------------------------------------------------- calibrate_camera
def observations(scene, noise_free=True, names=None):
    px = scene.exact if noise_free else scene.pixels
    n = len(scene.rvecs)
    views = [View(names[i] if names else f"img{i:02d}", scene.target.ids, px[scene.view_index == i]) for i in range(n)]
    return Observations(scene.target, scene.camera.image_size, tuple(views))


def truth_for(name, rng):
    # every parameter of every model non-zero (but skew, held at 0): tilts of 2.9° / 1.7° move pixels by 8-10 px
    vals = dict(fx=900.0, fy=905.0, cx=645.0, cy=478.0, k1=-0.25, k2=0.08, p1=1e-3, p2=-5e-4, k3=-0.01,
                k4=0.02, k5=-0.005, k6=0.001, tau_x=0.05, tau_y=-0.03, alpha_s=0.05, beta_s=-0.03,
                xi=0.1, alpha=0.55)        # ds: xi, alpha (a moderately wide lens)
    names = MODELS[name].param_names
    return CameraModel.create(name, IMAGE_SIZE, **{k: v for k, v in vals.items() if k in names})


@pytest.mark.parametrize("name", sorted(MODELS))
def test_calibrate_camera_recovers_noise_free_model(name):
    """Recovery of a seeded synthetic calibration for every registered model (DESIGN.md, example 8)."""
    truth = truth_for(name, None)
    free = [k for k in truth.param_names if k != "skew"]
    assert all(truth.get(k) != 0 for k in free), truth      # nothing recovered for free by starting at zero
    sc = make_scene(7, n_views=12, noise=0.0, camera=truth)
    tilt = [k for k in ("tau_x", "tau_y", "alpha_s", "beta_s") if k in truth.param_names]
    if tilt:                                                 # the premise: the tilt is visible in the data
        untilted = truth.replace(**{k: 0.0 for k in tilt})
        moved = untilted.project(sc.points, sc.rvecs[sc.view_index], sc.tvecs[sc.view_index]) - sc.exact
        assert np.abs(moved).max() > 5.0
    cal = calibrate_camera(observations(sc), model=name)
    assert cal.converged
    assert cal.model.name == name and cal.model.image_size == IMAGE_SIZE
    assert cal.rms < 1e-6
    if name == "opencv8":
        # the rational model's radial part (1 + k1 r² + k2 r⁴ + k3 r⁶)/(1 + k4 r² + k5 r⁴ + k6 r⁶) is not
        # identifiable from a board covering r < 0.45: other coefficients reproduce the pixels to 1e-10 px.
        # Check what is determined: the pinhole part, the tangential terms and the projection of the data.
        idx = [truth.param_names.index(k) for k in ("fx", "fy", "cx", "cy", "skew", "p1", "p2")]
        np.testing.assert_allclose(cal.model.params[idx], truth.params[idx], rtol=1e-6, atol=1e-9)
        P = np.array([p.vector for p in cal.poses])[sc.view_index]
        uv = cal.model.project(sc.points, P[:, :3], P[:, 3:])
        np.testing.assert_allclose(uv, sc.exact, atol=1e-6)
    elif name == "ds":
        # the double sphere's focal length, xi and alpha trade against each other over a narrow field
        # (this board spans < 35 deg off axis): fx 759 / xi -0.07 / alpha 0.536 reproduces the pixels of fx
        # 900 / xi 0.1 / alpha 0.55 to < 1e-6 px. Check what is determined: the principal point and the data.
        np.testing.assert_allclose(cal.model.params[2:5], truth.params[2:5], rtol=1e-6, atol=1e-9)
        P = np.array([p.vector for p in cal.poses])[sc.view_index]
        uv = cal.model.project(sc.points, P[:, :3], P[:, 3:])
        np.testing.assert_allclose(uv, sc.exact, atol=1e-6)
    else:
        np.testing.assert_allclose(cal.model.params, truth.params, rtol=1e-6, atol=1e-9)
    for k in tilt:                                           # 0.05 ± 5e-8 rad: far from the zero start
        assert abs(cal.model.get(k) - truth.get(k)) < 1e-6 * abs(truth.get(k)), (k, cal.model.get(k))
    assert cal.fixed == ("skew",) and cal.std["skew"] == 0.0
    assert len(cal.poses) == 12
    if name != "ds":                                         # ds: the focal length and the distance trade too
        for p, r, t in zip(cal.poses, sc.rvecs, sc.tvecs):
            assert p.angle_to(Pose.from_rvec(r, t)) < 1e-7
            np.testing.assert_allclose(p.t, t, rtol=1e-7, atol=1e-6)
    assert cal.per_view_rms.shape == (12,) and cal.residuals.shape == (12 * 54, 2)
    assert len(cal.view_names) == 12 and cal.rejected == ()
    s = cal.to_dict()
    assert s["model"] == name and set(s["parameters"]) == set(truth.param_names)


def test_calibrate_camera_with_noise_reports_honest_rms():
    sc = make_scene(8, n_views=15, noise=0.2)
    cal = calibrate_camera(observations(sc, noise_free=False))
    assert cal.rms == pytest.approx(0.2 * np.sqrt(2), rel=0.1)
    assert cal.sigma == pytest.approx(0.2, rel=0.1)
    for k in ("fx", "fy", "cx", "cy", "k1"):
        assert abs(cal.model.get(k) - TRUE_CAMERA.get(k)) < 5 * cal.std[k]
    assert set(cal.covariance_names) == set(TRUE_CAMERA.param_names) - {"skew"}


def test_calibrate_camera_fix_and_free():
    sc = make_scene(9, n_views=10, noise=0.0)
    obs = observations(sc)
    cal = calibrate_camera(obs, fix=("k3",))
    assert cal.model.get("k3") == 0.0 and cal.std["k3"] == 0.0
    assert set(cal.fixed) == {"skew", "k3"}
    cal = calibrate_camera(obs, free=("skew",))
    assert "skew" not in cal.fixed
    assert abs(cal.model.get("skew")) < 1e-6
    with pytest.raises(ModelError, match="model 'opencv5' has no parameter\\(s\\) k9; it has fx fy"):
        calibrate_camera(obs, fix=("k9",))
    with pytest.raises(ModelError, match="has no parameter\\(s\\) k4"):
        calibrate_camera(obs, free=("k4",))
    with pytest.raises(ModelError, match="unknown camera model 'fisheye9'"):
        calibrate_camera(obs, model="fisheye9")


def test_calibrate_camera_too_few_views():
    sc = make_scene(10, n_views=3, noise=0.0)
    obs = observations(sc)
    with pytest.raises(TooFewViewsError, match="at least 3 usable views, got 2"):
        calibrate_camera(Observations(obs.target, obs.image_size, obs.views[:2]))
    # a view with too few features is rejected (with the reason) and does not count
    short = View("short", obs.views[2].ids[:5], obs.views[2].pixels[:5])
    with pytest.raises(TooFewViewsError, match=r"got 2 \(1 rejected\)"):
        calibrate_camera(Observations(obs.target, obs.image_size, obs.views[:2] + (short,)))
    sc4 = make_scene(11, n_views=4, noise=0.0)
    obs4 = observations(sc4)
    cal = calibrate_camera(Observations(obs4.target, obs4.image_size, obs4.views + (short,)), model="radial2")
    assert cal.rejected == (("short", "only 5 features (need 6)"),)
    assert len(cal.view_names) == 4


@pytest.mark.parametrize("tilted", [False, True])
def test_calibrate_camera_parallel_views_are_degenerate(tilted):
    rng = np.random.default_rng(12)
    cam = TRUE_CAMERA
    R0 = matrix_from_rotvec([0.4, 0.3, 0.0]) if tilted else np.eye(3)
    views = []
    P = BOARD.points()
    for i in range(6):
        R = R0 @ matrix_from_rotvec([0, 0, rng.uniform(-0.5, 0.5)])
        t = np.array([rng.uniform(-50, 50), rng.uniform(-40, 40), rng.uniform(500, 700)]) - R @ P.mean(0)
        uv = cam.project(P, _rotvec(R), t) + 0.1 * rng.standard_normal((len(P), 2))
        views.append(View(f"v{i}", BOARD.ids, uv))
    with pytest.raises(DegenerateGeometryError, match="parallel"):
        calibrate_camera(Observations(BOARD, IMAGE_SIZE, tuple(views)))


def test_initial_model_is_close():
    sc = make_scene(13, n_views=8, noise=0.2)
    cam, rv, tv = initial_model(observations(sc, noise_free=False))
    assert cam.name == "opencv5"
    # distortion is ignored by the closed form, so only roughly right
    assert abs(cam.get("fx") / TRUE_CAMERA.get("fx") - 1) < 0.1
    assert np.all(tv[:, 2] > 0) and rv.shape == (8, 3)
