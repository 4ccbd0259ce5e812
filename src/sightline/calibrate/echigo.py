"""Echigo 1990: extrinsics and imaging distance from three (or more) families of parallel lines.

The method as restated in METHODS.md §1, in this order:

1. **Centred coordinates.** With the image center ``(u0, v0)`` and the aspect ratio ``a = fx / fy``
   known, ``x = (u − u0) / a``, ``y = v − v0``; the camera is ``u = a f x_n + u0``, ``v = f y_n + v0``
   (our choice for the paper's "aspect ratio x:y": ``fx = a·f``, ``fy = f``). A pixel line
   ``A u + B v + C = 0`` becomes ``(A a) x + B y + (A u0 + B v0 + C) = 0``.
2. **Virtual line of a family** (Appendix A): the vanishing point ``V`` is the unit vector
   minimising ``Σ (l_i · V)²`` over the family's normalised centred lines (smallest right singular
   vector, :func:`sightline.geometry.vanishing_point`; works at infinity). The virtual line through
   the image center and ``V`` has the direction ``(V_x, V_y) ∝ (g_x, g_y)`` — rotation only.
3. **Rotation.** Three families along the world axes: closed form (Appendix B restated): with
   ``β_k`` the virtual-line angles, ``Σ w_k cos²β_k = 1, Σ w_k sin²β_k = 1, Σ w_k cosβ_k sinβ_k = 0``
   is solved for ``w_k = t_k²``; rows ``r1 = (t_k cos β_k)``, ``r2 = (t_k sin β_k)`` of
   ``R_cam_world``, ``r3 = r1 × r2``; the 8 sign patterns of ``t_k`` are all kept as candidates.
   Three orthogonal non-axis directions use the same closed form in the frame of those directions.
   More than three families, or directions that are not orthogonal: least squares on SO(3) of
   ``n_k · (R G_k)`` (``n_k`` the unit normal of the virtual line) through the engine, started
   from the closed form (or from the 24 axis-aligned rotations when there is none).
4. **Translation and f** (Eqs. 10–15): ``q = R P``; ratio form ``x (q_y + t_y) − y (q_x + t_x) = 0``
   (linear in ``t_x, t_y``), then radial form ``ρ (q_z + t_z) = f √((q_x+t_x)² + (q_y+t_y)²)``
   (linear in ``t_z, f``), both by least squares over the known points.
5. **Signs.** Of the rotation candidates keep the one with ``f > 0``, every known point in front of
   the camera, and the smallest reprojection rms of the known points.
6. **Rejection of lines in gross error** (Eq. 9, as METHODS.md restates it): each line is scored by
   the angle between its direction and the direction from its midpoint to its family's current
   vanishing point; the worst line above ``reject_threshold_deg`` is dropped, the virtual lines and
   the rotation re-estimated, for at most ``max_rounds`` rounds (the paper: 9). A family never
   drops below 2 lines. Every dropped line is reported with its score and round.
7. **Joint refinement** (optional, not in the paper) with the engine: rotation, translation and
   f minimising the reprojection error of the known points (px) and, for lines whose world
   position is known, the distances (px) of the projected world endpoints to the measured lines.

Conventions at the edge: sightline's ``R_cam_world`` is the transpose of the paper's ``R`` (whose
columns are the camera axes in world coordinates); the paper's Euler angles are
``R_world_cam = Rz(φ) Ry(θ) Rz(ψ)`` (``sightline.geometry`` convention ``"echigo"``); the paper's
``T`` is the lens center in the world, ``C = −R_cam_worldᵀ t_cam_world``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline._docs import fill
from sightline.calibrate.engine import Block, Problem
from sightline.errors import DegenerateGeometryError, ShapeError
from sightline.geometry import (Pose, camera_center, euler_from_matrix, matrix_from_rotvec, normalize_line,
                                rotate_with_jacobian, rotvec_from_matrix, vanishing_point)
from sightline.models import CameraModel

#: default rejection threshold (deg) on the angle between a line and the direction to its family's VP
REJECT_THRESHOLD_DEG = 0.5
#: the paper's number of rejection rounds
MAX_ROUNDS = 9
#: two virtual lines closer than this (deg) make the rotation system singular
MIN_VIRTUAL_ANGLE_DEG = 2.0


@dataclass(frozen=True)
class LineFamily:
    """A family of image lines parallel in the world.

    The lines meet at the family's vanishing point, the image of the world direction ``direction``.

    Parameters
    ----------
    direction : (3,) world direction G_k of the family (normalised internally).
    lines : (n, 3) pixel lines ``a u + b v + c = 0``.
    names : n labels (for reports).
    midpoints : (n, 2) a pixel on each line's measured support (for the rejection score); default
        the foot of the perpendicular from the image center.
    world : optional per line (n,) world segments ``(p0, p1)`` (each (3,)) or None (joint refinement).
    label : str
        The family's label (e.g. ``X``).
    """

    direction: np.ndarray
    lines: np.ndarray
    names: tuple = ()
    midpoints: np.ndarray | None = None
    world: tuple | None = None
    label: str = ""

    def __post_init__(self):
        G = np.asarray(self.direction, float).reshape(-1)
        if G.shape != (3,) or not np.linalg.norm(G) > 0:
            raise ShapeError(f"a family direction must be a non-zero 3-vector, got {self.direction!r}")
        L = np.asarray(self.lines, float).reshape(-1, 3)
        object.__setattr__(self, "direction", G / np.linalg.norm(G))
        object.__setattr__(self, "lines", normalize_line(L) if len(L) else L)
        names = tuple(self.names) if self.names else tuple(f"{self.label or 'line'}{i}" for i in range(len(L)))
        if len(names) != len(L):
            raise ShapeError(f"{len(names)} names for {len(L)} lines")
        object.__setattr__(self, "names", names)
        if self.midpoints is not None:
            object.__setattr__(self, "midpoints", np.asarray(self.midpoints, float).reshape(-1, 2))
        if self.world is not None and len(self.world) != len(L):
            raise ShapeError(f"{len(self.world)} world segments for {len(L)} lines")

    def subset(self, keep) -> "LineFamily":
        """The family with only some of its lines.

        Parameters
        ----------
        keep : (n,) bool array_like
            Which lines to keep.

        Returns
        -------
        LineFamily
            The family with the kept lines (and their names, midpoints, world segments).
        """
        keep = np.asarray(keep, bool)
        return LineFamily(self.direction, self.lines[keep], tuple(n for n, k in zip(self.names, keep) if k),
                          None if self.midpoints is None else self.midpoints[keep],
                          None if self.world is None else tuple(w for w, k in zip(self.world, keep) if k),
                          self.label)


@dataclass(frozen=True)
class Rejection:
    """A line rejected as in gross error.

    One entry of :attr:`EchigoResult.rejected` per rejection round, in the order the lines were dropped.

    Parameters
    ----------
    family : str
        The family's label.
    line : str
        The line's name.
    score_deg : float
        Its rejection score (the angle of its virtual-line inconsistency), degrees.
    round : int
        The rejection round.
    reason : str
        Why, in words.
    """

    family: str
    line: str
    score_deg: float
    round: int
    reason: str


@dataclass(frozen=True)
class EchigoRefinement:
    """The joint refinement through the engine (:func:`refine_echigo`).

    It starts from the closed-form pose and ``f`` and minimises the point and line-endpoint residuals together.

    Parameters
    ----------
    cam_from_world : Pose
        The refined pose.
    f : float
        Refined imaging distance, px.
    std : dict
        Name -> standard deviation (rx ry rz tx ty tz f).
    rms : float
        Over all residual pairs (points and line endpoints), px.
    point_rms : float
        Over the known points only, px.
    iterations : int
    converged : bool
    engine : EngineResult
        The engine's result.
    """

    cam_from_world: Pose
    f: float
    std: dict              #: name -> standard deviation (rx ry rz tx ty tz f)
    rms: float             #: over all residual pairs (points and line endpoints), px
    point_rms: float       #: over the known points only, px
    iterations: int
    converged: bool
    engine: object = field(repr=False, default=None)


@dataclass(frozen=True)
class EchigoResult:
    """Echigo's calibration (a :class:`sightline.calibrate.result.CalibrationResult`, one view).

    Parameters
    ----------
    cam_from_world : Pose
        ``p_cam = R @ P + t`` (the closed form's).
    f : float
        Imaging distance, px (fy = f, fx = aspect·f).
    center : tuple
        (u0, v0), px.
    aspect : float
        fx / fy.
    rotation_method : str
        ``"closed-form"`` or ``"least-squares"``.
    virtual_angles_deg, vanishing_points : dict
        Per family label: the virtual line's angle (deg, centred coords), the vanishing point.
    w : ndarray or None
        The w_k of the closed form (None for least squares).
    rejected : tuple of Rejection
        Lines rejected, in order.
    point_residuals : ndarray
        (N, 2) projected − observed, px.
    rms : float
        Of the known points, px.
    sign_candidates : int
        Candidates that passed f > 0 and cheirality.
    refined : EchigoRefinement or None
        The engine's joint refinement.
    """

    cam_from_world: Pose
    f: float                          #: imaging distance, px (fy = f, fx = aspect·f)
    center: tuple                     #: (u0, v0), px
    aspect: float                     #: fx / fy
    rotation_method: str              #: "closed-form" or "least-squares"
    virtual_angles_deg: dict          #: family label -> angle of its virtual line (deg, centred coords)
    vanishing_points: dict            #: family label -> homogeneous unit vector (centred coords)
    w: np.ndarray | None              #: the w_k of the closed form (None for least squares)
    rejected: tuple                   #: Rejection entries, in order
    point_residuals: np.ndarray       #: (N, 2) projected − observed, px
    rms: float                        #: of the known points, px
    sign_candidates: int              #: candidates that passed f > 0 and cheirality
    refined: EchigoRefinement | None = field(default=None)

    @property
    def lens_center(self) -> np.ndarray:
        """The paper's T: the lens center in world coordinates."""
        return camera_center(self.cam_from_world.R, self.cam_from_world.t)

    @property
    def euler_deg(self) -> dict:
        """The paper's Euler angles θ (yaw), φ (pitch), ψ (tilt), degrees."""
        phi, theta, psi = euler_from_matrix(self.cam_from_world.R.T, "echigo", degrees=True)
        return {"theta": float(theta), "phi": float(phi), "psi": float(psi)}

    def camera_model(self, image_size=(512, 480)) -> CameraModel:
        """The pinhole model of the result.

        Parameters
        ----------
        image_size : (W, H), px.

        Returns
        -------
        CameraModel
        """
        return pinhole_model(self.f, self.aspect, self.center, image_size)

    @property
    def model(self) -> CameraModel:
        """The pinhole model at the paper's image size (512 × 480); :meth:`camera_model` for another."""
        return self.camera_model()

    @property
    def std(self) -> dict:
        """The refinement's standard deviations (empty without it)."""
        return dict(self.refined.std) if self.refined is not None else {}

    @property
    def covariance(self):
        """The refinement's covariance (None without it)."""
        return self.refined.engine.covariance if self.refined is not None and self.refined.engine else None

    @property
    def per_view_rms(self) -> np.ndarray:
        """(1,) the rms of the known points, px (one view)."""
        return np.array([self.rms])

    @property
    def engine(self):
        """The refinement's engine result (None without it)."""
        return self.refined.engine if self.refined is not None else None

    def to_dict(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            Pose (matrix, rotation vector, translation), lens center, Euler angles, f, center,
            aspect, rms, virtual-line angles, w, rejected lines, point residuals, the refinement.
        """
        R = self.cam_from_world.R
        d = {"method": "echigo1990", "rotation_method": self.rotation_method,
             "R_cam_world": R.tolist(), "rvec": rotvec_from_matrix(R).tolist(),
             "t_cam_world": self.cam_from_world.t.tolist(), "lens_center_world": self.lens_center.tolist(),
             "euler_deg": self.euler_deg, "f_px": self.f, "fx": self.aspect * self.f, "fy": self.f,
             "center": list(self.center), "aspect": self.aspect, "rms_px": self.rms,
             "virtual_line_angles_deg": self.virtual_angles_deg,
             "w": None if self.w is None else self.w.tolist(),
             "rejected": [r.__dict__ for r in self.rejected],
             "point_residuals_px": self.point_residuals.tolist()}
        if self.refined is not None:
            r = self.refined
            Rr, tr = r.cam_from_world.R, r.cam_from_world.t
            C = camera_center(Rr, tr)
            phi, theta, psi = euler_from_matrix(Rr.T, "echigo", degrees=True)
            d["refined"] = {"R_cam_world": Rr.tolist(), "rvec": rotvec_from_matrix(Rr).tolist(),
                            "t_cam_world": tr.tolist(), "lens_center_world": C.tolist(),
                            "euler_deg": {"theta": float(theta), "phi": float(phi), "psi": float(psi)},
                            "f_px": r.f, "std": r.std, "rms_px": r.rms, "point_rms_px": r.point_rms,
                            "iterations": r.iterations, "converged": r.converged}
        return d


def pinhole_model(f, aspect, center, image_size=(512, 480)) -> CameraModel:
    """The pinhole model of an Echigo camera: fx = aspect·f, fy = f, (cx, cy) = center.

    Parameters
    ----------
    f : float
        Imaging distance, px.
    aspect : float
        fx / fy.
    center : (u0, v0), px.
    image_size : (W, H), px.

    Returns
    -------
    CameraModel
        A ``pinhole`` model.
    """
    return CameraModel.create("pinhole", image_size, fx=aspect * f, fy=f, cx=center[0], cy=center[1])


# ------------------------------------------------------------------------------------------ pieces
@fill
def centred_lines(lines, center, aspect) -> np.ndarray:
    """Pixel lines (n, 3) → normalised lines in centred coordinates x = (u−u0)/a, y = v−v0.

    Parameters
    ----------
    lines : (n, 3) pixel lines ``a u + b v + c = 0``.
    %(echigo_center_aspect)s

    Returns
    -------
    ndarray
        (n, 3) normalised lines in centred coordinates.
    """
    L = np.asarray(lines, float).reshape(-1, 3)
    u0, v0 = center
    out = np.stack([L[:, 0] * aspect, L[:, 1], L[:, 0] * u0 + L[:, 1] * v0 + L[:, 2]], -1)
    return normalize_line(out)


@fill
def centred_points(pixels, center, aspect) -> np.ndarray:
    """Pixels → centred coordinates ``x = (u − u0)/a``, ``y = v − v0``.

    Parameters
    ----------
    pixels : (n, 2) px.
    %(echigo_center_aspect)s

    Returns
    -------
    ndarray
        (n, 2) centred coordinates.
    """
    p = np.asarray(pixels, float).reshape(-1, 2)
    return np.stack([(p[:, 0] - center[0]) / aspect, p[:, 1] - center[1]], -1)


@fill
def virtual_line(family: LineFamily, center, aspect):
    """The family's vanishing point V (centred, unit) and its virtual-line angle β (rad).

    Parameters
    ----------
    family : LineFamily
    %(echigo_center_aspect)s

    Returns
    -------
    (ndarray, float)
        The vanishing point (3,) and β.
    """
    if len(family.lines) < 2:
        raise DegenerateGeometryError(
            f"family {family.label or family.direction.tolist()} has {len(family.lines)} line(s); "
            "a vanishing point needs at least 2 lines per family")
    V = vanishing_point(centred_lines(family.lines, center, aspect))
    if np.hypot(V[0], V[1]) < 1e-12:
        raise DegenerateGeometryError(
            f"family {family.label}: the vanishing point is at the image center (lines along the optical axis); "
            "its virtual line is undefined")
    return V, float(np.arctan2(V[1], V[0]))


def _check_families(families):
    if len(families) < 3:
        raise DegenerateGeometryError(
            f"Echigo's method needs at least three families of parallel lines, got {len(families)}")
    D = np.array([f.direction for f in families])
    if np.linalg.matrix_rank(D, tol=1e-6) < 3:
        raise DegenerateGeometryError("the family directions do not span 3D (they are coplanar)")


def _axis_triplet(families):
    """Indices of three families with mutually orthogonal directions, or None."""
    n = len(families)
    D = np.array([f.direction for f in families])
    for i in range(n):
        for j in range(i + 1, n):
            for k in range(j + 1, n):
                M = D[[i, j, k]]
                if np.allclose(M @ M.T, np.eye(3), atol=1e-9):
                    return (i, j, k)
    return None


def closed_form_rotations(betas, check=True):
    """The 8 sign candidates R_cam_world (for G_k = e_k) from virtual-line angles β_k (rad), and w.

    Raises DegenerateGeometryError for nearly parallel virtual lines or a negative w_k.

    Parameters
    ----------
    betas : (3,) virtual-line angles, rad.
    check : bool
        Raise on degenerate input (else return what the formulas give).

    Returns
    -------
    (list of ndarray, ndarray)
        The candidate rotations (3, 3) and w (3,).
    """
    b = np.asarray(betas, float)
    c, s = np.cos(b), np.sin(b)
    if check:
        for i in range(3):
            for j in range(i + 1, 3):
                d = np.degrees(abs(np.arctan2(np.sin(b[i] - b[j]), np.cos(b[i] - b[j]))))
                d = min(d, 180 - d)
                if d < MIN_VIRTUAL_ANGLE_DEG:
                    raise DegenerateGeometryError(
                        f"the virtual lines of families {i} and {j} are nearly parallel ({d:.2f}° apart, need "
                        f"≥ {MIN_VIRTUAL_ANGLE_DEG}°); the rotation is undetermined — view the object so that "
                        "the three line directions look different")
    A = np.stack([c * c, s * s, c * s])
    if np.linalg.cond(A) > 1e10:
        raise DegenerateGeometryError("the rotation system of the virtual lines is singular (ill-conditioned)")
    w = np.linalg.solve(A, np.array([1.0, 1.0, 0.0]))
    if np.any(w < 0):
        raise DegenerateGeometryError(
            f"the rotation system gave a negative w_k ({', '.join(f'{x:.3g}' for x in w)}): the virtual lines are "
            "inconsistent with three orthogonal directions (wrong family assignment or lines in gross error)")
    t = np.sqrt(np.maximum(w, 0))
    out = []
    for signs in np.array(np.meshgrid([1, -1], [1, -1], [1, -1], indexing="ij")).reshape(3, -1).T:
        tk = t * signs
        r1, r2 = tk * c, tk * s
        R = np.stack([r1, r2, np.cross(r1, r2)])
        U, _, Vt = np.linalg.svd(R)          # clean up rounding
        out.append(U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt)
    return out, w


def _rotation_lsq(families, betas, R0):
    """Least squares on SO(3) of n_k · (R G_k) through the engine; returns (R, cost)."""
    n = np.stack([-np.sin(betas), np.cos(betas), np.zeros(len(betas))], -1)   # normals of the virtual lines
    G = np.array([f.direction for f in families])

    def residuals(vals):
        r = vals["rotation"]
        q, J, _ = rotate_with_jacobian(np.broadcast_to(r, G.shape), G)
        return np.einsum("ki,ki->k", n, q), {"rotation": np.einsum("ki,kij->kj", n, J)}

    prob = Problem([Block("rotation", rotvec_from_matrix(R0), ("rx", "ry", "rz"))], residuals)
    res = prob.solve()
    return matrix_from_rotvec(res.values["rotation"]), float(res.cost)


def _cube_rotations():
    from scipy.spatial.transform import Rotation

    return list(Rotation.create_group("O").as_matrix())


@fill
def rotation_candidates(families, center, aspect):
    """Rotation candidates from the families' virtual lines (translation and f play no part).

    Returns (candidates [R_cam_world], method, w or None, betas (rad), vanishing points).

    Parameters
    ----------
    families : sequence of LineFamily
    %(echigo_center_aspect)s

    Returns
    -------
    candidates : list of ndarray
        (3, 3) ``R_cam_world`` rotations still to be told apart by the known points.
    method : str
        ``"closed-form"`` (exactly three axis families), else ``"least-squares"``.
    w : ndarray or None
        The closed form's ``w_k`` (None when the least-squares search over cube rotations was used).
    betas : ndarray
        (F,) angle of each family's virtual line, rad.
    vanishing points : list of ndarray
        (3,) homogeneous vanishing point of each family, centred coordinates.

    Raises
    ------
    DegenerateGeometryError
        Fewer than three families, or family directions that do not span 3D.
    """
    _check_families(families)
    vb = [virtual_line(f, center, aspect) for f in families]
    V = [v for v, _ in vb]
    betas = np.array([b for _, b in vb])
    trip = _axis_triplet(families)
    cands, w = [], None
    if trip is not None:
        M = np.array([families[i].direction for i in trip]).T          # columns G_i
        flip = np.linalg.det(M) < 0
        if flip:
            M[:, 2] *= -1
        base, w = closed_form_rotations(betas[list(trip)])
        # R' = R M  (R' maps e_k to g_k) => R = R' M^T
        cands = [Rp @ M.T for Rp in base]
        method = "closed-form"
        if len(families) > 3:
            cands = [_rotation_lsq(families, betas, R)[0] for R in cands]
            method = "least-squares"
    else:
        sols = []
        for R0 in _cube_rotations():
            R, cost = _rotation_lsq(families, betas, R0)
            sols.append((cost, R))
        sols.sort(key=lambda x: x[0])
        best = sols[0][0]
        for cost, R in sols:
            if cost <= 10 * best + 1e-12 and not any(np.allclose(R, Q, atol=1e-6) for Q in cands):
                cands.append(R)
        method = "least-squares"
    return cands, method, w, betas, V


@fill
def translation_and_f(R, points_world, pixels, center, aspect):
    """Eqs. 10–15: (t_cam_world, f) for a given rotation by the ratio and the radial linear forms.

    Parameters
    ----------
    R : (3, 3) ``R_cam_world``.
    points_world : (N, 3) mm.
    pixels : (N, 2) px.
    %(echigo_center_aspect)s

    Returns
    -------
    (ndarray, float)
        ``t_cam_world`` (3,) and f (px).
    """
    P = np.asarray(points_world, float).reshape(-1, 3)
    xy = centred_points(pixels, center, aspect)
    if len(P) != len(xy):
        raise ShapeError(f"{len(P)} world points for {len(xy)} pixels")
    if len(P) < 2:
        raise DegenerateGeometryError(f"the translation step needs at least 2 known points, got {len(P)}")
    q = P @ np.asarray(R).T
    x, y = xy[:, 0], xy[:, 1]
    rho = np.hypot(x, y)
    d = np.stack([-y, x], -1)
    dn = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    sv = np.linalg.svd(dn[rho > 1e-9], compute_uv=False) if np.sum(rho > 1e-9) >= 2 else np.zeros(2)
    if len(sv) < 2 or sv[1] < 1e-3 * max(sv[0], 1e-300):
        raise DegenerateGeometryError(
            "the known points are collinear with the image center (or fewer than two lie off it); the ratio "
            "form cannot fix t_x, t_y — use points spread around the image")
    b = y * q[:, 0] - x * q[:, 1]
    txy, *_ = np.linalg.lstsq(d, b, rcond=None)
    dist = np.hypot(q[:, 0] + txy[0], q[:, 1] + txy[1])
    A = np.stack([rho, -dist], -1)
    if np.linalg.matrix_rank(A, tol=1e-9 * max(np.abs(A).max(), 1e-300)) < 2:
        raise DegenerateGeometryError("the radial form is singular: t_z and f are not separable from these points")
    (tz, f), *_ = np.linalg.lstsq(A, -rho * q[:, 2], rcond=None)
    return np.array([txy[0], txy[1], tz]), float(f)


def project_centred(R, t, f, points_world):
    """Centred image coordinates and depths of world points through ``(R, t, f)``.

    Parameters
    ----------
    R : (3, 3) ``R_cam_world``; t : (3,) ``t_cam_world``.
    t : (3,) array_like
        Translation of the world origin in camera coordinates, mm.
    f : float
        Imaging distance, px.
    points_world : (N, 3) mm.

    Returns
    -------
    (ndarray, ndarray)
        (N, 2) centred coordinates and (N,) depths.
    """
    q = np.asarray(points_world, float).reshape(-1, 3) @ np.asarray(R).T + t
    with np.errstate(divide="ignore", invalid="ignore"):
        return f * q[:, :2] / q[:, 2:3], q[:, 2]


def _to_pixels(xy, center, aspect):
    return np.stack([xy[:, 0] * aspect + center[0], xy[:, 1] + center[1]], -1)


def _score_lines(family, V, center, aspect):
    """Angles (deg) between each line and the direction from its midpoint to the family VP."""
    L = centred_lines(family.lines, center, aspect)
    if family.midpoints is not None:
        m = centred_points(family.midpoints, center, aspect)
    else:
        m = -L[:, :2] * L[:, 2:3]                     # foot of the perpendicular from the center
    d = np.stack([-L[:, 1], L[:, 0]], -1)             # line directions (unit)
    w = V[:2][None, :] - m * V[2]                    # direction to V (works for V at infinity)
    wn = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
    s = np.abs(d[:, 0] * wn[:, 1] - d[:, 1] * wn[:, 0])
    return np.degrees(np.arcsin(np.clip(s, 0, 1)))


# ------------------------------------------------------------------------------------------ the solver
def calibrate_echigo(families, points_world, pixels, center, aspect=1.0, *,
                     reject_threshold_deg: float = REJECT_THRESHOLD_DEG, max_rounds: int = MAX_ROUNDS,
                     refine: bool = False, image_size=(512, 480)) -> EchigoResult:
    """Echigo's calibration (see the module docstring).

    Parameters
    ----------
    families : sequence of :class:`LineFamily` (≥ 3; ≥ 2 lines each).
    points_world : (N, 3) known world points (mm), N ≥ 2, not collinear with the image center in the image.
    pixels : (N, 2) their pixels.
    center : (u0, v0) image center, px. aspect : fx / fy.
    aspect : float, default 1.0
        Pixel aspect ratio fx / fy (must be positive); held fixed by the solve.
    reject_threshold_deg, max_rounds : the rejection of lines in gross error (max_rounds = 0: none).
    refine : also run the joint refinement through the engine (``result.refined``).
    image_size : (W, H), default (512, 480)
        Image size in px given to the refinement's model; used only with ``refine``.

    Raises
    ------
    DegenerateGeometryError : fewer than three families, a family with fewer than two lines, nearly
        parallel virtual lines, negative w_k, points collinear with the image center, no candidate
        with f > 0 and every point in front.

    Returns
    -------
    EchigoResult
        The pose, f, the rejected lines and the fit (and the refinement with ``refine``).
    """
    families = [f if f.label else LineFamily(f.direction, f.lines, f.names, f.midpoints, f.world, f"family{i}")
                for i, f in enumerate(families)]
    if not (np.isfinite(aspect) and aspect > 0):
        raise DegenerateGeometryError(f"the aspect ratio must be positive, got {aspect!r}")
    P = np.asarray(points_world, float).reshape(-1, 3)
    px = np.asarray(pixels, float).reshape(-1, 2)
    rejected = []
    for rnd in range(1, max_rounds + 2):
        cands, method, w, betas, V = rotation_candidates(families, center, aspect)
        if rnd > max_rounds:
            break
        worst = None
        for fi, fam in enumerate(families):
            if len(fam.lines) <= 2:
                continue
            sc = _score_lines(fam, V[fi], center, aspect)
            i = int(np.argmax(sc))
            if worst is None or sc[i] > worst[0]:
                worst = (float(sc[i]), fi, i)
        if worst is None or worst[0] < reject_threshold_deg:
            break
        score, fi, i = worst
        fam = families[fi]
        rejected.append(Rejection(fam.label, fam.names[i], score, rnd,
                                  f"{score:.3f}° off the direction to its family's vanishing point "
                                  f"(threshold {reject_threshold_deg:g}°)"))
        keep = np.ones(len(fam.lines), bool)
        keep[i] = False
        families[fi] = fam.subset(keep)
    best = None
    n_ok = 0
    for R in cands:
        try:
            t, f = translation_and_f(R, P, px, center, aspect)
        except DegenerateGeometryError:
            raise
        xy, z = project_centred(R, t, f, P)
        if not (f > 0 and np.all(z > 0)):
            continue
        n_ok += 1
        res = _to_pixels(xy, center, aspect) - px
        rms = float(np.sqrt(np.mean(np.sum(res**2, 1))))
        if best is None or rms < best[0]:
            best = (rms, R, t, f, res)
    if best is None:
        raise DegenerateGeometryError(
            "no rotation candidate puts the known points in front of the camera with f > 0; check the family "
            "directions and the point correspondences")
    rms, R, t, f, res = best
    result = EchigoResult(cam_from_world=Pose(R, t), f=f, center=tuple(map(float, center)), aspect=float(aspect),
                          rotation_method=method,
                          virtual_angles_deg={fam.label: float(np.degrees(b)) for fam, b in zip(families, betas)},
                          vanishing_points={fam.label: v.tolist() for fam, v in zip(families, V)},
                          w=w, rejected=tuple(rejected), point_residuals=res, rms=rms, sign_candidates=n_ok)
    if refine:
        result = _replace(result, refined=refine_echigo(result, families, P, px, image_size))
    return result


def _replace(obj, **kw):
    from dataclasses import replace

    return replace(obj, **kw)


def refine_echigo(result: EchigoResult, families, points_world, pixels, image_size=(512, 480)) -> EchigoRefinement:
    """Joint refinement of (rotation, translation, f) through the engine (center and aspect fixed).

    Parameters
    ----------
    result : EchigoResult
        The closed-form solution (the start).
    families : sequence of LineFamily
        The lines (those with world segments contribute endpoint residuals).
    points_world : (N, 3) mm; pixels : (N, 2) px
        The known points.
    pixels : (N, 2) array_like
        Observed image positions of ``points_world``, px; each adds a reprojection residual.
    image_size : (W, H), px.

    Returns
    -------
    EchigoRefinement
    """
    P = np.asarray(points_world, float).reshape(-1, 3)
    px = np.asarray(pixels, float).reshape(-1, 2)
    lines, ends = [], []
    for fam in families:
        if fam.world is None:
            continue
        for l, seg in zip(fam.lines, fam.world):
            if seg is None:
                continue
            lines.append(l)
            ends.append(np.asarray(seg, float).reshape(2, 3))
    L = np.array(lines).reshape(-1, 3)
    E = np.array(ends).reshape(-1, 3)            # two endpoints per line
    a = result.aspect
    cam0 = pinhole_model(result.f, a, result.center, image_size)
    n_pts = len(P)

    def residuals(vals):
        pose = vals["pose"]
        f = vals["camera"][0]
        cam = pinhole_model(f, a, result.center, image_size)
        X = np.concatenate([P, E])
        uv, J = cam.project(X, pose[:3], pose[3:], jacobians=True)
        Jf = J.intrinsics[..., 0] * a + J.intrinsics[..., 1]          # d/df through fx = a f, fy = f
        r_pts = (uv[:n_pts] - px).reshape(-1)
        Jp_pts = J.pose[:n_pts].reshape(-1, 6)
        Jf_pts = Jf[:n_pts].reshape(-1, 1)
        Ll = np.repeat(L, 2, axis=0)
        r_lin = np.einsum("ij,ij->i", Ll[:, :2], uv[n_pts:]) + Ll[:, 2]
        Jp_lin = np.einsum("ij,ijk->ik", Ll[:, :2], J.pose[n_pts:])
        Jf_lin = np.einsum("ij,ij->i", Ll[:, :2], Jf[n_pts:])[:, None]
        r = np.concatenate([r_pts, r_lin])
        return r, {"pose": np.concatenate([Jp_pts, Jp_lin]), "camera": np.concatenate([Jf_pts, Jf_lin])}

    x0 = np.r_[rotvec_from_matrix(result.cam_from_world.R), result.cam_from_world.t]
    prob = Problem([Block("pose", x0, ("rx", "ry", "rz", "tx", "ty", "tz")), Block("camera", [result.f], ("f",))],
                   residuals, row_dim=2)
    res = prob.solve()
    del cam0
    pose = res.values["pose"]
    R = matrix_from_rotvec(pose[:3])
    rp = res.residuals[:2 * n_pts].reshape(-1, 2)
    std = dict(zip(("rx", "ry", "rz", "tx", "ty", "tz"), map(float, res.std["pose"])))
    std["f"] = float(res.std["camera"][0])
    return EchigoRefinement(Pose(R, pose[3:]), float(res.values["camera"][0]), std, res.rms,
                            float(np.sqrt(np.mean(np.sum(rp**2, 1)))) if n_pts else float("nan"),
                            res.iterations, res.converged, res)


def families_from_dicts(dicts) -> list:
    """:class:`LineFamily` objects from dicts (direction, lines, optional names, midpoints, world, label).

    Parameters
    ----------
    dicts : sequence of dict
        One per family, e.g. :meth:`sightline.detect.lines.LineGridDetection.family_data`.

    Returns
    -------
    list of LineFamily
        In the order of ``dicts``.
    """
    return [LineFamily(d["direction"], d["lines"], tuple(d.get("names") or ()), d.get("midpoints"), d.get("world"),
                       d.get("label", "")) for d in dicts]


@fill
def hypothesis_score(center, aspect):
    """A scorer for :func:`sightline.detect.lines.detect_linegrid`: Echigo without rejection,
    returning (rms of the known points, R_cam_world).

    Parameters
    ----------
    %(echigo_center_aspect)s

    Returns
    -------
    callable
        ``score(dicts, points_world, pixels) -> (rms, R)``.
    """
    def score(dicts, points_world, pixels):
        res = calibrate_echigo(families_from_dicts(dicts), points_world, pixels, center, aspect, max_rounds=0)
        return res.rms, res.cam_from_world.R
    return score
