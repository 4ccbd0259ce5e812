"""Symmetric and asymmetric circle grids: findCirclesGrid seeds, our centres against render truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sightline.detect import detect_images
from sightline.detect.circlegrid import detect_circle_grid
from sightline.errors import TargetNotFoundError, TargetSpecError
from sightline.models import CameraModel
from sightline.synth import random_views, render_target, true_pixels
from sightline.targets import parse_target, target_from_dict

CAMERA = CameraModel.create("opencv5", (640, 480), fx=600.0, fy=600.0, cx=320.0, cy=240.0, k1=-0.05)


def test_specs_points_and_bad_input():
    a = parse_target("acircles:4x11:10:8")
    assert a.asymmetric and a.n_features == 44 and target_from_dict(a.to_dict()) == a
    np.testing.assert_allclose(a.points([0, 1, 4, 5])[:, :2], [[0, 0], [20, 0], [10, 10], [30, 10]])
    s = parse_target("circles:7x5:20")
    assert not s.asymmetric and s.dot_diameter == 10.0 and parse_target(s.spec()).to_dict() == s.to_dict()
    for bad, match in (("circles:7x5:20:20", "below the distance"), ("acircles:4x11:10:15", "below the distance"),
                       ("circles:7x5:0", "pitch must be positive"), ("circles:7x5", "COLSxROWS:PITCH")):
        with pytest.raises(TargetSpecError, match=match):
            parse_target(bad)


@pytest.mark.parametrize("spec", ["circles:7x5:20:10", "acircles:4x11:10:8"])
def test_ids_and_centres_against_truth_beat_opencv(spec, tmp_path):
    t = parse_target(spec)
    ours, cv = [], []
    for k, pose in enumerate(random_views(CAMERA, t, 3, seed=2, fill=(0.5, 0.7), margin=15.0)):
        img = render_target(CAMERA, pose, t, supersample=6, blur=1.0, noise=1.0, seed=k)
        ids, px = true_pixels(CAMERA, pose, t)
        det = detect_circle_grid(img, t)
        np.testing.assert_array_equal(det.ids, ids)
        ours.append(det.pixels - px)
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID if t.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
        ok, c = cv2.findCirclesGrid(img, (t.cols, t.rows), flags=flags)
        cv.append(c.reshape(-1, 2) - px)
        cv2.imwrite(str(tmp_path / f"v{k}.png"), img)
    rms = [float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1)))) for e in (ours, cv)]
    assert rms[0] < 0.03 and rms[0] < 0.5 * rms[1], rms
    obs = detect_images(sorted(tmp_path.glob("*.png")), t)
    assert obs.n_views == 3 and obs.target == t


def test_no_grid_is_a_named_error():
    with pytest.raises(TargetNotFoundError, match="circle grid 7x5 not found"):
        detect_circle_grid(np.full((200, 300), 200, np.uint8), parse_target("circles:7x5:20"))
    with pytest.raises(TargetSpecError):
        detect_circle_grid(np.full((200, 300), 200, np.uint8), parse_target("checkerboard:9x6:30"))
