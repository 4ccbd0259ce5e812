"""Projector calibration as an inverse camera (paper 003 §6).

Inputs: 3D points measured by the cameras (world frame, mm) and their projector coordinates from the
fringe mapping (the cell centers, px). Steps:

1. **DLT** — the 3×4 projection matrix ``P ≃ K [R | t]`` from ≥ 6 non-coplanar point pairs, by SVD of
   the Hartley-normalised (centred, isotropically scaled) linear system;
2. **decomposition** — RQ of ``P[:, :3]`` (``scipy.linalg.rq``) into an upper-triangular ``K`` with a
   positive diagonal and a proper rotation ``R``, ``t = K⁻¹ P[:, 3]`` (the scale sign chosen so the
   points lie in front): initial ``fx, fy, skew, cx, cy`` and extrinsics, distortion 0;
3. **engine** (:mod:`sightline.calibrate.engine`), residual = projected − observed projector px,
   global blocks ``projector`` (the model's parameters) and ``pose`` (rvec, t of ``R_proj_world``):
   step A intrinsics + skew + pose with the distortion frozen, step B everything including
   ``k1 k2 k3 p1 p2`` (the paper's ρ7; ``opencv5`` semantics: distortion on normalised coordinates).

The paper's skew ``c`` is free by default (its ρ7 contains it); ``fix_skew=True`` holds it at 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.errors import ArgumentError, DegenerateGeometryError, ShapeError, SightlineError
from sightline.geometry import Pose, rotvec_from_matrix
from sightline.geometry.arrays import checked
from sightline.models import CameraModel, PosedCamera


def _normalize(pts):
    c = pts.mean(0)
    s = np.sqrt(pts.shape[1]) / max(np.sqrt(((pts - c) ** 2).sum(1)).mean(), 1e-300)
    n = pts.shape[1]
    T = np.eye(n + 1)
    T[:n, :n] *= s
    T[:n, n] = -s * c
    return T


def dlt(points, pixels) -> np.ndarray:
    """The 3×4 projection matrix from 3D points and their pixels (Hartley-normalised DLT).

    Parameters
    ----------
    points : (N, 3) world points, N ≥ 6, not coplanar.
    pixels : (N, 2) their pixels.

    Returns
    -------
    (3, 4) ``P`` with ``‖P‖_F = 1``.

    Raises
    ------
    DegenerateGeometryError : too few or (nearly) coplanar points.
    """
    X = np.asarray(points, float)
    x = np.asarray(pixels, float)
    if X.ndim != 2 or X.shape[1] != 3 or x.shape != (len(X), 2):
        raise ShapeError(f"points must be (N, 3) and pixels (N, 2), got {X.shape} and {x.shape}")
    ok = np.isfinite(X).all(1) & np.isfinite(x).all(1)
    X, x = X[ok], x[ok]
    if len(X) < 6:
        raise DegenerateGeometryError(f"the DLT needs at least 6 point pairs, got {len(X)}")
    sv = np.linalg.svd(X - X.mean(0), compute_uv=False)
    if sv[2] < 1e-6 * sv[0]:
        raise DegenerateGeometryError("the 3D points are (nearly) coplanar: a projector (inverse camera) cannot be "
                                      "calibrated from one plane by the DLT; scan an object with depth (step block, "
                                      "sphere) or several plane positions")
    T3 = _normalize(X)
    T2 = _normalize(x)
    Xh = np.c_[X, np.ones(len(X))] @ T3.T
    xh = np.c_[x, np.ones(len(x))] @ T2.T
    n = len(X)
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xh
    A[0::2, 8:12] = -xh[:, 0:1] * Xh
    A[1::2, 4:8] = Xh
    A[1::2, 8:12] = -xh[:, 1:2] * Xh
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    Pn = Vt[-1].reshape(3, 4)
    P = np.linalg.inv(T2) @ Pn @ T3
    return P / np.linalg.norm(P)


def decompose_projection(P, points=None):
    """``K, R, t`` of ``P ≃ K [R | t]``: K upper-triangular with positive diagonal, R a rotation.

    Parameters
    ----------
    P : (3, 4) projection matrix.
    points : optional (N, 3) points that fix the overall sign (they lie in front: positive depth).

    Returns
    -------
    K : (3, 3) intrinsic matrix (``K[2, 2] = 1``).
    R : (3, 3) rotation (``R_proj_world``).
    t : (3,) translation.

    Raises
    ------
    DegenerateGeometryError : a singular P, or the points behind the projector.
    """
    P = np.asarray(P, float)
    M = P[:, :3]
    if abs(np.linalg.det(M)) < 1e-300:
        raise DegenerateGeometryError("the projection matrix is singular")
    if np.linalg.det(M) < 0:
        P = -P
        M = P[:, :3]
    Kq, R = scipy.linalg.rq(M)
    S = np.diag(np.sign(np.diag(Kq)))
    Kq = Kq @ S
    R = S @ R
    t = np.linalg.solve(Kq, P[:, 3])
    scale = Kq[2, 2]
    Kq = Kq / scale
    if np.linalg.det(R) < 0:            # cannot happen after the det(M) > 0 sign fix, but keep R proper
        R, t = -R, -t
    if points is not None:
        depth = (np.asarray(points, float) @ R.T + t)[:, 2]
        if np.median(depth) < 0:
            # P and −P are the same projective map; the rotation must then turn by π about z … not a
            # proper solution: flip R's first two rows' signs via K and R together
            raise DegenerateGeometryError("the DLT solution puts the points behind the projector")
    return Kq, R, t


@dataclass(frozen=True)
class ProjectorCalibration:
    """A calibrated projector: its model (``opencv5`` by default) and pose projector ← world.

    Parameters
    ----------
    projector : :class:`sightline.models.PosedCamera` named ``"projector"`` (``cam_from_world`` is
        ``R_proj_world``, ``t_proj_world``).
    rms, rms_steps, std, result, n_points, dlt_K : see the fields.
    engine : EngineResult
        The engine's solve of the final step (covariance, iterations, convergence).
    """

    projector: PosedCamera
    rms: float                   #: reprojection rms of the final step (projector px)
    rms_steps: dict              #: rms after DLT, step A, step B
    std: dict                    #: parameter name -> standard deviation
    engine: EngineResult         #: the engine's result of the final step
    n_points: int
    dlt_K: np.ndarray            #: the DLT's intrinsic matrix (initial values)

    @property
    def model(self) -> CameraModel:
        """The projector's model (``self.projector.model``)."""
        return self.projector.model

    def to_dict(self) -> dict:
        """JSON-ready: model, pose (``rvec``, ``tvec`` of projector ← world), rms, per-step rms, std, DLT K.

        Returns
        -------
        dict
        """
        pose = self.projector.cam_from_world
        return {"model": self.model.to_dict(), "rvec": list(map(float, pose.rvec)),
                "tvec": list(map(float, pose.t)), "rms_px": self.rms, "rms_steps_px": self.rms_steps,
                "std": self.std, "n_points": self.n_points, "dlt_K": self.dlt_K.tolist()}


