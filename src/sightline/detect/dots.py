"""Circular dot grids: dot centers with the perspective bias of the ellipse center corrected.

A dot of a planar target images (through a pinhole) as an ellipse, but the image of the dot's
center is *not* the ellipse's center: the perspective bias grows with the dot's size, the tilt and
the closeness of the camera (about 0.1 px for 2.5 mm dots at 200 mm and 40° tilt with f = 3500 px).

Detection (:func:`detect_dots`):

1. Otsu threshold, dark connected components, kept by area and fill (the dots);
2. each dot's center as the first moment of its darkness ``w = (bg − I)/(bg − fg)`` clipped to
   [0, 1] in a *circular* window re-centered on the estimate (3 passes), radius the blob's half
   extent + 3 px (its blurred rim) but at most half the distance to the nearest dot; ``bg`` is the
   median of a 1.5 px ring outside the window, ``fg`` the window's 2nd percentile (the grey-level
   moments of an anti-aliased, blurred dot are those of the ideal ellipse: a symmetric blur keeps
   the centroid); the area centroid of an ellipse is its center — the *raw* center. A window fixed
   to the blob's pixel box instead is neither symmetric about the dot nor clear of its neighbours:
   on a 1 mm grid of 0.5 mm dots (≈ 8 px dots 15 px apart) it was off by 0.12–0.23 px rms, the
   circular one by 0.023 px (the renderer's own quantization is 0.02 px at supersample 3);
3. row-major ids: the four outer corners of the grid's convex hull give a homography from the
   grid, which assigns every dot; the id of dot 0 is the corner nearest the image's top-left, the
   ids run toward the neighbouring corner that keeps the target's frame right-handed (its z axis
   away from the camera). A square symmetric grid is ambiguous by quarter turns: :func:`turn_ids`
   relabels (a multi-camera rig needs the same labelling in every camera).

Bias correction (:func:`correct_dot_centers`): the homography ``H`` of the raw centers maps the
dot circle ``C`` (a conic in the target plane) to the image conic ``H⁻ᵀ C H⁻¹``; its center minus
``H`` (dot center) is the bias, subtracted from the raw center. With a camera model and the pose,
:func:`correct_dot_centers_model` does the same through the full model (distortion and tilt
included): the projected outline's area centroid minus the projected center. Both can be iterated
(the homography from corrected centers).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sightline.errors import SightlineError, TargetNotFoundError
from sightline.observations import View


@dataclass(frozen=True)
class DotDetection:
    """Dot centers of one image: ``ids`` (N,), raw ellipse centers and corrected centers (N, 2) px.

    Parameters
    ----------
    ids : (N,) ndarray of int
        Row-major dot ids of the grid.
    raw : (N, 2) ndarray
        Centers of the fitted dot ellipses, px (biased by perspective).
    pixels : (N, 2) ndarray
        The centers after the bias correction (equal to ``raw`` when none was applied), px.
    homography : (3, 3) ndarray
        Target (x, y) → pixels, from the corrected centers.
    """

    ids: np.ndarray
    raw: np.ndarray
    pixels: np.ndarray
    homography: np.ndarray      #: target (x, y) → pixels, from the corrected centers

    def to_view(self, name: str, corrected: bool = True) -> View:
        """The dots as an observations view.

        Parameters
        ----------
        name : str
            The view's name.
        corrected : bool, default True
            Use the bias-corrected centers (False: the raw ellipse centers).

        Returns
        -------
        View
            ``ids`` with the chosen centers.
        """
        return View(name, self.ids, self.pixels if corrected else self.raw)


def _to_float(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise SightlineError(f"expected a grey image (H, W), got shape {img.shape}")
    scale = 257.0 if img.dtype == np.uint16 else 1.0
    return img.astype(float) / scale


def _blobs(img, target_n: int):
    u8 = np.clip(img, 0, 255).astype(np.uint8)
    _, bw = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    n, lab, stats, cent = cv2.connectedComponentsWithStats(bw, connectivity=8)
    h, w = img.shape
    keep = []
    for i in range(1, n):
        x, y, bw_, bh, area = stats[i]
        if area < 12 or x == 0 or y == 0 or x + bw_ >= w or y + bh >= h:
            continue
        if area < 0.5 * bw_ * bh:           # a dot fills ~π/4 of its box
            continue
        keep.append(i)
    if len(keep) > target_n:                 # keep the target_n most typical areas
        areas = stats[keep, cv2.CC_STAT_AREA]
        med = np.median(areas)
        keep = [keep[i] for i in np.argsort(np.abs(np.log(areas / med)))[:target_n]]
    return stats[keep], cent[keep]


def _moment_center(img, center, radius, passes: int = 3):
    """Darkness centroid in a circular window of ``radius`` px, re-centered ``passes`` times (see step 2)."""
    h, w = img.shape
    c = np.asarray(center, float).copy()
    outer = radius + 1.5
    for _ in range(passes):
        x0, y0 = max(int(np.floor(c[0] - outer)), 0), max(int(np.floor(c[1] - outer)), 0)
        x1, y1 = min(int(np.ceil(c[0] + outer)) + 1, w), min(int(np.ceil(c[1] + outer)) + 1, h)
        win = img[y0:y1, x0:x1]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
        inside = d2 <= radius * radius
        ring = ~inside & (d2 <= outer * outer)
        if not inside.any() or not ring.any():
            return np.array([np.nan, np.nan])
        bg = np.median(win[ring])
        fg = np.percentile(win[inside], 2)
        if bg - fg <= 1e-9:
            return np.array([np.nan, np.nan])
        wgt = np.clip((bg - win) / (bg - fg), 0.0, 1.0) * inside
        m = wgt.sum()
        c = np.array([(wgt * xx).sum() / m, (wgt * yy).sum() / m])
    return c


def _dot_centers(img, stats, blob_centroids):
    """Raw centers of the blobs (step 2): window radius from each blob's extent and its nearest neighbour."""
    from scipy.spatial import cKDTree

    cent = np.asarray(blob_centroids, float)
    nn = cKDTree(cent).query(cent, 2)[0][:, 1] if len(cent) > 1 else np.full(len(cent), np.inf)
    out = []
    for s, c, d in zip(stats, cent, nn):
        radius = min(0.5 * max(s[2], s[3]) + 3.0, 0.5 * d)
        out.append(_moment_center(img, c, radius))
    return np.array(out).reshape(-1, 2)


