"""A PSF-linear chessboard corner: edges located by the first moment of the light across them.

This estimator is a *judge* of corner definitions on real images (docs/benchmarks.md §7), not a
replacement for :func:`sightline.detect.subpixel.refine_saddle`: it is about five times noisier
on renders. What it has that the others lack is linearity in the image. For a straight edge with unit
normal ``n`` blurred by any point-spread function ``h`` (linear light), the first moment of the
derivative across the edge (``∫ s I'(s) ds / ∫ I'(s) ds``) sits at the edge plus ``n · c_h``, where
``c_h`` is the centroid of ``h``. Two edges through a corner, each moved by its normal's share
of ``c_h``, cross at the true corner plus ``c_h`` exactly, whatever the edges' directions and the
shape of ``h``. So the corner it gives is the centroid of the local PSF, which is where a dot's
centroid would be. A fit with a symmetric model (ours) or gradient-squared weights
(``cv2.cornerSubPix``) moves by an amount that depends on ``h``'s shape, on the corner's
orientation and on the window. Two conditions apply: the window has to hold the PSF's tails (a
truncated tail moves the moment too), and the light has to be linear (a tone curve weights one
side of the edge; ``gamma`` undoes a power-law one).

How: for each edge (the one along ``dir_u`` and the one along ``dir_v``), sample profiles parallel
to the *other* edge at ``2 × samples`` positions ``t`` along this edge, ``inner … half`` px from the
corner on both sides. Profiles parallel to the other edge never cross it, whatever the angle
between the edges. Each profile is sampled at ``steps`` points over ``±half`` px by bilinear
interpolation (exact, unlike ``cv2.remap``'s 1/32 px tables), and its moment is
``m = (L (I(L) + I(−L)) − ∫ I ds) / (I(L) − I(−L))``, the moment of ``I'`` integrated by parts,
with ``L = half``. Fit ``m(t)`` with a polynomial of degree
``degree`` (the edge bent by distortion), weighting every profile by its contrast. Take the
line through ``m(0)`` with slope ``m'(0)``, intersect the two lines, and repeat from the new
corner (``iterations``).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from sightline.errors import ShapeError


def refine_edge_moment(image, corners, dir_u, dir_v, half, *, iterations: int = 3, inner: float = 1.5,
                       degree: int = 2, samples: int = 8, steps: int = 41, gamma: float | None = None,
                       max_move: float = 2.0):
    """Corners as the crossing of two edges located by first moments (module docstring).

    Parameters
    ----------
    image : ndarray (H, W)
        Grey image, any numeric dtype. Linear light unless ``gamma`` is given.
    corners : ndarray (n, 2)
        Starting corners (x, y), pixel-center origin, within about a pixel (e.g. our fit's).
    dir_u, dir_v : ndarray (n, 2)
        Directions of the two edges through each corner (any length; e.g.
        ``chessboard._edge_directions``).
    half : float or ndarray (n,)
        Half-width (px) of the region used: profiles ``±half`` long, ``half`` px along each edge.
        Must stay below half the distance to the next corner (0.4 × the spacing is safe).
    iterations : int
        Passes, each from the previous pass's corner.
    inner : float
        Profiles closer than this to the corner (px) are not used (the edges' blurs meet there).
    degree : int
        Degree of the polynomial fitted to the moments along each edge (2: bent edges).
    samples : int
        Profiles per edge on each side of the corner.
    steps : int
        Samples per profile.
    gamma : float, optional
        Linearise first: ``((I − lo) / (hi − lo))^gamma`` with ``lo``, ``hi`` the image's 1st and
        99.5th percentiles (a camera tone curve ``linear^(1/gamma)``).
    max_move : float
        Corners that end farther than this (px) from their start are returned as not ok.

    Returns
    -------
    refined : ndarray (n, 2)
        Corners (x, y); the start where ``ok`` is False.
    ok : ndarray (n,) bool
        Both edges found (enough profiles with contrast) and the corner moved less than
        ``max_move``.

    Raises
    ------
    ShapeError
        ``corners``, ``dir_u`` or ``dir_v`` not (n, 2), or ``image`` not 2-D.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ShapeError(f"image must be a 2-D grey image, got shape {img.shape}")
    c0 = np.asarray(corners, float)
    du, dv = np.asarray(dir_u, float), np.asarray(dir_v, float)
    if c0.ndim != 2 or c0.shape[1] != 2 or du.shape != c0.shape or dv.shape != c0.shape:
        raise ShapeError(f"corners, dir_u and dir_v must all be (n, 2), got {c0.shape}, {du.shape}, {dv.shape}")
    n = len(c0)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    g = img.astype(np.float64)
    if gamma is not None:
        lo, hi = np.percentile(g, [1.0, 99.5])
        g = np.clip((g - lo) / max(hi - lo, 1e-12), 0.0, None) ** float(gamma)
    half = np.broadcast_to(np.asarray(half, float), (n,))
    with np.errstate(invalid="ignore", divide="ignore"):
        ua = du / np.linalg.norm(du, axis=1, keepdims=True)
        ub = dv / np.linalg.norm(dv, axis=1, keepdims=True)
    reach = np.maximum(half, inner + 0.5)
    t = inner + (reach - inner)[:, None] * np.linspace(0.0, 1.0, samples)[None]
    t = np.concatenate([-t[:, ::-1], t], axis=1)                                  # (n, T)
    u = np.linspace(-1.0, 1.0, steps)
    s = half[:, None] * u[None]                                                   # (n, S)
    V = t[..., None] ** np.arange(degree + 1)                                     # (n, T, degree + 1)
    c = c0.copy()
    found = np.ones(n, bool)
    for _ in range(iterations):
        lines = []
        for a, across in ((ua, ub), (ub, ua)):
            P = (c[:, None, None] + t[:, :, None, None] * a[:, None, None]
                 + s[:, None, :, None] * across[:, None, None])                   # (n, T, S, 2)
            I = map_coordinates(g, [P[..., 1].ravel(), P[..., 0].ravel()], order=1, mode="nearest")
            I = I.reshape(n, t.shape[1], steps)
            L = half[:, None]
            step = np.diff(u)[0]
            integral = L * step * (I[..., 1:-1].sum(axis=2) + 0.5 * (I[..., 0] + I[..., -1]))
            jump = I[..., -1] - I[..., 0]
            with np.errstate(invalid="ignore", divide="ignore"):
                m = (L * (I[..., -1] + I[..., 0]) - integral) / jump
            w = np.abs(jump)
            w = np.where(w > 0.3 * np.median(w, axis=1, keepdims=True), w, 0.0)
            w = np.where(np.isfinite(m), w, 0.0)
            m = np.where(w > 0, m, 0.0)
            A = np.einsum("nt,nti,ntj->nij", w, V, V)
            b = np.einsum("nt,nti,nt->ni", w, V, m)
            enough = (w > 0).sum(axis=1) > degree + 2
            coef = np.full((n, degree + 1), np.nan)
            good = enough & (np.abs(np.linalg.det(A)) > 1e-12)
            coef[good] = np.linalg.solve(A[good], b[good][..., None])[..., 0]
            found &= good
            lines.append((c + coef[:, :1] * across, a + coef[:, 1:2] * across))
        (pA, dA), (pB, dB) = lines
        M = np.stack([dA, -dB], axis=2)
        ok = found & np.isfinite(M).all(axis=(1, 2)) & np.isfinite(pB - pA).all(axis=1)
        ok[ok] &= np.abs(np.linalg.det(M[ok])) > 1e-9
        lam = np.zeros(n)
        lam[ok] = np.linalg.solve(M[ok], (pB - pA)[ok][..., None])[:, 0, 0]
        c = np.where(ok[:, None], pA + lam[:, None] * dA, c)
        found = ok
    ok = found & (np.linalg.norm(c - c0, axis=1) < max_move)
    return np.where(ok[:, None], c, c0), ok
