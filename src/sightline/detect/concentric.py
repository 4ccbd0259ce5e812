"""Concentric-circle target features from an image: center, diameter lines, circle ellipses, crossings.

For an image of a :class:`sightline.targets.concentric.ConcentricTarget` (dark lines on white):

1. **Line points** with sub-pixel positions: Steger's ridge points of the dark lines
   (:func:`sightline.detect.lines.ridge_points`, Gaussian σ px).
2. **The two diameters**: RANSAC for the straight line with most ridge points (within ``tol`` px and
   with agreeing normals), its inliers removed, then the best line at least 20° away from it;
   each is refitted by total least squares with points beyond 3 rms dropped. Their intersection is
   the center ``o``.
3. **Labelling** (the target is symmetric under quarter turns): the diameter nearer the image's u
   axis is the target's x axis ``AB``, oriented toward +u; the other is ``CD``, oriented so that the
   frame is right-handed with z into the target (the image of +y is +x turned toward +v).
4. **Circles**: a coarse homography from the diameters' end points and ``o`` maps every other ridge
   point to the target plane; a point whose radius is within 30 % of the ring spacing of ``R_k``
   belongs to circle ``k``. An algebraic conic is fitted to each circle (normalized coordinates,
   smallest singular vector), points with Sampson distance beyond 3 rms (and 0.5 px) are dropped and
   the conic refitted; then the homography is re-estimated from all features and the assignment
   repeated once.
5. **Features**: each diameter line meets each conic in two points, ``a_k, b_k`` on ``AB`` and
   ``c_k, d_k`` on ``CD`` (``a`` on the +x side); with ``o`` these are the target's feature ids
   (id 0 = ``o``, ``1 + 4k + j``), as :class:`sightline.observations.View` pixels.

The stripe of a laser (bright) interrupts the dark lines where it crosses them; the ridge points
lost there do not matter (the lines and conics are fitted to the rest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.detect.lines import ridge_points
from sightline.errors import DegenerateGeometryError, TargetNotFoundError
from sightline.geometry import fit_line, normalize_line
from sightline.observations import View


@dataclass(frozen=True)
class ConcentricDetection:
    """Features of a concentric-circle target found in one image (pixel-center origin, px).

    Parameters
    ----------
    center : (2,) ndarray
        Image ``o`` of the target's center.
    lines : (2, 3) ndarray
        Normalized image lines of the diameters AB (x) and CD (y).
    directions : (2, 2) ndarray
        Unit image directions of the target's +x and +y at ``o``.
    conics : (n, 3, 3) ndarray
        Conic matrix of each circle's image (``xᵀ C x = 0``, ``x = (u, v, 1)``).
    ids, pixels : (N,) int and (N, 2) float ndarray
        Feature ids (see :mod:`sightline.targets.concentric`) and their pixels.
    conic_rms : (n,) ndarray
        Sampson rms of each conic fit, px.
    line_rms : (2,) ndarray
        rms distance of the diameter points to their lines, px.
    n_points : (n,) ndarray
        Ridge points used per circle.
    curvature_bias : float, default 0.0
        β (px²) of the ridge-curvature correction applied (points moved by β κ outward).
    """

    center: np.ndarray        #: (2,) image ``o`` of the center
    lines: np.ndarray         #: (2, 3) normalized image lines of the diameters AB (x) and CD (y)
    directions: np.ndarray    #: (2, 2) unit image directions of +x and +y at ``o``
    conics: np.ndarray        #: (n, 3, 3) conic matrices of the circles (xᵀ C x = 0, x = (u, v, 1))
    ids: np.ndarray           #: (N,) feature ids (see sightline.targets.concentric)
    pixels: np.ndarray        #: (N, 2) feature pixels
    conic_rms: np.ndarray     #: (n,) Sampson rms of each conic fit, px
    line_rms: np.ndarray      #: (2,) rms distance of the diameter points to their lines, px
    n_points: np.ndarray      #: (n,) ridge points used per circle
    curvature_bias: float = 0.0  #: β (px²) of the ridge-curvature correction applied (points moved by β κ outward)

    def view(self, name: str) -> View:
        """The features as an observations view.

        Parameters
        ----------
        name : str
            The view's name (the image it came from).

        Returns
        -------
        View
            ``ids`` and ``pixels`` of this detection under ``name``.
        """
        return View(name, self.ids, self.pixels)


# ------------------------------------------------------------------------------------------ conics
def fit_conic(points) -> np.ndarray:
    """Algebraic conic (3, 3) through points (m, 2), m ≥ 5, in normalized coordinates.

    Parameters
    ----------
    points : (m, 2) array_like
        Points on the curve, px; m ≥ 5 (least squares when more).

    Returns
    -------
    ndarray
        (3, 3) symmetric conic matrix in pixel coordinates, scaled to unit Frobenius norm.

    Raises
    ------
    DegenerateGeometryError
        Fewer than 5 points.
    """
    p = np.asarray(points, float)
    if len(p) < 5:
        raise DegenerateGeometryError(f"a conic needs at least 5 points, got {len(p)}")
    c = p.mean(0)
    s = np.sqrt(2) / max(np.sqrt(((p - c) ** 2).sum(1)).mean(), 1e-12)
    x, y = (p[:, 0] - c[0]) * s, (p[:, 1] - c[1]) * s
    A = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], -1)
    _, _, vt = np.linalg.svd(A, full_matrices=False)
    a, b, cc, d, e, f = vt[-1]
    Cn = np.array([[a, b / 2, d / 2], [b / 2, cc, e / 2], [d / 2, e / 2, f]])
    T = np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])
    C = T.T @ Cn @ T
    return C / np.linalg.norm(C)


def sampson_distance(C, points) -> np.ndarray:
    """First-order geometric distance (px) of points (m, 2) to the conic C.

    Parameters
    ----------
    C : (3, 3) ndarray
        The conic (any scale).
    points : (m, 2) array_like
        Pixels to measure.

    Returns
    -------
    ndarray
        (m,) signed Sampson distances, px (the sign says which side of the conic).
    """
    x = np.c_[np.asarray(points, float), np.ones(len(points))]
    Cx = x @ C.T
    alg = np.sum(x * Cx, 1)
    grad = 2 * Cx[:, :2]
    return alg / np.maximum(np.linalg.norm(grad, axis=1), 1e-300)


def line_conic_intersections(line, C, origin, direction):
    """The two points where ``line`` meets conic ``C``, ordered along ``direction`` from ``origin``.

    Returns (2, 2) pixels (first: negative side, second: positive side of ``origin``) or raises
    :class:`DegenerateGeometryError` when the line misses the conic.

    Parameters
    ----------
    line : (3,) array_like
        Homogeneous image line ``(a, b, c)``.
    C : (3, 3) ndarray
        The conic.
    origin : (2,) array_like
        A pixel whose foot on the line splits the two intersections.
    direction : (2,) array_like
        Which way along the line counts as positive.

    Returns
    -------
    ndarray
        (2, 2): the intersection on the negative side of ``origin``, then the one on the positive side.
    """
    l = normalize_line(line)
    o = np.asarray(origin, float)
    o = o - (l[:2] @ o + l[2]) * l[:2]                 # foot of origin on the line
    d = np.array([-l[1], l[0]])
    if d @ np.asarray(direction, float) < 0:
        d = -d
    P = np.array([o[0], o[1], 1.0])
    D = np.array([d[0], d[1], 0.0])
    a = D @ C @ D
    b = 2 * P @ C @ D
    c = P @ C @ P
    disc = b * b - 4 * a * c
    if not disc > 0 or a == 0:
        raise DegenerateGeometryError("the line does not cross the circle's image")
    r = np.sqrt(disc)
    t = np.sort([(-b - r) / (2 * a), (-b + r) / (2 * a)])
    return o[None, :] + t[:, None] * d[None, :]


def conic_curvature_shift(C, points) -> np.ndarray:
    """Per point (m, 2): ``κ n`` — the conic's curvature (1/px) times its outward unit normal there.

    Outward: away from the conic's center (the side where ``xᵀ C x`` has the sign opposite to its
    value at the center). A ridge detector with effective Gaussian scale ``s`` finds the center line
    of a curved dark line displaced by about ``s² κ / 2`` toward the center of curvature; adding
    ``β κ n`` (``β ≈ s² / 2``, px²) to the ridge points undoes it.

    Parameters
    ----------
    C : (3, 3) ndarray
        An ellipse's conic matrix.
    points : (m, 2) array_like
        Pixels on (or near) the conic where the curvature is evaluated.

    Returns
    -------
    ndarray
        (m, 2) ``κ n``, 1/px: multiply by ``β`` (px²) for the shift in px.
    """
    x = np.c_[np.asarray(points, float), np.ones(len(points))]
    g = 2 * (x @ C.T)[:, :2]
    A = C[:2, :2]
    t = np.stack([-g[:, 1], g[:, 0]], -1)
    gn = np.maximum(np.linalg.norm(g, axis=1), 1e-300)
    kappa = np.abs(2 * np.einsum("ij,jk,ik->i", t, A, t)) / gn**3
    try:
        c = -np.linalg.solve(A, C[:2, 2])
        side = np.sign(np.r_[c, 1.0] @ C @ np.r_[c, 1.0]) or 1.0
    except np.linalg.LinAlgError:
        side = 1.0
    return (-side * kappa / gn)[:, None] * g


def _chord_params(P, N, M):
    """Parameters t (m,) with P + t N on the curve(s) M: lines (m, 3) or conics (m, 3, 3); root nearest 0."""
    x = np.c_[P, np.ones(len(P))]
    d = np.c_[N, np.zeros(len(N))]
    if M.ndim == 2:
        return -np.sum(M * x, 1) / np.sum(M * d, 1)
    a = np.einsum("mi,mij,mj->m", d, M, d)
    b = 2 * np.einsum("mi,mij,mj->m", x, M, d)
    c = np.einsum("mi,mij,mj->m", x, M, x)
    r = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
    t1 = (-b + r) / (2 * a)
    t2 = (-b - r) / (2 * a)
    return np.where(np.abs(t1) < np.abs(t2), t1, t2)


def band_midline_offset(H, P, N, half_width, radius=None, axis=None) -> np.ndarray:
    """Offsets (m,) along the normals N of the imaged band's midpoint from the image of its axis.

    A dark line of constant printed width ``2 half_width`` around a target curve (a circle of
    ``radius`` (m,) about the origin, or the diameter along target ``axis`` 0 = x, 1 = y): a
    symmetric ridge detector finds the midpoint of the band's cross-section perpendicular to the
    image line, which under perspective is not on the image of the axis (it is off by about
    ``h² / L``, ``h`` the image half-width, ``L`` the distance to the vanishing line). For each
    ridge point ``P`` (m, 2) with unit image normal ``N`` (m, 2), the line ``P + t N`` is
    intersected with the images (through the target-to-image homography ``H``) of the two edges
    and of the axis; returns ``(t₊ + t₋) / 2 − t₀`` (px).

    Parameters
    ----------
    H : (3, 3) ndarray
        Target-to-image homography (target plane in the target's unit, image in px).
    P : (m, 2) ndarray
        Ridge points, px.
    N : (m, 2) ndarray
        Unit image normal of the ridge at each point.
    half_width : float
        Half the printed line width, target unit.
    radius : (m,) array_like, optional
        The circle each point belongs to (target unit); give it or ``axis``.
    axis : {0, 1}, optional
        For diameter points: the target axis (0 = x, 1 = y) the line is drawn along.

    Returns
    -------
    ndarray
        (m,) offset of the band's imaged midpoint from the imaged axis, px, along ``N``.
    """
    Hi = np.linalg.inv(H)
    m = len(P)
    ts = []
    for s in (-half_width, 0.0, half_width):
        if radius is not None:
            r = np.asarray(radius, float) + s
            Ct = np.zeros((m, 3, 3))
            Ct[:, 0, 0] = Ct[:, 1, 1] = 1.0
            Ct[:, 2, 2] = -r * r
            M = np.einsum("ji,mjk,kl->mil", Hi, Ct, Hi)
        else:
            lt = np.zeros(3)
            lt[1 - axis] = 1.0
            lt[2] = -s
            M = np.broadcast_to(Hi.T @ lt, (m, 3))
        ts.append(_chord_params(P, N, M))
    return 0.5 * (ts[0] + ts[2]) - ts[1]


def _estimate_curvature_bias(features, target, b1: float = 1.0) -> float:
    """β (px², ≥ 0) making the features most consistent with one homography of the target plane.

    ``features(β)`` gives ``(conics, ids, pixels)`` with the ridge points moved by ``β κ n``. The
    curvature shift moves the points of circle ``k`` by about ``β / r_k`` (``r_k`` its image radius),
    which no homography reproduces when there are two or more circles; the sum of squared residuals
    of the DLT homography is (to first order) quadratic in β, and its minimum is taken from three
    evaluations.
    """
    def ssq(b):
        _, ids, px = features(b)
        X = target.points(ids)[:, :2]
        return float(np.sum((px - _apply(_dlt(X, px), X)) ** 2))
    f0, f1, f2 = ssq(0.0), ssq(b1), ssq(2 * b1)
    a = (f2 - 2 * f1 + f0) / (2 * b1 * b1)
    if not a > 0:
        return 0.0
    slope0 = (4 * f1 - 3 * f0 - f2) / (2 * b1)
    return float(max(0.0, -slope0 / (2 * a)))


# ------------------------------------------------------------------------------------------ lines
def _ransac_line(P, N, tol, rng, iters=600, mask=None):
    idx = np.arange(len(P)) if mask is None else np.nonzero(mask)[0]
    if len(idx) < 10:
        return None, None
    best_in = None
    for _ in range(iters):
        i, j = rng.choice(idx, 2, replace=False)
        d = P[j] - P[i]
        nd = np.linalg.norm(d)
        if nd < 20:
            continue
        nrm = np.array([-d[1], d[0]]) / nd
        if abs(N[i] @ nrm) < 0.95 or abs(N[j] @ nrm) < 0.95:
            continue
        dist = np.abs((P[idx] - P[i]) @ nrm)
        inl = idx[(dist < tol) & (np.abs(N[idx] @ nrm) > 0.95)]
        if best_in is None or len(inl) > len(best_in):
            best_in = inl
    if best_in is None:
        return None, None
    return _refit_line(P, best_in)


def _refit_line(P, inl):
    for _ in range(3):
        l = fit_line(P[inl])
        r = P[inl] @ l[:2] + l[2]
        rms = np.sqrt(np.mean(r**2))
        keep = np.abs(r) <= max(3 * rms, 0.3)
        if keep.all():
            break
        inl = inl[keep]
    return l, inl


def _dlt(src, dst):
    """Homography dst ≃ H src from ≥ 4 pairs (normalized DLT; no calibrate import: layer rule)."""
    def norm(p):
        c = p.mean(0)
        s = np.sqrt(2) / max(np.sqrt(((p - c) ** 2).sum(1)).mean(), 1e-12)
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])
    Ts, Td = norm(src), norm(dst)
    s = np.c_[src, np.ones(len(src))] @ Ts.T
    d = np.c_[dst, np.ones(len(dst))] @ Td.T
    z = np.zeros((len(s), 3))
    A = np.concatenate([np.concatenate([s, z, -d[:, :1] * s], 1), np.concatenate([z, s, -d[:, 1:2] * s], 1)])
    _, _, vt = np.linalg.svd(A)
    H = np.linalg.solve(Td, vt[-1].reshape(3, 3) @ Ts)
    return H / H[2, 2]


def _apply(H, p):
    q = np.c_[p, np.ones(len(p))] @ H.T
    return q[:, :2] / q[:, 2:3]


# ------------------------------------------------------------------------------------------ main
def detect_concentric(image, target, *, sigma: float = 2.0, tol: float = 1.0, seed: int = 0,
                      ridge=None, curvature_bias="auto", band_correction: bool = True,
                      junction_margin: float = 5.0) -> ConcentricDetection:
    """Find the concentric-circle target's features in one image.

    Parameters
    ----------
    image : (H, W) gray (or BGR) image.
    target : :class:`~sightline.targets.concentric.ConcentricTarget`.
    sigma : Gaussian scale (px) of the ridge detector; about the drawn line width in px / 2.
    tol : inlier distance (px) for the diameter RANSAC.
    seed : RANSAC seed (the result is deterministic for a given image).
    ridge : optional precomputed ``(points, normals)`` of the dark lines.
    curvature_bias : ``"auto"`` (default): the ridge-curvature shift ``β`` (px²) is estimated from
        the image (step 5 of the module docstring; needs ≥ 2 circles, else no correction); a number:
        that ``β``; ``None``: no correction (the ridge points as detected).
    band_correction : move the ridge points of the second pass from the midpoint of the imaged band
        onto the image of the band's axis (:func:`band_midline_offset`, step 5), and refit the
        diameters without their points within ``junction_margin·sigma`` px (plus the half line
        width) of a crossing with a ring or the other diameter.
    junction_margin : float, default 5.0
        Size of those left-out zones around crossings, in units of ``sigma``.

    Returns
    -------
    :class:`ConcentricDetection`.

    Raises
    ------
    TargetNotFoundError : no two diameters, a circle with too few points, or a line missing a circle.
    """
    if ridge is None:
        P, N, _ = ridge_points(image, sigma=sigma)
    else:
        P, N = (np.asarray(a, float) for a in ridge)
    if len(P) < 50:
        raise TargetNotFoundError(f"only {len(P)} line points in the image; no concentric target")
    rng = np.random.default_rng(seed)
    l1, in1 = _ransac_line(P, N, tol, rng)
    if l1 is None:
        raise TargetNotFoundError("no straight diameter found")
    rest = np.ones(len(P), bool)
    rest[in1] = False
    # a second line well away in angle
    cand = rest & (np.abs(N @ l1[:2]) < np.cos(np.radians(20)))
    l2, in2 = _ransac_line(P, N, tol, rng, mask=cand)
    if l2 is None or len(in2) < 0.3 * len(in1):
        raise TargetNotFoundError("found one diameter but not the orthogonal one")
    oh = np.cross(l1, l2)
    if abs(oh[2]) < 1e-12:
        raise TargetNotFoundError("the two diameter lines are parallel in the image")
    o = oh[:2] / oh[2]
    # directions along each line, labelling
    dirs = []
    for l in (l1, l2):
        d = np.array([-l[1], l[0]])
        dirs.append(d)
    if abs(dirs[0][0]) < abs(dirs[1][0]):         # line nearer the u axis is x
        l1, l2, in1, in2 = l2, l1, in2, in1
        dirs = dirs[::-1]
    dx, dy = dirs
    if dx[0] < 0:
        dx = -dx
    if dx[0] * dy[1] - dx[1] * dy[0] < 0:
        dy = -dy
    lines = np.stack([normalize_line(l1), normalize_line(l2)])
    line_rms = np.array([np.sqrt(np.mean((P[i] @ l[:2] + l[2]) ** 2)) for i, l in ((in1, l1), (in2, l2))])
    # coarse homography from the diameter extents
    L = target.diameter_extent
    ends = []
    for inl, d in ((in1, dx), (in2, dy)):
        s = (P[inl] - o) @ d
        ends.append((o + s.max() * d, o + s.min() * d))
    src = np.array([[0, 0], [L, 0], [-L, 0], [0, L], [0, -L]], float)
    dst = np.array([o, ends[0][0], ends[0][1], ends[1][0], ends[1][1]])
    H = _dlt(src, dst)
    off = np.ones(len(P), bool)
    for l in lines:
        off &= np.abs(P @ l[:2] + l[2]) > 2.5 * sigma + 2 * tol
    radii = np.asarray(target.radii)
    gap = np.diff(np.r_[0.0, radii]).min()
    conics = rms = npts = None
    beta = 0.0
    Pc = P
    hw = 0.5 * target.line_width
    for _round in range(2):
        Q = _apply(np.linalg.inv(H), P)
        rho = np.hypot(Q[:, 0], Q[:, 1])
        k = np.argmin(np.abs(rho[:, None] - radii[None, :]), axis=1)
        near = off & (np.abs(rho - radii[k]) < 0.3 * gap)
        if _round == 1 and band_correction:
            # ridge points back onto the images of the band axes (through the round-0 homography),
            # then the diameters refitted
            Pc = P.copy()
            Pc[near] -= band_midline_offset(H, P[near], N[near], hw, radius=radii[k[near]])[:, None] * N[near]
            # bar points away from the junctions with the rings and the other bar (the crossing
            # lines pull the ridge, asymmetrically under perspective)
            scale = np.linalg.norm(ends[0][0] - ends[0][1]) / (2 * L)        # px per target unit
            margin = hw + junction_margin * sigma / scale
            stops = np.r_[0.0, radii, -radii]
            fit_in = []
            for inl, ax in ((in1, 0), (in2, 1)):
                Pc[inl] -= band_midline_offset(H, P[inl], N[inl], hw, axis=ax)[:, None] * N[inl]
                clear = np.abs(Q[inl, ax][:, None] - stops[None, :]).min(1) > margin
                fit_in.append(inl[clear] if clear.sum() >= 10 else inl)
            lines = np.stack([normalize_line(fit_line(Pc[fit_in[0]])), normalize_line(fit_line(Pc[fit_in[1]]))])
            oh = np.cross(lines[0], lines[1])
            o = oh[:2] / oh[2]
        conics, rms, npts, circle_pts = [], [], [], []
        for kk in range(len(radii)):
            pts = Pc[near & (k == kk)]
            if len(pts) < 12:
                raise TargetNotFoundError(f"circle {kk} (R = {radii[kk]:g}) has only {len(pts)} line points")
            C = fit_conic(pts)
            for _ in range(3):
                r = sampson_distance(C, pts)
                e = np.sqrt(np.mean(r**2))
                keep = np.abs(r) <= max(3 * e, 0.5)
                if keep.all():
                    break
                pts = pts[keep]
                C = fit_conic(pts)
            conics.append(C)
            circle_pts.append(pts)
        shifts = [conic_curvature_shift(C, pts) for C, pts in zip(conics, circle_pts)]

        def features(b):
            cs = [C if b == 0 else fit_conic(pts + b * sh) for C, pts, sh in zip(conics, circle_pts, shifts)]
            ids, px = [0], [o]
            for kk, C in enumerate(cs):
                try:
                    ab = line_conic_intersections(lines[0], C, o, dx)
                    cd = line_conic_intersections(lines[1], C, o, dy)
                except DegenerateGeometryError:
                    raise TargetNotFoundError(f"a diameter misses circle {kk} in the image") from None
                px += [ab[1], ab[0], cd[1], cd[0]]
                ids += [1 + 4 * kk + j for j in range(4)]
            return cs, np.array(ids), np.array(px)

        if _round == 1 and curvature_bias is not None and (curvature_bias != "auto" or len(radii) >= 2):
            if curvature_bias == "auto":
                beta = _estimate_curvature_bias(features, target)
            else:
                beta = float(curvature_bias)
        conics, ids, px = features(beta)
        for C, pts, sh in zip(conics, circle_pts, shifts):
            rms.append(np.sqrt(np.mean(sampson_distance(C, pts + beta * sh) ** 2)))
            npts.append(len(pts))
        H = _dlt(target.points(ids)[:, :2], px)
    return ConcentricDetection(o, lines, np.stack([dx, dy]), np.array(conics), ids, px, np.array(rms), line_rms,
                               np.array(npts), float(beta))
