"""Circle grids (:class:`sightline.targets.circlegrid.CircleGrid`), seeded by ``cv2.findCirclesGrid``.

1. ``cv2.findCirclesGrid`` (``CALIB_CB_SYMMETRIC_GRID`` or ``CALIB_CB_ASYMMETRIC_GRID``, its
   default blob detector) finds the whole grid and orders it: ids are the order it returns
   (``row * cols + col`` of OpenCV's object-point layout, as ``calibrateCamera`` users know it).
2. Every centre is re-measured as the dot-grid detector does (:mod:`sightline.detect.dots`): the
   darkness centroid in a circular window re-centred on the estimate (radius the circle's
   imaged radius + 3 px, at most half the distance to the nearest neighbour), then the
   perspective bias of the ellipse centre removed through the grid homography
   (:func:`~sightline.detect.dots.correct_dot_centers`).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from sightline.detect.chessboard import _to_uint8, as_gray
from sightline.detect.dots import DotDetection, _moment_center, correct_dot_centers
from sightline.errors import TargetNotFoundError, TargetSpecError


def detect_circle_grid(image, target, correct: bool = True) -> DotDetection:
    """Find a symmetric or asymmetric circle grid and measure its centres.

    Parameters
    ----------
    image : array_like (H, W) or (H, W, 3|4)
        Grey or BGR(A) image, any numeric dtype.
    target : CircleGrid
        The grid.
    correct : bool
        Remove the perspective bias of the ellipse centres (else ``pixels`` are the raw centres).

    Returns
    -------
    DotDetection
        Ids ``0 … cols·rows − 1`` in OpenCV's order, raw and corrected centres (x, y) px.

    Raises
    ------
    TargetNotFoundError
        ``findCirclesGrid`` does not find the whole grid, or a centre has no contrast.
    TargetSpecError
        ``target`` is not a circle grid.
    """
    if getattr(target, "kind", None) != "circlegrid":
        raise TargetSpecError(f"circle grid detection needs a CircleGrid target, got {type(target).__name__}")
    gray = as_gray(image)
    u8 = _to_uint8(image, gray)
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if target.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    ok, c = cv2.findCirclesGrid(u8, (target.cols, target.rows), flags=flags)
    name = f"{'asymmetric' if target.asymmetric else 'symmetric'} circle grid {target.cols}x{target.rows}"
    if not ok or c is None or len(c) != target.n_features:
        raise TargetNotFoundError(f"{name} not found")
    seeds = c.reshape(-1, 2).astype(np.float64)
    ids = np.arange(target.n_features)
    H, _ = cv2.findHomography(target.points(ids)[:, :2], seeds, 0)
    if H is None:
        raise TargetNotFoundError(f"{name} not found; its centres give no homography")
    # imaged radius: the homography's local scale at each centre times the circle radius
    P = target.points(ids)[:, :2]
    eps = 0.5 * target.dot_diameter

    def to_img(p):
        q = np.c_[p, np.ones(len(p))] @ H.T
        return q[:, :2] / q[:, 2:]

    r_px = 0.5 * np.maximum(np.linalg.norm(to_img(P + [eps, 0]) - to_img(P - [eps, 0]), axis=1),
                            np.linalg.norm(to_img(P + [0, eps]) - to_img(P - [0, eps]), axis=1))
    d = np.linalg.norm(seeds[:, None] - seeds[None], axis=-1)
    d[np.diag_indices_from(d)] = np.inf
    nn = d.min(axis=1)
    raw = np.array([_moment_center(gray, s, min(r + 3.0, 0.5 * n)) for s, r, n in zip(seeds, r_px, nn)])
    if not np.all(np.isfinite(raw)) or np.abs(raw - seeds).max() > 0.5 * nn.min():
        raise TargetNotFoundError(f"{name} not found; a circle has no contrast")
    if correct:
        pix, H = correct_dot_centers(target, ids, raw)
    else:
        pix = raw
    return DotDetection(ids, raw, pix, H)


def detect_circle_grid_images(paths, target, progress=None, jobs: int | None = 1, correct: bool = True):
    """:func:`detect_circle_grid` over image files → :class:`~sightline.observations.Observations`.

    Parameters
    ----------
    paths : iterable of path-like
    target : CircleGrid
    progress : callable(i, n, name), optional
    jobs : int or None
        Worker processes (None: core count); the result equals the serial one.
    correct : bool
        Perspective-bias correction of the centres.

    Returns
    -------
    Observations
    """
    from sightline.detect.each import detect_each

    return detect_each(paths, target, functools.partial(detect_circle_grid, target=target, correct=correct), progress,
                       f"circle grid {target.cols}x{target.rows} not found in any of the {{n_read}} readable images",
                       jobs=jobs)
