"""Render planar targets through any camera model, with exact ground truth.

The renderer works backwards, from pixels to the target: every pixel is split into
``supersample × supersample`` sub-samples (pixel centers at integer coordinates; by default a
rotated "n-rooks" grid, or the plain regular grid at offsets ``(k + 0.5) / s − 0.5``, see
:func:`sample_offsets`), each sub-sample is unprojected through the model
into a ray, the ray is intersected with the target plane ``z = 0`` (target frame) and the target's
reflectance ``target.color(x, y)`` is read there. The mean over the sub-samples is the pixel's
anti-aliased coverage (a box filter over the pixel area, centered on the pixel center, so it shifts
no edge). Because it only uses :meth:`CameraModel.unproject`, any registered model renders,
distortion and sensor stages included. Wide projections (``fisheye``, ``ds``: fields of view of 180°
and more) are interpolated in unit rays rather than normalised coordinates, which end at 90°.

Speed: Newton undistortion of every sub-sample (4.9 M rays for 640×480 at ``supersample=4``) takes
~15 s in numpy. The rays do not depend on the pose, and the undistortion map is smooth, so we
unproject *exactly* on a coarse pixel grid (every
:data:`sightline.models.raytable.FIELD_COARSE_STEP` px, plus a border) and evaluate an
interpolating bicubic spline of the normalized coordinates on the sub-sample grid. The spline is
checked against exact ``unproject`` on random sub-samples; if it is off by more than
:data:`sightline.models.raytable.FIELD_TOLERANCE_PX` anywhere (a wild model), or where the coarse
unprojection failed (NaN) nearby, the exact per-ray ``unproject`` is used instead. The spline lives
in the model's cached ray table (:meth:`sightline.models.raytable.RayTable.grid`).

Photometry, in order: coverage ``c`` (0 black .. 1 white) → gray ``255 · illum · (black + (white −
black) · c)`` with a linear illumination ramp → Gaussian blur (optics) → additive Gaussian noise →
clip → quantize.
"""

from __future__ import annotations


import cv2
import numpy as np

from sightline.errors import SightlineError
from sightline.geometry.pose import Pose
from sightline.models.raytable import ray_table
from sightline.geometry.arrays import checked

#: rays per spline evaluation (:meth:`RayTable.grid` call, the unit its results are kept in)
_CHUNK_SAMPLES = 1 << 18
#: rays per step of the arithmetic on a grid (a few float64 arrays of this many elements stay in the CPU cache)
_BLOCK_SAMPLES = 1 << 14


def _pose(cam_from_target):
    """``(R, t)`` of a :class:`Pose` camera ← target; SightlineError if it is not one."""
    if not isinstance(cam_from_target, Pose):
        raise SightlineError(f"the view pose must be a Pose (cam_from_target), got {type(cam_from_target).__name__}")
    return cam_from_target.R, cam_from_target.t


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


SAMPLING_PATTERNS = ("rotated", "regular")


@checked(supersample="count", pattern="str")
def sample_offsets(supersample: int, pattern: str = "rotated") -> np.ndarray:
    """Sub-sample offsets (s², 2) as (dx, dy) px from the pixel center.

    ``"regular"``: the s × s grid ``((k + 0.5) / s − 0.5, (l + 0.5) / s − 0.5)``.
    ``"rotated"`` (default): the same grid sheared so that every sub-sample has its own column
    and its own row (an "n-rooks" lattice), ``dx = (k + (l + 0.5) / s) / s − 0.5``,
    ``dy = (l + (k + 0.5) / s) / s − 0.5``. Both are point-symmetric about the pixel center (no
    shift of edges), but the regular grid quantizes the position of an axis-aligned edge to
    1/s px (up to 1/(2s) px error: 0.125 px at s = 4, seen by corner detectors on fronto-parallel
    boards), the rotated one to 1/s² px.
    """
    s = int(supersample)
    if s < 1:
        raise SightlineError(f"supersample must be a positive integer, got {supersample!r}")
    k, l = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
    k, l = k.ravel().astype(float), l.ravel().astype(float)
    if pattern == "regular":
        return np.stack([(k + 0.5) / s - 0.5, (l + 0.5) / s - 0.5], -1)
    if pattern == "rotated":
        return np.stack([(k + (l + 0.5) / s) / s - 0.5, (l + (k + 0.5) / s) / s - 0.5], -1)
    raise SightlineError(f"unknown sampling pattern {pattern!r}; known: {', '.join(SAMPLING_PATTERNS)}")


