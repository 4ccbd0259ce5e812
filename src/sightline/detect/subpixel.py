"""Sub-pixel chessboard corner location.

Our refinement (:func:`refine_saddle`) fits, around every corner at once, a model of the image of
an X-junction: two straight edges through the corner ``c`` with unit normals ``n1``, ``n2`` (angles
``phi1``, ``phi2``), blurred by a Gaussian of width ``sigma`` (optics + pixel integration), with
offset ``a`` and contrast ``b``::

    I(x) = a + b * erf(n1 . (x - c) / s) * erf(n2 . (x - c) / s),     s = sqrt(2) * sigma

The fit is a batched Levenberg–Marquardt over all corners (vectorised numpy: one (n, k, p)
Jacobian per iteration for n corners, k free parameters and p window pixels; no Python loop over
pixels or corners). Its cost is numpy's passes over those arrays, so the window holds only the
pixels of weight > 0, only the corners still iterating are evaluated, the Jacobians are written
into buffers kept for the whole fit, and the default model (:func:`_model_straight`) computes the
two edges as one array (docs/benchmarks.md §7 has the timings). Why this model: a homography maps the two edges of a checkerboard corner to
two straight lines, and the blurred XOR of two half-planes is point-symmetric about their
crossing whatever the angle between them; the product-of-erf model is point-symmetric too, so
its misfit (exact only for orthogonal edges and a Gaussian blur; pixel integration is a box)
is symmetric and, in a window that is symmetric about the estimate, hardly moves the
least-squares centre. The window is a disc with a one-pixel linear edge taper, re-centred on the
latest estimate between passes. What remains is the window's sampling on the pixel grid
(0.002–0.01 px on ideal corners) and, on distorted images, the bend of the edges, which is not
point-symmetric (about −0.003 px radially at k1 = −0.25; ``curvature=True`` models it, at a cost
in noise). Noise averages over every pixel of the window, not only the high-gradient ones.

:func:`refine_opencv` wraps ``cv2.cornerSubPix`` for comparison.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
from sightline.errors import SightlineError
from sightline.geometry.arrays import checked

_TWO_OVER_SQRT_PI = 2.0 / np.sqrt(np.pi)
#: largest edge curvature fitted (1/px): a radius of curvature of 20 px
MAX_CURVATURE = 0.05

# Abramowitz & Stegun 7.1.26: erf(x) = 1 - t P(t) exp(-x^2), t = 1 / (1 + p x), |error| < 1.5e-7.
_AS_P = 0.3275911
_AS_A = (1.061405429, -1.453152027, 1.421413741, -0.284496736, 0.254829592)


def _erf_gauss(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``erf(d)`` (absolute error < 1.5e-7) and ``exp(-d**2)``, sharing one exponential.

    About three times faster than ``scipy.special.erf`` plus ``np.exp``; the error is far
    below any image noise (it is relative to the corner contrast).
    """
    gauss = np.multiply(d, d)
    np.negative(gauss, out=gauss)
    np.exp(gauss, out=gauss)
    t = np.abs(d)
    t *= _AS_P
    t += 1.0
    np.divide(1.0, t, out=t)
    e = t * _AS_A[0]
    for a in _AS_A[1:]:
        e += a
        e *= t
    e *= gauss
    np.subtract(1.0, e, out=e)
    return np.copysign(e, d, out=e), gauss


