"""A fringe renderer with the error sources of a real unit, each a named option with a physical magnitude.

:func:`sightline.synth.fringe.render_fringe` is an ideal projector seen through a uniformly blurred
camera. :func:`render_realistic` adds, each switched by one field of :class:`ErrorSources`:

``projector_gamma``
    the projector's intensity response ``x^γ`` (consumer DLP/LCD: γ ≈ 2.2); applied to the drive
    level before the projector optics, so projector blur acts on the light.
``camera_defocus_px_per_mm``
    depth-dependent camera defocus: the Gaussian blur std grows by this many px per mm between the
    seen point and the focus plane (the table ``z = 0``, which the Scheimpflug cameras focus on).
    Thin lens: blur-circle diameter ``b = (f/N) v |Δ| / u²`` on the sensor; f = 16 mm, N = 8, u =
    200 mm, v = 17.4 mm, 5 µm pixels → 0.17 px diameter per mm, std ≈ b/4 ≈ 0.045 px/mm.
``projector_blur_px`` / ``projector_defocus_px_per_mm``
    projector lens blur (std, projector px) at its focus (the table) and its growth per mm away
    from it (a projector lens is fast: f/2, 20 mm, 200 mm → ≈ 0.1 px/mm). Exact for the fringes
    (each harmonic ``n`` of the projected light damped by ``exp(−2π² σ² n² / P²)``) and the Gray
    stripes (Gaussian-blurred edges).
``vignetting``
    relative fall-off of the light at the corners of the camera image and of the projector image
    (``1 − v r²``, r = 1 at the corner): a real lens loses 20–40 %.
``scatter_um``
    subsurface scattering: the light entering the surface re-emerges spread by a Gaussian of this
    std (µm) on the surface (matte plastic, paper 30–100 µm; bare metal 0), rendered as projector
    blur of ``scatter / (projector pixel footprint)`` px.
``lens_residual_px`` (and ``lens_field_seed``)
    the camera lens's *unmodelled* distortion: a smooth per-camera pixel displacement field of this
    rms (px, vector, over the image) that the calibrated model cannot represent
    (:func:`lens_residual_field`: polynomials of degree 2–5 in the image coordinates with what the
    model's intrinsics and a camera rotation absorb projected out). A world point the model
    projects to ``p`` appears at ``p + δ(p)``. Magnitude: 0.04 px, the image-position-consistent
    part of a real calibration's residuals (OpenCV's left chessboard set, opencv5 model: total rms
    0.16 px, of which 0.04 px is a field that cross-validates between halves of the views; the
    rest is per-view and per-corner noise, docs/fringe.md "A realistic unit").
``full_well_e``
    photon shot noise of a real sensor: the full well (electrons) mapped onto 255 grey levels, so a
    pixel at ``I`` grey levels has shot-noise std ``sqrt(I · 255 / full_well)`` grey levels
    (Gaussian approximation of the Poisson count; 0: no shot noise). 10 000 e⁻ is the order of a
    5 µm-pixel machine-vision sensor's saturation capacity; ``noise_grey`` is then the read noise
    (10 e⁻ = 0.26 grey levels at 39 e⁻ per grey level).
``noise_grey``, ``camera_blur_px``
    the ideal renderer's additive noise and in-focus camera blur.

Target printing error (the world-view dot target's coordinates known only to ± a few tens of µm)
is an option of the experiment (:mod:`sightline.experiments.fringe_realistic`), not of the renderer.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import cached_property, lru_cache

import numpy as np

from sightline.errors import SightlineError
from sightline.models.raytable import ray_table
from sightline.synth.fringe import FringeRender, PixelTruth, _surface
from sightline.synth.render import sensor_response
from sightline.targets.fringe_patterns import PatternSet

#: harmonics of the projected fringe kept in the exact projector-blur model
HARMONICS = 12


@dataclass(frozen=True)
class ErrorSources:
    """The error sources of :func:`render_realistic` (module docstring: meaning and magnitudes).

    Parameters
    ----------
    projector_gamma : response exponent γ (1: linear).
    camera_blur_px : in-focus camera blur std (px).
    camera_defocus_px_per_mm : growth of the camera blur std per mm from the table plane.
    projector_blur_px : in-focus projector blur std (projector px).
    projector_defocus_px_per_mm : growth of the projector blur std per mm from the table plane.
    vignetting : relative light fall-off at the image corners (camera and projector), 0..1.
    scatter_um : subsurface-scattering std on the surface (µm).
    noise_grey : additive Gaussian noise std (grey levels).
    lens_residual_px : rms of each camera's unmodelled lens distortion field (px, vector rms).
    lens_field_seed : seed of those fields (camera ``i`` draws from ``(lens_field_seed, i)``).
    full_well_e : full-well capacity (electrons) at 255 grey levels for the shot noise (0: none).
    """

    projector_gamma: float = 1.0
    camera_blur_px: float = 0.8
    camera_defocus_px_per_mm: float = 0.0
    projector_blur_px: float = 0.0
    projector_defocus_px_per_mm: float = 0.0
    vignetting: float = 0.0
    scatter_um: float = 0.0
    noise_grey: float = 1.0
    lens_residual_px: float = 0.0
    lens_field_seed: int = 0
    full_well_e: float = 0.0

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not (np.isfinite(v) and v >= 0):
                raise SightlineError(f"error source {k} must be a finite number ≥ 0, got {v!r}")
        if self.projector_gamma <= 0 or self.vignetting >= 1:
            raise SightlineError("projector_gamma must be > 0 and vignetting < 1")

    def to_dict(self) -> dict:
        """The options as a dict.

        Returns
        -------
        dict
        """
        return asdict(self)


#: unmodelled lens distortion (px rms): the cross-validated systematic part of the OpenCV left set's residuals
LENS_RESIDUAL_PX = 0.04
#: the same set's whole calibration rms (px): an upper bound, if all of it were an unmodelled field
LENS_RESIDUAL_UPPER_PX = 0.16
#: full well (e⁻) mapped to 255 grey levels, and the read noise (10 e⁻) in grey levels at that gain
FULL_WELL_E = 10000.0
READ_NOISE_GREY = 10.0 * 255.0 / FULL_WELL_E
#: the ideal renderer's settings of ``reproduce fringe`` (noise 1, blur 0.8, nothing else)
IDEAL = ErrorSources()
#: magnitudes of a real unit (module docstring)
REALISTIC = ErrorSources(projector_gamma=2.2, camera_blur_px=0.8, camera_defocus_px_per_mm=0.045,
                         projector_blur_px=0.5, projector_defocus_px_per_mm=0.1, vignetting=0.3, scatter_um=50.0,
                         noise_grey=READ_NOISE_GREY, lens_residual_px=LENS_RESIDUAL_PX, full_well_e=FULL_WELL_E)
#: one source at a time, for the error budget: name -> the ideal settings with that source at its REALISTIC value
SOURCE_FIELDS = {"projector_gamma": ("projector_gamma",),
                 "camera_defocus": ("camera_defocus_px_per_mm",),
                 "projector_defocus": ("projector_blur_px", "projector_defocus_px_per_mm"),
                 "vignetting": ("vignetting",),
                 "scatter": ("scatter_um",),
                 "sensor_noise": ("full_well_e", "noise_grey"),
                 "lens_residual": ("lens_residual_px",)}


def one_source(name: str, base: ErrorSources = IDEAL, full: ErrorSources = REALISTIC) -> ErrorSources:
    """``base`` with one named source of :data:`SOURCE_FIELDS` switched to its value in ``full``.

    Parameters
    ----------
    name : a key of :data:`SOURCE_FIELDS`.
    base, full : the settings without and with every source.

    Returns
    -------
    ErrorSources
    """
    if name not in SOURCE_FIELDS:
        raise SightlineError(f"unknown error source {name!r}; known: {', '.join(SOURCE_FIELDS)}")
    return replace(base, **{f: getattr(full, f) for f in SOURCE_FIELDS[name]})


#: highest total degree of the lens residual field's polynomials (the lowest is 2)
LENS_FIELD_DEGREE = 5


def image_monomials(pixels, size, degree):
    """Monomials ``u^i v^j`` (i + j ≤ degree) of the image coordinates scaled to [−1, 1] across the width.

    Parameters
    ----------
    pixels : array_like, shape (..., 2)
        Pixel coordinates (pixel-centre origin).
    size : (int, int)
        Image ``(width, height)``.
    degree : int
        Highest total degree.

    Returns
    -------
    ndarray, shape (..., M)
        The monomials, ``M = (degree + 1)(degree + 2) / 2``, ordered by ``i`` then ``j``.
    """
    w, h = size
    half = (w - 1) / 2.0
    p = np.asarray(pixels, float)
    u = (p[..., 0] - half) / half
    v = (p[..., 1] - (h - 1) / 2.0) / half
    up = [u ** i for i in range(degree + 1)]       # each power once (the same floats as u ** i in every product)
    vp = [v ** j for j in range(degree + 1)]
    return np.stack([up[i] * vp[j] for i in range(degree + 1) for j in range(degree + 1 - i)], -1)


@dataclass(frozen=True, eq=False)
class LensResidualField:
    """A smooth pixel displacement field ``δ(p)`` (px): what a camera's lens does beyond its calibrated model.

    Parameters
    ----------
    coef : (M, 2) coefficients of the monomials of :func:`image_monomials` (x and y displacement).
    image_size : (width, height) of the camera.
    degree : the monomials' highest total degree.
    """

    coef: np.ndarray
    image_size: tuple
    degree: int = LENS_FIELD_DEGREE

    def __call__(self, pixels) -> np.ndarray:
        """The displacement at ``pixels``.

        Parameters
        ----------
        pixels : (..., 2) pixel positions.

        Returns
        -------
        (..., 2) displacement (px): a point the model projects to ``p`` appears at ``p + δ(p)``.
        """
        return image_monomials(pixels, self.image_size, self.degree) @ self.coef

    def apply(self, pixels) -> np.ndarray:
        """Where model pixels appear through the real lens: ``p + δ(p)``.

        Parameters
        ----------
        pixels : (..., 2) pixels as the calibrated model projects.

        Returns
        -------
        (..., 2) pixels in the real image.
        """
        p = np.asarray(pixels, float)
        return p + self(p)

    def source(self, pixels) -> np.ndarray:
        """The model pixel seen at real pixel ``x``: ``p`` with ``p + δ(p) = x`` (fixed point, 6 steps).

        Parameters
        ----------
        pixels : (..., 2) pixels of the real image.

        Returns
        -------
        (..., 2) the model's pixels (whose rays the real pixels see).
        """
        x = np.asarray(pixels, float)
        p = x
        for _ in range(6):
            p = x - self(p)
        return p

    @cached_property
    def source_image(self) -> np.ndarray:
        """:meth:`source` of every pixel of the image, clipped to the image: (H, W, 2), computed once per field.

        Returns
        -------
        ndarray
            The model pixel whose ray pixel ``(x, y)`` of the real image sees, at ``[y, x]``.
        """
        w, h = self.image_size
        pix0 = np.stack(np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float)), -1)
        src = self.source(pix0)
        src = np.stack([np.clip(src[..., 0], 0, w - 1), np.clip(src[..., 1], 0, h - 1)], -1)
        src.setflags(write=False)
        return src

    def rms(self, grid: int = 64) -> float:
        """The vector rms of the field over a regular grid of the image.

        Parameters
        ----------
        grid : grid columns (rows in proportion).

        Returns
        -------
        float, px.
        """
        return float(np.sqrt(np.mean(np.sum(self(_image_grid(self.image_size, grid)) ** 2, -1))))


def _image_grid(size, n):
    w, h = size
    xs = np.linspace(0, w - 1, n)
    ys = np.linspace(0, h - 1, max(2, int(round(n * h / w))))
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


def absorbable_basis(model, pixels) -> np.ndarray:
    """What a calibration can absorb of a pixel displacement field: d pixel / d (intrinsics, rotation, translation).

    Parameters
    ----------
    model : the calibrated camera model.
    pixels : (N, 2) where the field is evaluated.

    Returns
    -------
    (2N, K) columns (x and y of each pixel interleaved), unit norm: the projection's Jacobian with
    respect to every model parameter and a camera pose at the identity, for the points on the
    pixels' rays at unit depth.
    """
    r = ray_table(model).rays(pixels)
    P = r / r[:, 2:3]
    _, J = model.project(P, np.zeros(3), np.zeros(3), jacobians=True)
    A = np.concatenate([J.intrinsics, J.pose], -1).reshape(2 * len(P), -1)
    n = np.linalg.norm(A, axis=0)
    return A[:, n > 0] / n[n > 0]


def lens_residual_field(model, rms_px: float, seed=0, *, degree: int = LENS_FIELD_DEGREE,
                        grid: int = 64) -> LensResidualField:
    """A random smooth per-camera displacement field of a given rms that ``model`` cannot absorb.

    Random Gaussian coefficients of the monomials of total degree 2..``degree`` (x and y); from the
    field on a ``grid`` over the image the part a calibration absorbs (:func:`absorbable_basis`: every
    intrinsic parameter and a camera rotation and translation) is removed by least squares; the rest is
    fitted by all monomials of degree 0..``degree`` and scaled to ``rms_px`` (vector rms over the image).

    Parameters
    ----------
    model : the calibrated camera model (:class:`sightline.models.CameraModel`).
    rms_px : the field's vector rms over the image (px).
    seed : int, tuple or Generator for the coefficients.
    degree : highest total degree of the polynomials.
    grid : grid columns used for the projection and the rms.

    Returns
    -------
    LensResidualField
        Kept for a seed given as integers (an int or a tuple of ints, which fix the field): the same
        object, with read-only ``coef``, for the same arguments again.

    Raises
    ------
    SightlineError
        A negative or non-finite rms, or a degree below 2.
    """
    if not (np.isfinite(rms_px) and rms_px >= 0) or int(degree) < 2:
        raise SightlineError(f"lens residual field: rms_px must be ≥ 0 and degree ≥ 2, got {rms_px!r}, {degree!r}")
    degree = int(degree)
    ints = (int, np.integer)
    if isinstance(seed, ints) or (isinstance(seed, tuple) and all(isinstance(k, ints) for k in seed)):
        return _kept_field(model, float(rms_px), (seed,) if isinstance(seed, ints) else seed, degree, int(grid))
    return _lens_residual_field(model, rms_px, seed, degree, grid)


@lru_cache(maxsize=32)
def _kept_field(model, rms_px, seed, degree, grid):
    """:func:`lens_residual_field` of a seed given as integers (a pure function of its arguments
    then), kept with a read-only ``coef`` (``default_rng((k,))`` draws as ``default_rng(k)``)."""
    field = _lens_residual_field(model, rms_px, seed, degree, grid)
    field.coef.setflags(write=False)
    return field


def _lens_residual_field(model, rms_px, seed, degree, grid):
    """:func:`lens_residual_field` itself (arguments checked)."""
    size = tuple(int(s) for s in model.image_size)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    G = _image_grid(size, grid)
    B = image_monomials(G, size, degree)
    orders = np.array([i + j for i in range(degree + 1) for j in range(degree + 1 - i)])
    c = np.where((orders >= 2)[:, None], rng.normal(size=(len(orders), 2)), 0.0)
    F = (B @ c).reshape(-1)
    A = absorbable_basis(model, G)
    a, *_ = np.linalg.lstsq(A, F, rcond=1e-10)
    Fp = (F - A @ a).reshape(-1, 2)
    coef, *_ = np.linalg.lstsq(B, Fp, rcond=None)
    rms = np.sqrt(np.mean(np.sum((B @ coef) ** 2, -1)))
    coef = coef * (rms_px / rms) if rms > 0 else coef * 0.0
    return LensResidualField(coef, size, degree)


def camera_lens_field(sources: ErrorSources, model, index: int):
    """Camera ``index``'s unmodelled lens field under ``sources`` (None when ``lens_residual_px`` is 0).

    Parameters
    ----------
    sources : the error sources (``lens_residual_px``, ``lens_field_seed``).
    model : the camera's model (the one the calibration has).
    index : the camera's index in the unit (each camera draws its own field).

    Returns
    -------
    LensResidualField or None
    """
    if sources.lens_residual_px <= 0:
        return None
    # an integer seed: lens_residual_field keeps the field (the same camera gets the same object)
    return lens_residual_field(model, sources.lens_residual_px, (int(sources.lens_field_seed), int(index)))


def _fringe_harmonics(light, steps):
    """Cosine-series coefficients a_n of ``light(½ + ½ cos θ)`` (even in θ), n = 0..HARMONICS."""
    n = 1024
    th = 2 * np.pi * np.arange(n) / n
    f = light(0.5 + 0.5 * np.cos(th))
    c = np.fft.rfft(f) / n
    a = np.real(c[:HARMONICS + 1]) * 2
    a[0] /= 2
    return a


def _phi(x):
    from scipy.special import ndtr

    return ndtr(x)


def _pattern_light(patterns: PatternSet, name, u, v, sigma, light, harm):
    """The light of frame ``name`` at projector coordinates (u, v) with projector blur std ``sigma`` (px)."""
    if name in ("white", "black") or name == "gamma":
        return light(patterns.value(name, u, v))
    kind, d, idx = name.split("_")
    idx = int(idx)
    c = u if d == "x" else v
    P = patterns.period
    if kind == "phase":
        th = 2 * np.pi * (c + 0.5) / P - patterns.deltas()[idx]
        out = np.full(c.shape, harm[0])
        for k in range(1, len(harm)):
            out += harm[k] * np.exp(-2 * np.pi ** 2 * (sigma * k / P) ** 2) * np.cos(k * th)
        return out
    # Gray stripe j spans c + ½ in [j P/2, (j+1) P/2); the bits are 0/1 so the response leaves them alone
    half = P / 2
    j = np.floor((c + 0.5) / half)
    s = np.maximum(sigma, 1e-6)
    out = np.zeros(c.shape)
    phi_lo = None
    for dj in (-2, -1, 0, 1, 2):
        jj = j + dj
        lo, hi = jj * half - 0.5, (jj + 1) * half - 0.5
        # a stripe's lower edge is the previous one's upper edge (the same floats: small integers j): its Φ once
        phi_lo = _phi((lo - c) / s) if phi_lo is None else phi_lo
        phi_hi = _phi((hi - c) / s)
        w = phi_hi - phi_lo
        phi_lo = phi_hi
        cc = np.clip((jj + 0.5) * half - 0.5, -0.5, None)
        bit = patterns.value(name, cc if d == "x" else u, cc if d == "y" else v)
        out += w * bit
    return out


def _vignette(pix, size, v):
    if v == 0:
        return 1.0
    w, h = size
    x = (pix[..., 0] - (w - 1) / 2) / ((w - 1) / 2)
    y = (pix[..., 1] - (h - 1) / 2) / ((h - 1) / 2)
    return 1.0 - v * (x * x + y * y) / 2.0


def render_realistic(unit, scene, patterns: PatternSet, sources: ErrorSources = REALISTIC, *, seed=None,
                     drive=None, ambient: float = 0.08, gain: float = 0.8, dtype=np.uint8, cameras=None,
                     frames=None) -> FringeRender:
    """Render fringe frames with the error sources of ``sources``.

    Parameters
    ----------
    unit : the cameras and the projector (:class:`sightline.synth.fringe.FringeUnit`).
    scene : what they look at.
    patterns : the projected pattern set.
    sources : the error sources and their magnitudes.
    seed : noise seed (int or Generator).
    drive : the projector's drive for a pattern value (0..1 → 0..1) before its response, e.g. the
        pre-distortion ``g⁻¹`` quantised to 8 bits; default the pattern itself.
    ambient, gain : photometry as :func:`~sightline.synth.fringe.render_fringe`.
    dtype : image dtype.
    cameras : indices of the cameras to render (default all).
    frames : frame names (default all of the pattern set).

    Returns
    -------
    FringeRender (images, exact truth per camera pixel, settings).
    """
    from sightline.synth.psf import variable_blur      # OpenCV, loaded when a render needs it

    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    g = float(sources.projector_gamma)

    def light(x):
        x = np.asarray(x, float)
        if drive is not None:
            x = drive(x)
        return x ** g if g != 1.0 else x

    harm = _fringe_harmonics(light, patterns.steps)
    names = tuple(frames) if frames is not None else tuple(patterns.frame_names)
    idx = range(len(unit.cameras)) if cameras is None else cameras
    P = unit.projector
    pw, ph = P.model.image_size
    # projector pixel footprint on the table (mm): distance / f
    foot_mm = float(np.linalg.norm(P.center[2])) / float(P.model.get("fx"))
    images, truths = [], []
    for ci in idx:
        cam = unit.cameras[ci]
        field = camera_lens_field(sources, cam.model, ci)
        if field is None:
            rays = ray_table(cam.model).pixel_rays(1)[0]
        else:                                       # the real lens: pixel x sees the model's ray at p, p + δ(p) = x
            rays = ray_table(cam.model).rays(field.source_image)
        X, hit, lit, uvp, cosi, alb = _surface(cam, scene, unit, rays)
        truths.append(PixelTruth(np.where(lit, uvp[..., 0], np.nan), np.where(lit, uvp[..., 1], np.nan), X, hit, lit))
        dz = np.abs(np.where(hit, X[..., 2], 0.0))                # mm from the table (the focus plane)
        sig_p = sources.projector_blur_px + sources.projector_defocus_px_per_mm * dz
        if sources.scatter_um > 0:
            sig_p = np.sqrt(sig_p ** 2 + (sources.scatter_um / 1000.0 / foot_mm) ** 2)
        sig_c = sources.camera_blur_px + sources.camera_defocus_px_per_mm * dz
        H, W = hit.shape
        pix = np.stack(np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float)), -1)
        vig_c = _vignette(pix, (W, H), sources.vignetting)                  # the camera lens: all light
        vig_p = _vignette(np.nan_to_num(uvp), (pw, ph), sources.vignetting)  # the projector lens: its light
        uu = np.where(lit, uvp[..., 0], 0.0)
        vv = np.where(lit, uvp[..., 1], 0.0)
        out = {}
        for fname in names:
            pat = np.where(lit, _pattern_light(patterns, fname, uu, vv, sig_p, light, harm), 0.0)
            img = np.where(hit, 255.0 * alb * vig_c * (ambient + gain * cosi * vig_p * pat), 0.0)
            img = variable_blur(img.astype(np.float32), sig_c, sources.camera_blur_px)
            if sources.full_well_e > 0:             # shot noise: std sqrt(I / (e⁻ per grey level)) grey levels
                img = img + rng.normal(0.0, 1.0, img.shape) * np.sqrt(np.maximum(img, 0.0) * 255.0 / sources.full_well_e)
            out[fname] = sensor_response(img, blur=0.0, noise=sources.noise_grey, rng=rng, dtype=dtype)
        images.append(out)
    settings = {"sources": sources.to_dict(), "ambient": ambient, "gain": gain, "predistorted": drive is not None,
                "projector_footprint_mm": foot_mm, "scene": scene.name}
    return FringeRender(images, truths, settings)


__all__ = ["image_monomials", "ErrorSources", "IDEAL", "REALISTIC", "SOURCE_FIELDS", "one_source", "render_realistic", "HARMONICS",
           "LensResidualField", "lens_residual_field", "camera_lens_field", "absorbable_basis", "LENS_RESIDUAL_PX",
           "LENS_RESIDUAL_UPPER_PX", "FULL_WELL_E", "READ_NOISE_GREY", "LENS_FIELD_DEGREE"]
