"""Laser stripe centers with sub-pixel accuracy, per image column, and stripe–circle intersections.

The stripe of a line laser is a bright ridge across the image. Per column ``u``:

1. **Background removal**: the laser-off image of the same pose is subtracted when given;
   otherwise a white top-hat with a vertical structuring element of ``tophat`` px (longer than the
   stripe is wide, shorter than the white areas of the target) keeps the narrow bright stripe and
   removes the slowly varying scene.
2. **Peak**: the row of the largest value; the column is rejected (no stripe) when the peak is
   below ``min_contrast`` gray levels or below ``snr`` times the image's robust noise level, or
   when it lies within ``half_window`` px of the image border.
3. **Gaussian fit**: ``ln I(v)`` of the samples above 15 % of the peak within ``±half_window`` px is
   fitted by a parabola (weights ``I²``, the standard Gaussian-fit weighting), the stripe center is
   its vertex, ``−b / 2a``, and ``σ = √(−1 / 2a)`` its width; columns where the vertex leaves the
   window or the parabola opens upward are rejected.

The per-column model assumes the stripe crosses the columns (runs within ±45° of the image rows),
which is how a line-laser sensor is mounted; :func:`stripe_centers` raises for a stripe that is
steeper (most centers jumping by more than a pixel per column).

On a planar target the stripe is a straight image line (undistorted camera);
:func:`fit_stripe_line` fits it robustly and :func:`stripe_circle_points` intersects it with every
circle's conic: ``a1, b1`` of Liu's method.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sightline.detect.concentric import line_conic_intersections
from sightline.errors import DegenerateGeometryError, ShapeError, TargetNotFoundError
from sightline.geometry import fit_line


@dataclass(frozen=True)
class StripeDetection:
    """Sub-pixel stripe centers of one image.

    Parameters
    ----------
    points : (n, 2) ndarray
        Stripe centers (u, v), px, one per accepted column.
    amplitude : (n,) ndarray
        Peak height above background, gray levels.
    width : (n,) ndarray
        Gaussian σ across the stripe, px.
    rejected : int
        Number of columns without an accepted stripe.
    noise : float
        Robust noise level of the background-free image, gray levels.
    """

    points: np.ndarray      #: (n, 2) stripe centers (u, v) px, one per accepted column
    amplitude: np.ndarray   #: (n,) peak height above background, gray levels
    width: np.ndarray       #: (n,) Gaussian σ across the stripe, px
    rejected: int           #: number of columns without an accepted stripe
    noise: float            #: robust noise level of the background-free image, gray levels

    def __len__(self):
        return len(self.points)


def _gray(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ShapeError(f"expected a 2D gray image, got shape {img.shape}")
    return img.astype(np.float64)


def stripe_centers(image, *, background=None, tophat: int = 31, half_window: int = 6, min_contrast: float = 10.0,
                   snr: float = 8.0) -> StripeDetection:
    """Sub-pixel stripe center per column (see the module docstring).

    Parameters
    ----------
    image : (H, W) gray image with the laser on.
    background : optional (H, W) laser-off image of the same scene.
    tophat : vertical top-hat length, px (used without ``background``).
    half_window : half-size of the fitting window across the stripe, px.
    min_contrast : smallest accepted peak above background, gray levels.
    snr : smallest accepted peak over the robust noise level.

    Returns
    -------
    :class:`StripeDetection`.

    Raises
    ------
    TargetNotFoundError : no column with a stripe.
    """
    img = _gray(image)
    if background is not None:
        bg = _gray(background)
        if bg.shape != img.shape:
            raise ShapeError(f"background image {bg.shape} does not match the stripe image {img.shape}")
        T = img - bg
    else:
        k = int(tophat) | 1
        T = cv2.morphologyEx(img.astype(np.float32), cv2.MORPH_TOPHAT, np.ones((k, 1), np.uint8)).astype(np.float64)
    h, w = T.shape
    # robust noise: MAD of the vertical differences (insensitive to the stripe itself)
    noise = float(1.4826 * np.median(np.abs(np.diff(T, axis=0))) / np.sqrt(2)) + 1e-9
    v0 = np.argmax(T, axis=0)
    cols = np.arange(w)
    peak = T[v0, cols]
    hw = int(half_window)
    ok = (peak > max(min_contrast, snr * noise)) & (v0 >= hw) & (v0 < h - hw)
    offs = np.arange(-hw, hw + 1)
    rows = np.clip(v0[None, :] + offs[:, None], 0, h - 1)
    Y = T[rows, cols[None, :]]                         # (2hw+1, W)
    use = Y > 0.15 * peak[None, :]
    Yc = np.where(use, Y, 1.0)
    z = np.log(np.maximum(Yc, 1e-9))
    wgt = np.where(use, Y**2, 0.0)
    x = offs[:, None].astype(float) * np.ones((1, w))
    # weighted LSQ of z = a x² + b x + c per column, normal equations 3×3
    S = [np.sum(wgt * x**p, 0) for p in range(5)]
    Tz = [np.sum(wgt * z * x**p, 0) for p in range(3)]
    A = np.stack([np.stack([S[4], S[3], S[2]], -1), np.stack([S[3], S[2], S[1]], -1),
                  np.stack([S[2], S[1], S[0]], -1)], -2)
    rhs = np.stack([Tz[2], Tz[1], Tz[0]], -1)
    ok &= use.sum(0) >= 3
    coef = np.full((w, 3), np.nan)
    if ok.any():
        coef[ok] = np.linalg.solve(A[ok] + 1e-12 * np.eye(3), rhs[ok][..., None])[..., 0]
    a, b = coef[:, 0], coef[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        dv = -b / (2 * a)
        sig = np.sqrt(-1.0 / (2 * a))
    ok &= np.isfinite(dv) & (a < 0) & (np.abs(dv) < 1.0)
    u = cols[ok].astype(float)
    v = v0[ok] + dv[ok]
    if len(u) == 0:
        raise TargetNotFoundError("no laser stripe found in the image (no column above the contrast threshold)")
    if len(u) > 10:
        jumps = np.abs(np.diff(v)) / np.maximum(np.diff(u), 1)
        if np.median(jumps) > 1.0:
            raise DegenerateGeometryError("the stripe runs steeper than 45° to the image rows; the per-column "
                                          "detector needs a stripe across the columns (rotate the image)")
    return StripeDetection(np.stack([u, v], -1), peak[ok], sig[ok], int(w - ok.sum()), noise)


def fit_stripe_line(points, *, threshold: float = 3.0, min_points: int = 10):
    """Robust straight line through stripe centers (n, 2): TLS, dropping points beyond ``threshold`` rms.

    Parameters
    ----------
    points : (n, 2) array_like
        Stripe centers, px.
    threshold : float, default 3.0
        Points farther from the line than this many times the rms (or the MAD-based spread, if smaller)
        are dropped and the line refitted, until the inlier set settles.
    min_points : int, default 10
        Fewest points (before and during the rejection) a line may rest on.

    Raises
    ------
    TargetNotFoundError
        Too few points, or the rejection leaves fewer than ``min_points``.

    Returns
    -------
    line : (3,) normalized; inliers : (n,) bool; rms : float px.
    """
    P = np.asarray(points, float)
    if len(P) < min_points:
        raise TargetNotFoundError(f"only {len(P)} stripe points; a stripe line needs {min_points}")
    keep = np.ones(len(P), bool)
    # start robust: median-based rejection against a first fit
    for _ in range(8):
        l = fit_line(P[keep])
        r = P @ l[:2] + l[2]
        rms = np.sqrt(np.mean(r[keep] ** 2))
        mad = 1.4826 * np.median(np.abs(r[keep]))
        new = np.abs(r) <= max(threshold * min(rms, 3 * mad + 1e-9), 0.05)
        if (new == keep).all():
            break
        keep = new
        if keep.sum() < min_points:
            raise TargetNotFoundError("the stripe points do not form a straight line")
    return l, keep, float(rms)


def stripe_circle_points(line, conics, center, direction=None):
    """``a1, b1`` on every circle: the stripe line ∩ each conic.

    Parameters
    ----------
    line : (3,) stripe line; conics : (n, 3, 3); center : (2,) image ``o``.
    conics : (n, 3, 3) array_like
        The circles' image conics, innermost first (as :class:`ConcentricDetection` gives them).
    center : (2,) array_like
        Image ``o`` of the circle center; it splits each circle's two crossings.
    direction : (2,) image direction that orders the two points (default +u).

    Returns
    -------
    (n, 2, 2) pixels, ``[k, 0]`` on the positive side of ``direction`` from ``o`` (``a1``), ``[k, 1]``
    the other (``b1``).
    """
    d = np.array([1.0, 0.0]) if direction is None else np.asarray(direction, float)
    out = []
    for k, C in enumerate(np.asarray(conics)):
        try:
            pq = line_conic_intersections(line, C, center, d)
        except DegenerateGeometryError:
            raise DegenerateGeometryError(f"the stripe misses circle {k}") from None
        out.append(pq[::-1])
    return np.array(out)


@dataclass(frozen=True)
class StripeView:
    """A calibration image with the laser on: the target's features and the stripe on it.

    Parameters
    ----------
    name : str
        The image's name.
    target : View
        :class:`sightline.observations.View` of the concentric target's features.
    center : (2,) ndarray
        Image ``o`` of the circle center.
    conics : (n, 3, 3) ndarray
        Circle conics.
    stripe : (m, 2) ndarray
        Stripe centers on the target (inliers of the line fit), px.
    line : (3,) ndarray
        The fitted stripe line.
    line_rms : float
        rms of the stripe centers about the line, px.
    crossings : (n, 2, 2) ndarray
        ``a1, b1`` per circle (a1 on the +u side of o).
    center_offset : float
        Distance of ``o`` from the stripe line, px.
    diameter_angle : float
        Smallest image angle between the stripe line and a diameter line, degrees.
    """

    name: str
    target: object           #: :class:`sightline.observations.View` of the concentric target's features
    center: np.ndarray       #: (2,) image ``o`` of the circle center
    conics: np.ndarray       #: (n, 3, 3) circle conics
    stripe: np.ndarray       #: (m, 2) stripe centers on the target (inliers of the line fit)
    line: np.ndarray         #: (3,) stripe line
    line_rms: float          #: rms of the stripe centers about the line, px
    crossings: np.ndarray    #: (n, 2, 2) ``a1, b1`` per circle (a1 on the +u side of o)
    center_offset: float     #: distance of ``o`` from the stripe line, px
    diameter_angle: float    #: smallest image angle between the stripe line and a diameter line, degrees


def detect_stripe_view(image, target, name: str = "image", *, background=None, sigma: float = 2.0,
                       **stripe_options) -> StripeView:
    """Target features, stripe centers and ``a1, b1`` of one laser-on calibration image.

    Stripe centers are kept within the outermost circle's image (the target's printed area) and
    outside 2σ + 1 px of the dark lines' image, then fitted by :func:`fit_stripe_line`.

    Parameters
    ----------
    image : array_like
        (H, W) gray (or BGR) image with the laser on.
    target : ConcentricTarget
        The concentric-circle target in view.
    name : str, default ``"image"``
        Name given to the view.
    background : array_like, optional
        Laser-off image of the same scene (see :func:`stripe_centers`).
    sigma : float, default 2.0
        Ridge scale of the target detection, px; also sets the margin kept from the dark lines.
    stripe_options
        More keywords for :func:`stripe_centers` (``tophat``, ``half_window``, ``min_contrast``, ``snr``).

    Returns
    -------
    StripeView
        The features, the stripe and its crossings with every circle.

    Raises
    ------
    TargetNotFoundError
        No target, no stripe, or too few stripe points for a line.
    DegenerateGeometryError
        The stripe line misses a circle.
    """
    from sightline.detect.concentric import detect_concentric, sampson_distance

    det = detect_concentric(image, target, sigma=sigma)
    sd = stripe_centers(image, background=background, **stripe_options)
    P = sd.points
    Couter = det.conics[-1]
    # inside the outer circle: the conic's sign at the center
    x = np.c_[P, np.ones(len(P))]
    sgn0 = np.sign(np.array([*det.center, 1.0]) @ Couter @ np.array([*det.center, 1.0]))
    inside = np.sign(np.sum(x * (x @ Couter.T), 1)) == sgn0
    away = np.ones(len(P), bool)
    for C in det.conics:
        away &= np.abs(sampson_distance(C, P)) > 2 * sigma + 1
    for l in det.lines:
        away &= np.abs(P @ l[:2] + l[2]) > 2 * sigma + 1
    # a stripe that runs along a diameter keeps the points on the dark line (the robust fit copes)
    P = P[inside & away] if (inside & away).sum() >= 50 else P[inside]
    line, keep, rms = fit_stripe_line(P)
    off = float(abs(line[:2] @ det.center + line[2]))
    cross = stripe_circle_points(line, det.conics, det.center)
    ang = min(np.degrees(np.arccos(min(1.0, abs(line[:2] @ l[:2])))) for l in det.lines)
    return StripeView(name, det.view(name), det.center, det.conics, P[keep], line, rms, cross, off, float(ang))