@checked(model="model", target="scene")
def render_coverage(model, cam_from_target, target, *, supersample: int = 4, background: float = 1.0,
                    sampling: str = "rotated", field_offset: float = 0.0) -> np.ndarray:
    """Anti-aliased reflectance of the target seen through the model, before photometry.

    Parameters
    ----------
    model : CameraModel
    cam_from_target : Pose
        Camera ← target (``p_cam = R p_target + t``, target unit).
    target : a planar target with ``color(x, y)`` (0 black .. 1 white) on its plane z = 0.
    supersample : sub-samples per pixel along each axis (≥ 1); supersample² rays per pixel.
    background : reflectance where a ray misses the plane, fails to unproject, or sees the
        target's back side.
    sampling : ``"rotated"`` or ``"regular"`` sub-sample pattern (:func:`sample_offsets`).
    field_offset : an interlaced camera's field offset (px, |offset| < 1): the odd rows sample the
        scene ``field_offset`` px further down than their row (so the odd field's image of a point
        sits that much higher); the even rows are exact.

    Returns
    -------
    (H, W) float64 in [0, 1] (or ``background``).
    """
    _check_field_offset(field_offset)
    return _coverage(model, cam_from_target, target, supersample, background, sampling, (0.0, float(field_offset)))


def _check_field_offset(field_offset) -> None:
    """SightlineError unless ``field_offset`` is a finite number of px with |offset| < 1."""
    if not (np.isfinite(field_offset) and abs(field_offset) < 1):
        raise SightlineError(f"field_offset must be a number of px between -1 and 1, got {field_offset!r}")


