"""Dot-grid detection and the perspective bias of the ellipse center."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.detect.dots import conic_center, correct_dot_centers, detect_dots, turn_ids
from sightline.errors import SightlineError, TargetNotFoundError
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
    from sightline.synth import render_target, true_pixels

    tg = DotGrid(5, 5, 5.0, 2.5)
    m = CameraModel.create("pinhole", (480, 360), fx=1500, fy=1500)
    rv, tv = np.array([0.2, -0.1, 0.05]), np.array([-10, -10, 140.0])
    det = detect_dots(render_target(m, rv, tv, tg, supersample=3, blur=0.7), tg)
    ids, tp = true_pixels(m, rv, tv, tg)
    np.testing.assert_array_equal(det.ids, ids)
    assert np.abs(det.pixels - tp).max() < 0.03
    # the conic of a circle under a homography has the closed-form center
    C = np.array([[1.0, 0, -2], [0, 1, -3], [-2, -3, 4 + 9 - 1]])
    np.testing.assert_allclose(conic_center(C), [2, 3])
    corr, _ = correct_dot_centers(tg, ids, tp)
    assert np.isfinite(corr).all()


def test_turns_and_errors():
    tg = DotGrid(5, 5, 5.0)
    ids = np.arange(25)
    np.testing.assert_array_equal(turn_ids(tg, turn_ids(tg, ids, 1), 3), ids)
    assert turn_ids(tg, [0], 1)[0] == 4
    with pytest.raises(SightlineError, match="square grid"):
        turn_ids(DotGrid(5, 4, 5.0), ids, 1)
    with pytest.raises(TargetNotFoundError, match="not found"):
        detect_dots(np.full((100, 100), 200, np.uint8), tg)
