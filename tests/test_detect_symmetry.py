"""The model-free point-symmetry check of X-junctions (sightline.detect.symmetry, issue 12).

On renders with a point-symmetric blur every corner is symmetric about its true point at every
radius; a known offset of the reference corners comes back; a spread with a tail (not point-
symmetric) puts the junction's middle off its arms. On the shared real left images the middle
sits on the arms (docs/benchmarks.md §7: 0.16 px off on the issue-12 set, whose corners move with
the fit window).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from sightline.detect import detect_chessboard
from sightline.detect.symmetry import junction_symmetry
from sightline.errors import SightlineError
from sightline.models import CameraModel
from sightline.synth import random_views, render_target, true_pixels
from sightline.targets import Checkerboard

CAMERA = CameraModel.create("opencv5", (640, 480), fx=657.0, fy=657.0, cx=319.5, cy=239.5, k1=-0.2)
BOARD = Checkerboard(13, 12, 30.0)
LEFT = sorted((Path(__file__).parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard").glob("left*.jpg"))


@pytest.fixture(scope="module")
def pose():
    return random_views(CAMERA, BOARD, 1, seed=4, fill=(0.6, 0.9), margin=8.0)[0]


def _truth(pose):
    return true_pixels(CAMERA, pose, BOARD)[1]


def test_a_symmetric_blur_keeps_every_junction_symmetric_about_its_point(pose):
    # anisotropic and with a tone curve: still point-symmetric
    img = render_target(CAMERA, pose, BOARD, supersample=4, blur=(0.7, 1.0), noise=1.0, seed=1, tone_gamma=1.8)
    truth = _truth(pose)
    d = junction_symmetry(img, truth, radii=(2.0, 5.0))
    assert d.shape == (len(truth), 2, 2) and np.isfinite(d).all()
    assert np.abs(d.mean(axis=0)).max() < 0.01, d.mean(axis=0)          # every radius on the true point
    assert np.sqrt((d[:, 1] ** 2).mean()) < 0.03
    core_minus_arms = d[:, 0] - d[:, 1]
    assert np.abs(core_minus_arms.mean(axis=0)).max() < 0.01


def test_an_offset_of_the_reference_corners_comes_back(pose):
    img = render_target(CAMERA, pose, BOARD, supersample=4, blur=0.8, noise=0.5, seed=2)
    truth = _truth(pose)
    d = junction_symmetry(img, truth + [0.3, -0.2], radii=(2.0, 5.0))
    np.testing.assert_allclose(d.mean(axis=0), [[-0.3, 0.2], [-0.3, 0.2]], atol=0.02)


def test_a_tail_puts_the_middle_of_the_junction_off_its_arms(pose):
    """Light spread upwards (30 % in a 3 px tail), with the issue set's anisotropic blur and tone
    curve: both centres of symmetry move up, the middle's less than the arms' (measured +0.057 px
    here, +0.11 px on renders at the issue set's poses with its coma, +0.15 px on its real images)."""
    img = render_target(CAMERA, pose, BOARD, supersample=4, blur=(0.7, 1.0), noise=0.5, seed=3, tone_gamma=1.8,
                        tail=(0.3, 3.0, 0.0))
    d = junction_symmetry(img, _truth(pose), radii=(2.0, 5.0))
    assert (d[:, :, 1].mean(axis=0) < -0.3).all()                        # towards the tail
    core_minus_arms = (d[:, 0] - d[:, 1]).mean(axis=0)
    assert core_minus_arms[1] > 0.03 and abs(core_minus_arms[0]) < 0.02, core_minus_arms



def test_a_mirrored_image_gives_the_mirrored_offsets(pose):
    """REAL-DATA.md's mirror check on the estimator itself: flip the image (and the corners) left to
    right, and the offsets come back with x negated, to the interpolation's precision."""
    img = render_target(CAMERA, pose, BOARD, supersample=4, blur=(0.7, 1.0), noise=0.5, seed=5, tail=(0.3, 3.0, 40.0))
    truth = _truth(pose)
    d = junction_symmetry(img, truth)
    flipped = junction_symmetry(np.ascontiguousarray(img[:, ::-1]), np.c_[img.shape[1] - 1 - truth[:, 0], truth[:, 1]])
    np.testing.assert_allclose(flipped * [-1, 1], d, atol=1e-6)
    assert np.abs(d[:, 0] - d[:, 1]).mean() > 0.05                       # there is something to mirror

def test_corners_near_the_border_and_bad_arguments(pose):
    img = np.zeros((60, 80))
    d = junction_symmetry(img, [[3.0, 30.0], [40.0, 30.0]], radii=(2.0, 5.0))
    assert np.isnan(d[0]).all()                                          # 3 px from the edge: no region
    for bad in ((0.0,), (np.nan,), ()):
        with pytest.raises(SightlineError, match="radii"):
            junction_symmetry(img, [[40.0, 30.0]], radii=bad)
    with pytest.raises(SightlineError, match="iterations"):
        junction_symmetry(img, [[40.0, 30.0]], iterations=0)


@pytest.mark.skipif(len(LEFT) != 13, reason="real stereo chessboard images not found in shared/data")
def test_real_left_images_junctions_are_symmetric():
    """The shared left set is window-invariant, and its junctions' middles sit on their arms
    (measured −0.002 / +0.003 px over 639 corners within 200 px of the centre)."""
    board = Checkerboard(9, 6, 30.0)
    offsets = []
    for p in LEFT:
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        c = detect_chessboard(g, board).pixels
        near = np.linalg.norm(c - [319.5, 239.5], axis=1) < 200
        d = junction_symmetry(g, c[near], radii=(2.0, 5.0))
        offsets.append(d[:, 0] - d[:, 1])
    core_minus_arms = np.concatenate(offsets)
    assert len(core_minus_arms) > 500
    assert np.abs(np.nanmean(core_minus_arms, axis=0)).max() < 0.02


def _write_set(directory, tail):
    """Four renders of a 9×6 board (the issue set's anisotropic blur and tone curve) written as PNG."""
    cam = CameraModel.create("opencv5", (640, 480), fx=600.0, fy=600.0, cx=319.5, cy=239.5, k1=-0.1)
    board = Checkerboard(9, 6, 30.0)
    paths = []
    for k, pose in enumerate(random_views(cam, board, 4, seed=7, fill=(0.5, 0.8), margin=10.0)):
        img = render_target(cam, pose, board, supersample=4, blur=(0.7, 1.0), noise=0.5, seed=k, tone_gamma=1.8,
                            tail=tail)
        paths.append(directory / f"view_{k}.png")
        cv2.imwrite(str(paths[-1]), img)
    return paths, board


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    out = {}
    for label, tail in (("symmetric", None), ("tail", (0.3, 3.0, 0.0))):
        d = tmp_path_factory.mktemp(label)
        out[label] = _write_set(d, tail)
    return out


def test_a_sets_junction_symmetry_says_which_set_is_asymmetric(sets):
    from sightline.detect import detect_images
    from sightline.detect.symmetry import ASYMMETRY_NOTE_PX, junction_symmetry_of_views

    res = {}
    for label, (paths, board) in sets.items():
        res[label] = junction_symmetry_of_views(paths, detect_images(paths, board), views=3, corners=20)
        assert res[label]["corners"] == 60 and len(res[label]["views"]) == 3
    assert not res["symmetric"]["asymmetric"] and res["symmetric"]["size_px"] < 0.02
    # measured +0.12 px (the middle below its arms: light spread upwards)
    assert res["tail"]["asymmetric"] and res["tail"]["middle_minus_arms_px"][1] > 2 * ASYMMETRY_NOTE_PX
    with pytest.raises(SightlineError, match="at least 1"):
        junction_symmetry_of_views(*sets["tail"][:1], detect_images(*sets["tail"]), views=0)
    # no image of the views at hand (or none readable): nothing measured, nothing claimed
    paths, board = sets["tail"]
    obs = detect_images(paths, board)
    paths[0].rename(paths[0].with_suffix(".moved"))
    try:
        one = junction_symmetry_of_views(paths[:1], obs)
        assert one == {"middle_minus_arms_px": None, "size_px": None, "sem_px": None, "corners": 0, "views": [],
                       "asymmetric": False}
    finally:
        paths[0].with_suffix(".moved").rename(paths[0])


def test_calibrate_notes_asymmetric_junctions(sets, capsys):
    from sightline.cli import main

    for label, (paths, _) in sets.items():
        out, report = paths[0].parent / "camera.json", paths[0].parent / "report"
        rc = main(["calibrate", *map(str, paths), "--target", "checkerboard:9x6:30", "-o", str(out), "--json",
                   "--report", str(report)])
        captured = capsys.readouterr()
        assert rc in (0, None) and "Traceback" not in captured.err
        info = json.loads(captured.out)["junction_symmetry"]
        noted = "not point-symmetric" in captured.err
        assert noted == (label == "tail") == info["asymmetric"], (label, info, captured.err)
        page = (report / "index.html").read_text()
        assert ("not point-symmetric" in page) == noted and "point-symmetric in these images" in page
