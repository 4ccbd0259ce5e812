"""Camera calibration from the vanishing points of orthogonal diameters (Liu et al. 2018, METHODS.md §3).

Input: views of a :class:`~sightline.targets.concentric.ConcentricTarget` as
:class:`~sightline.observations.View` (feature ids: 0 the center ``o``; ``1 + 4k + j`` the points
``a_k, b_k, c_k, d_k`` of circle ``k`` on the diameters, see the target module).

1. **Vanishing points by harmonic conjugates** (:func:`view_vanishing_points`). ``O`` is the midpoint
   of ``A_k B_k``, so ``(A_k, B_k; O, ∞) = −1``; the vanishing point ``p`` of ``AB`` is the harmonic
   conjugate of ``o`` w.r.t. ``a_k, b_k`` (``geometry.harmonic_conjugate``); likewise ``q`` from
   ``c_k, d_k``. With several circles, ``p`` is estimated from all of them by least squares: the
   1D projective map from target positions ``(0, ±R_k)`` to positions along the image line is
   fitted by DLT and ``p`` is the image of infinity (:func:`line_vanishing_point`; for one circle
   it *is* the harmonic conjugate). ``vp_method="harmonic"`` instead combines the per-circle
   harmonic conjugates (dominant singular vector of their unit homogeneous vectors in conditioned
   coordinates); it weights the short inner chords as much as the long outer ones and is noisier.
2. **Intrinsics, linear** (:func:`intrinsics_from_vanishing_points`). ``AB ⊥ CD`` ⇒
   ``(K⁻¹p)·(K⁻¹q) = 0``; zero skew, ``λ = fx²/fy²``, ``C = u0² + λ v0² + fx²``; in homogeneous
   form ``p1 q1 − u0 (p1 q3 + p3 q1) + λ p2 q2 − λv0 (p2 q3 + p3 q2) + C p3 q3 = 0``, linear in
   ``(u0, λ, λv0, C)``, one equation per view, n ≥ 4 views. ``variant="paper"`` is the paper's
   route: divide by ``p3 q3`` (finite vanishing points), subtract the first view's equation from
   the others to drop ``C``, solve for ``(u0, λ, λv0)``, then ``C`` as the mean over views;
   ``variant="homogeneous"`` (default) keeps ``C`` as an unknown — the same constraint without the
   division, so vanishing points near infinity do not blow up. Both are solved in the conditioned
   coordinates (the constraint is invariant to image translations and isotropic scaling). Then
   ``v0 = λv0 / λ``, ``fx² = C − u0² − λ v0²``, ``fy² = fx² / λ``.
   Fronto-parallel views (both vanishing points at infinity: the target tilted by less than
   ``min_tilt_deg``) carry no information and are rejected, named, before the solve.
3. **Extrinsics from two vanishing points** (:func:`pose_from_vanishing_points`). ``r1 ∝ K⁻¹p``,
   ``r2 ∝ K⁻¹q``; the sign of each (the paper's four cases, its Table 1) is chosen so that the image
   of a small step along ``r1`` from ``O`` moves from ``o`` toward ``a`` (``r2`` toward ``c``);
   ``r3 = r1 × r2``; the matrix ``[r1 r2 r3]`` is made a rotation by SVD (closest orthonormal
   matrix, ``U diag(1, 1, det(U Vᵀ)) Vᵀ``), which is where the paper's Rodrigues construction also
   ends. Translation ``t = s K⁻¹õ`` (the center lies on the ray of ``o``) with ``s`` the least-squares
   scale putting every ``O ± R_k r1, O ± R_k r2`` on the ray of its image point (the known radii).
4. **Bundle adjustment through the engine** (:func:`calibrate_vanishing`): intrinsics and every pose
   refined on the reprojection of all features (the problem of
   :func:`sightline.calibrate.camera._camera_problem`), with standard deviations. Both the linear
   and the refined models are returned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate.camera import _camera_problem  # the one bundle-adjustment problem
from sightline.calibrate.engine import EngineResult
from sightline.calibrate.result import pose_vectors, poses_from_vectors
from sightline.errors import DegenerateGeometryError, TooFewViewsError
from sightline.geometry import Pose, harmonic_conjugate
from sightline.geometry.rotations import rotvec_from_matrix
from sightline.models import CameraModel
from sightline.observations import View

#: a view whose two vanishing points both lie beyond this tilt's distance is fronto-parallel
MIN_TILT_DEG = 3.0


def _conditioner(image_size):
    w, h = image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    s = 0.5 * float(np.hypot(w, h))
    T = np.array([[1 / s, 0, -c[0] / s], [0, 1 / s, -c[1] / s], [0, 0, 1.0]])
    return T, c, s


def combine_points(points_h, image_size) -> np.ndarray:
    """Least-squares common point of homogeneous estimates (m, 3) of one point: unit (3,), image coords.

    The dominant right singular vector of the unit vectors in conditioned coordinates (signs
    aligned), mapped back; works for points at or near infinity.

    Parameters
    ----------
    points_h : (m, 3) homogeneous estimates.
    image_size : (W, H), px (conditioning).

    Returns
    -------
    ndarray
        (3,) unit.
    """
    T, _, _ = _conditioner(image_size)
    X = np.asarray(points_h, float).reshape(-1, 3) @ T.T
    X = X / np.linalg.norm(X, axis=1, keepdims=True)
    X = X * np.sign(X @ X[0])[:, None]
    _, _, vt = np.linalg.svd(X)
    v = np.linalg.solve(T, vt[0])
    return v / np.linalg.norm(v)


def _features(view: View, n_circles: int):
    """o (2,) and per-circle (a, b, c, d) (k, 4, 2) with the circles that have all four points."""
    where = {int(i): k for k, i in enumerate(view.ids)}
    if 0 not in where:
        raise DegenerateGeometryError(f"view {view.name!r}: the center (id 0) was not detected")
    o = view.pixels[where[0]]
    quads, ks = [], []
    for k in range(n_circles):
        ids = [1 + 4 * k + j for j in range(4)]
        if all(i in where for i in ids):
            quads.append([view.pixels[where[i]] for i in ids])
            ks.append(k)
    if not quads:
        raise DegenerateGeometryError(f"view {view.name!r}: no circle with all four diameter points")
    return o, np.array(quads), np.array(ks)


def harmonic_vanishing_point(o, a, b) -> np.ndarray:
    """Homogeneous (3,) vanishing point of line ``ab`` whose midpoint images to ``o`` (``(a, b; o, p) = −1``).

    Parameters
    ----------
    o, a, b : (2,) pixels.

    Returns
    -------
    ndarray
        (3,).
    """
    return harmonic_conjugate(np.asarray(a, float), np.asarray(b, float), np.asarray(o, float))


def line_vanishing_point(o, lows, highs, radii, image_size) -> np.ndarray:
    """Least-squares vanishing point (unit homogeneous (3,), px) of one diameter from all its circles.

    The points ``o`` (target position 0), ``lows`` (−R_k) and ``highs`` (+R_k) on one image line are
    related to their target positions by a 1D projective map ``t = (α x + β) / (γ x + δ)`` (``t`` the
    position along the fitted image line); the map is fitted by DLT to all ``2n + 1`` points
    (conditioned) and the vanishing point is the image of ``x = ∞``, ``t = α / γ``. With one circle
    (three points) the map is exact and this is the harmonic conjugate of ``o`` w.r.t. ``a, b``.

    Parameters
    ----------
    o : (2,) image of the center.
    lows, highs : (n, 2) images of the points at −R_k and +R_k.
    radii : (n,) R_k, mm.
    image_size : (W, H), px.

    Returns
    -------
    ndarray
        (3,) unit homogeneous.
    """
    from sightline.geometry import fit_line

    pts = np.concatenate([np.asarray(o, float)[None], np.asarray(lows, float), np.asarray(highs, float)])
    x = np.concatenate([[0.0], -np.asarray(radii, float), np.asarray(radii, float)])
    l = fit_line(pts)
    d = np.array([-l[1], l[0]])
    d = d if (np.asarray(highs, float).mean(0) - o) @ d >= 0 else -d
    base = np.asarray(o, float) - (l[:2] @ o + l[2]) * l[:2]
    t = (pts - base) @ d
    _, _, s = _conditioner(image_size)
    ts, xs = t / s, x / max(np.abs(x).max(), 1e-12)
    A = np.stack([xs, np.ones_like(xs), -ts * xs, -ts], -1)
    _, _, vt = np.linalg.svd(A)
    al, be, ga, de = vt[-1]
    # t_inf = (α / γ) in scaled units: homogeneous point (γ·base + α s d, γ)
    v = np.array([ga * base[0] + al * s * d[0], ga * base[1] + al * s * d[1], ga])
    return v / np.linalg.norm(v)


def view_vanishing_points(view: View, target, image_size, method: str = "lsq"):
    """(p, q) unit homogeneous vanishing points of the target's x (AB) and y (CD) directions in one view.

    ``method="lsq"`` (default): :func:`line_vanishing_point` over all circles at once; ``"harmonic"``:
    the per-circle harmonic conjugates combined by :func:`combine_points`.

    Parameters
    ----------
    view : View
    target : ConcentricTarget
    image_size : (W, H), px.
    method : str

    Returns
    -------
    (ndarray, ndarray)
    """
    o, quads, ks = _features(view, target.n_circles)
    if method == "harmonic":
        P = harmonic_conjugate(quads[:, 0], quads[:, 1], np.broadcast_to(o, quads[:, 0].shape))
        Q = harmonic_conjugate(quads[:, 2], quads[:, 3], np.broadcast_to(o, quads[:, 2].shape))
        return combine_points(P, image_size), combine_points(Q, image_size)
    radii = np.asarray(target.radii)[ks]
    return (line_vanishing_point(o, quads[:, 1], quads[:, 0], radii, image_size),
            line_vanishing_point(o, quads[:, 3], quads[:, 2], radii, image_size))


def is_fronto_parallel(p, q, image_size, min_tilt_deg: float = MIN_TILT_DEG) -> bool:
    """Whether both vanishing points are so far that the target is (nearly) parallel to the image.

    A direction tilted by θ out of the image plane vanishes about ``f / tan θ`` from the principal
    point; with ``f`` unknown we take ``f ≈`` the image diagonal (a generous upper bound for most
    lenses), so a view is rejected when both points are beyond ``diag / tan(min_tilt_deg)``.

    Parameters
    ----------
    p, q : (3,) homogeneous vanishing points.
    image_size : (W, H), px.
    min_tilt_deg : float

    Returns
    -------
    bool
    """
    T, _, s = _conditioner(image_size)
    lim = 2.0 / np.tan(np.radians(min_tilt_deg))      # diag / tan θ in units of the half-diagonal s
    far = []
    for v in (p, q):
        x = T @ np.asarray(v, float)
        far.append(abs(x[2]) * lim < np.hypot(x[0], x[1]))
    return bool(all(far))


def intrinsics_from_vanishing_points(P, Q, image_size, variant: str = "homogeneous") -> np.ndarray:
    """Zero-skew K (3×3) from orthogonal vanishing-point pairs of n ≥ 4 views (see the module docstring).

    Parameters
    ----------
    P, Q : (n, 3) homogeneous vanishing points of the two orthogonal directions, image pixels.
    image_size : (W, H), for conditioning only.
    variant : ``"homogeneous"`` (default) or ``"paper"`` (differences of views, finite points).

    Raises
    ------
    TooFewViewsError : fewer than 4 views.
    DegenerateGeometryError : ill-conditioned system or a non-positive fx² / λ.

    Returns
    -------
    ndarray
        (3, 3) K.
    """
    P = np.asarray(P, float).reshape(-1, 3)
    Q = np.asarray(Q, float).reshape(-1, 3)
    if len(P) < 4:
        raise TooFewViewsError(f"intrinsics from vanishing points need at least 4 views, got {len(P)}")
    T, c, s = _conditioner(image_size)
    p = P @ T.T
    q = Q @ T.T
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if variant == "homogeneous":
        A = np.stack([-(p[:, 0] * q[:, 2] + p[:, 2] * q[:, 0]), p[:, 1] * q[:, 1],
                      -(p[:, 1] * q[:, 2] + p[:, 2] * q[:, 1]), p[:, 2] * q[:, 2]], -1)
        b = -p[:, 0] * q[:, 0]
        sv = np.linalg.svd(A, compute_uv=False)
        if sv[-1] < 1e-9 * sv[0]:
            raise DegenerateGeometryError("the vanishing-point equations are degenerate (views too similar in "
                                          "orientation); tilt the target about different axes")
        u0, lam, lv0, C = np.linalg.lstsq(A, b, rcond=None)[0]
    elif variant == "paper":
        if np.any(np.abs(p[:, 2] * q[:, 2]) < 1e-9):
            raise DegenerateGeometryError("the paper's variant needs finite vanishing points; use variant="
                                          "'homogeneous'")
        pu, pv = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        qu, qv = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
        # equation i: pu qu − u0 (pu+qu) + λ pv qv − λv0 (pv+qv) + C = 0
        rows = np.stack([-(pu + qu), pv * qv, -(pv + qv)], -1)
        rhs = -pu * qu
        A = rows[1:] - rows[0]
        b = rhs[1:] - rhs[0]
        sv = np.linalg.svd(A, compute_uv=False)
        if sv[-1] < 1e-9 * sv[0]:
            raise DegenerateGeometryError("the vanishing-point equations are degenerate (views too similar)")
        u0, lam, lv0 = np.linalg.lstsq(A, b, rcond=None)[0]
        C = float(np.mean(rhs - rows @ np.array([u0, lam, lv0])))
    else:
        raise DegenerateGeometryError(f"unknown variant {variant!r}; known: homogeneous, paper")
    if not lam > 0:
        raise DegenerateGeometryError(f"the vanishing points give a non-positive aspect λ = {lam:.3g}")
    v0 = lv0 / lam
    fx2 = C - u0**2 - lam * v0**2
    if not fx2 > 0:
        raise DegenerateGeometryError(f"the vanishing points give fx² = {fx2:.3g} ≤ 0 (noise too large for the "
                                      "tilts used, or the views are degenerate)")
    fx = np.sqrt(fx2)
    fy = fx / np.sqrt(lam)
    # back to pixels: x' = (x − c) / s
    return np.array([[fx * s, 0.0, u0 * s + c[0]], [0.0, fy * s, v0 * s + c[1]], [0.0, 0.0, 1.0]])


def orthonormalize(M) -> np.ndarray:
    """The rotation closest to M (Frobenius), by SVD.

    Parameters
    ----------
    M : (3, 3)

    Returns
    -------
    ndarray
        (3, 3) rotation.
    """
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _image_step_direction(K, o, r):
    """Image direction (2,) in which o moves for a small step of the point O along camera direction r."""
    v = K @ r
    return v[:2] - np.asarray(o, float) * v[2]


def pose_from_vanishing_points(K, p, q, view: View, target):
    """(R_cam_target (3, 3), t_cam_target (3,)) of one view from its two vanishing points and the radii.

    See step 3 of the module docstring. Raises :class:`DegenerateGeometryError` when the result has
    the target behind the camera or seen from its back (a mirrored labelling).

    Parameters
    ----------
    K : (3, 3)
    p, q : (3,) vanishing points of the target's x and y directions.
    view : View
    target : ConcentricTarget

    Returns
    -------
    (ndarray, ndarray)
        R (3, 3) and t (3,) of ``cam_from_target``.
    """
    Ki = np.linalg.inv(K)
    o, quads, ks = _features(view, target.n_circles)
    r1 = Ki @ np.asarray(p, float)
    r2 = Ki @ np.asarray(q, float)
    r1 /= np.linalg.norm(r1)
    r2 /= np.linalg.norm(r2)
    a_dir = quads[:, 0].mean(0) - quads[:, 1].mean(0)     # image direction of +x at o (a − b)
    c_dir = quads[:, 2].mean(0) - quads[:, 3].mean(0)
    if _image_step_direction(K, o, r1) @ a_dir < 0:
        r1 = -r1
    if _image_step_direction(K, o, r2) @ c_dir < 0:
        r2 = -r2
    R = orthonormalize(np.stack([r1, r2, np.cross(r1, r2)], axis=1))
    ob = Ki @ np.array([o[0], o[1], 1.0])
    radii = np.asarray(target.radii)[ks]
    num = den = 0.0
    for j, (axis, sgn) in enumerate(((0, 1), (0, -1), (1, 1), (1, -1))):
        for m in range(len(ks)):
            x = quads[m, j]
            ab = Ki @ np.array([x[0], x[1], 1.0])
            u = np.cross(ab, ob)
            w = np.cross(ab, sgn * radii[m] * R[:, axis])
            num += u @ w
            den += u @ u
    if den <= 0:
        raise DegenerateGeometryError(f"view {view.name!r}: the scale of the translation is undetermined")
    s = -num / den
    t = s * ob
    if not t[2] > 0:
        raise DegenerateGeometryError(f"view {view.name!r}: the target comes out behind the camera")
    if not R[:, 2] @ t > 0:
        raise DegenerateGeometryError(f"view {view.name!r}: the target is seen from its back (mirrored labelling)")
    return R, t


@dataclass(frozen=True)
class VanishingCalibration:
    """The result of :func:`calibrate_vanishing` (a :class:`sightline.calibrate.result.CalibrationResult`).

    Parameters
    ----------
    linear : CameraModel
        Intrinsics of the linear vanishing-point solution.
    model : CameraModel
        After bundle adjustment (the engine); ``linear`` without refinement.
    std : dict
        Parameter -> standard deviation after BA (0 for fixed; empty without refinement).
    covariance : ndarray
        Covariance of the free intrinsics after BA, named by ``covariance_names``.
    covariance_names : tuple of str
    poses_linear : tuple of Pose
        ``cam_from_target`` of each used view from the vanishing points (with the linear K).
    poses : tuple of Pose
        ``cam_from_target`` after BA.
    pose_std : ndarray
        (V, 6) standard deviations of each pose's ``(rvec, t)``.
    view_names : tuple of str
    vanishing_points : ndarray
        (V, 2, 3) p, q per used view (unit homogeneous, px).
    rms_linear, rms : float
        Reprojection rms of the linear solution and after BA, px.
    per_view_rms : ndarray
        (V,) px after BA (NaN without refinement).
    sigma : float
    rejected : tuple
        (name, reason) of views not used.
    engine : EngineResult or None
        The bundle adjustment's engine result.
    """

    linear: CameraModel               #: intrinsics of the linear vanishing-point solution
    model: CameraModel                #: after bundle adjustment (engine)
    std: dict                         #: parameter -> standard deviation after BA (0 for fixed)
    covariance: np.ndarray            #: covariance of the free intrinsics after BA
    covariance_names: tuple
    poses_linear: tuple               #: Pose cam_from_target per view from the vanishing points (linear K)
    poses: tuple                      #: Pose cam_from_target per view after BA
    pose_std: np.ndarray              #: (V, 6)
    view_names: tuple
    vanishing_points: np.ndarray      #: (V, 2, 3) p, q per used view (unit homogeneous, px)
    rms_linear: float                 #: reprojection rms of the linear solution, px
    rms: float                        #: after BA, px
    per_view_rms: np.ndarray
    sigma: float
    rejected: tuple                   #: (name, reason)
    engine: EngineResult = field(repr=False, default=None)

    def to_dict(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            Linear and refined parameters, std, rms before and after BA, per-view rms, rejected views.
        """
        return {
            "linear": self.linear.as_dict(), "refined": self.model.as_dict(),
            "std": {k: float(v) for k, v in self.std.items()},
            "rms_linear_px": self.rms_linear, "rms_px": self.rms,
            "views": [{"name": n, "rms_px": float(r)} for n, r in zip(self.view_names, self.per_view_rms)],
            "rejected": [{"name": n, "reason": r} for n, r in self.rejected],
        }


