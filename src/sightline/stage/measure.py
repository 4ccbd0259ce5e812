"""Sub-pixel near and far black-to-white transitions in an image, and their signed misalignment.

The centering images show a far target (a wall, a door) with a vertical black-to-white edge ``H``
across the upper part of the image and a near card with a vertical black-to-white edge ``G`` in
the lower part (the paper's Fig. 4). In each row of a band the transition is the strongest
dark-to-light step going right: the peak of the central-difference gradient, located to sub-pixel
accuracy as the centroid of the positive gradient in a window around it (recentred once), which is
unbiased for a symmetric blur. Rows whose position is more than 4 robust sigmas from the band's
median are dropped.

Misalignment: every edge pixel is turned into a ray through the camera model (``unproject``:
distortion removed), the far edge's rays are fitted by a plane through the center of projection
(the plane of the far vertical edge), and the signed misalignment is the mean azimuth of the near
edge's rays from that plane about the vertical (the camera's ``y`` projected into the plane) —
the top-view angle at the center between the two edges, positive when the near edge lies to the
right (camera ``+x``). This
is exact whatever the lens distortion, and it is zero for every stage angle exactly when the
center of projection lies in the plane of both edges, which is what centering establishes. Without
a calibrated model a pinhole with a given (or estimated, :func:`focal_from_far_edge`) focal length
stands in; then strong distortion biases the angle (use a calibrated camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError, TargetNotFoundError
from sightline.geometry.arrays import checked

#: default row bands (fractions of the image height): far edge on top, near card at the bottom
FAR_ROWS = (0.05, 0.40)
NEAR_ROWS = (0.65, 0.95)


@dataclass(frozen=True)
class EdgeTrace:
    """Sub-pixel positions of one vertical transition, one per accepted row.

    pixels : (n, 2) (x, y) px, pixel-center origin.
    spread_px : robust standard deviation of x about a straight line fit, px.
    """

    pixels: np.ndarray
    spread_px: float


@dataclass(frozen=True)
class Misalignment:
    """Signed misalignment of the near and far transitions in one image.

    alpha : rad, near minus far (positive: near edge to the right).
    std : rad, standard error of alpha from the scatter of the near edge's rows.
    far_azimuth : rad, azimuth of the far edge's plane in the camera frame (for the protractor fit).
    near, far : EdgeTrace.
    """

    alpha: float
    std: float
    far_azimuth: float
    near: EdgeTrace
    far: EdgeTrace

    def to_dict(self) -> dict:
        return {"alpha_deg": float(np.degrees(self.alpha)), "std_deg": float(np.degrees(self.std)),
                "far_azimuth_deg": float(np.degrees(self.far_azimuth)),
                "near_rows": int(len(self.near.pixels)), "far_rows": int(len(self.far.pixels)),
                "near_x_px": float(np.mean(self.near.pixels[:, 0])), "far_x_px": float(np.mean(self.far.pixels[:, 0]))}


def _gray(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = img[..., :3].astype(float) @ np.array([0.114, 0.587, 0.299])[: img.shape[2]] if img.shape[2] >= 3 \
            else img[..., 0].astype(float)
    if img.ndim != 2:
        raise ShapeError(f"expected a gray (H, W) or color (H, W, 3) image, got shape {np.shape(image)}")
    return img.astype(float)


@checked(image="image")
def trace_edge(image, rows, *, window: int = 5, min_contrast: float = 0.25) -> EdgeTrace:
    """Locate the strongest dark-to-light vertical transition in every row of ``rows``.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array.
    rows : (lo, hi) fractions of the image height (0..1), or an explicit sequence of row indices.
    window : half width (px) of the gradient centroid window.
    min_contrast : a row counts only if its gradient peak exceeds this fraction of the band's
        strongest peak.

    Raises
    ------
    TargetNotFoundError : fewer than 5 rows with a transition.
    """
    g = _gray(image)
    h, w = g.shape
    rows = np.asarray(rows, float)
    if rows.shape == (2,) and np.all((rows >= 0) & (rows <= 1)):
        idx = np.arange(int(np.floor(rows[0] * h)), int(np.ceil(rows[1] * h)))
    else:
        idx = rows.astype(int)
    idx = idx[(idx >= 0) & (idx < h)]
    if len(idx) == 0:
        raise SightlineError(f"no image rows in the band {rows.tolist()}")
    band = g[idx]
    grad = np.zeros_like(band)
    grad[:, 1:-1] = 0.5 * (band[:, 2:] - band[:, :-2])
    grad[:, : window + 1] = 0
    grad[:, w - window - 1:] = 0
    peak = grad.max(axis=1)
    top = np.percentile(peak, 90)
    if not top > 0:
        raise TargetNotFoundError("no dark-to-light transition found in the row band")
    ok = peak > min_contrast * top
    xs = np.full(len(idx), np.nan)
    cols = np.arange(w, dtype=float)
    for i in np.flatnonzero(ok):
        x0 = int(np.argmax(grad[i]))
        xc = float(x0)
        for _ in range(2):
            c = int(round(xc))
            lo, hi = max(0, c - window), min(w, c + window + 1)
            wts = np.clip(grad[i, lo:hi], 0, None)
            if wts.sum() <= 0:
                break
            xc = float(np.sum(wts * cols[lo:hi]) / wts.sum())
        xs[i] = xc
    good = np.isfinite(xs)
    if good.sum() < 5:
        raise TargetNotFoundError(f"the transition was found in only {int(good.sum())} rows of the band "
                                  f"(need 5); check the row band and the lighting")
    y = idx[good].astype(float)
    x = xs[good]
    # robust straight-line fit x = a + b y; drop rows off it (occlusions, clutter)
    keep = np.ones(len(x), bool)
    for _ in range(3):
        A = np.c_[np.ones(keep.sum()), y[keep]]
        coef = np.linalg.lstsq(A, x[keep], rcond=None)[0]
        res = x - (coef[0] + coef[1] * y)
        s = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep]))) + 1e-6
        new = np.abs(res) < 4 * s + 0.05
        if np.array_equal(new, keep) or new.sum() < 5:
            break
        keep = new
    res = x[keep] - (coef[0] + coef[1] * y[keep])
    return EdgeTrace(pixels=np.c_[x[keep], y[keep]], spread_px=float(np.std(res)))


class MisalignmentMeter:
    """Measures the signed misalignment of the near and far transitions in centering images.

    Parameters
    ----------
    camera : CameraModel or None
        Calibrated model used to turn pixels into rays (recommended; exact under distortion).
    focal_px : float or None
        Without ``camera``: pinhole focal length (px) with the principal point at the image center.
    near_rows, far_rows : (lo, hi) fractions of the image height holding the near and far edges.
    """

    def __init__(self, camera=None, focal_px: float | None = None, near_rows=NEAR_ROWS, far_rows=FAR_ROWS):
        if camera is None and focal_px is None:
            raise SightlineError("a misalignment meter needs a calibrated camera model or a focal length in px")
        if focal_px is not None and not (np.isfinite(focal_px) and focal_px > 0):
            raise SightlineError(f"focal_px must be a positive number, got {focal_px!r}")
        self.camera = camera
        self.focal_px = None if focal_px is None else float(focal_px)
        self.near_rows = tuple(near_rows)
        self.far_rows = tuple(far_rows)

    def rays(self, pixels, image_size) -> np.ndarray:
        """Unit rays (n, 3) in the camera frame of pixels (n, 2)."""
        pixels = np.asarray(pixels, float)
        if self.camera is not None:
            return self.camera.unproject(pixels)
        w, h = image_size
        x = (pixels[:, 0] - (w - 1) / 2) / self.focal_px
        y = (pixels[:, 1] - (h - 1) / 2) / self.focal_px
        r = np.c_[x, y, np.ones_like(x)]
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def measure(self, image) -> Misalignment:
        """Signed misalignment (:class:`Misalignment`) of one image."""
        g = _gray(image)
        size = (g.shape[1], g.shape[0])
        far = trace_edge(g, self.far_rows)
        near = trace_edge(g, self.near_rows)
        rf = self.rays(far.pixels, size)
        rn = self.rays(near.pixels, size)
        # plane of the far edge through the center of projection; the vertical (the rotation axis,
        # the direction of both edges) is taken as the camera's y projected into that plane, and
        # azimuths are measured about it: alpha is the dihedral angle between the far edge's plane
        # and the planes through the vertical and each near-edge ray (the top-view angle at C).
        _, sv, vt = np.linalg.svd(rf, full_matrices=False)
        n = vt[-1]
        if n[0] < 0:
            n = -n
        v = np.array([0.0, 1.0, 0.0]) - n[1] * n
        v /= np.linalg.norm(v)
        zp = np.cross(n, v)                       # in the far plane, forward (x' × y' = z')
        a = np.arctan2(rn @ n, rn @ zp)
        af = np.arctan2(rf @ n, rf @ zp)
        a = a - np.mean(af)
        std = float(np.std(a) / np.sqrt(len(a)))
        far_az = float(np.arctan2(-n[2], n[0]))
        return Misalignment(alpha=float(np.mean(a)), std=std, far_azimuth=far_az, near=near, far=far)


@checked(far_x_px="nonempty", angles="nonempty", image_width="count")
def focal_from_far_edge(far_x_px, angles, image_width: int) -> float:
    """Pinhole focal length (px) from the far edge's image position at known stage angles.

    The far edge is nearly at infinity, so its azimuth in the camera frame is ``θ0 − φ``:
    ``u = cx + f tan(θ0 − φ)``. Fitted with the engine over (f, cx, θ0); needs ≥ 3 angles spanning
    at least 10°.
    """
    from sightline.calibrate.engine import Block, Problem

    u = np.asarray(far_x_px, float)
    phi = np.asarray(angles, float)
    if len(u) < 3 or len(u) != len(phi):
        raise SightlineError(f"the focal length needs the far edge at ≥ 3 stage angles, got {len(u)} positions "
                             f"and {len(phi)} angles")
    if np.ptp(phi) < np.radians(10):
        raise DegenerateGeometryError("the stage angles span less than 10°: the far edge's motion does not "
                                      "determine the focal length")
    # linear start: u ≈ cx + f (θ0 − φ) for small angles
    A = np.c_[np.ones_like(phi), -phi]
    c0, f0 = np.linalg.lstsq(A, u, rcond=None)[0]
    cx0 = (image_width - 1) / 2
    th0 = (c0 - cx0) / f0

    def residuals(vals):
        f, cx, th = vals["p"]
        t = np.tan(th - phi)
        sec2 = 1 + t ** 2
        r = cx + f * t - u
        J = np.c_[t, np.ones_like(t), f * sec2]
        return r, {"p": J}

    res = Problem([Block("p", [abs(f0), cx0, th0], ("f", "cx", "theta0"))], residuals).solve()
    return float(res.values["p"][0])
