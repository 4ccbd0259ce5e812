"""The Heikkilä–Silvén route (Tomasi & Zhang, Section 4) and the rotation-validation computation.

Model: pinhole → radial ``k1 r² + k2 r⁴`` (and, in the full model, tangential ``p1, p2``) →
pixel scaling and principal point: the registry's ``radial2`` and ``radtan4`` models. The paper's
``su`` (Eq. 12 scales the *horizontal* coordinate, ``u = D su ũ + uc``, ``v = D ṽ + vc``) is
``fx / fy`` in our pinhole; its focal distance in mm is ``fy × pixel pitch``.

Initial estimate: the direct linear transform for non-coplanar points (:func:`dlt`, Hartley-
normalised, decomposed by RQ into K, R, t), Zhang's closed form for a planar target (reusing
:func:`sightline.calibrate.calibrate_camera`). Refinement: the engine, first the pinhole part with
the distortion at zero, then everything (the same two steps as ``calibrate_camera``).

Validation (Section 3): for views taken while a rotation stage turns the camera, the centers
``C_k = −R_kᵀ t_k`` (target frame) must coincide when the center of projection is on the axis,
and the rotations from camera 1 to camera k, ``R_1 R_kᵀ``, must have the commanded pan as their
middle XYZ Euler angle (:func:`euler_from_matrix(..., "tomasi-zhang")`, the paper's
``[−atan2(R23, R33), asin(R13), −atan2(R12, R11)]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline._docs import fill
from sightline.calibrate.camera import (CameraCalibration, _camera_problem, calibrate_camera)
from sightline.errors import DegenerateGeometryError, ModelError, SightlineError, TooFewViewsError
from sightline.calibrate.result import EngineCovariance, poses_from_vectors
from sightline.geometry import Pose, camera_center, euler_from_matrix, rotvec_from_matrix
from sightline.models import CameraModel, get_spec

HEIKKILA_MODELS = ("radial2", "radtan4")


def _normalizer(x):
    c = x.mean(0)
    s = np.sqrt(x.shape[1]) / max(np.sqrt(((x - c) ** 2).sum(1)).mean(), 1e-300)
    T = np.eye(x.shape[1] + 1)
    T[:-1, :-1] *= s
    T[:-1, -1] = -s * c
    return T


def dlt(points, pixels) -> np.ndarray:
    """Projection matrix ``P`` (3, 4) with ``ũ ≃ P X̃`` from ≥ 6 non-coplanar points (normalised DLT).

    Parameters
    ----------
    points : (n, 3) world points. pixels : (n, 2) their images, px.
    pixels : (n, 2) array_like
        Image of each of ``points``, px, in the same order.

    Raises
    ------
    DegenerateGeometryError : fewer than 6 points, or (nearly) coplanar ones (use Zhang's method).

    Returns
    -------
    ndarray
        (3, 4) projection matrix.
    """
    X = np.asarray(points, float)
    u = np.asarray(pixels, float)
    if X.ndim != 2 or X.shape[1] != 3 or u.shape != (len(X), 2):
        raise SightlineError(f"DLT needs points (n, 3) and pixels (n, 2), got {X.shape} and {u.shape}")
    if len(X) < 6:
        raise DegenerateGeometryError(f"the DLT needs at least 6 points, got {len(X)}")
    sv = np.linalg.svd(X - X.mean(0), compute_uv=False)
    if sv[2] < 1e-6 * sv[0]:
        raise DegenerateGeometryError("the DLT needs non-coplanar points; these are (nearly) coplanar — use "
                                      "Zhang's planar initialisation (several views of the plane)")
    Tx, Tu = _normalizer(X), _normalizer(u)
    Xn = (np.c_[X, np.ones(len(X))] @ Tx.T)
    un = (np.c_[u, np.ones(len(u))] @ Tu.T)
    A = np.zeros((2 * len(X), 12))
    A[0::2, 0:4] = Xn
    A[0::2, 8:12] = -un[:, [0]] * Xn
    A[1::2, 4:8] = Xn
    A[1::2, 8:12] = -un[:, [1]] * Xn
    _, s, vt = np.linalg.svd(A)
    if s[-2] < 1e-10 * s[0]:
        raise DegenerateGeometryError("the DLT system is rank-deficient (degenerate point configuration)")
    Pn = vt[-1].reshape(3, 4)
    return np.linalg.inv(Tu) @ Pn @ Tx


def decompose_projection(P):
    """``(K, R_cam_world, t_cam_world)`` of a projection matrix (RQ decomposition, ``K`` with positive diagonal).

    Parameters
    ----------
    P : (3, 4) projection matrix.

    Returns
    -------
    (ndarray, ndarray, ndarray)
        K (3, 3), R (3, 3), t (3,).
    """
    from scipy.linalg import rq

    P = np.asarray(P, float)
    M = P[:, :3]
    if np.linalg.det(M) < 0:
        P = -P
        M = -M
    K, R = rq(M)
    S = np.diag(np.sign(np.diag(K)))
    K, R = K @ S, S @ R
    t = np.linalg.solve(K, P[:, 3])
    if np.linalg.det(R) < 0:              # cannot happen with det(M) > 0, kept as a guard
        R, t = -R, -t
    return K / K[2, 2], R, t


@fill
@dataclass(frozen=True)
class Calibration3D(EngineCovariance):
    """Result of :func:`calibrate_heikkila_3d` (non-coplanar points, one or more views).

    Parameters
    ----------
    %(calibrated_model_std)s
    poses : tuple of Pose
        ``cam_from_target`` (target = the control points' frame) of each view.
    rms : float
        Reprojection rms, px.
    per_view_rms : ndarray
        (V,) px.
    initial : CameraModel
        The DLT starting model.
    iterations : int
    converged : bool
    engine : EngineResult
        The engine's result of the final solve.
    rejected : tuple
        Always empty (every view is used).
    """

    model: CameraModel
    std: dict
    poses: tuple
    rms: float
    per_view_rms: np.ndarray
    initial: CameraModel
    iterations: int
    converged: bool
    engine: object = field(repr=False, default=None)
    rejected: tuple = ()

    def to_dict(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            Model, parameters with std, rms, per-view rms and poses.
        """
        return {"model": self.model.name, "image_size": list(self.model.image_size),
                "parameters": self.model.as_dict(), "std": {k: float(v) for k, v in self.std.items()},
                "rms_px": self.rms, "views": [{"rms_px": float(r), **p.to_dict()}
                                              for r, p in zip(self.per_view_rms, self.poses)],
                "converged": self.converged, "iterations": self.iterations}


def calibrate_heikkila_3d(views, image_size, model: str = "radtan4", fix=()) -> Calibration3D:
    """Heikkilä–Silvén calibration from non-coplanar control points: DLT start, then the engine.

    Parameters
    ----------
    views : list of (points (n, 3) mm, pixels (n, 2) px), one per image (one is enough).
    image_size : (W, H).
    model : ``radial2`` or ``radtan4`` (or any registered model).
    fix : parameter names held fixed (``skew`` is by default).

    Returns
    -------
    Calibration3D
        The model, its std and the per-view poses.
    """
    spec = get_spec(model)
    bad = [p for p in fix if p not in spec.param_names]
    if bad:
        raise ModelError(f"model {model!r} has no parameter(s) {', '.join(bad)}")
    if len(views) == 0:
        raise TooFewViewsError("no views given")
    Ks, rv, tv = [], [], []
    for pts, px in views:
        K, R, t = decompose_projection(dlt(pts, px))
        Ks.append(K)
        rv.append(rotvec_from_matrix(R))
        tv.append(t)
    K = np.mean(Ks, axis=0)
    cam0 = CameraModel.create(model, image_size, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
    pts = np.concatenate([np.asarray(p, float) for p, _ in views])
    px = np.concatenate([np.asarray(u, float) for _, u in views])
    vidx = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(views)])
    problem = _camera_problem(cam0, pts, px, vidx, np.array(rv), np.array(tv))
    fixed = set(fix) | set(spec.default_fixed)
    distortion = spec.distortion.names + spec.sensor.names
    s1 = problem.solve(fix=[f"camera.{p}" for p in fixed | set(distortion)], ftol=1e-6)
    res = problem.solve(fix=[f"camera.{p}" for p in fixed], values=s1.values)
    cam = cam0.replace(res.values["camera"])
    pose = res.values["pose"]
    return Calibration3D(model=cam, std=dict(zip(cam.param_names, map(float, res.std["camera"]))),
                         poses=poses_from_vectors(pose), rms=res.rms,
                         per_view_rms=res.group_rms, initial=cam0, iterations=s1.iterations + res.iterations,
                         converged=res.converged, engine=res)


def calibrate_heikkila(obs, model: str = "radial2", fix=(), free=(), initial: CameraModel | None = None,
                       loss: str = "linear") -> CameraCalibration:
    """Heikkilä–Silvén calibration from views of a planar target (Zhang start, engine refinement).

    ``model``: ``radial2`` (k1 k2, the paper's) or ``radtan4`` (+ p1 p2, Heikkilä's full model).
    Everything else is :func:`sightline.calibrate.calibrate_camera`'s.

    Parameters
    ----------
    obs : Observations
    model : str
    fix, free : sequence of str
    initial : CameraModel, optional
    loss : str

    Returns
    -------
    CameraCalibration
    """
    if model not in HEIKKILA_MODELS:
        get_spec(model)          # unknown names raise ModelError; other registered models are allowed
    return calibrate_camera(obs, model, fix=fix, free=free, initial=initial, loss=loss)


def paper_euler(R) -> np.ndarray:
    """The paper's XYZ Euler angles (rad) ``[−atan2(R23, R33), asin(R13), −atan2(R12, R11)]`` of (..., 3, 3).

    Parameters
    ----------
    R : (..., 3, 3) rotation matrices.

    Returns
    -------
    ndarray
        (..., 3) angles, rad.
    """
    R = np.asarray(R, float)
    return np.stack([-np.arctan2(R[..., 1, 2], R[..., 2, 2]), np.arcsin(np.clip(R[..., 0, 2], -1, 1)),
                     -np.arctan2(R[..., 0, 1], R[..., 0, 0])], -1)


@dataclass(frozen=True)
class RotationValidation:
    """The paper's Tables 2–3 for views taken at several stage angles.

    Parameters
    ----------
    centers : (n, 3) ``C_k = −R_kᵀ t_k``, target frame, mm. centroid : (3,).
    centroid : (3,) ndarray
        Mean of the camera centers, target frame, mm.
    displacements : (n, 3) ``C_k − centroid``. center_spread : mm, max ``|C_k − centroid|``.
    center_spread : float
        mm, max ``|C_k − centroid|``: how far the camera center wanders while the stage turns.
    relative : (n, 3, 3) ``R_1 R_kᵀ`` (camera k → camera 1). euler_deg : (n, 3) their XYZ Euler
    angles (tomasi-zhang), deg. pans_deg : (n,) the middle angle. pan_errors_deg : (n,) pans minus
    commanded (NaN without ``commanded_deg``). pan_error : deg, max |pan error|.
    euler_deg : (n, 3) ndarray
        XYZ Euler angles (tomasi-zhang convention) of each ``relative`` rotation, deg.
    pans_deg : (n,) ndarray
        The middle Euler angle of each view: the measured pan.
    pan_errors_deg : (n,) ndarray
        Measured minus commanded pan, deg (NaN without ``commanded_deg``).
    pan_error : float
        deg, the largest ``|pan_errors_deg|``.
    """

    centers: np.ndarray
    centroid: np.ndarray
    displacements: np.ndarray
    center_spread: float
    relative: np.ndarray
    euler_deg: np.ndarray
    pans_deg: np.ndarray
    pan_errors_deg: np.ndarray
    pan_error: float

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
        """
        return {"centers_mm": self.centers.tolist(), "centroid_mm": self.centroid.tolist(),
                "displacements_mm": self.displacements.tolist(), "center_spread_mm": self.center_spread,
                "euler_deg": self.euler_deg.tolist(), "pans_deg": self.pans_deg.tolist(),
                "pan_errors_deg": self.pan_errors_deg.tolist(), "pan_error_deg": self.pan_error}


def rotation_validation(poses, commanded_deg=None, reference: int = 0) -> RotationValidation:
    """Camera centers and relative rotations of views taken by a rotating camera (the paper's Section 3).

    Parameters
    ----------
    poses : sequence of Pose
        ``cam_from_target`` of each view (t in mm).
    commanded_deg : (n,) commanded pans (deg) relative to the reference view, optional.
    reference : index of "camera 1".

    Returns
    -------
    RotationValidation
        Centers, their spread, relative rotations and pan errors.
    """
    poses = list(poses)
    if len(poses) < 2 or not all(isinstance(p, Pose) for p in poses):
        raise SightlineError(f"the validation needs ≥ 2 poses (Pose values), got {len(poses)}")
    R = np.array([p.R for p in poses])
    tvecs = np.array([p.t for p in poses])
    C = camera_center(R, tvecs)
    centroid = C.mean(0)
    disp = C - centroid
    rel = np.einsum("ij,nkj->nik", R[reference], R)          # R_1 R_kᵀ
    eul = np.degrees(euler_from_matrix(rel, "tomasi-zhang"))
    pans = eul[:, 1]
    if commanded_deg is None:
        err = np.full(len(pans), np.nan)
        perr = float("nan")
    else:
        cmd = np.asarray(commanded_deg, float).ravel()
        if cmd.shape != pans.shape:
            raise SightlineError(f"got {len(cmd)} commanded pans for {len(pans)} views")
        err = pans - cmd
        perr = float(np.max(np.abs(err)))
    return RotationValidation(centers=C, centroid=centroid, displacements=disp,
                              center_spread=float(np.max(np.linalg.norm(disp, axis=1))), relative=rel,
                              euler_deg=eul, pans_deg=pans, pan_errors_deg=err, pan_error=perr)