def calibrate_projector(points, proj_coords, image_size, *, model: str = "opencv5", fix_skew: bool = False,
                        loss: str = "linear", loss_scale: float = 1.0, max_points: int = 20000,
                        seed=0) -> ProjectorCalibration:
    """Calibrate a projector from measured 3D points and their projector coordinates (paper §6).

    Parameters
    ----------
    points : (N, 3) world points (mm), e.g. a scan's :class:`sightline.measure.triangulate.PointCloud`.
    proj_coords : (N, 2) their projector coordinates (px). They may be a subset of the solve's points
        (``G`` is then that subset's, ``Cov e`` still the full solve's: ``calibrate-projector`` takes 3000).
    image_size : projector (width, height).
    model : registered model to fit (``opencv5``: k1 k2 p1 p2 k3, the paper's distortion).
    fix_skew : hold the skew at 0 (the paper frees it).
    loss, loss_scale : robust loss (scale in projector px).
    max_points : use at most this many points (a seeded random subset).
    seed : seed of that subset.

    Returns
    -------
    :class:`ProjectorCalibration`
    """
    X = np.asarray(points, float)
    q = np.asarray(proj_coords, float)
    ok = np.isfinite(X).all(1) & np.isfinite(q).all(1)
    X, q = X[ok], q[ok]
    if len(X) > max_points:
        sel = np.sort(np.random.default_rng(seed).choice(len(X), max_points, replace=False))
        X, q = X[sel], q[sel]
    P = dlt(X, q)
    K, R, t = decompose_projection(P, X)
    init = CameraModel.create(model, tuple(image_size), fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2],
                              skew=K[0, 1])
    rvec = rotvec_from_matrix(R)
    proj = X @ R.T + t
    pred = proj[:, :2] / proj[:, 2:] @ K[:2, :2].T + K[:2, 2]
    rms_dlt = float(np.sqrt(np.mean(np.sum((pred - q) ** 2, 1))))
    names = init.param_names

    def residuals(vals):
        m = init.replace(params=vals["projector"])
        uv, J = m.project(X, vals["pose"][:3], vals["pose"][3:], jacobians=True)
        r = (uv - q).reshape(-1)
        return r, {"projector": J.intrinsics.reshape(-1, len(names)), "pose": J.pose.reshape(-1, 6)}

    problem = Problem([Block("projector", init.params, names), Block("pose", np.r_[rvec, t],
                                                                      ("rx", "ry", "rz", "tx", "ty", "tz"))],
                      residuals, row_dim=2)
    dist = [n for n in names if n[0] in "kp" and n[1:].isdigit()]
    base_fix = ["projector.skew"] if fix_skew else []
    resA = problem.solve(fix=base_fix + [f"projector.{n}" for n in dist], loss=loss, loss_scale=loss_scale)
    resB = problem.solve(fix=base_fix, values=resA.values, loss=loss, loss_scale=loss_scale)
    final = init.replace(params=resB.values["projector"])
    std = {n: float(s) for n, s in zip(names, resB.std["projector"])}
    std.update({f"pose.{c}": float(s) for c, s in zip(("rx", "ry", "rz", "tx", "ty", "tz"), resB.std["pose"])})
    pose = Pose.from_rvec(resB.values["pose"][:3], resB.values["pose"][3:])
    return ProjectorCalibration(projector=PosedCamera(final, pose, "projector"),
                                rms=resB.rms, rms_steps={"dlt": rms_dlt, "intrinsics_pose": resA.rms,
                                                         "with_distortion": resB.rms},
                                std=std, engine=resB, n_points=len(X), dlt_K=K)