@functools.lru_cache(maxsize=64)
def _window_offsets(half: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer offsets (dx, dy), each (p,), of the pixels within ``half + 0.5`` of the centre (read-only)."""
    r = np.arange(-half, half + 1)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    disc = dx * dx + dy * dy <= (half + 0.5) ** 2
    dx, dy = dx[disc], dy[disc]
    dx.flags.writeable = False
    dy.flags.writeable = False
    return dx, dy


#: parameter vector of one corner: centre, edge-normal angles, edge curvatures, log blur, offset,
#: contrast, edge-profile skews
PARAMS = ("cx", "cy", "phi1", "phi2", "kappa1", "kappa2", "log_s", "a", "b", "g1", "g2")
_NP = len(PARAMS)
#: indices of the parameters fitted without curvature or skew
STRAIGHT = np.array([0, 1, 2, 3, 6, 7, 8])
#: largest edge-profile skew coefficient fitted (|g|; 0.2 is a line-spread skewness of about 1.5)
MAX_SKEW = 0.2


def free_parameters(curvature: bool, skew: bool) -> np.ndarray:
    """Indices into :data:`PARAMS` of the parameters fitted with these model options.

    Parameters
    ----------
    curvature : bool
        Fit the two edge curvatures ``kappa1``, ``kappa2``.
    skew : bool
        Fit the edge-profile skews ``g1``, ``g2``.

    Returns
    -------
    ndarray
        Sorted int indices: always centre, edge angles, log blur, offset and contrast, plus the options.
    """
    idx = [0, 1, 2, 3] + ([4, 5] if curvature else []) + [6, 7, 8] + ([9, 10] if skew else [])
    return np.array(idx)


def _edge_profile(D: np.ndarray, g, skew: bool):
    """Edge profile ``E(D)`` in -1..1 and ``dE/dD``, for ``D`` = signed distance / s.

    Without skew ``E = erf(D)`` (a Gaussian line-spread function). With skew ``g`` it is the
    first Gram–Charlier correction of a skewed line spread, ``E = erf(D) + g exp(-D²)(2D² - 1)``:
    the line-spread function keeps its centroid and variance and gains a third moment
    (skewness ``-3 sqrt(2 pi) g``), so the edge position stays the centroid of the blur.
    Also returns ``exp(-D²)`` (the row of dE/dg is ``exp(-D²)(2D² - 1)``).
    """
    e, gauss = _erf_gauss(D)
    if not skew:
        return e, _TWO_OVER_SQRT_PI * gauss, gauss
    D2 = D * D
    e = e + g * gauss * (2.0 * D2 - 1.0)
    de = gauss * (_TWO_OVER_SQRT_PI + g * D * (6.0 - 4.0 * D2))
    return e, de, gauss


def _model(params: np.ndarray, X: np.ndarray, Y: np.ndarray, jac: bool, curvature: bool = True,
           skew: bool = False, out: np.ndarray | None = None):
    """Model intensities (n, p) and optionally the Jacobian (n, k, p).

    ``params`` (n, 11) in the order of :data:`PARAMS`; ``X``, ``Y`` (n, p) pixel coordinates.
    Edge k is the parabola ``u_k + kappa_k v_k² / 2 = 0`` in its own frame (``u_k`` along the
    normal ``(cos phi_k, sin phi_k)``, ``v_k`` along the tangent ``(-sin phi_k, cos phi_k)``):
    a straight line bent by lens distortion, to second order. Its profile across is
    :func:`_edge_profile` with skew ``g_k``. With ``curvature=False`` the kappas are taken as 0,
    with ``skew=False`` the skews; the Jacobian has the rows of :func:`free_parameters` only.
    It is parameter-major (a contiguous row of p pixels per parameter), written into ``out``
    (n, k, p) where given.
    """
    if not (curvature or skew):
        return _model_straight(params, X, Y, jac, out)
    cx, cy, p1, p2, k1, k2, ls, a, b, g1, g2 = (params[:, k:k + 1] for k in range(_NP))
    inv_s = np.exp(-ls)
    c1, s1, c2, s2 = np.cos(p1), np.sin(p1), np.cos(p2), np.sin(p2)
    dx = X - cx
    dy = Y - cy
    u1 = c1 * dx + s1 * dy
    u2 = c2 * dx + s2 * dy
    if curvature:
        v1 = c1 * dy - s1 * dx
        v2 = c2 * dy - s2 * dx
        D1 = (u1 + (0.5 * k1) * v1 * v1) * inv_s
        D2 = (u2 + (0.5 * k2) * v2 * v2) * inv_s
    else:
        D1 = u1 * inv_s
        D2 = u2 * inv_s
    e1, de1, g1e = _edge_profile(D1, g1, skew)
    e2, de2, g2e = _edge_profile(D2, g2, skew)
    e12 = e1 * e2
    m = a + b * e12
    if not jac:
        return m, None
    k = b * inv_s
    h1 = (k * de1) * e2  # dm / d(signed distance to edge 1)
    h2 = (k * de2) * e1
    free = free_parameters(curvature, skew)
    J = np.empty((X.shape[0], len(free), X.shape[1])) if out is None else out
    if curvature:
        kv1 = k1 * v1
        kv2 = k2 * v2
        J[:, 0] = h1 * (kv1 * s1 - c1) + h2 * (kv2 * s2 - c2)
        J[:, 1] = -(h1 * (s1 + kv1 * c1) + h2 * (s2 + kv2 * c2))
        J[:, 2] = h1 * (v1 - kv1 * u1)
        J[:, 3] = h2 * (v2 - kv2 * u2)
        J[:, 4] = (0.5 * h1) * v1 * v1
        J[:, 5] = (0.5 * h2) * v2 * v2
        j = 6
    else:
        J[:, 0] = -(h1 * c1 + h2 * c2)
        J[:, 1] = -(h1 * s1 + h2 * s2)
        J[:, 2] = h1 * (c1 * dy - s1 * dx)
        J[:, 3] = h2 * (c2 * dy - s2 * dx)
        j = 4
    J[:, j] = -(h1 * D1 + h2 * D2) / inv_s  # d / d log s
    J[:, j + 1] = 1.0
    J[:, j + 2] = e12
    if skew:
        J[:, j + 3] = b * e2 * g1e * (2.0 * D1 * D1 - 1.0)
        J[:, j + 4] = b * e1 * g2e * (2.0 * D2 * D2 - 1.0)
    return m, J


def _model_straight(params: np.ndarray, X: np.ndarray, Y: np.ndarray, jac: bool, out: np.ndarray | None = None):
    """:func:`_model` for straight edges without skew (the default fit), with fewer passes.

    The two edges are computed as one stacked (2, n, p) array, and the per-corner factors
    (``cos phi / s``, the contrast over ``s``, …) are folded into (2, n, 1) coefficients, so that
    each row of the Jacobian takes one or two passes over the window; the parameters' order is
    that of :data:`STRAIGHT`.
    """
    return _straight_model(_straight_edges(params, X, Y), params[:, 7:8], params[:, 8:9], jac, out)


def _straight_edges(params: np.ndarray, X: np.ndarray, Y: np.ndarray) -> tuple:
    """The part of :func:`_model_straight` that does not depend on the offset and contrast.

    Returns ``(dx, dy, D, E, G, inv_s, c, s)``: the pixels' offsets from the centre (n, p), the two
    edges' scaled signed distances ``D`` (2, n, p), their profiles ``E = erf(D)`` and
    ``G = exp(-D²)``, ``1 / s`` (n, 1), and the normals' cosines and sines (2, n, 1).
    """
    cx, cy, p1, p2, ls = (params[:, k:k + 1] for k in STRAIGHT[:5])
    inv_s = np.exp(-ls)
    phi = np.stack([p1, p2])
    c, s = np.cos(phi), np.sin(phi)
    dx = X - cx
    dy = Y - cy
    D = (c * inv_s) * dx
    D += (s * inv_s) * dy
    E, G = _erf_gauss(D)
    return dx, dy, D, E, G, inv_s, c, s


def _straight_model(edges: tuple, a: np.ndarray, b: np.ndarray, jac: bool, out: np.ndarray | None = None):
    """:func:`_model_straight` from :func:`_straight_edges` and the offset, contrast (n, 1) each.

    With ``jac`` the edges' arrays are used as scratch (they cannot be used again).
    """
    dx, dy, D, E, G, inv_s, c, s = edges
    e12 = E[0] * E[1]
    m = b * e12
    m += a
    if not jac:
        return m, None
    # dm / d(signed distance to edge k) = kb * gauss_k * e_other, kb = b / s * 2 / sqrt(pi)
    kb = (_TWO_OVER_SQRT_PI * b) * inv_s
    H = np.multiply(G, E[::-1], out=G)
    J = np.empty((dx.shape[0], len(STRAIGHT), dx.shape[1])) if out is None else out
    T = np.multiply(H, -kb * c, out=E)
    np.add(T[0], T[1], out=J[:, 0])
    np.multiply(H, -kb * s, out=T)
    np.add(T[0], T[1], out=J[:, 1])
    V = np.multiply(dy, kb * c, out=T)
    V -= (kb * s) * dx
    np.multiply(H, V, out=J[:, 2:4].transpose(1, 0, 2))
    # d / d log s: -(h1 D1 + h2 D2) s, with h_k = kb H_k and D_k s the distance
    np.multiply(H, D, out=D)
    np.add(D[0], D[1], out=J[:, 4])
    J[:, 4] *= -(_TWO_OVER_SQRT_PI * b)
    J[:, 5] = 1.0
    J[:, 6] = e12
    return m, J


def _spread_model(params: np.ndarray, X: np.ndarray, Y: np.ndarray, parts, jac: bool = True, out=None):
    """The straight-edge corner model blurred by a spread's parts, and its Jacobian.

    Parameters
    ----------
    params : ndarray (n, 11)
        Corner parameters in the order of :data:`PARAMS` (the centre is the centroid; only the
        straight-edge ones are used).
    X, Y : ndarray (n, p)
        Pixel coordinates.
    parts : list of (weight, sigma, offsets (n, 2))
        :meth:`sightline.detect.spread.SpreadField.parts` at the corners (weight and sigma floats, or
        (n, 1) arrays: one per corner).
    jac : bool
        Also return the Jacobian.
    out : ndarray (n, 7, p), optional
        Where to write the Jacobian.

    Returns
    -------
    m : ndarray (n, p)
        Model intensities.
    J : ndarray (n, 7, p) or None
        Rows in the order of :data:`STRAIGHT`.
    """
    a, b = params[:, 7:8], params[:, 8:9]
    s2 = np.exp(2.0 * params[:, 6:7])
    zero = np.zeros_like(a)
    m = np.zeros(X.shape)
    J = None
    if jac:
        J = np.zeros((X.shape[0], len(STRAIGHT), X.shape[1])) if out is None else out
        J[:] = 0.0
    for w, sigma, o in parts:
        wj = w[:, :, None] if np.ndim(w) else w          # a per-corner weight (n, 1) on the (n, 4, p) rows
        q = params.copy()
        q[:, :2] += o
        sk2 = s2 + 2.0 * sigma * sigma
        q[:, 6:7] = 0.5 * np.log(sk2)
        mk, Jk = _straight_model(_straight_edges(q, X, Y), zero, b, jac)
        m += w * mk
        if jac:
            J[:, :4] += wj * Jk[:, :4]
            J[:, 4] += (w * s2 / sk2) * Jk[:, 4]
            J[:, 6] += w * Jk[:, 6]
    m += a
    if jac:
        J[:, 5] = 1.0
    return m, J


def _spread_model_of(parts):
    """:func:`_lm`'s ``model`` callable for :func:`_spread_model` with ``parts`` (one entry per corner of
    the fit, per-corner weights and sigmas taken at the rows ``_lm`` evaluates)."""
    return lambda p, Xr, Yr, out, rows: _spread_model(
        p, Xr, Yr, [(w[rows] if np.ndim(w) else w, sg[rows] if np.ndim(sg) else sg, o[rows]) for w, sg, o in parts],
        True, out)


def _bounds(centres: np.ndarray, halves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fit's box bounds (n, 11) each: the centre within ``halves`` of ``centres``, the curvatures and
    skews within their limits, the blur between 0.1 px and the window's half-width."""
    n = len(centres)
    lo = np.full((n, _NP), -np.inf)
    hi = np.full((n, _NP), np.inf)
    lo[:, :2] = centres - halves[:, None]
    hi[:, :2] = centres + halves[:, None]
    lo[:, 4:6], hi[:, 4:6] = -MAX_CURVATURE, MAX_CURVATURE
    lo[:, 9:11], hi[:, 9:11] = -MAX_SKEW, MAX_SKEW
    lo[:, 6] = np.log(np.sqrt(2.0) * 0.1)
    hi[:, 6] = np.log(np.sqrt(2.0) * np.maximum(halves, 1))
    return lo, hi


