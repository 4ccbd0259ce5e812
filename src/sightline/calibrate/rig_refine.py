"""Additional extrinsic optimisation of a multi-camera rig from fringe correspondences (paper 003 §5).

Given the cameras' intrinsics (fixed) and extrinsics (initial, e.g. from the common world frame of
§3.4) and ``N ≥ 100`` correspondences — the same projector cell seen by ≥ 2 cameras — jointly adjust
all cameras' extrinsics and the N points to minimise the point-to-ray distances (the paper's Eq. 14).

Through the engine (:mod:`sightline.calibrate.engine`):

* per-item block ``points`` (N, 3): each 3D point, eliminated by the Schur complement;
* global block ``extrinsics`` (6 K): ``cam{k}_rx, …, cam{k}_tz``, the rotation vector of
  ``R_cam_world`` and ``t_cam_world`` of every camera;
* residual of point ``n`` in camera ``k``: the vector from the ray to the point in the camera frame,
  ``e = (I − r rᵀ)(R_k X_n + t_k)`` with ``r`` the unit ray through the observed sub-pixel location
  (3 rows; ``|e|`` is the point-to-ray distance in mm; ``row_dim = 3``).

Gauge. A point-to-ray objective is invariant under a similarity of the whole configuration, and a
*shrink* lowers every distance, so both the frame and the scale must be fixed: the gauge camera's six
extrinsics are frozen (the world frame stays where the calibration put it) and one translation
component of the camera farthest from it — the one along the baseline, in that camera's frame — is
frozen too (the scale of the calibration is kept). Seven parameters, exactly the similarity gauge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.errors import DegenerateGeometryError, SightlineError
from sightline.geometry import Pose, rotate_with_jacobian, rotvec_from_matrix
from sightline.geometry.pose import POSE_COLUMNS
from sightline.geometry.rays import closest_points_to_rays
from sightline.models import PosedCamera
from sightline.models.raytable import camera_rays

MIN_CORRESPONDENCES = 100


@dataclass(frozen=True)
class RigRefinement:
    """The outcome of :func:`refine_rig`.

    Parameters
    ----------
    cameras, points, before_mm, after_mm, result, gauge, changes : see the fields.
    engine : EngineResult
        The joint solve: std of every extrinsic, covariance, rms (mm) and convergence.
    """

    cameras: list            #: refined :class:`~sightline.models.PosedCamera` per camera (models, names unchanged)
    points: np.ndarray       #: (N, 3) refined points of the correspondences used (mm)
    before_mm: dict          #: point-to-ray residual of the initial rig: mean, std, median (mm), n
    after_mm: dict           #: … of the refined rig
    engine: EngineResult     #: the engine's result (std of every extrinsic, covariance, rms)
    gauge: str               #: what was held fixed
    changes: list            #: per camera: rotation change (deg), center shift (mm)

    def to_dict(self) -> dict:
        """JSON-ready summary (residuals in µm, gauge, per-camera changes, engine rms and convergence).

        Returns
        -------
        dict
        """
        return {"before_um": {k: (v * 1000 if k != "n" else v) for k, v in self.before_mm.items()},
                "after_um": {k: (v * 1000 if k != "n" else v) for k, v in self.after_mm.items()},
                "gauge": self.gauge, "changes": self.changes, "engine_rms_um": 1000 * self.engine.rms,
                "iterations": self.engine.iterations, "converged": self.engine.converged,
                "n_points": int(len(self.points))}


def _stats(dist) -> dict:
    per_point = np.nanmean(dist, axis=1)
    per_point = per_point[np.isfinite(per_point)]
    return {"mean": float(per_point.mean()), "std": float(per_point.std()), "median": float(np.median(per_point)),
            "n": int(len(per_point))}


def bundle_residuals(cameras, rays_cam) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate camera-frame rays with the given extrinsics.

    Parameters
    ----------
    cameras : K :class:`~sightline.models.PosedCamera`.
    rays_cam : (M, K, 3) rays in each camera's frame (NaN: unseen).

    Returns
    -------
    points : (M, 3) closest points of the world rays (NaN where undetermined).
    distances : (M, K) point-to-ray distances (mm).
    """
    K = len(cameras)
    D = np.empty_like(rays_cam)
    C = np.empty((K, 3))
    for k, cam in enumerate(cameras):
        R = cam.cam_from_world.R
        D[:, k] = rays_cam[:, k] @ R
        C[k] = cam.center
    X, dist, _ = closest_points_to_rays(C, D)
    return X, dist


