"""Tomasi & Zhang's checkerboard corner detector (Section 5), selectable beside our X-junction fit.

Filter: a 5 × 5 kernel whose center row and column are zero, the top-left and bottom-right 2 × 2
blocks +1 and the other two −1. Correlated with the image, it responds most strongly (in absolute
value; the sign tells the two kinds of X-junction apart) at checkerboard corners.

Sub-pixel position: around the integer extremum of ``|response|``, fit
``q(x, y) = A (x − cx)² + B (y − cy)²`` to the 5 × 5 window by the differences to the center
sample: ``q_k − q_0 = A (x_k² − x_0²) − 2 A cx (x_k − x_0) + B (y_k² − y_0²) − 2 B cy (y_k − y_0)``,
linear in ``θ = [A, A cx, B, B cy]`` — 24 equations, 4 unknowns, least squares — and take
``(cx, cy) = (θ₂/θ₁, θ₄/θ₃)``.

* :func:`tz_response` — the filter response.
* :func:`refine_corners_tz` — the quadratic fit around given approximate corners.
* :func:`detect_corners_tz` — every corner in an image (local extrema of ``|response|``).
* :func:`detect_chessboard_tz` — :func:`sightline.detect.detect_chessboard` for the board and its
  ids, with the corners refined by ``refine="tz"`` (the paper's), ``"sightline"`` or ``"opencv"``.

Pixel convention: (0, 0) is the center of the top-left pixel, x right, y down.
"""

from __future__ import annotations

import cv2
import numpy as np

from sightline.errors import ShapeError, SightlineError

REFINE_METHODS_TZ = ("tz", "sightline", "opencv", "none")


def tz_kernel() -> np.ndarray:
    """The paper's 5 × 5 corner filter (float32).

    Returns
    -------
    ndarray
        (5, 5) float32: +1 in the top-left and bottom-right 2 × 2 blocks, −1 in the other two, 0 on the
        middle row and column.
    """
    k = np.zeros((5, 5), np.float32)
    k[:2, :2] = 1
    k[3:, 3:] = 1
    k[:2, 3:] = -1
    k[3:, :2] = -1
    return k


def _gray(image) -> np.ndarray:
    from sightline.detect.chessboard import as_gray

    return np.asarray(as_gray(image), np.float32)


def tz_response(image) -> np.ndarray:
    """Correlation of the image with :func:`tz_kernel` (H, W) float32 (reflected borders).

    Parameters
    ----------
    image : array_like
        Grey or BGR image (see :func:`~sightline.detect.chessboard.as_gray`).

    Returns
    -------
    ndarray
        (H, W) float32 response; its sign tells the two corner polarities apart.
    """
    g = _gray(image)
    return cv2.filter2D(g, cv2.CV_32F, tz_kernel(), borderType=cv2.BORDER_REFLECT)


_OFF = np.array([(dx, dy) for dy in range(-2, 3) for dx in range(-2, 3) if (dx, dy) != (0, 0)], float)
_DESIGN = np.c_[_OFF[:, 0] ** 2, -2 * _OFF[:, 0], _OFF[:, 1] ** 2, -2 * _OFF[:, 1]]      # (24, 4), x0 = y0 = 0
_PINV = np.linalg.pinv(_DESIGN)


def quadratic_peak(window) -> tuple[float, float]:
    """``(cx, cy)`` offsets (px) from the center of a 5 × 5 window by the paper's 24 × 4 fit.

    NaN where the fit has no extremum (``A`` or ``B`` zero, or of different signs).

    Parameters
    ----------
    window : (5, 5) array_like
        Filter response around an integer extremum, the extremum at ``[2, 2]``.

    Returns
    -------
    (float, float)
        Sub-pixel offsets ``(cx, cy)`` of the extremum, px, or ``(nan, nan)``.

    Raises
    ------
    ShapeError
        ``window`` is not 5 × 5.
    """
    w = np.asarray(window, float)
    if w.shape != (5, 5):
        raise ShapeError(f"the quadratic fit needs a 5 × 5 window, got {w.shape}")
    d = (w.ravel() - w[2, 2])
    d = np.delete(d, 12)
    th = _PINV @ d
    A, Acx, B, Bcy = th
    if A == 0 or B == 0 or np.sign(A) != np.sign(B):
        return float("nan"), float("nan")
    return float(Acx / A), float(Bcy / B)