def _order(centers, target):
    """Row-major ids of detected centers (all cols × rows dots must be present)."""
    cols, rows = target.cols, target.rows
    hull = cv2.convexHull(centers.astype(np.float32)).reshape(-1, 2).astype(float)
    approx = cv2.approxPolyDP(hull.astype(np.float32), 0.02 * cv2.arcLength(hull.astype(np.float32), True),
                              True).reshape(-1, 2)
    if len(approx) != 4:
        raise TargetNotFoundError(f"the dots do not form a {cols}x{rows} grid (hull has {len(approx)} corners)")
    corners = []
    for a in approx:                            # snap to the nearest detected centers
        corners.append(centers[np.argmin(np.linalg.norm(centers - a, axis=1))])
    corners = np.array(corners)
    # start at the corner nearest the image's top-left; orientation: keep the hull's winding such that the
    # target frame (x along columns, y along rows, z into the target) is right-handed as seen by the camera
    start = int(np.argmin(corners.sum(1)))
    corners = np.roll(corners, -start, axis=0)
    area = 0.5 * np.sum(corners[:, 0] * np.roll(corners[:, 1], -1) - np.roll(corners[:, 0], -1) * corners[:, 1])
    if area < 0:                                 # image y is down: clockwise on screen has positive area
        corners = np.r_[corners[:1], corners[1:][::-1]]
    grid = np.array([[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]], float)
    if cols != rows:
        # the long side of the grid goes along the long side of the image quadrilateral
        d01 = np.linalg.norm(corners[1] - corners[0])
        d03 = np.linalg.norm(corners[3] - corners[0])
        if (d01 < d03) != (cols < rows):
            raise TargetNotFoundError("the grid's orientation is ambiguous in this view (rectangular grid turned "
                                      "by 90°); use a square grid or turn the target")
    H, _ = cv2.findHomography(grid, corners)
    g = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2).astype(float)
    pred = cv2.perspectiveTransform(g[None], H)[0]
    d = np.linalg.norm(pred[:, None, :] - centers[None], axis=-1)
    assign = d.argmin(1)
    spacing = np.linalg.norm(pred[1] - pred[0])
    if len(set(assign)) != len(g) or d[np.arange(len(g)), assign].max() > 0.3 * spacing:
        raise TargetNotFoundError(f"the dots do not form a {cols}x{rows} grid")
    return centers[assign]


def turn_ids(target, ids, quarter_turns: int):
    """Relabel row-major ids of a square grid by quarter turns (the grid's symmetry), counter-clockwise
    in the target frame: id ``(r, c)`` becomes ``(c, n − 1 − r)`` per turn.

    Parameters
    ----------
    target : DotGrid
        A square grid (``cols == rows``).
    ids : array_like of int
        Row-major ids to relabel.
    quarter_turns : int
        Number of counter-clockwise quarter turns (taken modulo 4).

    Returns
    -------
    ndarray
        The relabelled ids, same shape as ``ids``.

    Raises
    ------
    SightlineError
        The grid is not square.
    """
    if target.cols != target.rows:
        raise SightlineError("only a square grid can be turned by a quarter turn")
    n = target.cols
    r, c = np.divmod(np.asarray(ids, int), n)
    for _ in range(int(quarter_turns) % 4):
        r, c = c, n - 1 - r
    return r * n + c


