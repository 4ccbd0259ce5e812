"""Straight grid lines from images: ridge points, line fits, families, world assignment, intersections.

The pipeline for an image of a :class:`sightline.targets.linegrid.LineGrid` (dark lines on light
plates):

1. **Line points with sub-pixel positions** (:func:`ridge_points`): the image is smoothed with a
   Gaussian (σ px) and its Hessian taken; a pixel is a line point when the largest eigenvalue
   ``λ1`` (curvature across a dark line) is strong, the other one small (``|λ2| < ½ λ1``, which drops
   the crossings), the image is brighter on both sides (``±3σ`` along the normal; drops plate
   borders), and the extremum of the second-order Taylor model along the normal lies inside the
   pixel — its position is the sub-pixel point (Steger's ridge detector). These are the centers of
   the drawn lines (their two edges averaged), so thick lines give no bias.
2. **A fit per grid line** (:func:`fit_grid_lines`): neighbouring line points with similar normals
   form segments (the crossings split every line into segments); a total-least-squares line is fitted
   to each; collinear segments are merged (angle < 1.5°, offsets < 1.5 px) and refitted with points
   beyond 3 rms (and 1 px) dropped.
3. **Families by common vanishing point** (:func:`group_families`): k-means on the doubled line
   angle gives k families, then each line moves to the family whose vanishing point it agrees with
   best (angle between the line and the direction from its midpoint to the vanishing point), until
   stable; lines that agree with none (> 2°) are rejected.
4. **Families → world directions, lines → positions** (:func:`detect_linegrid`): lines of two
   families that cross inside their segments lie on one face; each hypothesis (families → axes,
   and the order of the lines of each face along each family reversed or not) gives point
   correspondences at the grid intersections; Echigo's solver scores it by the reprojection rms of
   those points and the best one wins. A symmetric object (two hypotheses with different rotations
   and nearly the same rms) is an error, with a hint.
5. **Grid intersections** of the matched lines: pixels and world points (also Tsai's input).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sightline.errors import DegenerateGeometryError, TargetNotFoundError
from sightline.geometry import fit_line, intersect_lines, normalize_line, vanishing_point

_AX = "xyz"


@dataclass(frozen=True)
class DetectedLine:
    """One straight dark line found in the image.

    Parameters
    ----------
    id : int
        Index of the line in the detection (``line{id}`` in names and rejections).
    line : (3,) ndarray
        Normalised homogeneous line ``(a, b, c)`` in pixels (``a² + b² = 1``).
    points : (n, 2) ndarray
        The ridge points the line was fitted to, px.
    rms : float
        rms distance of those points to the line, px.
    """

    id: int
    line: np.ndarray           #: normalised (a, b, c), pixels
    points: np.ndarray         #: (n, 2) support points
    rms: float                 #: of the support points' distances, px

    @property
    def midpoint(self) -> np.ndarray:
        """(2,) mean of the support points, px."""
        return self.points.mean(0)

    @property
    def extent(self) -> tuple[float, float]:
        """``(min, max)`` position of the support points along the line's direction ``(−b, a)``, px."""
        d = np.array([-self.line[1], self.line[0]])
        s = self.points @ d
        return float(s.min()), float(s.max())


@dataclass(frozen=True)
class LineGridDetection:
    """The lines of a line-grid target found in one image and matched to the target's grid lines.

    Parameters
    ----------
    lines : tuple of DetectedLine
        Every accepted line.
    family_of : dict
        Line id -> world axis ``"x"``, ``"y"`` or ``"z"`` of its family.
    grid_line_of : dict
        Line id -> id of the target's :class:`GridLine` it was matched to.
    points_world : (N, 3) ndarray
        Matched grid intersections, target frame.
    pixels : (N, 2) ndarray
        Their pixels: intersections of the fitted image lines.
    point_faces : tuple of str
        (N,) face name of each intersection.
    rejected : tuple of (str, str)
        ``(line name, reason)`` of lines left out.
    hypothesis_rms : float
        Reprojection rms of the chosen match hypothesis (Echigo), px.
    runner_up_rms : float
        Best rms of a hypothesis with a different rotation (inf if none), px.
    """

    lines: tuple               #: DetectedLine, every accepted line
    family_of: dict            #: line id -> world axis "x"/"y"/"z"
    grid_line_of: dict         #: line id -> id of the target's GridLine
    points_world: np.ndarray   #: (N, 3) matched grid intersections
    pixels: np.ndarray         #: (N, 2) their pixels (intersections of the fitted lines)
    point_faces: tuple         #: (N,) face names
    rejected: tuple            #: (name, reason)
    hypothesis_rms: float      #: reprojection rms of the chosen hypothesis (Echigo, px)
    runner_up_rms: float       #: best rms of a hypothesis with a different rotation (inf if none)

    def family_data(self, target):
        """One dict per family (direction, lines, names, midpoints, world segments, label) — what
        :func:`sightline.calibrate.echigo.families_from_dicts` turns into Echigo's families.

        Parameters
        ----------
        target : LineGrid
            The target the detection was matched to (gives the world segment of each grid line).

        Returns
        -------
        list of dict
            One per family of ``target``, in ``target.families`` order.
        """
        gl = {g.id: g for g in target.lines()}
        out = []
        for ax in target.families:
            ls = [l for l in self.lines if self.family_of.get(l.id) == ax]
            out.append({"direction": np.eye(3)[_AX.index(ax)], "lines": np.array([l.line for l in ls]),
                        "names": tuple(f"line{l.id}" for l in ls),
                        "midpoints": np.array([l.midpoint for l in ls]).reshape(-1, 2),
                        "world": tuple((gl[self.grid_line_of[l.id]].p0, gl[self.grid_line_of[l.id]].p1) for l in ls),
                        "label": ax})
        return out


