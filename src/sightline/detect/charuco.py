"""ChArUco board detection: OpenCV's ``CharucoDetector`` for markers and ids, our fit for sub-pixel corners.

1. ``cv2.aruco.CharucoDetector(board).detectBoard`` finds the ArUco markers, and from them the
   chessboard corners between markers with OpenCV's ids (row by row of the board image, as
   :class:`sightline.targets.charuco.Charuco` numbers them). Partial and occluded boards are
   fine: every corner is identified by the markers beside it. OpenCV reports only corners
   next to a detected marker; the others are predicted from nearby corners and markers by
   local homographies and kept where the fit finds an X-junction at the prediction.
2. A homography from the target plane to the image (fitted to OpenCV's corners) gives each
   corner's two edge directions and the local square size.
3. Every corner is refined by :func:`sightline.detect.subpixel.refine_saddle` (window 0.4 × the
   local square size, between 2 and 7 px, widened to the blur's support as for chessboards);
   corners whose fit is no X-junction are dropped (``dropped_ids``). ``refine="opencv"`` keeps
   ``cv2.cornerSubPix`` instead, ``"none"`` OpenCV's positions.
4. A view with fewer than 4 corners, or with all corners on one line, cannot give a pose: it is
   rejected with that reason (:class:`TargetNotFoundError`).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from sightline.detect.chessboard import (REFINE_METHODS, ChessboardDetection, _corner_like, _to_uint8, _widen_to_blur,
                                         as_gray)
from sightline.detect.subpixel import refine_opencv, refine_saddle
from sightline.errors import SightlineError, TargetNotFoundError, TargetSpecError

#: fewest corners a view needs (a homography; fewer, or all on one line, give no pose)
MIN_CORNERS = 4


@functools.lru_cache(maxsize=8)
def _detector(board_key: tuple):
    from sightline.targets.charuco import charuco_from_dict

    board = charuco_from_dict(dict(board_key)).opencv_board()
    return cv2.aruco.CharucoDetector(board)


def _key(target) -> tuple:
    return tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in sorted(target.to_dict().items()))


def _collinear(points: np.ndarray) -> bool:
    """Whether target points (n, 2) lie on one line (relative spread across it below 1e-6)."""
    c = points - points.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(len(s) < 2 or s[1] <= 1e-6 * max(s[0], 1e-12))


def _predict_missing(target, ids, px, marker_corners, marker_ids, shape):
    """Board corners OpenCV did not report, predicted from nearby known points by local homographies.

    Anchors: OpenCV's corners and the detected markers' corners (board coordinates from
    ``CharucoBoard.getObjPoints``). A missing corner is predicted from its 8 nearest anchors on
    the board when the nearest lies within 1.5 squares; predictions outside the image are dropped.
    Returns ids (m,) and pixels (m, 2).
    """
    board = target.opencv_board()
    obj = board.getObjPoints()
    board_ids = np.asarray(board.getIds()).reshape(-1).tolist()
    a_xy = [target.points(ids)[:, :2]]
    a_px = [px]
    if marker_ids is not None:
        for mc, mid in zip(marker_corners, np.asarray(marker_ids).reshape(-1)):
            if int(mid) in board_ids:
                o = np.asarray(obj[board_ids.index(int(mid))], float)[:, :2] - target.square  # OpenCV → our frame
                a_xy.append(o)
                a_px.append(np.asarray(mc, float).reshape(-1, 2))
    a_xy, a_px = np.concatenate(a_xy), np.concatenate(a_px)
    missing = np.setdiff1d(target.ids, ids)
    out_ids, out_px = [], []
    h, w = shape
    for i in missing:
        p = target.points([i])[0, :2]
        d = np.linalg.norm(a_xy - p, axis=1)
        near = np.argsort(d)[:8]
        if d[near[0]] > 1.5 * target.square or len(near) < 4 or _collinear(a_xy[near]):
            continue
        H, _ = cv2.findHomography(a_xy[near], a_px[near], 0)
        if H is None:
            continue
        q = H @ np.r_[p, 1.0]
        if abs(q[2]) < 1e-12:
            continue
        q = q[:2] / q[2]
        if 2 <= q[0] <= w - 3 and 2 <= q[1] <= h - 3:
            out_ids.append(int(i))
            out_px.append(q)
    return np.asarray(out_ids, int), np.asarray(out_px, float).reshape(-1, 2)


def detect_charuco(image, target, refine: str = "sightline", *, window: int | None = None) -> ChessboardDetection:
    """Find a ChArUco board's corners with their ids and locate them to sub-pixel accuracy.

    Parameters
    ----------
    image : array_like (H, W) or (H, W, 3|4)
        Grey or BGR(A) image, any numeric dtype.
    target : sightline.targets.charuco.Charuco
        The board.
    refine : {"sightline", "opencv", "none"}
        Sub-pixel method (module docstring).
    window : int, optional
        Half-width of the refinement window (px); default per corner from the local square size.

    Returns
    -------
    ChessboardDetection
        ``finder`` is ``"charuco"``; ids increasing.

    Raises
    ------
    TargetNotFoundError
        No marker of the board's dictionary, fewer than :data:`MIN_CORNERS` corners, or all
        corners on one line.
    TargetSpecError
        ``target`` is not a ChArUco board.
    SightlineError
        Unknown ``refine`` or a window outside 2–50 px.
    """
    if getattr(target, "kind", None) != "charuco":
        raise TargetSpecError(f"ChArUco detection needs a ChArUco target, got {type(target).__name__}")
    if refine not in REFINE_METHODS:
        raise SightlineError(f"refine must be one of {', '.join(REFINE_METHODS)}, got {refine!r}")
    if window is not None and not (isinstance(window, (int, np.integer)) and 2 <= window <= 50):
        raise SightlineError(f"window must be a half-width of 2 to 50 pixels, got {window!r}")
    gray = as_gray(image)
    u8 = _to_uint8(image, gray)
    corners, ids, marker_corners, marker_ids = _detector(_key(target)).detectBoard(u8)
    what = f"ChArUco board {target.squares_x}x{target.squares_y} ({target.dictionary})"
    if marker_ids is None or len(marker_ids) == 0:
        raise TargetNotFoundError(f"{what} not found; no {target.dictionary} marker in the image")
    n = 0 if ids is None else len(ids)
    if n < MIN_CORNERS:
        raise TargetNotFoundError(f"{what} not found; {len(marker_ids)} markers but only {n} corners "
                                  f"(a view needs {MIN_CORNERS})")
    ids = ids.reshape(-1).astype(int)
    px = corners.reshape(-1, 2).astype(np.float64)
    predicted = np.zeros(len(ids), bool)
    if refine != "none":
        more_ids, more_px = _predict_missing(target, ids, px, marker_corners, marker_ids, gray.shape)
        ids, px = np.r_[ids, more_ids], np.r_[px, more_px]
        predicted = np.r_[predicted, np.ones(len(more_ids), bool)]
    order = np.argsort(ids)
    ids, px, predicted = ids[order], px[order], predicted[order]
    n = len(ids)
    board_xy = target.points(ids)[:, :2]
    if _collinear(board_xy):
        raise TargetNotFoundError(f"{what} not found; its {n} corners lie on one line (no pose)")
    H, _ = cv2.findHomography(board_xy, px, 0)
    if H is None:
        raise TargetNotFoundError(f"{what} not found; its corners give no homography")
    s = target.square

    def to_img(p):
        q = np.c_[p, np.ones(len(p))] @ H.T
        return q[:, :2] / q[:, 2:]

    du = to_img(board_xy + [0.5 * s, 0]) - to_img(board_xy - [0.5 * s, 0])
    dv = to_img(board_xy + [0, 0.5 * s]) - to_img(board_xy - [0, 0.5 * s])
    local = np.minimum(np.linalg.norm(du, axis=1), np.linalg.norm(dv, axis=1))
    nan = np.full(n, np.nan)
    none = np.zeros(0, int)
    if refine == "none":
        return ChessboardDetection(ids, px, refine, "charuco", nan, nan, nan, none)
    # the clean X-junction around a corner reaches to the markers in the white squares: their
    # nearest corner is (square - marker) / 2 away along each axis, 0.71 (square - marker) along
    # the diagonal; keep the disc window inside that, with room for the blur
    frac = min(0.4, 0.6 * (target.square - target.marker) / target.square)
    auto = np.clip(np.floor(frac * local), 2, 7).astype(int)
    half = auto if window is None else np.full(n, int(window))
    fitted, ok, info = refine_saddle(gray, px, du, dv, half=half)
    cap = np.clip(np.floor(frac * local), 2, None).astype(int)
    fitted, ok, info = _widen_to_blur(gray, px, du, dv, half, cap, fitted, ok, info)
    keep = _corner_like(ok, info)
    # a corner predicted from its neighbours (not reported by OpenCV) is kept only where the fit
    # found an X-junction right there: the occluded or unseen ones are not corner-like, and the
    # marker bits' own junctions lie at least (square - marker) / 2 away
    moved = np.linalg.norm(fitted - px, axis=1)
    keep &= ~predicted | (moved < np.maximum(1.5, 0.1 * local))
    if keep.sum() < MIN_CORNERS or _collinear(board_xy[keep]):
        raise TargetNotFoundError(f"{what} not found; only {int(keep.sum())} of its {n} corners fit as X-junctions "
                                  "(or they lie on one line)")
    if refine == "opencv":
        kept = keep
        start = np.where(predicted[:, None], fitted, px)[kept]
        return ChessboardDetection(ids[kept], refine_opencv(gray, start, half=5 if window is None else int(window)),
                                   refine, "charuco", nan[kept], nan[kept], nan[kept], ids[~kept])
    return ChessboardDetection(ids[keep], fitted[keep], refine, "charuco", info["contrast"][keep],
                               info["sigma"][keep], info["rms"][keep], ids[~keep])


def detect_charuco_images(paths, target, refine: str = "sightline", progress=None, jobs: int | None = 1,
                          window: int | None = None):
    """:func:`detect_charuco` over image files → :class:`~sightline.observations.Observations`.

    Parameters
    ----------
    paths : iterable of path-like
    target : Charuco
    refine : {"sightline", "opencv", "none"}
    progress : callable(i, n, name), optional
    jobs : int or None
        Worker processes (None: core count); the result equals the serial one.
    window : int, optional
        Refinement half-width (px).

    Returns
    -------
    Observations
        Views with the corners found (any subset of the board); images without the board are
        listed in ``rejected`` with the reason.

    Raises
    ------
    ImageReadError : no paths, or none readable.
    TargetNotFoundError : the board was found in none of the readable images.
    """
    from sightline.detect.each import detect_each

    if refine not in REFINE_METHODS:
        raise SightlineError(f"refine must be one of {', '.join(REFINE_METHODS)}, got {refine!r}")
    return detect_each(paths, target, functools.partial(detect_charuco, target=target, refine=refine, window=window),
                       progress, f"ChArUco board {target.squares_x}x{target.squares_y} ({target.dictionary}) not found "
                       "in any of the {n_read} readable images", jobs=jobs)