def _gather(img: np.ndarray, centers: np.ndarray, halves: np.ndarray):
    """Window samples around ``centers`` (n, 2), with weights symmetric about each centre.

    The weight of a pixel falls linearly from 1 to 0 as its distance from the (fractional)
    centre goes from ``R - 0.5`` to ``R + 0.5``: the window is, to sub-pixel precision, a disc
    centred on the current estimate, not on the nearest pixel. That matters: the model's misfit
    (pixel integration is not quite a Gaussian; non-orthogonal edges are not quite a product
    of erfs) is point-symmetric about the corner and only cancels in a window that is too.
    ``R`` is ``halves`` (n,) shrunk so that the disc stays inside the image.

    Returns pixel coordinates X, Y (n, p), values (n, p), weights (n, p) and ``R`` (n,).
    """
    h, w = img.shape
    half = int(halves.max()) if len(halves) else 1
    dx, dy = _window_offsets(half + 1)
    ic = np.rint(centers).astype(int)
    border = np.minimum(np.minimum(centers[:, 0], w - 1 - centers[:, 0]),
                        np.minimum(centers[:, 1], h - 1 - centers[:, 1]))
    radius = np.clip(np.minimum(halves, np.floor(border)), 0, None)
    X = ic[:, :1] + dx[None, :]
    Y = ic[:, 1:] + dy[None, :]
    ox = X - centers[:, :1]
    oy = Y - centers[:, 1:]
    ox *= ox
    oy *= oy
    ox += oy
    dist = np.sqrt(ox, out=ox)
    wts = np.clip(np.subtract((radius + 0.5)[:, None], dist, out=dist), 0.0, 1.0, out=dist)
    reach = half + 1
    inside_image = (ic >= reach).all() and (ic[:, 0] < w - reach).all() and (ic[:, 1] < h - reach).all()
    if not inside_image:
        wts[(X < 0) | (X >= w) | (Y < 0) | (Y >= h)] = 0.0
    # only the pixels of weight > 0 enter the fit: each row's come first, in window order, and
    # the columns beyond the largest count (the square's corners, the ring outside the taper) go
    inside = wts > 0.0
    width = max(int(inside.sum(axis=1).max()), 1) if len(wts) else 1
    order = np.argsort(~inside, axis=1, kind="stable")[:, :width]
    order += (np.arange(len(order)) * X.shape[1])[:, None]   # into the flattened (n, P) arrays
    X, Y, wts = (np.take(a, order) for a in (X, Y, wts))
    flat = Y * w + X if inside_image else np.clip(Y, 0, h - 1) * w + np.clip(X, 0, w - 1)
    vals = np.ascontiguousarray(img).ravel()[flat].astype(np.float64, copy=False)
    return X.astype(float), Y.astype(float), vals, wts, radius