def refine_corners_tz(image, corners, search: int = 2) -> np.ndarray:
    """Refine approximate corners (n, 2) by the paper's method; (n, 2), NaN where the fit fails.

    The integer extremum of ``|response|`` is searched within ``±search`` px of each rounded
    corner, then the 24 × 4 quadratic fit of the 5 × 5 window around it gives the sub-pixel
    position (accepted only within 1.5 px of that extremum).

    Parameters
    ----------
    image : array_like
        Grey or BGR image.
    corners : (n, 2) array_like
        Approximate corner pixels (rows with NaN are passed through as NaN).
    search : int, default 2
        Half-size of the square searched for the integer extremum, px.

    Returns
    -------
    ndarray
        (n, 2) refined corners, px; NaN rows where no fit was accepted.
    """
    resp = np.abs(tz_response(image)).astype(float)
    h, w = resp.shape
    c = np.asarray(corners, float).reshape(-1, 2)
    out = np.full_like(c, np.nan)
    for i, (x, y) in enumerate(c):
        if not np.isfinite(x + y):
            continue
        xi, yi = int(round(x)), int(round(y))
        x0, x1 = max(2, xi - search), min(w - 3, xi + search)
        y0, y1 = max(2, yi - search), min(h - 3, yi + search)
        if x1 < x0 or y1 < y0:
            continue
        patch = resp[y0:y1 + 1, x0:x1 + 1]
        py, px = np.unravel_index(np.argmax(patch), patch.shape)
        mx, my = x0 + px, y0 + py
        dx, dy = quadratic_peak(resp[my - 2:my + 3, mx - 2:mx + 3])
        if np.isfinite(dx) and abs(dx) <= 1.5 and abs(dy) <= 1.5:
            out[i] = (mx + dx, my + dy)
    return out


def detect_corners_tz(image, threshold: float = 0.3, min_distance: int = 4) -> np.ndarray:
    """All corners (n, 2) in an image: local maxima of ``|response|`` above ``threshold`` × its maximum,
    at least ``min_distance`` px apart, refined by :func:`quadratic_peak`.

    Parameters
    ----------
    image : array_like
        Grey or BGR image.
    threshold : float, default 0.3
        Fraction of the strongest ``|response|`` a peak must exceed.
    min_distance : int, default 4
        Non-maximum suppression radius, px.

    Returns
    -------
    ndarray
        (n, 2) corner pixels (NaN rows where the quadratic fit failed); (0, 2) for a flat image.
    """
    resp = np.abs(tz_response(image))
    if not resp.max() > 0:
        return np.zeros((0, 2))
    k = 2 * int(min_distance) + 1
    dil = cv2.dilate(resp, np.ones((k, k), np.uint8))
    peaks = (resp >= dil) & (resp > threshold * resp.max())
    peaks[:2] = peaks[-2:] = False
    peaks[:, :2] = peaks[:, -2:] = False
    ys, xs = np.nonzero(peaks)
    return refine_corners_tz(image, np.c_[xs, ys], search=0)


def detect_chessboard_tz(image, target, refine: str = "tz"):
    """Find a chessboard (OpenCV finders and our id ordering/checks) and refine its corners.

    ``refine``: ``"tz"`` (the paper's filter and quadratic fit), ``"sightline"`` (our X-junction
    fit), ``"opencv"`` (``cv2.cornerSubPix``) or ``"none"``. Corners whose ``tz`` fit fails are dropped.

    Parameters
    ----------
    image : array_like
        Grey or BGR image of the board.
    target : Checkerboard
        The board's inner-corner grid.
    refine : str, default ``"tz"``
        One of :data:`REFINE_METHODS_TZ`, as above.

    Returns
    -------
    View-ready ``(ids (n,), pixels (n, 2))`` and the :class:`ChessboardDetection` of the finder.
    """
    from sightline.detect.chessboard import detect_chessboard

    if refine not in REFINE_METHODS_TZ:
        raise SightlineError(f"unknown corner refinement {refine!r}; known: {', '.join(REFINE_METHODS_TZ)}")
    if refine != "tz":
        det = detect_chessboard(image, target, refine=refine)
        return det.ids, det.pixels, det
    det = detect_chessboard(image, target, refine="sightline")
    px = refine_corners_tz(image, det.pixels)
    ok = np.isfinite(px).all(1)
    return det.ids[ok], px[ok], det