# ------------------------------------------------------------------------------------------ 1. ridge points
def ridge_points(image, sigma: float = 1.5, strength: float = 0.25):
    """Sub-pixel centers of dark lines: (points (n, 2), normals (n, 2), pixel indices (n, 2) [x, y]).

    Parameters
    ----------
    image : array_like
        (H, W) grey or (H, W, 3) BGR image.
    sigma : float, default 1.5
        Gaussian scale of the Hessian, px (about half the drawn line width).
    strength : float, default 0.25
        Keep pixels whose ridge strength exceeds this fraction of its 99.5th percentile.

    Returns
    -------
    points : (n, 2) ndarray
        Sub-pixel ridge centers, px.
    normals : (n, 2) ndarray
        Unit normal across the line at each point.
    pixel indices : (n, 2) ndarray of int
        The integer pixel ``[x, y]`` each point came from.

    Raises
    ------
    TargetNotFoundError
        The image has no dark lines.
    """
    img = np.asarray(image, np.float64)
    if img.ndim == 3:
        img = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_BGR2GRAY).astype(np.float64)
    k = 2 * int(np.ceil(4 * sigma)) + 1
    G = cv2.GaussianBlur(img, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    gy, gx = np.gradient(G)
    gyy, gyx = np.gradient(gy)
    gxy, gxx = np.gradient(gx)
    hxy = 0.5 * (gxy + gyx)
    tr = gxx + gyy
    disc = np.sqrt(((gxx - gyy) / 2) ** 2 + hxy**2)
    l1 = tr / 2 + disc
    l2 = tr / 2 - disc
    # eigenvector of l1
    nx = hxy
    ny = l1 - gxx
    alt = np.abs(nx) + np.abs(ny) < 1e-12
    nx = np.where(alt, 1.0, nx)
    ny = np.where(alt, 0.0, ny)
    # when gxx is the larger, (l1 - gyy, hxy) is better conditioned
    swap = np.abs(l1 - gxx) < np.abs(l1 - gyy)
    nx = np.where(swap, l1 - gyy, nx)
    ny = np.where(swap, hxy, ny)
    nn = np.hypot(nx, ny)
    nn[nn == 0] = 1
    nx, ny = nx / nn, ny / nn
    pos = l1[l1 > 0]
    if pos.size == 0:
        raise TargetNotFoundError("no dark lines in the image")
    thr = strength * np.percentile(pos, 99.5)
    cand = (l1 > thr) & (np.abs(l2) < 0.5 * l1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(gx * nx + gy * ny) / l1
        ox, oy = t * nx, t * ny
    cand &= (np.abs(ox) <= 0.5) & (np.abs(oy) <= 0.5)
    ys, xs = np.nonzero(cand)
    h, w = img.shape
    px = xs + ox[ys, xs]
    py = ys + oy[ys, xs]
    nxs, nys = nx[ys, xs], ny[ys, xs]
    # brighter on both sides
    d = 3 * sigma
    def sample(x, y):
        xi = np.clip(np.rint(x).astype(int), 0, w - 1)
        yi = np.clip(np.rint(y).astype(int), 0, h - 1)
        return G[yi, xi]
    c0 = G[ys, xs]
    s1 = sample(px + d * nxs, py + d * nys)
    s2 = sample(px - d * nxs, py - d * nys)
    contrast = np.minimum(s1, s2) - c0
    ok = contrast > 0.25 * np.percentile(np.maximum(s1, s2) - c0, 90)
    return (np.stack([px[ok], py[ok]], -1), np.stack([nxs[ok], nys[ok]], -1),
            np.stack([xs[ok], ys[ok]], -1))


# ------------------------------------------------------------------------------------------ 2. lines
def _segments(points, normals, pix, max_angle_deg=20.0):
    """Connected groups of neighbouring line points with similar normals."""
    n = len(points)
    if n == 0:
        return []
    index = {(int(x), int(y)): i for i, (x, y) in enumerate(pix)}
    rows, cols = [], []
    cmin = np.cos(np.radians(max_angle_deg))
    for dx, dy in ((1, 0), (0, 1), (1, 1), (-1, 1), (2, 0), (0, 2)):
        for i, (x, y) in enumerate(pix):
            j = index.get((int(x) + dx, int(y) + dy))
            if j is not None and abs(normals[i] @ normals[j]) > cmin:
                rows.append(i)
                cols.append(j)
    A = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, lab = connected_components(A, directed=False)
    return [np.flatnonzero(lab == k) for k in range(lab.max() + 1)]


def _fit(points, iterations=3):
    keep = np.ones(len(points), bool)
    l = fit_line(points)
    for _ in range(iterations):
        d = np.abs(points @ l[:2] + l[2])
        rms = np.sqrt(np.mean(d[keep] ** 2))
        new = d <= max(3 * rms, 1.0)
        if new.sum() < 2 or np.array_equal(new, keep):
            break
        keep = new
        l = fit_line(points[keep])
    d = np.abs(points[keep] @ l[:2] + l[2])
    return l, keep, float(np.sqrt(np.mean(d**2)))


def fit_grid_lines(points, normals, pix, *, min_segment=8, min_length=30.0, merge_angle_deg=1.5,
                   merge_dist=1.5):
    """Lines from ridge points: segments → fits → merged collinear segments → refits.

    Parameters
    ----------
    points, normals, pix : (n, 2) ndarray
        What :func:`ridge_points` returns.
    min_segment : int, default 8
        Fewest ridge points of a connected segment that is fitted.
    min_length : float, default 30.0
        Shortest extent (px) of a merged line that is kept.
    merge_angle_deg : float, default 1.5
        Segments whose directions differ by less than this may merge.
    merge_dist : float, default 1.5
        ... when each one's centroid lies within this distance (px) of the other's line.

    Returns
    -------
    list of DetectedLine
        The kept lines, numbered from 0.
    """
    segs = []
    for idx in _segments(points, normals, pix):
        if len(idx) < min_segment:
            continue
        l, keep, rms = _fit(points[idx])
        if rms > 0.5:
            continue
        segs.append((l, idx[keep]))
    m = len(segs)
    parent = list(range(m))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    ca = np.cos(np.radians(merge_angle_deg))
    cent = [points[ix].mean(0) for _, ix in segs]
    for i in range(m):
        for j in range(i + 1, m):
            li, lj = segs[i][0], segs[j][0]
            if abs(li[:2] @ lj[:2]) < ca:
                continue
            if abs(li[:2] @ cent[j] + li[2]) < merge_dist and abs(lj[:2] @ cent[i] + lj[2]) < merge_dist:
                parent[find(i)] = find(j)
    groups = {}
    for i in range(m):
        groups.setdefault(find(i), []).append(i)
    out = []
    for g in groups.values():
        idx = np.concatenate([segs[i][1] for i in g])
        P = points[idx]
        l, keep, rms = _fit(P)
        P = P[keep]
        d = np.array([-l[1], l[0]])
        s = P @ d
        if s.max() - s.min() < min_length:
            continue
        out.append(DetectedLine(len(out), l, P, rms))
    return out


# ------------------------------------------------------------------------------------------ 3. families
def _score(line: DetectedLine, V):
    d = np.array([-line.line[1], line.line[0]])
    m = line.midpoint
    w = V[:2] - m * V[2]
    nw = np.linalg.norm(w)
    if nw == 0:
        return 90.0
    return float(np.degrees(np.arcsin(min(1.0, abs(d[0] * w[1] - d[1] * w[0]) / nw))))


def group_families(lines, k: int, max_score_deg: float = 2.0, iterations: int = 10):
    """Assign lines to k families by direction then by common vanishing point.

    Returns (labels (n,) in 0..k-1 or -1 for rejected, vanishing points [V], rejected [(id, reason)]).

    Parameters
    ----------
    lines : sequence of DetectedLine
        The lines to group.
    k : int
        Number of families (world axes) the target has.
    max_score_deg : float, default 2.0
        A line pointing more than this far from its family's vanishing point is rejected.
    iterations : int, default 10
        Rounds of vanishing-point fit and re-assignment.

    Returns
    -------
    labels : (n,) ndarray of int
        Family of each line, or −1.
    vanishing points : list of ndarray
        (3,) homogeneous vanishing point per family.
    rejected : list of (int, str)
        Line id and reason.

    Raises
    ------
    TargetNotFoundError
        Fewer than ``2 k`` lines.
    """
    n = len(lines)
    if n < 2 * k:
        raise TargetNotFoundError(f"found {n} straight lines; {k} families of at least 2 lines are needed")
    ang = np.array([np.arctan2(l.line[1], l.line[0]) for l in lines])
    z = np.stack([np.cos(2 * ang), np.sin(2 * ang)], -1)
    # farthest-point initialisation, then k-means
    centers = [z[0]]
    for _ in range(1, k):
        dist = np.min([np.sum((z - c) ** 2, 1) for c in centers], axis=0)
        centers.append(z[int(np.argmax(dist))])
    C = np.array(centers)
    for _ in range(20):
        lab = np.argmin(((z[:, None, :] - C[None]) ** 2).sum(-1), axis=1)
        C = np.array([z[lab == j].mean(0) if np.any(lab == j) else C[j] for j in range(k)])
    rejected = []
    for _ in range(iterations):
        Vs = []
        for j in range(k):
            members = [lines[i].line for i in range(n) if lab[i] == j]
            if len(members) < 2:
                raise TargetNotFoundError(f"a line family has {len(members)} line(s); need at least 2 per family")
            Vs.append(vanishing_point(members))
        S = np.array([[_score(lines[i], V) for V in Vs] for i in range(n)])
        new = np.argmin(S, axis=1)
        new = np.where(S[np.arange(n), new] > max_score_deg, -1, new)
        if np.array_equal(new, lab):
            break
        lab = new
    for i in range(n):
        if lab[i] < 0:
            rejected.append((lines[i].id, f"agrees with no family's vanishing point (best {S[i].min():.2f}°)"))
    return lab, Vs, rejected


# ------------------------------------------------------------------------------------------ 4. assignment
def _crosses(a: DetectedLine, b: DetectedLine, margin=2.0):
    h = intersect_lines(a.line, b.line)
    if abs(h[2]) < 1e-12:
        return False, None
    p = h[:2] / h[2]
    for l in (a, b):
        d = np.array([-l.line[1], l.line[0]])
        s0, s1 = l.extent
        s = p @ d
        if not (s0 - margin <= s <= s1 + margin):
            return False, p
    return True, p


def detect_linegrid(image, target, score, *, sigma: float = 1.5) -> LineGridDetection:
    """Find the line grid in an image and match its lines to the target (see the module docstring).

    score : callable ``score(families, points_world, pixels) -> (rms px, R_cam_world)`` rating one
        match hypothesis (``families`` as in :meth:`LineGridDetection.family_data`; raise
        DegenerateGeometryError for an impossible one) — e.g.
        :func:`sightline.calibrate.echigo.hypothesis_score` (detect does not import calibrate).

    Parameters
    ----------
    image : array_like
        Grey or BGR image of the target.
    target : LineGrid
        Faces and grid lines to match.
    score : callable
        The hypothesis rating described above.
    sigma : float, default 1.5
        Ridge scale passed to :func:`ridge_points`, px.

    Returns
    -------
    LineGridDetection
        The lines, their families and grid lines, and the matched intersections.

    Raises
    ------
    TargetNotFoundError
        Too few lines, no consistent match, or a best match that reprojects worse than 3 px.
    """

    pts, nrm, pix = ridge_points(image, sigma)
    lines = fit_grid_lines(pts, nrm, pix)
    axes = target.families
    k = len(axes)
    lab, _, rej = group_families(lines, k)
    rejected = [(f"line{i}", r) for i, r in rej]
    byid = {l.id: l for l in lines}
    fam_lines = {j: [l for l, g in zip(lines, lab) if g == j] for j in range(k)}
    # the other family each line crosses most, and the crossing points
    cross = {}
    for j1, j2 in itertools.combinations(range(k), 2):
        for a in fam_lines[j1]:
            for b in fam_lines[j2]:
                ok, p = _crosses(a, b)
                if ok:
                    cross[(a.id, b.id)] = cross[(b.id, a.id)] = p
    partner = {}
    for j in range(k):
        for l in fam_lines[j]:
            counts = {jj: sum((l.id, o.id) in cross for o in fam_lines[jj]) for jj in range(k) if jj != j}
            best = max(counts, key=counts.get)
            if counts[best] == 0:
                rejected.append((f"line{l.id}", "crosses no line of another family"))
                continue
            partner[l.id] = best
    faces = {f.name: f for f in target.faces}
    gl = target.lines()
    fam_index = {l.id: j for j in range(k) for l in fam_lines[j]}
    results = []
    for perm in itertools.permutations(axes):          # family j -> world axis perm[j]
        groups = {}
        valid = True
        for lid, pj in partner.items():
            j = fam_index[lid]
            fa, fb = perm[j], perm[pj]
            name = next((n for n in faces if set(n) == {fa, fb}), None)
            if name is None:
                valid = False
                break
            groups.setdefault((name, fa), []).append(lid)
        if not valid:
            continue
        # each (face, family) group must have as many lines as the face has positions
        if any(len(groups.get((f.name, a), [])) != len(f.positions) for f in target.faces for a in f.axes):
            continue
        # order each group along a crossing line of the other family on the same face
        order = {}
        for (name, fa), ids in groups.items():
            fb = next(a for a in faces[name].axes if a != fa)
            other = groups[(name, fb)]
            ref = byid[other[len(other) // 2]]
            d = np.array([-ref.line[1], ref.line[0]])
            s = []
            for lid in ids:
                h = intersect_lines(byid[lid].line, ref.line)
                s.append((h[:2] / h[2]) @ d if abs(h[2]) > 1e-12 else np.inf)
            order[(name, fa)] = [ids[i] for i in np.argsort(s)]
        keys = sorted(order)
        for flips in itertools.product((False, True), repeat=len(keys)):
            assign = {}
            for key, flip in zip(keys, flips):
                name, fa = key
                ids = order[key][::-1] if flip else order[key]
                cands = sorted([g for g in gl if g.face == name and g.family == fa], key=lambda g: g.position)
                for lid, g in zip(ids, cands):
                    assign[lid] = g
            Pw, px, pf = [], [], []
            for f in target.faces:
                a, b = f.axes
                for la in [i for i in assign if assign[i].face == f.name and assign[i].family == a]:
                    for lb in [i for i in assign if assign[i].face == f.name and assign[i].family == b]:
                        h = intersect_lines(byid[la].line, byid[lb].line)
                        if abs(h[2]) < 1e-12:
                            continue
                        Pw.append(f.to_world(assign[lb].position, assign[la].position))
                        px.append(h[:2] / h[2])
                        pf.append(f.name)
            fams = [{"direction": np.eye(3)[_AX.index(perm[j])], "lines": np.array([l.line for l in fam_lines[j]]),
                     "label": perm[j]} for j in range(k)]
            try:
                rms, Rh = score(fams, np.array(Pw), np.array(px))
            except DegenerateGeometryError:
                continue
            results.append((rms, Rh, perm, assign, np.array(Pw), np.array(px), tuple(pf)))
    if not results:
        raise TargetNotFoundError(
            f"could not match the {len(lines)} detected lines to {target.spec() if hasattr(target, 'spec') else 'the target'}"
            " (missing or extra lines in a face, or a family not found)")
    results.sort(key=lambda r: r[0])
    best = results[0]
    runner = min((r[0] for r in results[1:]
                  if np.degrees(np.arccos(np.clip((np.trace(r[1].T @ best[1]) - 1) / 2, -1, 1))) > 1.0),
                 default=np.inf)
    if best[0] > 3.0:
        raise TargetNotFoundError(
            f"the detected lines do not match the target spec (best match reprojects the grid intersections with "
            f"rms {best[0]:.2f} px); check --target and --center")
    if runner < 2 * best[0] + 0.5:
        raise DegenerateGeometryError(
            f"the line grid is symmetric in this view: two different matches fit equally well (rms {best[0]:.2f} and "
            f"{runner:.2f} px); give its faces different line offsets, e.g. linegrid:xy=10x5,yz=10x5+5")
    rms, _, perm, assign, Pw, px, pf = best
    family_of = {lid: assign[lid].family for lid in assign}
    for l in lines:
        if l.id not in assign and not any(r[0] == f"line{l.id}" for r in rejected):
            rejected.append((f"line{l.id}", "not matched to a grid line"))
    used = tuple(l for l in lines if l.id in assign)
    return LineGridDetection(used, family_of, {lid: g.id for lid, g in assign.items()}, Pw, px, pf,
                             tuple(rejected), float(rms), float(runner))


__all__ = ["DetectedLine", "LineGridDetection", "ridge_points", "fit_grid_lines", "group_families",
           "detect_linegrid", "normalize_line"]
