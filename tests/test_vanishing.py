"""Liu's vanishing-point camera calibration: exactness, degenerate input, accuracy from rendered images."""

import numpy as np
import pytest

from sightline.calibrate.vanishing import (calibrate_vanishing, harmonic_vanishing_point, intrinsics_from_vanishing_points,
                                           line_vanishing_point, orthonormalize, pose_from_vanishing_points,
                                           view_vanishing_points)
from sightline.errors import DegenerateGeometryError, TooFewViewsError
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.synth import fronto_parallel_views, random_views, synthetic_observations
from test_laser_fixtures import CAM, TARGET, target_data


def _true_vp(R, axis):
    v = CAM.K @ R[:, axis]
    return v / np.linalg.norm(v)


def _rel(a, b):
    """Relative distance of two homogeneous points (sign-free)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    return min(np.linalg.norm(a - b), np.linalg.norm(a + b))


def test_harmonic_conjugate_vanishing_point_is_exact():
    poses = random_views(CAM, TARGET, 6, 3, tilt_range_deg=(10, 60))
    for pose in poses:
        R, tv = pose.R, pose.t
        for axis in (0, 1):
            for Rk in TARGET.radii:
                e = np.eye(3)[axis] * Rk
                a, b, o = CAM.project(np.stack([e, -e, np.zeros(3)]) @ R.T + tv)
                p = harmonic_vanishing_point(o, a, b)
                assert _rel(p, _true_vp(R, axis)) < 1e-9
            # the all-circle least-squares estimate reduces to it on exact data
            pts = CAM.project(np.array([[0, 0, 0]] + [np.eye(3)[axis] * s * r for s in (1, -1) for r in TARGET.radii])
                              @ R.T + tv)
            n = len(TARGET.radii)
            p2 = line_vanishing_point(pts[0], pts[1 + n:], pts[1:1 + n], np.array(TARGET.radii), CAM.image_size)
            assert _rel(p2, _true_vp(R, axis)) < 1e-9


@pytest.mark.parametrize("variant", ["homogeneous", "paper"])
def test_linear_intrinsics_and_poses_exact_without_noise(variant):
    poses = random_views(CAM, TARGET, 5, 4, tilt_range_deg=(20, 50))
    obs, truth = synthetic_observations(CAM, TARGET, poses)
    P, Q = zip(*(view_vanishing_points(v, TARGET, CAM.image_size) for v in obs.views))
    K = intrinsics_from_vanishing_points(P, Q, CAM.image_size, variant)
    assert np.allclose(K, CAM.K, rtol=1e-9, atol=1e-7)
    for v, pose, p, q in zip(obs.views, poses, P, Q):
        R, t = pose_from_vanishing_points(K, p, q, v, TARGET)
        # equal up to the target's quarter-turn symmetry: same plane normal and center
        assert np.allclose(R[:, 2], pose.R[:, 2], atol=1e-9) and np.allclose(t, pose.t, rtol=1e-9)


def test_orthonormalize_gives_a_rotation():
    M = matrix_from_rotvec([0.3, -0.2, 0.5]) + 1e-3 * np.arange(9).reshape(3, 3)
    R = orthonormalize(M)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)


def test_fronto_parallel_views_are_rejected_by_name():
    fp = fronto_parallel_views(CAM, TARGET, 2, distance=420)
    tilted = random_views(CAM, TARGET, 4, 6, tilt_range_deg=(25, 45))
    obs, _ = synthetic_observations(CAM, TARGET, fp + tilted, noise=0.02, seed=1)
    cal = calibrate_vanishing(obs.views, TARGET, CAM.image_size)
    from sightline.calibrate.result import conforms

    assert conforms(cal) and len(cal.poses) == len(cal.poses_linear) == len(cal.view_names) == 4
    names = [n for n, r in cal.rejected if "fronto-parallel" in r]
    assert names == ["view_000.png", "view_001.png"]
    obs2, _ = synthetic_observations(CAM, TARGET, fp + tilted[:3], noise=0.02, seed=1)
    with pytest.raises(TooFewViewsError, match=r"at least 4 tilted views, got 3.*view_000.png: fronto-parallel"):
        calibrate_vanishing(obs2.views, TARGET, CAM.image_size)


def test_degenerate_system_is_named():
    # the same orientation 4 times: one equation repeated
    obs, _ = synthetic_observations(CAM, TARGET, [Pose.from_rvec([0.5, 0.1, 0.2], [0, 0, 400.0 + 10 * k]) for k in range(4)])
    P, Q = zip(*(view_vanishing_points(v, TARGET, CAM.image_size) for v in obs.views))
    with pytest.raises(DegenerateGeometryError, match="degenerate"):
        intrinsics_from_vanishing_points(P, Q, CAM.image_size)


def _rendered_views(n, seed, render):
    from sightline.detect.concentric import detect_concentric
    from sightline.synth import render_target

    poses = random_views(CAM, TARGET, n, seed, tilt_range_deg=(30, 50), fill=(0.55, 0.7))
    return [detect_concentric(render_target(CAM, pose, TARGET, seed=1000 * seed + i, **render), TARGET,
                              sigma=1.5).view(f"target_{i}.png") for i, pose in enumerate(poses)]


@pytest.mark.parametrize("seed", [5, 6])
def test_intrinsics_from_rendered_images(seed, render_cache):
    """Acceptance: linear solution within 1 % (fx, fy) and 2 px (cx, cy); refined within 3 std (16 views).

    Seed 5 is the worst of the six seeds of the study in docs/laser.md (fx at −2.6 std after the
    detection corrections; −8.4 std before them).
    """
    from test_laser_fixtures import RENDER

    views = render_cache(f"vanishing-seed{seed}", _rendered_views, n=16, seed=seed, render=RENDER)
    cal = calibrate_vanishing(views, TARGET, CAM.image_size)
    assert not cal.rejected
    lin, ref, std = cal.linear.as_dict(), cal.model.as_dict(), cal.std
    truth = CAM.as_dict()
    for k in ("fx", "fy"):
        assert abs(lin[k] / truth[k] - 1) < 0.01, (k, lin[k])
    for k in ("cx", "cy"):
        assert abs(lin[k] - truth[k]) < 2.0, (k, lin[k])
    for k in ("fx", "fy", "cx", "cy"):
        assert std[k] > 0
        assert abs(ref[k] - truth[k]) < 3 * std[k], (k, ref[k], std[k])
    assert cal.rms < cal.rms_linear and cal.rms < 0.1


def _bias_images(render):
    from sightline.synth import render_target

    poses = random_views(CAM, TARGET, 6, 11, tilt_range_deg=(30, 50), fill=(0.55, 0.7))
    return [(pose, render_target(CAM, pose, TARGET, seed=i, **render)) for i, pose in enumerate(poses)]


def test_detection_bias_is_removed(render_cache):
    """Per-feature error against the exact projection: no radial bias per circle (it was −0.8/R px)."""
    from scipy.spatial.transform import Rotation

    from sightline.detect.concentric import detect_concentric
    from test_laser_fixtures import RENDER

    rad = {k: [] for k in range(TARGET.n_circles)}
    raw = {k: [] for k in range(TARGET.n_circles)}
    for pose, img in render_cache("vanishing-bias-images", _bias_images, render=RENDER):
        for store, kw in ((rad, {}), (raw, dict(curvature_bias=None, band_correction=False))):
            det = detect_concentric(img, TARGET, sigma=1.5, **kw)
            uvs = [CAM.project(pose.apply(TARGET.points(det.ids) @ Rotation.from_rotvec([0, 0, q * np.pi / 2]).as_matrix().T))
                   for q in range(4)]
            uv = min(uvs, key=lambda u: np.abs(u - det.pixels).max())
            r = uv - uv[0]
            r[0] = 1
            r /= np.linalg.norm(r, axis=1, keepdims=True)
            er = np.sum((det.pixels - uv) * r, 1)
            for k in range(TARGET.n_circles):
                store[k] += list(er[1 + 4 * k:5 + 4 * k])
    for k in range(TARGET.n_circles):
        assert abs(np.mean(rad[k])) < 0.004, (k, np.mean(rad[k]))
        assert np.mean(raw[k]) < -0.01      # the uncorrected ridge is biased inward