def _coverage(model, cam_from_target, target, supersample, background, sampling, shifts):
    """:func:`render_coverage` with the even rows sampling the scene ``shifts[0]`` px and the odd rows
    ``shifts[1]`` px further down than their row."""
    from sightline.synth.board_texture import renderable

    target = renderable(target)                      # ChArUco boards: OpenCV's board image as texture
    offsets = sample_offsets(supersample, sampling)
    R, t = _pose(cam_from_target)
    w, h = model.image_size
    C = -R.T @ t                                     # camera center in the target frame
    if not C[2] < 0:                                 # camera behind (or on) the printed side
        return np.full((h, w), float(background))
    field = ray_table(model)
    out = np.zeros((h, w))
    cols = np.arange(w, dtype=float)
    rows_per_chunk = max(1, _CHUNK_SAMPLES // w)
    rows_per_block = max(1, _BLOCK_SAMPLES // w)
    bufs = [np.empty(min(rows_per_block, h) * w) for _ in range(4)]
    masks = [np.empty(min(rows_per_block, h) * w, bool) for _ in range(2)]
    for r0 in range(0, h, rows_per_chunk):
        r1 = min(h, r0 + rows_per_chunk)
        rows = np.arange(r0, r1, dtype=float)
        if any(shifts):
            rows += np.where(np.arange(r0, r1) % 2 == 1, shifts[1], shifts[0])
        for dx, dy in offsets:                       # each sub-sample position is a tensor grid
            grid = field.grid(cols + dx, rows + dy)
            for b0 in range(0, r1 - r0, rows_per_block):     # the arithmetic block by block, in the cache
                b1 = min(r1 - r0, b0 + rows_per_block)
                rays = [g[b0:b1] if getattr(g, "ndim", 0) else g for g in grid]
                _accumulate(out[r0 + b0:r0 + b1], rays, R, C, target, background, bufs, masks)
    out /= len(offsets)
    return out


def _accumulate(acc, grid, R, C, target, background, bufs, masks):
    """Add the reflectance seen along the rays ``grid`` (``x, y, z`` of :meth:`RayTable.grid`, rows of ``acc``) to ``acc``.

    ``bufs`` (four float64) and ``masks`` (two bool) are scratch arrays of at least ``acc.size`` elements.
    """
    shape = acc.shape
    n = acc.size
    Dx, Dy, Dz, tmp = (b[:n].reshape(shape) for b in bufs)
    hit, miss = (m[:n].reshape(shape) for m in masks)
    x, y, z = grid
    wide = getattr(z, "ndim", 0) > 0                 # unit rays past 90 degrees: z an array, else 1.0
    # ray direction in the target frame: D = R^T (x, y, z), z = 1 but past 90 degrees; evaluated in
    # place, term by term in the order of R[0, k] * x + R[1, k] * y + R[2, k] * z (the same floats)
    for k, D in enumerate((Dx, Dy, Dz)):
        np.multiply(x, R[0, k], out=D)
        D += np.multiply(y, R[1, k], out=tmp)
        D += np.multiply(z, R[2, k], out=tmp) if wide else R[2, k] * z
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.divide(-C[2], Dz, out=Dz)
        np.greater(lam, 0, out=hit)
        hit &= np.less(lam, np.inf, out=miss)        # finite and in front
        np.logical_not(hit, out=miss)
        any_miss = miss.any()
        X = np.multiply(lam, Dx, out=Dx)
        X += C[0]
        Y = np.multiply(lam, Dy, out=Dy)
        Y += C[1]
        if any_miss:
            np.copyto(X, 0.0, where=miss)
            np.copyto(Y, 0.0, where=miss)
    col = np.asarray(target.color(X, Y), float)
    acc += np.where(hit, col, background) if any_miss else col


@checked(model="model", target="scene")
def render_target(model, cam_from_target, target, *, supersample: int = 4, blur: float = 0.0, noise: float = 0.0,
                  gradient: float = 0.0, black: float = 0.1, white: float = 0.9, seed=None,
                  dtype=np.uint8, background: float = 1.0, sampling: str = "rotated", coma: float = 0.0,
                  vertical_tail: float = 0.0, tone_gamma: float = 1.0, field_offset: float = 0.0,
                  coma_tail: tuple | None = None, tail: tuple | None = None) -> np.ndarray:
    """Render a planar target as a camera image.

    Parameters
    ----------
    model : CameraModel
        Any registered model; only ``unproject`` is used.
    cam_from_target : Pose
        Camera ← target (target unit), so that ``p_cam = R P + t``; the camera sees the printed
        side when ``t_z > 0`` (target z into it).
    target : Checkerboard, DotGrid, or anything with ``color(x, y) -> reflectance``.
    supersample : int
        Sub-samples per pixel and axis (the pixel is averaged over ``supersample²`` rays).
    blur : float or (float, float)
        Standard deviation (px) of a Gaussian blur (kernel ``2·ceil(4σ)+1``, reflected borders); 0: none.
        A pair ``(σx, σy)`` blurs the rows and the columns apart: an anisotropic spread, as the
        issue-12 camera's (its vertical line spread is 1.4 × its horizontal one, docs/benchmarks.md §7).
    noise : float
        Standard deviation of additive Gaussian noise, in gray levels of 255.
    gradient : float
        Relative amplitude of a linear illumination ramp across the image (0.2: from 0.9 to 1.1
        of nominal, corner to corner along a direction drawn from ``seed``).
    black, white : float
        Gray of reflectance 0 and 1 as fractions of 255.
    seed : int, numpy Generator or None
        Seeds the gradient direction and the noise (the direction is always drawn first, so the
        noise does not depend on ``gradient``).
    dtype : numpy dtype
        ``uint8`` (0..255), ``uint16`` (0..65535, the 0..255 scale times 257) or a float type
        (0..255, not quantized).
    background : float
        Reflectance where a ray misses the plane or cannot be unprojected.
    sampling : str
        Sub-sample pattern, ``"rotated"`` (default, 1/s² px edge quantization) or ``"regular"``
        (the plain s × s grid); see :func:`sample_offsets`.
    coma : float
        Off-axis asymmetric lens spread (:func:`sightline.synth.psf.apply_coma`): inward shift
        (px) of the PSF core at the image corner, centroid kept on the true point; 0: none.
    coma_tail : (weight, sigma, growth[, centre weight]), optional
        The coma's tail: its fraction of the light, its spread (px) at the centre, the spread's
        growth per px of radius and, optionally, its fraction at the centre (growing linearly to
        ``weight`` at the image corner) (``apply_coma``'s ``tail_weight``, ``tail_sigma``,
        ``tail_growth``, ``centre_weight``; default ``(0.3, 1.2, 0)``).
    vertical_tail : float
        Fraction of the light spread upwards into a 1.5 px exponential tail
        (:func:`sightline.synth.psf.apply_vertical_tail`), the true point staying with the rest; 0: none.
    tail : (fraction, length, angle), optional
        An exponential tail of that fraction of the light and decay length (px), pointing ``angle``
        degrees clockwise from up (:func:`sightline.synth.psf.apply_tail`), after ``vertical_tail``;
        the true point stays with the rest of the light.
    tone_gamma : float
        The camera's tone curve: the recorded grey is ``255 (I / 255)^(1 / tone_gamma)`` of the
        blurred linear image ``I`` (:func:`sensor_response`); 1: linear.
    field_offset : float
        An interlaced camera's offset between its two fields (:func:`render_coverage`): the odd
        rows see the scene ``field_offset`` px further down; the truth is the even rows'. Each
        field is rendered as a whole image (blur, spreads and noise its own) before their rows
        are interleaved, as the optics blur the scene before the sensor samples it; twice the
        time. The issue-12 set measures −0.20 px (docs/benchmarks.md §7, "Interlaced fields").

    Returns
    -------
    image : (H, W) array of ``dtype``.
    """
    blur = _check_blur(blur)
    if tail is not None:
        try:
            tail = tuple(float(v) for v in tail)
        except (TypeError, ValueError):
            tail = ()
        if len(tail) != 3:
            raise SightlineError("tail must be (fraction, length px, angle in degrees)")
    for name, val in (("noise", noise), ("gradient", gradient)):
        if not (np.isfinite(val) and val >= 0):
            raise SightlineError(f"{name} must be a finite number ≥ 0, got {val!r}")
    _check_field_offset(field_offset)
    rng = _rng(seed)
    # an interlaced camera's fields are two images of the blurred scene, sampled field_offset apart:
    # each is rendered whole (the optics blur it before the sensor samples it) and their rows interleaved
    fields = [(0.0, 0.0)] + ([(float(field_offset),) * 2] if field_offset else [])
    coverages = [_coverage(model, cam_from_target, target, supersample, background, sampling, f) for f in fields]
    h, w = coverages[0].shape
    theta = rng.uniform(0.0, 2 * np.pi)
    images = []
    for c in coverages:
        img = np.multiply(c, white - black, out=c)      # 255 · (black + (white − black) · c), in place
        img += black
        img *= 255.0
        if gradient > 0:
            du, dv = np.cos(theta), np.sin(theta)
            uu = np.arange(w) - (w - 1) / 2
            vv = np.arange(h) - (h - 1) / 2
            proj = vv[:, None] * dv + uu[None, :] * du
            span = abs(du) * (w - 1) + abs(dv) * (h - 1)
            img *= 1.0 + gradient * proj / max(span, 1e-12)
        if coma:
            from sightline.synth.psf import apply_coma

            img = apply_coma(img, coma, *(coma_tail or ()))
        if vertical_tail:
            from sightline.synth.psf import apply_vertical_tail

            img = apply_vertical_tail(img, vertical_tail)
        if tail is not None:
            from sightline.synth.psf import apply_tail

            img = apply_tail(img, *tail)
        images.append(sensor_response(img, blur=blur, noise=noise, rng=rng, dtype=dtype, tone_gamma=tone_gamma))
    if len(images) > 1:
        images[0][1::2] = images[1][1::2]
    return images[0]


def _check_blur(blur):
    """``blur`` as a float, or as a pair ``(σx, σy)`` where the two differ; SightlineError unless ≥ 0 and finite."""
    pair = np.atleast_1d(np.asarray(blur, dtype=float)) if not isinstance(blur, str) else np.array([np.nan])
    if pair.shape not in ((1,), (2,)) or not (np.isfinite(pair).all() and (pair >= 0).all()):
        raise SightlineError(f"blur must be a finite number ≥ 0 or a pair (σx, σy) of them, got {blur!r}")
    return float(pair[0]) if len(pair) == 1 or pair[0] == pair[1] else (float(pair[0]), float(pair[1]))


def _gaussian_kernel(sigma: float) -> np.ndarray:
    """The 1-D Gaussian kernel of std ``sigma`` px, ``2·⌈4σ⌉+1`` taps, OpenCV's (``[1]`` for 0)."""
    if sigma <= 0:
        return np.ones((1, 1))
    return cv2.getGaussianKernel(2 * int(np.ceil(4 * sigma)) + 1, sigma, cv2.CV_64F)


def sensor_response(img, *, blur, noise: float, rng, dtype=np.uint8, tone_gamma: float = 1.0) -> np.ndarray:
    """The camera's optics and sensor applied to an ideal image on the 0..255 scale.

    Gaussian blur of std ``blur`` px (kernel 2·⌈4σ⌉+1, reflected borders), the tone curve
    ``255 (I / 255)^(1 / tone_gamma)`` where ``tone_gamma`` ≠ 1, additive Gaussian noise of std
    ``noise`` grey levels drawn from ``rng`` (in the recorded greys), then clipping and quantisation
    to ``dtype`` (uint8; uint16 scaled by 257; float types clipped only). Every renderer in synth
    ends with this.

    Parameters
    ----------
    img : (H, W) float image on the 0..255 scale.
    blur : Gaussian blur std (px), or a pair (σx, σy) for the rows and the columns; 0: none.
    noise : additive Gaussian noise std (grey levels); 0: none.
    rng : numpy Generator the noise is drawn from.
    dtype : ``uint8``, ``uint16`` or a float type.
    tone_gamma : the camera's tone-curve exponent (> 0); 1: linear.

    Returns
    -------
    (H, W) array of ``dtype``.

    Raises
    ------
    SightlineError : another dtype.
    """
    own = False                                      # whether img is an array of this function's (then in place)
    blur = _check_blur(blur)
    if isinstance(blur, tuple):                      # anisotropic: the rows and the columns apart
        img = cv2.sepFilter2D(np.asarray(img, np.float64), cv2.CV_64F, _gaussian_kernel(blur[0]),
                              _gaussian_kernel(blur[1]), borderType=cv2.BORDER_REFLECT)
        own = True
    elif blur > 0:
        k = 2 * int(np.ceil(4 * blur)) + 1
        img = cv2.GaussianBlur(img, (k, k), sigmaX=blur, sigmaY=blur, borderType=cv2.BORDER_REFLECT)
        own = True
    if tone_gamma != 1.0:
        if not (np.isfinite(tone_gamma) and tone_gamma > 0):
            raise SightlineError(f"tone_gamma must be a finite number > 0, got {tone_gamma!r}")
        img = 255.0 * np.clip(np.asarray(img, np.float64) / 255.0, 0.0, 1.0) ** (1.0 / tone_gamma)
        own = True
    if noise > 0:
        n = rng.normal(0.0, noise, img.shape)
        if own and img.dtype == n.dtype:
            img += n
        else:
            img = np.add(img, n, out=n)
            own = True
    dtype = np.dtype(dtype)
    if dtype == np.uint8:
        q = np.rint(img, out=img if own else None)   # the rounding and clipping in place (the same numbers)
        return np.clip(q, 0, 255, out=q).astype(np.uint8)
    if dtype == np.uint16:
        return np.clip(np.rint(img * 257.0), 0, 65535).astype(np.uint16)
    if dtype.kind == "f":
        return np.clip(img, 0, 255).astype(dtype)
    raise SightlineError(f"dtype must be uint8, uint16 or a float type, got {dtype}")


@checked(model="model", target="scene")
def true_pixels(model, cam_from_target, target, *, margin: float = 0.0):
    """Exact pixel positions of the target features visible in the image.

    A feature is visible when it is in front of the camera (for wide projections: where the model
    projects it, also beyond 90°), the camera sees the printed side, its
    projection lies inside the image (the pixel area ``[-0.5, W − 0.5] × [-0.5, H − 0.5]`` shrunk by
    ``margin`` px) and unprojecting that pixel gives back the feature's ray (which rejects
    points that strong distortion folds back into the image).

    Parameters
    ----------
    model : CameraModel
    cam_from_target : Pose
        Camera ← target.
    target : planar target with ``ids`` and ``points(ids)``.
    margin : float, px.

    Returns
    -------
    ids : (n,) int
    pixels : (n, 2) float, (u, v) with (0, 0) the center of the top-left pixel.
    """
    R, t = _pose(cam_from_target)
    ids = np.asarray(target.ids, int)
    P = target.points(ids)
    q = P @ R.T + t
    if not (-R.T @ t)[2] < 0 or len(ids) == 0:
        return np.zeros(0, int), np.zeros((0, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = model.project(q)
    w, h = model.image_size
    from sightline.models.stages import Pinhole

    front = q[:, 2] > 0 if isinstance(model.spec.projection, Pinhole) else True    # wide lenses: their visible()
    ok = front & np.isfinite(uv).all(-1)
    ok &= (uv[:, 0] >= -0.5 + margin) & (uv[:, 0] <= w - 0.5 - margin)
    ok &= (uv[:, 1] >= -0.5 + margin) & (uv[:, 1] <= h - 0.5 - margin)
    if ok.any():
        ray = model.unproject(np.where(ok[:, None], uv, 0.0))
        qn = q / np.linalg.norm(q, axis=1, keepdims=True)
        with np.errstate(invalid="ignore"):
            ok &= np.nan_to_num(np.sum(ray * qn, axis=1), nan=-1.0) > 1 - 1e-12
    return ids[ok], uv[ok]