def _reprojection_rms(cam, views, target, poses):
    err = []
    for v, p in zip(views, poses):
        uv = cam.project(target.points(v.ids), p.rvec, p.t)
        err.append(np.sum((uv - v.pixels) ** 2, 1))
    return float(np.sqrt(np.mean(np.concatenate(err))))


def calibrate_vanishing(views, target, image_size, *, model: str = "pinhole", variant: str = "homogeneous",
                        min_tilt_deg: float = MIN_TILT_DEG, refine: bool = True, fix=(),
                        vp_method: str = "lsq") -> VanishingCalibration:
    """Liu et al.'s camera calibration (linear, from vanishing points) followed by bundle adjustment.

    Parameters
    ----------
    views : iterable of :class:`View` of the concentric target.
    target : :class:`~sightline.targets.concentric.ConcentricTarget`.
    image_size : (W, H) px.
    model : camera model of the refinement (``pinhole``; ``opencv5`` frees distortion in the BA).
    variant : linear solver variant (:func:`intrinsics_from_vanishing_points`).
    vp_method : ``"lsq"`` or ``"harmonic"`` (:func:`view_vanishing_points`).
    min_tilt_deg : views tilted less than this are rejected as fronto-parallel.
    refine : run the bundle adjustment (else ``model`` = ``linear``, std empty).
    fix : parameters held fixed in the bundle adjustment (besides the model's defaults, e.g. skew).

    Returns
    -------
    VanishingCalibration
        The linear and refined intrinsics, the per-view poses and the fit.

    Raises
    ------
    TooFewViewsError : fewer than 4 usable views (the message names the rejected ones).
    """
    views = list(views)
    used, P, Q, rejected = [], [], [], []
    for v in views:
        try:
            p, q = view_vanishing_points(v, target, image_size, vp_method)
        except DegenerateGeometryError as e:
            rejected.append((v.name, str(e)))
            continue
        if is_fronto_parallel(p, q, image_size, min_tilt_deg):
            rejected.append((v.name, f"fronto-parallel view (both vanishing points at infinity, target tilted "
                                     f"< {min_tilt_deg:g}°): no information on the intrinsics"))
            continue
        used.append(v)
        P.append(p)
        Q.append(q)
    if len(used) < 4:
        detail = "; ".join(f"{n}: {r}" for n, r in rejected)
        raise TooFewViewsError(f"vanishing-point calibration needs at least 4 tilted views, got {len(used)}"
                               + (f" (rejected: {detail})" if detail else ""))
    K = intrinsics_from_vanishing_points(P, Q, image_size, variant)
    lin = CameraModel.create(model, image_size, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
    Rs, ts = [], []
    for v, p, q in zip(used, P, Q):
        R, t = pose_from_vanishing_points(K, p, q, v, target)
        Rs.append(R)
        ts.append(t)
    rv = rotvec_from_matrix(np.array(Rs))
    tv = np.array(ts)
    poses_lin = poses_from_vectors(np.c_[rv, tv])
    rms_lin = _reprojection_rms(lin, used, target, poses_lin)
    names = tuple(v.name for v in used)
    vps = np.stack([np.array(P), np.array(Q)], 1)
    if not refine:
        return VanishingCalibration(lin, lin, {}, np.zeros((0, 0)), (), poses_lin, poses_lin, np.zeros((len(used), 6)),
                                    names, vps, rms_lin, rms_lin, np.full(len(used), np.nan), np.nan,
                                    tuple(rejected))
    vidx = np.concatenate([np.full(len(v), i) for i, v in enumerate(used)])
    pts = np.concatenate([target.points(v.ids) for v in used])
    px = np.concatenate([v.pixels for v in used])
    problem = _camera_problem(lin, pts, px, vidx, rv, tv)
    spec = lin.spec
    fixed = [f"camera.{p}" for p in lin.param_names if p in fix or p in spec.default_fixed]
    res = problem.solve(fix=fixed)
    cam = lin.replace(res.values["camera"])
    pose = res.values["pose"]
    return VanishingCalibration(
        linear=lin, model=cam, std=dict(zip(cam.param_names, map(float, res.std["camera"]))),
        covariance=res.covariance, covariance_names=tuple(n.split(".", 1)[1] for n in res.covariance_names),
        poses_linear=poses_lin, poses=poses_from_vectors(pose),
        pose_std=res.std["pose"].copy(), view_names=names, vanishing_points=vps, rms_linear=rms_lin,
        rms=res.rms, per_view_rms=res.group_rms, sigma=res.sigma, rejected=tuple(rejected), engine=res)


def refine_poses(camera: CameraModel, views, target, poses):
    """Per-view poses refined with the camera held fixed (engine).

    Parameters
    ----------
    camera : CameraModel
        The (fixed) camera.
    views : sequence of View
        Detections of ``target``.
    target : target
        The planar target.
    poses : sequence of Pose
        Starting ``cam_from_target`` of each view.

    Returns
    -------
    (tuple of Pose, ndarray)
        The refined poses and the (V, 6) standard deviations of their ``(rvec, t)``.
    """
    views = list(views)
    vidx = np.concatenate([np.full(len(v), i) for i, v in enumerate(views)])
    pts = np.concatenate([target.points(v.ids) for v in views])
    px = np.concatenate([v.pixels for v in views])
    P = pose_vectors(poses)
    res = _camera_problem(camera, pts, px, vidx, P[:, :3], P[:, 3:]).solve(fix=["camera"])
    return poses_from_vectors(res.values["pose"]), res.std["pose"].copy()


def poses_from_vanishing_points(camera: CameraModel, views, target) -> tuple:
    """Linear poses of views with a known camera (zero skew, no distortion assumed).

    Parameters
    ----------
    camera : CameraModel
        The calibrated camera (its K).
    views : sequence of View
        Detections of the concentric target.
    target : ConcentricTarget

    Returns
    -------
    tuple of Pose
        ``cam_from_target`` of each view.
    """
    K = camera.K
    out = []
    for v in views:
        p, q = view_vanishing_points(v, target, camera.image_size)
        R, t = pose_from_vanishing_points(K, p, q, v, target)
        out.append(Pose.from_rvec(rotvec_from_matrix(R), t))
    return tuple(out)
