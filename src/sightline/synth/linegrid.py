"""Render the multi-plane line-grid object (:class:`sightline.targets.linegrid.LineGrid`).

Like :mod:`sightline.synth.render`, the renderer works backwards from pixels: every pixel is split
into ``supersample²`` sub-samples on a regular grid centered on the pixel center, each sub-sample is
unprojected through the camera model (so any registered model renders), the ray is intersected
with the plane of every face (:func:`sightline.geometry.ray_plane_intersection`), and the *nearest*
hit inside a plate gives the reflectance there (plates occlude one another; both sides are
printed). Rays that hit no plate see ``background``. The mean over the sub-samples is the pixel's
coverage.

Photometry as render.py: coverage → grey ``255·(black + (white − black)·c)``, then the shared
:func:`sightline.synth.render.sensor_response` (blur, noise, clip, quantize).
"""

from __future__ import annotations

import numpy as np

from sightline._docs import fill
from sightline.errors import SightlineError
from sightline.geometry import ray_plane_intersection
from sightline.synth.render import sensor_response

_CHUNK_RAYS = 1 << 19


def _offsets(s: int) -> np.ndarray:
    return (np.arange(s) + 0.5) / s - 0.5


@fill
def linegrid_coverage(model, cam_from_world, grid, *, supersample: int = 3, background: float = 0.5) -> np.ndarray:
    """Anti-aliased reflectance (H, W) in [0, 1] of the line grid seen through ``model``.

    Parameters
    ----------
    %(linegrid_scene)s
    supersample : int
        Sub-samples per pixel and axis (regular grid).
    background : float
        Reflectance where a ray hits no plate.

    Returns
    -------
    (H, W) float64 in [0, 1].
    """
    s = int(supersample)
    if s < 1:
        raise SightlineError(f"supersample must be a positive integer, got {supersample!r}")
    R, t = cam_from_world.R, cam_from_world.t
    C = -R.T @ t
    w, h = model.image_size
    off = _offsets(s)
    u = (np.arange(w)[:, None] + off[None, :]).ravel()
    out = np.empty((h, w))
    rows = max(1, _CHUNK_RAYS // (w * s * s))
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        v = (np.arange(r0, r1)[:, None] + off[None, :]).ravel()
        U, V = np.meshgrid(u, v)
        d = model.unproject(np.stack([U, V], -1)).reshape(-1, 3) @ R     # world directions (R^T d)
        best = np.full(len(d), np.inf)
        col = np.full(len(d), float(background))
        for face in grid.faces:
            X, lam = ray_plane_intersection(C[None, :], d, face.normal, 0.0)
            ia, ib = ("xyz".index(k) for k in face.axes)
            with np.errstate(invalid="ignore"):
                c = grid.color_on_face(face.name, X[:, ia], X[:, ib])
                hit = np.isfinite(lam) & (lam > 0) & np.isfinite(c) & (lam < best)
            best = np.where(hit, lam, best)
            col = np.where(hit, c, col)
        out[r0:r1] = col.reshape(r1 - r0, s, w, s).mean(axis=(1, 3))
    return out


@fill
def render_linegrid(model, cam_from_world, grid, *, supersample: int = 3, blur: float = 0.0, noise: float = 0.0,
                    black: float = 0.1, white: float = 0.9, background: float = 0.5, seed=None) -> np.ndarray:
    """Render the line grid as a uint8 camera image (see the module docstring for the photometry).

    Parameters
    ----------
    %(linegrid_scene)s
    supersample, background : as in :func:`linegrid_coverage`.
    blur, noise, black, white, seed : as in :func:`sightline.synth.render.render_target`.

    Returns
    -------
    (H, W) uint8 image.
    """
    for name, val in (("blur", blur), ("noise", noise)):
        if not (np.isfinite(val) and val >= 0):
            raise SightlineError(f"{name} must be a finite number ≥ 0, got {val!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    c = linegrid_coverage(model, cam_from_world, grid, supersample=supersample, background=background)
    img = 255.0 * (black + (white - black) * c)
    return sensor_response(img, blur=blur, noise=noise, rng=rng, dtype=np.uint8)


@fill
def true_lines(model, cam_from_world, grid):
    """Exact image lines (pinhole models) of every grid line.

    Parameters
    ----------
    %(linegrid_scene)s

    Returns
    -------
    dict
        Grid line id -> normalised image line (a, b, c).
    """
    from sightline.geometry import line_through

    out = {}
    for ln in grid.lines():
        uv = model.project(cam_from_world.apply(np.stack([ln.p0, ln.p1])))
        out[ln.id] = line_through(uv[0], uv[1])
    return out