def _pad_columns(width: int, X, Y, vals, wts):
    """Window arrays (n, p) padded to ``width`` columns of weight 0 (coordinates and values repeated)."""
    pad = width - X.shape[1]
    if pad <= 0:
        return X, Y, vals, wts
    X, Y, vals = (np.pad(a, ((0, 0), (0, pad)), mode="edge") for a in (X, Y, vals))
    return X, Y, vals, np.pad(wts, ((0, 0), (0, pad)))


def _initial_params(centers, dir_u, dir_v, X, Y, vals, wts, sigma0):
    """Start values (n, 11): straight edges along the grid directions, a and b from a linear fit.

    Also returns the edges at those values (:func:`_straight_edges`), for the fit's first model.
    """
    n = len(centers)
    params = np.zeros((n, _NP))
    params[:, :2] = centers
    # an edge along u has its normal perpendicular to u
    params[:, 2] = np.arctan2(dir_u[:, 0], -dir_u[:, 1])
    params[:, 3] = np.arctan2(dir_v[:, 0], -dir_v[:, 1])
    params[:, 6] = np.log(np.sqrt(2.0) * sigma0)
    params[:, 8] = 1.0
    # a, b enter linearly: weighted least squares with the basis (1, e1 e2)
    edges = _straight_edges(params, X, Y)
    e12 = edges[3][0] * edges[3][1]
    BtB, Btv = _normal_equations(np.stack([np.ones_like(e12), e12], axis=1), vals, wts)
    BtB += 1e-9 * np.eye(2)
    params[:, 7:9] = _solve(BtB, Btv)
    return params, edges


