"""ChArUco boards: spec parsing and bad input, OpenCV's id numbering, occluded renders with truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sightline.detect import detect_images
from sightline.detect.charuco import detect_charuco
from sightline.errors import TargetNotFoundError, TargetSpecError
from sightline.models import CameraModel
from sightline.synth import random_views, render_target, true_pixels
from sightline.targets import Checkerboard, parse_target, target_from_dict
from sightline.targets.charuco import Charuco

CAMERA = CameraModel.create("opencv5", (640, 480), fx=600.0, fy=600.0, cx=320.0, cy=240.0, k1=-0.2, k2=0.05)
BOARD = parse_target("charuco:9x7:20:14:DICT_5X5_100")


def test_spec_parses_and_round_trips():
    t = parse_target("charuco:5x7:40mm:2cm:4x4_50:legacy")
    assert (t.squares_x, t.squares_y, t.cols, t.rows, t.n_features) == (5, 7, 4, 6, 24)
    assert (t.square, t.marker, t.dictionary, t.legacy) == (40.0, 20.0, "DICT_4X4_50", True)
    assert target_from_dict(t.to_dict()) == t
    assert parse_target(t.spec()) == t


@pytest.mark.parametrize("spec, match", [
    ("charuco:9x7:20:14:DICT_9X9_50", "unknown ArUco dictionary"),
    ("charuco:9x7:20:20:DICT_5X5_100", "must be smaller than the square"),
    ("charuco:9x7:20:25:DICT_5X5_100", "must be smaller than the square"),
    ("charuco:9x7:0:14:DICT_5X5_100", "square size must be positive"),
    ("charuco:9x7:20:0:DICT_5X5_100", "marker size must be positive"),
    ("charuco:9x7:20:14", "charuco:COLSxROWS:SQUARE:MARKER:DICT"),
    ("charuco:9x7:20:14:DICT_5X5_100:old", "may only be 'legacy'"),
    ("charuco:2x7:20:14:DICT_5X5_100", "at least 3x3 squares"),
    ("charuco:20x20:20:14:DICT_4X4_50", "needs 200 markers"),
])
def test_bad_specs_are_named_errors(spec, match):
    with pytest.raises(TargetSpecError, match=match):
        parse_target(spec)


def test_ids_and_points_follow_opencv_charuco_board():
    board = BOARD.opencv_board()
    cv = np.asarray(board.getChessboardCorners())
    assert len(cv) == BOARD.n_features
    np.testing.assert_allclose(BOARD.points()[:, :2] + BOARD.square, cv[:, :2])


def _occluded_views(n=6, frac=0.3, seed=4):
    rng = np.random.default_rng(seed)
    out = []
    for k, pose in enumerate(random_views(CAMERA, BOARD, n, seed=seed, fill=(0.5, 0.7), margin=10.0)):
        img = render_target(CAMERA, pose, BOARD, supersample=6, blur=1.0, noise=2.0, seed=k).copy()
        ids, px = true_pixels(CAMERA, pose, BOARD)
        lo, hi = px.min(axis=0), px.max(axis=0)
        w, h = np.sqrt(frac) * (hi - lo)             # a rectangle of 30 % of the board's extent
        x0 = rng.uniform(lo[0], hi[0] - w)
        y0 = rng.uniform(lo[1], hi[1] - h)
        img[int(y0):int(y0 + h) + 1, int(x0):int(x0 + w) + 1] = 128
        near = ((px[:, 0] > x0 - 8) & (px[:, 0] < x0 + w + 8) & (px[:, 1] > y0 - 8) & (px[:, 1] < y0 + h + 8))
        out.append((img, ids, px, ids[~near]))
    return out


def test_occluded_views_give_right_ids_and_beat_cornersubpix():
    found = visible = 0
    err_ours, err_cv = [], []
    for img, ids, px, vis in _occluded_views():
        truth = dict(zip(ids.tolist(), px))
        det = detect_charuco(img, BOARD)
        cv = detect_charuco(img, BOARD, refine="opencv", window=4)   # cornerSubPix's best window here (3-5)
        e = det.pixels - np.array([truth[i] for i in det.ids])
        assert np.abs(e).max() < 0.5, "a wrong id (or a corner far off)"
        found += np.isin(vis, det.ids).sum()
        visible += len(vis)
        both = np.intersect1d(det.ids, cv.ids)
        err_ours.append(det.pixels[np.searchsorted(det.ids, both)] - np.array([truth[i] for i in both]))
        err_cv.append(cv.pixels[np.searchsorted(cv.ids, both)] - np.array([truth[i] for i in both]))
    rms = [float(np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1)))) for e in (err_ours, err_cv)]
    assert found >= 0.9 * visible, (found, visible)
    assert rms[0] <= rms[1], rms
    assert rms[0] < 0.03


def test_too_few_corners_and_a_chessboard_image_are_rejected(tmp_path):
    img, ids, px, _ = _occluded_views(1, frac=0.0)[0]
    x, y = np.rint(px[0]).astype(int)
    tile = np.ascontiguousarray(img[max(y - 25, 0):y + 25, max(x - 25, 0):x + 25])
    with pytest.raises(TargetNotFoundError, match="ChArUco board 9x7"):
        detect_charuco(tile, BOARD)
    cb = Checkerboard(8, 6, 20.0)
    pose, = random_views(CAMERA, cb, 1, seed=2, fill=(0.5, 0.7), margin=10.0)
    chess = render_target(CAMERA, pose, cb, supersample=4, blur=1.0, noise=1.0, seed=0)
    with pytest.raises(TargetNotFoundError, match="no DICT_5X5_100 marker"):
        detect_charuco(chess, BOARD)
    cv2.imwrite(str(tmp_path / "chess.png"), chess)
    cv2.imwrite(str(tmp_path / "charuco.png"), img)
    obs = detect_images([tmp_path / "chess.png", tmp_path / "charuco.png"], BOARD)
    assert [v.name for v in obs.views] == ["charuco.png"]
    assert obs.rejected[0][0] == "chess.png" and "marker" in obs.rejected[0][1]
    assert obs.views[0].detection["finder"] == "charuco"
    with pytest.raises(TargetNotFoundError, match="not found in any of the 1 readable images"):
        detect_images([tmp_path / "chess.png"], BOARD)
    with pytest.raises(TargetSpecError):
        detect_charuco(img, cb)


def test_charuco_target_rejects_bad_fields():
    with pytest.raises(TargetSpecError):
        Charuco(9, 7, 20.0, float("nan"))
    with pytest.raises(TargetSpecError):
        Charuco(9, 7.0, 20.0, 10.0)
