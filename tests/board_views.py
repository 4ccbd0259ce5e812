"""Rendered views of a Bouguet-like camera and board, for the corner-definition tests
(``test_detect_moment.py``, ``test_detect_spread.py``)."""

from __future__ import annotations

from sightline.detect import detect_chessboard
from sightline.detect.chessboard import _edge_directions
from sightline.models import CameraModel
from sightline.synth import random_views, render_target, true_pixels
from sightline.targets import Checkerboard

CAMERA = CameraModel.create("opencv5", (640, 480), fx=657.0, fy=657.0, cx=303.0, cy=242.6, k1=-0.254, k2=0.12)
BOARD = Checkerboard(13, 12, 30.0)


def rendered_views(n, **effects):
    """(image, truth, our detection, du, dv, grid) for ``n`` renders (blur 0.8, noise 1) with ``effects``
    (``render_target`` options); each whole board is found."""
    out = []
    for k, pose in enumerate(random_views(CAMERA, BOARD, n, seed=3, fill=(0.6, 0.9), margin=8.0)):
        img = render_target(CAMERA, pose, BOARD, supersample=6, blur=0.8, noise=1.0, seed=k, **effects)
        ids, px = true_pixels(CAMERA, pose, BOARD)
        det = detect_chessboard(img, BOARD)
        assert len(det) == BOARD.n_features
        grid = det.pixels.reshape(BOARD.rows, BOARD.cols, 2)
        du, dv = _edge_directions(grid)
        out.append((img, px[det.ids], det, du, dv, grid))
    return out