def _normal_equations(J, r, wts, scratch=None):
    """Weighted normal equations: A = J W J^T (n, k, k) and g = J W r (n, k), for J (n, k, p).

    ``scratch``: an array of J's shape (or more rows) for J W.
    """
    Jw = np.multiply(J, wts[:, None, :], out=None if scratch is None else scratch[:len(J)])
    A = np.matmul(Jw, J.transpose(0, 2, 1))
    g = np.matmul(Jw, r[..., None])[..., 0]
    return A, g


def _solve(A: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Batched solve of A x = g (n, k, k), (n, k); least squares where a system is singular."""
    try:
        return np.linalg.solve(A, g[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("nij,nj->ni", np.linalg.pinv(A), g)


def _lm(params, X, Y, vals, wts, iterations, tol, lo, hi, free, first=None, model=None):
    """Batched Levenberg–Marquardt on the corner model, within box bounds ``lo``, ``hi`` (n, 11).

    Only the parameters indexed by ``free`` (:func:`free_parameters`) move. Every corner has its own damping and stops on
    its own (centre step below ``tol`` px); only the corners still active are evaluated. Steps
    are clipped to the bounds (which keep the centre near its start and blur and curvature in a
    sane range, so that a neighbourhood that is no corner cannot run off to overflow). ``first``,
    if given, returns the model and Jacobian at ``params`` written into its argument (n, k, p).
    Returns params (n, 11) and the weighted cost (n,).
    """
    params = params.copy()
    curv = 4 in free
    skew = 9 in free
    # three Jacobian-sized buffers for the whole fit, so that no iteration maps and faults in
    # arrays afresh: the accepted Jacobians (in buffers[cur]), the trial's (in the other) and J W
    buffers = np.empty((3, len(params), len(free), X.shape[1]))
    cur = 0
    if model is not None:
        m, J = model(params, X, Y, buffers[cur], np.arange(len(params)))
    elif first is None:
        m, J = _model(params, X, Y, jac=True, curvature=curv, skew=skew, out=buffers[cur])
    else:
        m, J = first(buffers[cur])
    r = vals - m
    cost = np.einsum("np,np->n", wts, r * r)
    act = np.arange(len(params))
    eye = np.eye(len(free))
    # the active corners' rows, kept compact (taken again only when corners stop): their
    # pixels, weights, bounds, damping, cost and the latest accepted residuals/Jacobians
    Xa, Ya, va, wa, loa, hia = X, Y, vals, wts, lo, hi
    pa, lama, costa, Ja, ra = params.copy(), np.full(len(params), 1e-3), cost.copy(), J, r
    for _ in range(iterations):
        if act.size == 0:
            break
        A, g = _normal_equations(Ja, ra, wa, buffers[2])
        diag = np.maximum(np.einsum("nii->ni", A), 1e-12)
        A += (lama[:, None] * diag)[:, :, None] * eye
        trial = pa.copy()
        trial[:, free] += _solve(A, g)
        np.minimum(np.maximum(trial, loa, out=trial), hia, out=trial)
        step = trial - pa
        if model is None:
            m_t, J_t = _model(trial, Xa, Ya, jac=True, curvature=curv, skew=skew, out=buffers[1 - cur][:len(act)])
        else:
            m_t, J_t = model(trial, Xa, Ya, buffers[1 - cur][:len(act)], act)
        r_t = va - m_t
        cost_t = np.einsum("np,np->n", wa, r_t * r_t)
        better = cost_t <= costa
        lama = np.where(better, lama * 0.3, lama * 10.0)
        if better.all():
            pa, costa, Ja, ra = trial, cost_t, J_t, r_t
            cur = 1 - cur
        else:
            pa[better] = trial[better]
            costa[better] = cost_t[better]
            # rejected corners keep their old residuals/Jacobians
            Ja[better] = J_t[better]
            ra[better] = r_t[better]
        done = (better & (np.abs(step[:, :2]).max(axis=1) < tol)) | (lama > 1e8)
        if done.any():
            params[act[done]] = pa[done]
            cost[act[done]] = costa[done]
            keep = np.flatnonzero(~done)
            act = act[keep]
            Xa, Ya, va, wa, loa, hia = Xa[keep], Ya[keep], va[keep], wa[keep], loa[keep], hia[keep]
            pa, lama, costa, ra = pa[keep], lama[keep], costa[keep], ra[keep]
            Ja = np.take(Ja, keep, axis=0, out=buffers[1 - cur][:len(keep)])
            cur = 1 - cur
    params[act] = pa
    cost[act] = costa
    return params, cost


@checked(image="gray", corners="points2", dir_u="array", dir_v="array", half="array")
def refine_saddle(image, corners, dir_u, dir_v, half=7, iterations=30, passes=4, sigma0=1.0,
                  tol=1e-4, recentre_tol=0.25, curvature=False, skew=False, spread=None):
    """Refine chessboard corners by fitting the blurred X-junction model (module docstring).

    Parameters
    ----------
    image : ndarray (H, W)
        Grey image, any numeric dtype and scale (the fit has free offset and contrast).
    corners : ndarray (n, 2)
        Initial corner positions (x, y) in pixels, pixel-center origin; within about 1.5 px.
    dir_u, dir_v : ndarray (n, 2)
        Directions (any length) of the two edges through each corner, e.g. towards the
        neighbouring corners along the row and along the column of the grid.
    half : int or ndarray (n,)
        Half-width in pixels of the (circular) fitting window; per corner if an array. Near the
        image border the window shrinks to stay inside the image.
    iterations : int
        Levenberg–Marquardt iterations per pass.
    passes : int
        Fits with the window re-centred on the latest estimate (at most; a corner whose
        estimate moved less than ``recentre_tol`` px since its window was placed stops).
    sigma0 : float
        Starting blur (px).
    tol : float
        Convergence threshold on the centre step (px).
    recentre_tol : float
        Centre movement (px) that triggers another pass with a re-centred window.
    curvature : bool
        Also fit a curvature per edge (edges bent by lens distortion; bounded to a radius of
        curvature of at least 20 px). Off by default: on the benchmark renders (opencv5 camera,
        k1 = -0.25, blur 2 px) it halves the small radial pull of a bent edge on the straight-edge
        model (mean radial error -0.0031 → -0.0016 px) but raises the RMS error by ~60 %
        (0.009 → 0.015 px), because the bends soak up sampling error.
    skew : bool
        Also fit a skew of each edge's profile (:func:`_edge_profile`): a blur whose line-spread
        function is asymmetric, as off-axis lens aberrations (coma) make it.
    spread : sightline.detect.spread.SpreadField, optional
        Blur the model by this field of asymmetric spreads (core plus offset components) on top of
        the fitted Gaussian; the corner returned is then the spread's centroid. Straight edges only
        (not with ``curvature`` or ``skew``). About twice the time per component.

    Returns
    -------
    refined : ndarray (n, 2)
        Refined corners (x, y) in pixels; the initial position where ``ok`` is False.
    ok : ndarray (n,) bool
        The fit converged to a plausible corner (moved < half/2 + 1 px, window radius >= 2 px,
        positive blur below the window size, nonzero contrast).
    info : dict of ndarray (n,)
        ``contrast`` (|b|, image units: half the black-white difference), ``sigma`` (fitted
        Gaussian edge width, px), ``rms`` (residual RMS, image units), ``radius`` (window radius
        used, px); ``params`` (n, 11): the fitted model parameters in the order of :data:`PARAMS`;
        ``cost``: the weighted sum of squared residuals.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _refine_saddle(np.asarray(image), corners, dir_u, dir_v, half, iterations,
                              passes, sigma0, tol, recentre_tol, curvature, skew, spread)


def _refine_saddle(img, corners, dir_u, dir_v, half, iterations, passes, sigma0, tol, recentre_tol, curvature,
                   skew, spread=None):
    """:func:`refine_saddle` without the floating-point error state."""
    if spread is not None and (curvature or skew):
        raise SightlineError("a spread field is fitted with straight edges only (curvature=False, skew=False)")
    c0 = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    n = len(c0)
    du = np.asarray(dir_u, dtype=np.float64).reshape(-1, 2)
    dv = np.asarray(dir_v, dtype=np.float64).reshape(-1, 2)
    halves = np.broadcast_to(np.asarray(half, dtype=int), (n,))
    X, Y, vals, wts, radius = _gather(img, c0, halves)
    params, edges = _initial_params(c0, du, dv, X, Y, vals, wts, sigma0)
    lo, hi = _bounds(c0, halves)
    start_blur = params[:, 6].copy()
    params[:, 6] = np.clip(params[:, 6], lo[:, 6], hi[:, 6])
    free = free_parameters(curvature, skew)

    def spread_model_at(points):
        """The model callable of :func:`_lm` for the spread's parts at ``points`` (None: the default)."""
        return None if spread is None else _spread_model_of(spread.parts(points))
    first = None
    if spread is None and not (curvature or skew) and np.array_equal(params[:, 6], start_blur):
        # the start's edges are those of the linear fit above (offset and contrast aside)
        first = functools.partial(_straight_model, edges, params[:, 7:8].copy(), params[:, 8:9].copy(), True)
    params, cost = _lm(params, X, Y, vals, wts, iterations, tol, lo, hi, free, first, spread_model_at(c0))
    window_centre = c0.copy()
    # re-centre: corners that moved get a window centred on their new estimate and another fit
    for _ in range(passes - 1):
        moved = np.flatnonzero((np.abs(params[:, :2] - window_centre).max(axis=1) > recentre_tol)
                               & np.isfinite(params[:, :2]).all(axis=1))
        if moved.size == 0:
            break
        window_centre[moved] = params[moved, :2]
        Xm, Ym, vm, wm, radius[moved] = _gather(img, params[moved, :2], halves[moved])
        # the re-centred windows may hold a few pixels more or fewer than the first ones
        width = max(X.shape[1], Xm.shape[1])
        X, Y, vals, wts = _pad_columns(width, X, Y, vals, wts)
        Xm, Ym, vm, wm = _pad_columns(width, Xm, Ym, vm, wm)
        X[moved], Y[moved], vals[moved], wts[moved] = Xm, Ym, vm, wm
        params[moved], cost[moved] = _lm(params[moved], Xm, Ym, vm, wm, iterations, tol, lo[moved], hi[moved],
                                         free, None, spread_model_at(params[moved, :2]))
    refined = params[:, :2].copy()
    sigma = np.exp(params[:, 6]) / np.sqrt(2.0)
    npix = np.maximum(wts.sum(axis=1), 1.0)
    rms = np.sqrt(cost / npix)
    contrast = np.abs(params[:, 8])
    ok = (
        (np.linalg.norm(refined - c0, axis=1) < 0.5 * halves + 1.0)
        & (radius >= 2)
        & np.isfinite(refined).all(axis=1)
        & (sigma > 0.1001) & (sigma < 0.999 * np.maximum(halves, 1))
        & (contrast > 1e-6 * (np.abs(params[:, 7]) + 1e-12))
    )
    refined[~ok] = c0[~ok]
    return refined, ok, {"contrast": contrast, "sigma": sigma, "rms": rms, "radius": radius, "params": params,
                         "cost": cost}


@checked(image="gray", corners="points2", half="array")
def refine_opencv(image, corners, half=5, max_iter=30, eps=1e-3):
    """``cv2.cornerSubPix`` with window ``(2 half + 1)²`` and EPS+COUNT criteria.

    Parameters
    ----------
    image : ndarray (H, W)
        Grey image; converted to float32 (cornerSubPix is scale-invariant).
    corners : ndarray (n, 2)
        Initial corners (x, y), pixels.
    half : int
        Half window size (``winSize=(half, half)``); OpenCV's window is ``2 half + 1`` wide.
    max_iter, eps : int, float
        Termination criteria.

    Returns
    -------
    ndarray (n, 2)
        Refined corners (x, y), pixels.
    """
    img = np.ascontiguousarray(image, dtype=np.float32)
    pts = np.ascontiguousarray(np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2))
    if len(pts) == 0:
        return np.zeros((0, 2))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, int(max_iter), float(eps))
    out = cv2.cornerSubPix(img, pts, (int(half), int(half)), (-1, -1), crit)
    return out.reshape(-1, 2).astype(np.float64)
