"""Spreads of the light that are not a centred Gaussian: off-axis coma; an upward tail.

Measured on the shared real sets (docs/benchmarks.md, "Real images"): on the OpenCV stereo
images the line-spread function of edges facing the image centre is symmetric near the centre
but, 200–300 px out, has its core displaced inwards and a tail outwards (skewness +0.22 ± 0.03,
width 1.18 → 1.41 px). :func:`apply_coma` gives a render that spread, with the centroid of the
spread left on the geometric image point (so the renderer's truth stays the centroid):

    PSF(x) = (1 - w) δ(x + d_core û) + w G_tail(x - d_tail û),   (1 - w) d_core = w d_tail

``û`` is the outward radial unit vector from the image centre and ``d_core`` grows linearly
with the distance from it, reaching ``coma`` px at the image corner. The Gaussian core blur of
:func:`sightline.synth.render.sensor_response` is applied on top.

:func:`apply_vertical_tail` moves a fraction of every pixel's light upwards (towards −y) into an
exponential tail, the same everywhere in the image: the spread measured on the issue-12 set
(Bouguet's toolbox example, docs/benchmarks.md §7), where bright regions grow 0.6 px upwards and
0.1 px downwards. The true point stays where the untailed light is (the tail moves the
centroid). :func:`apply_tail` is the same tail in any direction, the light spread in steps of a
quarter pixel and split between the four nearest pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from sightline.errors import SightlineError

#: fraction of the light in the tail and the tail's own Gaussian spread (px)
TAIL_WEIGHT = 0.3
TAIL_SIGMA = 1.2
#: decay length (px) of :func:`apply_vertical_tail`'s exponential
VERTICAL_TAIL_PX = 1.5


def variable_blur(img: np.ndarray, sigma_map: np.ndarray, base: float, levels: int = 5) -> np.ndarray:
    """Gaussian blur with a per-pixel std (``sigma_map``, (H, W), at least ``base``; NaN: ``base``).

    The image blurred at ``levels`` stds evenly spaced from ``base`` to the map's largest,
    interpolated linearly per pixel between the two nearest (std 0: the image itself); one blur at
    ``base`` where the map hardly varies.
    """
    smax = float(np.nanmax(sigma_map)) if np.isfinite(sigma_map).any() else base
    if smax - base < 1e-3:
        k = 2 * int(np.ceil(4 * base)) + 1
        return cv2.GaussianBlur(img, (k, k), base, borderType=cv2.BORDER_REFLECT) if base > 0 else img
    stds = np.linspace(base, smax, levels)
    stack = []
    for s in stds:
        k = 2 * int(np.ceil(4 * s)) + 1
        stack.append(cv2.GaussianBlur(img, (k, k), s, borderType=cv2.BORDER_REFLECT) if s > 0 else img)
    sm = np.clip(np.nan_to_num(sigma_map, nan=base), base, smax)
    t = (sm - base) / (smax - base) * (levels - 1)
    i0 = np.minimum(t.astype(int), levels - 2)
    f = t - i0
    out = np.zeros_like(img)
    for i in range(levels - 1):
        m = i0 == i
        out[m] = (1 - f[m]) * stack[i][m] + f[m] * stack[i + 1][m]
    return out


def apply_coma(img: np.ndarray, coma: float, tail_weight: float = TAIL_WEIGHT,
               tail_sigma: float = TAIL_SIGMA, tail_growth: float = 0.0, centre_weight: float | None = None) -> np.ndarray:
    """Spread an ideal (float) image by the field-dependent asymmetric PSF of the module docstring.

    Parameters
    ----------
    img : ndarray (H, W) float
        Ideal image (before the sensor's Gaussian blur and noise).
    coma : float
        Inward displacement (px) of the PSF core at the image corner; 0 returns ``img``.
    tail_weight : float
        Fraction of the light in the outward tail (0 < w < 1).
    tail_sigma : float
        Gaussian spread (px) of the tail at the image centre.
    tail_growth : float
        Growth of the tail's spread with the distance ``r`` from the centre: its std is
        ``tail_sigma + tail_growth · r`` (px per px, ≥ 0). A real lens's comatic flare widens
        as it lengthens (the issue-12 set's, fitted: 0 + 0.007–0.008 r, docs/benchmarks.md §7).
    centre_weight : float, optional
        The tail's fraction at the centre: it then grows linearly with the distance from the centre,
        from ``centre_weight`` there to ``tail_weight`` at the image corner (a flare that gathers
        more of the light further off axis). The tail's offset from the centroid keeps the rate it
        has at the corner, and the core moves in by whatever keeps each source's centroid in place
        (``coma`` px at the corner).

    Returns
    -------
    ndarray (H, W) float64
    """
    if not (np.isfinite(coma) and coma >= 0):
        raise SightlineError(f"coma must be a finite number ≥ 0 (px), got {coma!r}")
    if not 0 < tail_weight < 1:
        raise SightlineError(f"tail_weight must be between 0 and 1, got {tail_weight!r}")
    if centre_weight is not None and not 0 <= centre_weight < 1:
        raise SightlineError(f"centre_weight must be in [0, 1), got {centre_weight!r}")
    if not (np.isfinite(tail_sigma) and tail_sigma >= 0 and np.isfinite(tail_growth) and tail_growth >= 0):
        raise SightlineError(f"the tail's spread and its growth must be finite and ≥ 0, got {tail_sigma!r}, "
                             f"{tail_growth!r}")
    img = np.asarray(img, np.float64)
    if coma == 0:
        return img
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    rx, ry = xx - cx, yy - cy
    scale = coma / np.hypot(cx, cy)               # d_core / r
    d_tail = (1 - tail_weight) / tail_weight      # d_tail / d_core
    # a source point p (relative to the centre) lands at p (1 + a) for a radial displacement a·p:
    # out(x) = in(x / (1 + a)); core displaced inwards (a = -scale), tail outwards
    def radial(src, a):
        return cv2.remap(src, (cx + rx / (1 + a)).astype(np.float32), (cy + ry / (1 + a)).astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    rate = d_tail * scale                         # the tail's outward offset from the centroid / r
    if centre_weight is not None:
        # each source's light split by its own weight; its core moved in to keep its centroid
        wmap = centre_weight + (tail_weight - centre_weight) * np.hypot(rx, ry) / np.hypot(cx, cy)
        core = radial((img * (1 - wmap)).astype(np.float32), -rate * wmap / (1 - wmap))
        src = (img * wmap).astype(np.float32)
    else:
        core = (1 - tail_weight) * radial(img.astype(np.float32), -scale)
        src = (tail_weight * img).astype(np.float32)
    if tail_growth > 0:
        wide = variable_blur(src, tail_sigma + tail_growth * np.hypot(rx, ry), tail_sigma, levels=9)
    else:
        k = 2 * int(np.ceil(4 * tail_sigma)) + 1
        wide = cv2.GaussianBlur(src, (k, k), tail_sigma, borderType=cv2.BORDER_REFLECT).astype(np.float32)
    return core.astype(np.float64) + radial(wide, rate).astype(np.float64)


def apply_vertical_tail(img: np.ndarray, fraction: float, length: float = VERTICAL_TAIL_PX) -> np.ndarray:
    """Move ``fraction`` of each pixel's light upwards into an exponential tail (module docstring).

    Parameters
    ----------
    img : ndarray (H, W) float
        Image in linear light (before the tone curve, blur and noise).
    fraction : float
        Fraction of the light in the tail (0 ≤ f < 1); 0 returns ``img``.
    length : float
        Decay length (px) of the tail: the light at ``d`` px above a source is ∝ exp(−d / length),
        d = 1 … ⌈5 length⌉.

    Returns
    -------
    ndarray (H, W) float64
        The same total light (borders reflected); its centroid is ``fraction`` × the tail's mean
        distance above the source.
    """
    _check_tail(fraction, length, "vertical_tail", "the vertical tail's length")
    img = np.asarray(img, np.float64)
    if fraction == 0:
        return img
    d = np.arange(1, int(np.ceil(5 * length)) + 1)
    tail = np.exp(-d / length)
    n = len(d)
    # correlation: out(y) = Σ_j k[j] in(y + j - n); the source at y + d lands d px above it
    kernel = np.r_[np.zeros(n), 1.0 - fraction, fraction * tail / tail.sum()]
    return cv2.filter2D(img, -1, kernel.reshape(-1, 1), borderType=cv2.BORDER_REFLECT)


def _check_tail(fraction: float, length: float, fraction_name: str, length_name: str) -> None:
    """SightlineError unless 0 ≤ ``fraction`` < 1 and ``length`` > 0 (both finite), naming them as given."""
    if not (np.isfinite(fraction) and 0 <= fraction < 1):
        raise SightlineError(f"{fraction_name} must be a fraction in [0, 1), got {fraction!r}")
    if not (np.isfinite(length) and length > 0):
        raise SightlineError(f"{length_name} must be > 0 px, got {length!r}")


def apply_tail(img: np.ndarray, fraction: float, length: float, angle: float) -> np.ndarray:
    """Move ``fraction`` of each pixel's light into an exponential tail pointing ``angle`` degrees
    clockwise from up (0: towards −y, as :func:`apply_vertical_tail`; 90: towards +x).

    The light at ``d`` px from its source along the tail is ∝ exp(−d / length), d = 0.25, 0.5, …
    up to 5 × length, each step split bilinearly between its four nearest pixels (so that any
    direction renders; :func:`apply_vertical_tail`'s whole-pixel steps are kept as they were).

    Parameters
    ----------
    img : ndarray (H, W) float
        Image in linear light (before the tone curve, blur and noise).
    fraction : float
        Fraction of the light in the tail (0 ≤ f < 1); 0 returns ``img``.
    length : float
        Decay length (px), > 0.
    angle : float
        Direction of the tail, degrees clockwise from −y (image up).

    Returns
    -------
    ndarray (H, W) float64
        The same total light (borders reflected); its centroid moves by ``fraction`` × the tail's
        mean distance (:func:`tail_mean_distance`) along the direction.

    Raises
    ------
    SightlineError
        A fraction outside [0, 1), a length ≤ 0 or a non-finite angle.
    """
    _check_tail(fraction, length, "the tail", "the tail's length")
    if not np.isfinite(angle):
        raise SightlineError(f"the tail's angle must be a finite number of degrees, got {angle!r}")
    img = np.asarray(img, np.float64)
    if fraction == 0:
        return img
    d, w = _tail_steps(length)
    a = np.radians(angle)
    direction = np.array([np.sin(a), -np.cos(a)])
    reach = int(np.ceil(d[-1])) + 1
    kernel = np.zeros((2 * reach + 1, 2 * reach + 1))
    kernel[reach, reach] = 1.0 - fraction
    # correlation: out(p) = Σ k(q) in(p + q), so the light of a source s that lands at s + d·t sits at q = −d·t
    qx, qy = reach - d * direction[0], reach - d * direction[1]
    x0, y0 = np.floor(qx).astype(int), np.floor(qy).astype(int)
    fx, fy = qx - x0, qy - y0
    for dx, dy, share in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(kernel, (y0 + dy, x0 + dx), fraction * w * share)
    return cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)


def _tail_steps(length: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`apply_tail`'s distances (px) and their shares of the tail's light (summing to 1)."""
    d = np.arange(0.25, 5.0 * length + 1e-9, 0.25)
    w = np.exp(-d / length)
    return d, w / w.sum()


def tail_mean_distance(length: float) -> float:
    """The mean distance (px) of :func:`apply_tail`'s light from its source, for a decay ``length``.

    Parameters
    ----------
    length : float
        Decay length (px), > 0.

    Returns
    -------
    float
    """
    d, w = _tail_steps(length)
    return float((d * w).sum())