def _circle_conic(cx, cy, rad):
    return np.array([[1.0, 0, -cx], [0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - rad * rad]])


def conic_center(C) -> np.ndarray:
    """Center (2,) of a conic given as a symmetric 3×3 matrix.

    Parameters
    ----------
    C : (3, 3) ndarray
        A central conic (ellipse or hyperbola); its upper-left 2 × 2 block must be invertible.

    Returns
    -------
    ndarray
        (2,) the point where the conic's gradient vanishes, in the conic's coordinates.
    """
    return np.linalg.solve(C[:2, :2], -C[:2, 2])


def correct_dot_centers(target, ids, raw, iterations: int = 2):
    """Perspective-bias correction by the target homography (no camera model needed).

    Parameters
    ----------
    target : DotGrid
        The grid (dot positions and ``dot_diameter``).
    ids : (N,) array_like of int
        Ids of the dots in ``raw``.
    raw : (N, 2) array_like
        Measured ellipse centers, px.
    iterations : int, default 2
        Rounds of homography fit and bias update.

    Raises
    ------
    TargetNotFoundError
        The centers do not determine a homography.

    Returns
    -------
    corrected : (N, 2) px; H : (3, 3) target (x, y) → pixels from the corrected centers.
    """
    P = target.points(ids)[:, :2]
    rad = 0.5 * target.dot_diameter
    pix = np.asarray(raw, float).copy()
    for _ in range(iterations):
        H, _ = cv2.findHomography(P, pix, 0)
        if H is None:
            raise TargetNotFoundError("the dot centers do not determine a homography")
        Hi = np.linalg.inv(H)
        bias = []
        for (x, y) in P:
            Cimg = Hi.T @ _circle_conic(x, y, rad) @ Hi
            c = H @ np.array([x, y, 1.0])
            bias.append(conic_center(Cimg) - c[:2] / c[2])
        pix = np.asarray(raw, float) - np.array(bias)
    H, _ = cv2.findHomography(P, pix, 0)
    return pix, H


def _polygon_centroid(poly):
    x, y = poly[..., 0], poly[..., 1]
    xn, yn = np.roll(x, -1, -1), np.roll(y, -1, -1)
    cr = x * yn - xn * y
    a = cr.sum(-1) / 2
    return np.stack([((x + xn) * cr).sum(-1), ((y + yn) * cr).sum(-1)], -1) / (6 * a[..., None])


def correct_dot_centers_model(target, ids, raw, model, rvec, tvec, n_outline: int = 256):
    """Perspective-bias correction through a camera model and the target pose (distortion, tilt included):
    ``raw − (centroid of the projected dot outline − projected dot center)``.

    Parameters
    ----------
    target : DotGrid
        The grid whose dots were measured.
    ids : (N,) array_like of int
        Dot ids, in the order of ``raw``.
    raw : (N, 2) array_like
        Measured dot centers, px.
    model : CameraModel
        The camera (its distortion is part of the correction).
    rvec, tvec : (3,) array_like
        Pose ``cam_from_target`` of the grid (rotation vector, translation in the target unit).
    n_outline : int, default 256
        Points sampled around each dot's rim to form its projected outline.

    Returns
    -------
    ndarray
        (N, 2) corrected centers, px.
    """
    P = target.points(ids)
    rad = 0.5 * target.dot_diameter
    t = np.linspace(0, 2 * np.pi, n_outline, endpoint=False)
    ring = np.stack([rad * np.cos(t), rad * np.sin(t), np.zeros_like(t)], -1)
    outline = model.project(P[:, None, :] + ring[None], rvec, tvec)
    center = model.project(P, rvec, tvec)
    return np.asarray(raw, float) - (_polygon_centroid(outline) - center)


def detect_dots(image, target, correct: bool = True) -> DotDetection:
    """Detect a dot grid's centers in one image.

    Parameters
    ----------
    image : (H, W) grey (uint8, uint16 or float 0..255).
    target : DotGrid.
    correct : apply the homography bias correction (else ``pixels`` = raw centers).

    Returns
    -------
    DotDetection
        Every dot of the grid, in id order, with the homography of the centers.

    Raises
    ------
    TargetNotFoundError : fewer dots than the grid has, or no grid order.
    """
    img = _to_float(image)
    n = target.cols * target.rows
    stats, blob_centroids = _blobs(img, n)
    if len(stats) < n:
        raise TargetNotFoundError(f"dot grid {target.cols}x{target.rows} not found; {len(stats)} dots of {n}")
    centers = _dot_centers(img, stats, blob_centroids)
    if not np.all(np.isfinite(centers)):
        raise TargetNotFoundError("a dot has no contrast")
    raw = _order(centers, target)
    ids = np.arange(n)
    if correct:
        pix, H = correct_dot_centers(target, ids, raw)
    else:
        pix = raw
        H, _ = cv2.findHomography(target.points(ids)[:, :2], raw, 0)
    return DotDetection(ids, raw, pix, H)
