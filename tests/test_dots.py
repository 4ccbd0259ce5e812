"""Dot-grid detection and the perspective bias of the ellipse center."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.detect.dots import conic_center, correct_dot_centers, detect_dots, turn_ids
from sightline.errors import SightlineError, TargetNotFoundError
from sightline.geometry import Pose
from sightline.models import CameraModel
from sightline.targets import DotGrid


def test_bias_corrected_at_40_degrees():
    """Corrected centers at least 5x closer to the truth than raw ellipse centers (rendered, 40° tilt)."""
    from sightline.experiments.scheimpflug import dot_bias_study

    m = CameraModel.create("pinhole", (640, 480), fx=1800, fy=1800)
    r = dot_bias_study(m, DotGrid(5, 5, 5.0, 2.5), 40.0, n=4, noise=0.5, seed=1, distance=150.0)
    assert r["raw_rms_px"] > 0.04
    assert r["ratio"] >= 5, r


def test_detect_order_and_exact_bias():
    """Noise-free renders (deterministic: no random input reaches the image), so the bounds are not flaky.

    The error left is the renderer's edge quantization (1/s² px per pixel for s × s rotated sub-samples):
    measured max |component| 0.0204 px at s = 3 and 0.0082 px at s = 6; the bounds are 1.5× those.
    """
    from sightline.synth import render_target, true_pixels

    tg = DotGrid(5, 5, 5.0, 2.5)
    m = CameraModel.create("pinhole", (480, 360), fx=1500, fy=1500)
    pose = Pose.from_rvec([0.2, -0.1, 0.05], [-10, -10, 140.0])
    ids, tp = true_pixels(m, pose, tg)
    for s, bound in ((3, 0.03), (6, 0.0125)):
        det = detect_dots(render_target(m, pose, tg, supersample=s, blur=0.7), tg)
        np.testing.assert_array_equal(det.ids, ids)
        assert np.abs(det.pixels - tp).max() < bound, s
    # the conic of a circle under a homography has the closed-form center
    C = np.array([[1.0, 0, -2], [0, 1, -3], [-2, -3, 4 + 9 - 1]])
    np.testing.assert_allclose(conic_center(C), [2, 3])
    corr, _ = correct_dot_centers(tg, ids, tp)
    assert np.isfinite(corr).all()


def test_dense_small_dots_are_not_pulled_by_their_neighbours():
    """The fringe experiment's 1 mm grid of 0.5 mm dots (≈ 8 px dots 15 px apart) seen by a unit camera, noise
    free: centers within 0.04 px rms of the truth (measured 0.024; the renderer's own quantization is ~0.02).
    A window fixed to each blob's pixel box was off by 0.23 px rms here (asymmetric, reaching the neighbours)."""
    from sightline.synth import render_target, true_pixels
    from sightline.synth.fringe_rig import four_camera_rig

    cam = four_camera_rig().cameras[0]
    tg = DotGrid(21, 21, 1.0, 0.5)
    det = detect_dots(render_target(cam.model, cam.cam_from_world, tg, supersample=3, blur=0.8), tg)
    _, tp = true_pixels(cam.model, cam.cam_from_world, tg)
    j = np.linalg.norm(tp[:, None] - det.pixels[None], axis=-1).argmin(1)
    err = np.linalg.norm(det.pixels[j] - tp, axis=1)
    assert len(set(j)) == tg.n_features
    assert np.sqrt(np.mean(err ** 2)) < 0.04 and err.max() < 0.12


def test_turns_and_errors():
    tg = DotGrid(5, 5, 5.0)
    ids = np.arange(25)
    np.testing.assert_array_equal(turn_ids(tg, turn_ids(tg, ids, 1), 3), ids)
    assert turn_ids(tg, [0], 1)[0] == 4
    with pytest.raises(SightlineError, match="square grid"):
        turn_ids(DotGrid(5, 4, 5.0), ids, 1)
    with pytest.raises(TargetNotFoundError, match="not found"):
        detect_dots(np.full((100, 100), 200, np.uint8), tg)


def test_bias_study_places_tilted_views_in_the_image():
    """The study's configuration (the unit's f = 3478 px camera, 1024 x 768): the default distance and the
    push-back keep every 40°-tilted target wholly in view (it once put the grid outside the image and failed)."""
    from sightline.experiments.scheimpflug import dot_bias_study
    from sightline.synth.fringe_rig import four_camera_rig

    m = four_camera_rig().cameras[0].model.replace(alpha_s=0.0, beta_s=0.0, k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    r = dot_bias_study(m, DotGrid(5, 5, 5.0, 2.5), 40.0, n=2, noise=1.0, seed=3)
    assert r["views"] == 2 and not r["rejected_views"]
    assert r["ratio"] > 3


def test_cropped_render_equals_full_render():
    from sightline.synth.fringe_rig import render_views

    tg = DotGrid(5, 5, 5.0, 2.5)
    m = CameraModel.create("scheimpflug", (320, 240), fx=900, fy=900, cx=150, cy=130, alpha_s=0.04, beta_s=-0.02,
                           k1=0.1)
    pose = Pose.from_rvec([0.3, -0.2, 0.1], [-12.0, -10.0, 120.0])
    full = render_views(m, [pose], tg, noise=0.0, crop=False)[0]
    crop = render_views(m, [pose], tg, noise=0.0, crop=True)[0]
    np.testing.assert_array_equal(full, crop)
