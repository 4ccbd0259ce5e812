"""The paper's 5×5 corner filter and 24×4 quadratic fit (issue 4)."""

import numpy as np
import pytest

from sightline.detect.corners_tz import (detect_chessboard_tz, detect_corners_tz, quadratic_peak, refine_corners_tz,
                                         tz_kernel, tz_response)
from sightline.errors import ShapeError, SightlineError
from sightline.synth import true_pixels
from sightline.synth.stage_rig import StageRig, board_facing_camera
from sightline.targets import Checkerboard


def test_kernel_structure():
    k = tz_kernel()
    assert k.shape == (5, 5)
    assert np.all(k[2] == 0) and np.all(k[:, 2] == 0)
    assert np.all(k[:2, :2] == 1) and np.all(k[3:, 3:] == 1) and np.all(k[:2, 3:] == -1) and np.all(k[3:, :2] == -1)


@pytest.mark.parametrize("c", [(0.0, 0.0), (0.3, -0.4), (-0.9, 0.6)])
def test_quadratic_peak_is_exact_on_a_quadratic(c):
    y, x = np.mgrid[-2:3, -2:3].astype(float)
    w = -1.7 * (x - c[0]) ** 2 - 0.6 * (y - c[1]) ** 2 + 5
    np.testing.assert_allclose(quadratic_peak(w), c, atol=1e-12)
    with pytest.raises(ShapeError, match="5 × 5"):
        quadratic_peak(np.zeros((3, 3)))


def _board(blur):
    tg = Checkerboard(10, 7, 30.0)
    rig = StageRig(supersample=3, seed=0)
    board = board_facing_camera(tg, 290.0)
    img = rig.render_board(tg, board, angle=np.radians(5), blur=blur)
    cam_from_board = rig.board_pose(board, np.radians(5))
    ids, px = true_pixels(rig.camera, cam_from_board, tg)
    return img, tg, dict(zip(ids, px))


def test_tz_refinement_on_renders_and_against_ours():
    img, tg, truth = _board(1.0)
    rms = {}
    for m in ("tz", "sightline", "opencv"):
        ids, px, _ = detect_chessboard_tz(img, tg, refine=m)
        err = px - np.array([truth[i] for i in ids])
        rms[m] = float(np.sqrt((err ** 2).sum(1).mean()))
        assert len(ids) == 70
    assert rms["tz"] < 0.2                    # the paper's detector: ~0.1 px on these renders
    assert rms["sightline"] < rms["tz"]       # our X-junction fit is better (measured, see docs)
    with pytest.raises(SightlineError, match="unknown corner refinement"):
        detect_chessboard_tz(img, tg, refine="magic")


def test_detect_corners_tz_finds_the_board():
    img, tg, truth = _board(1.0)
    found = detect_corners_tz(img, threshold=0.3)
    tp = np.array(list(truth.values()))
    d = np.linalg.norm(found[:, None, :] - tp[None], axis=2)
    matched = d.min(0) < 0.5
    assert matched.mean() > 0.9
    r = tz_response(img)
    assert r.shape == img.shape
    assert np.isnan(refine_corners_tz(img, [[np.nan, 1.0]])).all()
