"""The PSF-linear corner judge (``sightline.detect.moment.refine_edge_moment``, docs/benchmarks.md §7).

On renders it is unbiased without effects. Under an asymmetric blur it lands on the blur's
centroid (the renderer's truth for coma; the tailed centroid for the upward tail), and with
coma it approaches that centroid as its window grows. It is linear in the image (offset and
gain do not move it) and mirror-symmetric. On the real left images cornerSubPix's corners sit
radially inwards of it, ours do not.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from board_views import rendered_views
from sightline.detect import detect_chessboard
from sightline.detect.chessboard import _auto_half, _edge_directions
from sightline.detect.moment import refine_edge_moment
from sightline.detect.subpixel import refine_opencv
from sightline.errors import ShapeError
from sightline.synth.psf import VERTICAL_TAIL_PX
from sightline.targets import Checkerboard

CENTRE = np.array([303.0, 242.6])


def _views(n=2, **effects):
    return rendered_views(n, **effects)


def _judge(views, window, **kw):
    err = []
    for img, truth, det, du, dv, grid in views:
        c, ok = refine_edge_moment(img, det.pixels, du, dv, _auto_half(grid, window), **kw)
        assert ok.mean() > 0.97
        err.append(np.where(ok[:, None], c - truth, np.nan))
    return np.concatenate(err)


def _radial(views, err):
    truth = np.concatenate([v[1] for v in views])
    u = truth - CENTRE
    r = np.linalg.norm(u, axis=1)
    return np.sum(err * u / r[:, None], axis=1), r


def test_unbiased_without_effects():
    views = _views()
    for w in (3, 7):
        e = _judge(views, w)
        assert np.all(np.abs(np.nanmean(e, axis=0)) < 0.01)
        assert np.sqrt(np.nanmean(e ** 2)) < 0.08


def test_lands_on_the_centroid_of_an_upward_tail():
    fraction = 0.3
    views = _views(vertical_tail=fraction)
    d = np.arange(1, int(np.ceil(5 * VERTICAL_TAIL_PX)) + 1)
    tail = np.exp(-d / VERTICAL_TAIL_PX)
    centroid_y = -fraction * float(np.sum(d * tail) / tail.sum())        # upwards = −y
    judge = np.nanmean(_judge(views, 10)[:, 1])
    csp = np.mean(np.concatenate([refine_opencv(img, det.pixels, half=5) - t for img, t, det, *_ in views])[:, 1])
    assert abs(judge - centroid_y) < 0.06
    assert abs(csp - centroid_y) > 0.25                                  # gradient² weights: nearer the core


def test_approaches_the_coma_centroid_as_the_window_grows():
    views = _views(coma=1.2)
    far = []
    for w in (3, 10):
        radial, r = _radial(views, _judge(views, w))
        far.append(np.nanmean(radial[r > 250]))
    csp = np.concatenate([refine_opencv(img, det.pixels, half=5) - t for img, t, det, *_ in views])
    radial, r = _radial(views, csp)
    assert far[0] < far[1] < 0                                            # a truncated tail pulls inwards
    assert abs(far[1]) < 0.5 * abs(far[0])
    assert abs(far[1]) < 0.5 * abs(np.mean(radial[r > 250]))


def test_linear_in_the_image_and_mirror_symmetric():
    img, truth, det, du, dv, grid = _views(1)[0]
    half = _auto_half(grid, 5)
    c, ok = refine_edge_moment(img, det.pixels, du, dv, half)
    c2, ok2 = refine_edge_moment(3.0 * img.astype(float) - 40.0, det.pixels, du, dv, half)
    assert np.array_equal(ok, ok2) and np.allclose(c, c2, atol=1e-9)
    w = img.shape[1]
    flip = lambda p: np.column_stack([w - 1 - p[:, 0], p[:, 1]])
    mirror = lambda d: np.column_stack([-d[:, 0], d[:, 1]])
    cm, okm = refine_edge_moment(img[:, ::-1], flip(det.pixels), mirror(du), mirror(dv), half)
    assert np.array_equal(ok, okm) and np.allclose(flip(cm), c, atol=1e-9)


def test_bad_shapes_and_empty():
    with pytest.raises(ShapeError):
        refine_edge_moment(np.zeros((10, 10, 3)), np.zeros((1, 2)), np.ones((1, 2)), np.ones((1, 2)), 3)
    with pytest.raises(ShapeError):
        refine_edge_moment(np.zeros((10, 10)), np.zeros((2, 2)), np.ones((1, 2)), np.ones((2, 2)), 3)
    c, ok = refine_edge_moment(np.zeros((10, 10)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), 3)
    assert c.shape == (0, 2) and ok.shape == (0,)


DATA = Path(__file__).parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
LEFT = sorted(DATA.glob("left*.jpg"))


@pytest.mark.skipif(len(LEFT) != 13, reason=f"real stereo chessboard images not found in {DATA}")
def test_real_left_set_cornersubpix_sits_inwards_of_the_psf_centroid():
    """docs/benchmarks.md §7: the judge's corners against ours and cornerSubPix's, radially, 100–300 px
    from the centre, pooled over the 13 real left views."""
    board = Checkerboard(9, 6, 30.0)
    centre = np.array([319.5, 239.5])
    to_ours, to_csp = [], []
    for f in LEFT:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        det = detect_chessboard(img, board)
        csp = detect_chessboard(img, board, "opencv", window=7)
        if len(det) != board.n_features or len(csp) != board.n_features:
            continue
        grid = det.pixels.reshape(board.rows, board.cols, 2)
        du, dv = _edge_directions(grid)
        c, ok = refine_edge_moment(img, det.pixels, du, dv, _auto_half(grid, 7))
        u = c - centre
        r = np.linalg.norm(u, axis=1)
        keep = ok & (r > 100) & (r < 300)
        ur = u[keep] / r[keep, None]
        to_ours.append(np.sum((c - det.pixels)[keep] * ur, axis=1))
        to_csp.append(np.sum((c - csp.pixels)[keep] * ur, axis=1))
    a, b = np.concatenate(to_ours), np.concatenate(to_csp)
    se = np.std(b - a) / np.sqrt(len(a))
    assert len(a) > 300
    assert abs(a.mean()) < 0.03                      # ours: at the PSF centroid
    assert b.mean() > 0.04                           # cornerSubPix: inwards of it
    assert b.mean() - a.mean() > 5 * se