POSE = ("rx", "ry", "rz", "tx", "ty", "tz")


def _callable(x, name):
    """Raise :class:`~sightline.errors.ArgumentError` unless ``x`` is callable.

    Parameters
    ----------
    x : the argument.
    name : its name, for the message.
    """
    if not callable(x):
        raise ArgumentError(f"{name} must be callable, got {type(x).__name__}")


@checked(cameras="sequence", covariance="sequence", points_of=_callable, proj_coords="rows2",
         calibration=ProjectorCalibration, image_size="sequence")
def projector_covariance(cameras, covariance, points_of, proj_coords, calibration, image_size, **calibrate_options):
    """Joint covariance of a rig's parameters and the projector :func:`calibrate_projector` solved from its scan.

    The projector is fitted to points triangulated by the rig's cameras, so an error ``δθ`` of the rig's
    intrinsics and poses moves the points and, through the whole solve (DLT, RQ, the two engine steps),
    the projector's parameters: ``δφ = G δθ + e``. ``G`` by central differences of the whole projector
    solve, the points re-triangulated from the same correspondences with each rig parameter moved by
    ± its std (2 P solves, as :func:`sightline.calibrate.rig.refined_rig_covariance` does for
    ``refine-rig``); ``Cov e`` the final solve's own σ̂-scaled covariance (the points' and projector
    coordinates' noise, independent of the rig's calibration). Then
    ``Cov(θ, φ) = [[Σ_θθ, Σ_θθ Gᵀ], [G Σ_θθ, G Σ_θθ Gᵀ + Cov e]]``.

    Parameters
    ----------
    cameras : the rig's K :class:`~sightline.models.PosedCamera` (named as in ``covariance``).
    covariance : ``(names, matrix)`` of the rig (a rig file's ``covariance``).
    points_of : callable, ``points_of(cameras) -> (N, 3)``: the points the projector was calibrated from,
        triangulated by the given cameras from the same correspondences (the same N rows for every
        camera set, e.g. ``triangulate(corr, cameras, table=False).points``).
    proj_coords : (N, 2) their projector coordinates (px).
    calibration : the :class:`ProjectorCalibration` of those points.
    image_size : projector (width, height).
    **calibrate_options : the options ``calibrate_projector`` was run with (``fix_skew``, ``max_points``, …).

    Returns
    -------
    names : the rig's names, then ``"<projector>.<parameter>"`` and ``"<projector>.pose.<component>"``;
    matrix : the joint covariance.

    Raises
    ------
    SightlineError : a covariance that is not a finite square matrix for its names, or ``points_of`` giving
        another number of points.
    """
    from sightline.calibrate.rig import rig_covariance_matrix, rig_with_parameter_moved

    cams = list(cameras)
    names, S = rig_covariance_matrix(covariance)
    cnames = [c.name for c in cams]
    if any(n.split(".", 1)[0] not in cnames for n in names):
        raise SightlineError("the rig covariance names devices that are not the rig's cameras")
    q = np.asarray(proj_coords, float)
    pname = calibration.projector.name
    eng = calibration.engine
    enames = tuple(eng.covariance_names)
    onames = tuple(f"{pname}.{n.split('.', 1)[1]}" if n.startswith("projector.") else f"{pname}.{n}"
                   for n in enames)

    def solve(cs):
        X = np.asarray(points_of(cs), float)
        if X.shape != (len(q), 3):
            raise SightlineError(f"points_of gave {X.shape} points for {len(q)} projector coordinates")
        pc = calibrate_projector(X, q, image_size, **calibrate_options)
        vals = dict(zip(pc.model.param_names, pc.model.params))
        vals.update({f"pose.{c}": v for c, v in zip(POSE, pc.projector.cam_from_world.vector)})
        return np.array([vals[n.split(".", 1)[1] if n.startswith("projector.") else n] for n in enames])

    def moved(j, h):
        return rig_with_parameter_moved(cams, names[j], h)

    G = np.zeros((len(enames), len(names)))
    for j in range(len(names)):
        h = float(np.sqrt(S[j, j]))
        if h > 0:
            G[:, j] = (solve(moved(j, h)) - solve(moved(j, -h))) / (2 * h)
    cond = np.asarray(eng.covariance, float)
    Sp = G @ S @ G.T + cond
    Sx = G @ S
    out = np.block([[S, Sx.T], [Sx, Sp]])
    return names + onames, 0.5 * (out + out.T)


__all__ = ["dlt", "decompose_projection", "ProjectorCalibration", "calibrate_projector", "projector_covariance"]
