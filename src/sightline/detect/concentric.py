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
    """Features of a concentric-circle target found in one image (pixel-center origin, px)."""

    center: np.ndarray        #: (2,) image ``o`` of the center
    lines: np.ndarray         #: (2, 3) normalized image lines of the diameters AB (x) and CD (y)
    directions: np.ndarray    #: (2, 2) unit image directions of +x and +y at ``o``
    conics: np.ndarray        #: (n, 3, 3) conic matrices of the circles (xᵀ C x = 0, x = (u, v, 1))
    ids: np.ndarray           #: (N,) feature ids (see sightline.targets.concentric)
    pixels: np.ndarray        #: (N, 2) feature pixels
    conic_rms: np.ndarray     #: (n,) Sampson rms of each conic fit, px
    line_rms: np.ndarray      #: (2,) rms distance of the diameter points to their lines, px
    n_points: np.ndarray      #: (n,) ridge points used per circle

    def view(self, name: str) -> View:
        return View(name, self.ids, self.pixels)


# ------------------------------------------------------------------------------------------ conics
def fit_conic(points) -> np.ndarray:
    """Algebraic conic (3, 3) through points (m, 2), m ≥ 5, in normalized coordinates."""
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
    """First-order geometric distance (px) of points (m, 2) to the conic C."""
    x = np.c_[np.asarray(points, float), np.ones(len(points))]
    Cx = x @ C.T
    alg = np.sum(x * Cx, 1)
    grad = 2 * Cx[:, :2]
    return alg / np.maximum(np.linalg.norm(grad, axis=1), 1e-300)


def line_conic_intersections(line, C, origin, direction):
    """The two points where ``line`` meets conic ``C``, ordered along ``direction`` from ``origin``.

    Returns (2, 2) pixels (first: negative side, second: positive side of ``origin``) or raises
    :class:`DegenerateGeometryError` when the line misses the conic.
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


# ------------------------------------------------------------------------------------------ lines
def _ransac_line(P, N, tol, rng, iters=600, mask=None):
    idx = np.arange(len(P)) if mask is None else np.nonzero(mask)[0]
    if len(idx) < 10:
        return None, None
    best, best_in = None, None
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
            best, best_in = nrm, inl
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
                      ridge=None) -> ConcentricDetection:
    """Find the concentric-circle target's features in one image.

    Parameters
    ----------
    image : (H, W) gray (or BGR) image.
    target : :class:`~sightline.targets.concentric.ConcentricTarget`.
    sigma : Gaussian scale (px) of the ridge detector; about the drawn line width in px / 2.
    tol : inlier distance (px) for the diameter RANSAC.
    seed : RANSAC seed (the result is deterministic for a given image).
    ridge : optional precomputed ``(points, normals)`` of the dark lines.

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
    for _round in range(2):
        Q = _apply(np.linalg.inv(H), P)
        rho = np.hypot(Q[:, 0], Q[:, 1])
        k = np.argmin(np.abs(rho[:, None] - radii[None, :]), axis=1)
        near = off & (np.abs(rho - radii[k]) < 0.3 * gap)
        conics, rms, npts = [], [], []
        for kk in range(len(radii)):
            pts = P[near & (k == kk)]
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
            rms.append(np.sqrt(np.mean(sampson_distance(C, pts) ** 2)))
            npts.append(len(pts))
        ids, px = [0], [o]
        for kk, C in enumerate(conics):
            try:
                ab = line_conic_intersections(lines[0], C, o, dx)
                cd = line_conic_intersections(lines[1], C, o, dy)
            except DegenerateGeometryError:
                raise TargetNotFoundError(f"a diameter misses circle {kk} in the image") from None
            px += [ab[1], ab[0], cd[1], cd[0]]
            ids += [1 + 4 * kk + j for j in range(4)]
        ids = np.array(ids)
        px = np.array(px)
        H = _dlt(target.points(ids)[:, :2], px)
    return ConcentricDetection(o, lines, np.stack([dx, dy]), np.array(conics), ids, px, np.array(rms), line_rms,
                               np.array(npts))