def refine_rig(cameras, pixels, *, max_points: int = 5000, seed=0, gauge_camera: int = 0, fix_scale: bool = True,
               loss: str = "linear", loss_scale: float = 0.01, max_residual: float | None = None,
               min_points: int = MIN_CORRESPONDENCES) -> RigRefinement:
    """Jointly refine all cameras' extrinsics and the points (paper §5).

    Parameters
    ----------
    cameras : K :class:`~sightline.models.PosedCamera` (intrinsics are kept).
    pixels : (M, K, 2) sub-pixel locations of M correspondences (NaN: unseen), e.g.
        ``Correspondences.pixels`` of one or several scans.
    max_points : use at most this many correspondences (a seeded random subset, spread over all).
    seed : seed of that subset.
    gauge_camera : the camera whose extrinsics are held fixed (the world frame).
    fix_scale : also fix the baseline component of the farthest camera (see the module docstring);
        without it the objective can shrink the rig.
    loss, loss_scale : robust loss of the engine (scale in mm), ``"linear"`` by default.
    max_residual : drop correspondences whose initial mean ray distance exceeds this (mm).
    min_points : refuse fewer correspondences than this (the paper recommends ≥ 100).

    Returns
    -------
    :class:`RigRefinement`; ``before_mm`` / ``after_mm`` are measured on *all* M correspondences.
    """
    cams = list(cameras)
    for c in cams:
        if not isinstance(c, PosedCamera):
            raise SightlineError(f"refine-rig needs PosedCamera objects, got {type(c).__name__}")
    K = len(cams)
    if K < 2:
        raise DegenerateGeometryError(f"refine-rig needs at least 2 cameras, got {K}")
    if not 0 <= gauge_camera < K:
        raise SightlineError(f"gauge camera {gauge_camera} out of range 0..{K - 1}")
    pixels = np.asarray(pixels, float)
    rays = np.stack([camera_rays(c.model, pixels[:, k]) for k, c in enumerate(cams)], axis=1)
    X0, dist0 = bundle_residuals(cams, rays)
    usable = np.isfinite(X0).all(1) & (np.isfinite(dist0).sum(1) >= 2)
    if max_residual is not None:
        cnt = np.isfinite(dist0).sum(1)
        usable &= np.nansum(dist0, axis=1) / np.maximum(cnt, 1) <= max_residual
    idx = np.flatnonzero(usable)
    if len(idx) < min_points:
        raise DegenerateGeometryError(f"refine-rig needs at least {min_points} correspondences seen by ≥ 2 cameras "
                                      f"(paper §5), got {len(idx)}")
    rng = np.random.default_rng(seed)
    if len(idx) > max_points:
        idx = np.sort(rng.choice(idx, max_points, replace=False))
    r = rays[idx]
    X = X0[idx]
    obs_n, obs_k = np.nonzero(np.isfinite(r[..., 0]))          # point-major order (rows grouped by item)
    rv = r[obs_n, obs_k]                                        # (n_obs, 3)
    Pm = np.eye(3) - rv[:, :, None] * rv[:, None, :]            # projector off the ray
    ext0 = np.concatenate([c.cam_from_world.vector for c in cams])
    cols = tuple(f"cam{k}_{c}" for k in range(K) for c in POSE_COLUMNS)
    n_obs = len(obs_n)

    def residuals(vals):
        ext = vals["extrinsics"].reshape(K, 6)
        P = vals["points"]
        q, dq_dr, R = rotate_with_jacobian(ext[obs_k, :3], P[obs_n])
        q = q + ext[obs_k, 3:]
        e = np.einsum("nij,nj->ni", Pm, q)
        Jx = Pm @ R                                             # (n_obs, 3, 3)
        Jg = np.zeros((n_obs, 3, 6 * K))
        Jr = Pm @ dq_dr
        for k in range(K):
            sel = obs_k == k
            Jg[sel, :, 6 * k:6 * k + 3] = Jr[sel]
            Jg[sel, :, 6 * k + 3:6 * k + 6] = Pm[sel]
        return e.reshape(-1), {"extrinsics": Jg.reshape(-1, 6 * K), "points": Jx.reshape(-1, 3)}

    problem = Problem([Block("extrinsics", ext0, cols), Block("points", X, ("x", "y", "z"), per_item=True)],
                      residuals, row_items={"points": np.repeat(obs_n, 3)}, row_dim=3,
                      groups=obs_k)
    fix = [f"extrinsics.cam{gauge_camera}_{c}" for c in POSE_COLUMNS]
    gauge = f"cam{gauge_camera} extrinsics fixed"
    if fix_scale:
        C = [c.center for c in cams]
        far = int(np.argmax([np.linalg.norm(C[k] - C[gauge_camera]) if k != gauge_camera else -1 for k in range(K)]))
        base = cams[far].cam_from_world.R @ (C[far] - C[gauge_camera])
        axis = "xyz"[int(np.argmax(np.abs(base)))]
        fix.append(f"extrinsics.cam{far}_t{axis}")
        gauge += f"; scale: cam{far}_t{axis} fixed (baseline component)"
    res = problem.solve(fix=fix, loss=loss, loss_scale=loss_scale)
    ext = res.values["extrinsics"].reshape(K, 6)
    new = [cams[k].with_pose(Pose.from_rvec(ext[k, :3], ext[k, 3:])) for k in range(K)]
    _, dist1 = bundle_residuals(new, rays)
    keep = usable
    changes = []
    for k in range(K):
        R0 = cams[k].cam_from_world.R
        R1 = new[k].cam_from_world.R
        dR = np.degrees(np.linalg.norm(rotvec_from_matrix(R1 @ R0.T)))
        dC = np.linalg.norm(-R1.T @ new[k].cam_from_world.t + R0.T @ cams[k].cam_from_world.t)
        changes.append({"camera": k, "rotation_deg": float(dR), "center_mm": float(dC)})
    return RigRefinement(cameras=new, points=res.values["points"], before_mm=_stats(dist0[keep]),
                         after_mm=_stats(dist1[keep]), engine=res, gauge=gauge, changes=changes)


__all__ = ["RigRefinement", "refine_rig", "bundle_residuals", "MIN_CORRESPONDENCES"]
