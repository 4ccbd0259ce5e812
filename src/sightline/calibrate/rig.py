"""A common world frame for a multi-camera unit (paper 003, §3.4).

One image of the target taken by every camera at once; per camera, the engine solves for the
extrinsics only (the intrinsics stay as calibrated): ``R_cam_world``, ``t_cam_world`` with the target
frame as the world frame. The camera-to-world transform is ``R_world_cam = R_cam_worldᵀ`` and the
camera center ``C = −R_cam_worldᵀ t_cam_world`` (mm, world frame).

Start values: the pose from the homography of the undistorted, untilted normalized coordinates
(``unproject`` of the pixels, so tilt and distortion are already removed), refined by the engine.

Calibration covariance (:func:`world_pose_covariance`): the pose is fitted with the camera file's
intrinsics ``θ`` held, so to first order ``δpose = G δθ + e`` with ``G = −(J_pᵀJ_p)⁻¹J_pᵀJ_θ`` and
``Cov e = σ̂² (J_pᵀJ_p)⁻¹``; with the camera file's ``Σ_θ`` the joint covariance of one camera's
``(θ, pose)`` is ``[[Σ_θ, Σ_θ Gᵀ], [G Σ_θ, G Σ_θ Gᵀ + Cov e]]``. Cameras are independent of each
other (separate intrinsic calibrations, independent pixel noise on the world view); the dot grid's
own printing error, common to all cameras, is not modelled. :func:`refined_rig_covariance` carries it
through ``refine_rig`` (docs/uncertainty.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.calibrate.engine import Block, Problem
from sightline.calibrate.zhang import homography, pose_from_homography
from sightline.errors import DegenerateGeometryError, SightlineError
from sightline.geometry.pose import Pose
from sightline.geometry.rotations import matrix_from_rotvec, rotvec_from_matrix
from sightline.models import CameraModel, PosedCamera


@dataclass(frozen=True)
class RigCalibration:
    """Every camera of the unit in the common world frame (the target frame of the world view).

    Parameters
    ----------
    cameras : tuple of :class:`sightline.models.PosedCamera`, one per camera (``cam_from_world``, named).
    target : the target whose frame is the world frame.
    pose_std : per camera, the (6,) std of ``(rvec, t)`` of ``cam_from_world``.
    center_std : per camera, the (3,) std of the camera center (mm).
    rms : per camera, the reprojection rms on the world view (px).
    n_points : per camera, the target points used.
    covariance : ``(names, matrix)``, the joint covariance of every camera's free intrinsics
        (``"<camera>.<parameter>"``) and pose (``"<camera>.pose.<rx|ry|rz|tx|ty|tz>"``, ``cam_from_world``
        as :attr:`sightline.geometry.Pose.rvec` and ``t``), or None (no intrinsics covariance given).
    """

    cameras: tuple
    target: object
    pose_std: tuple = ()
    center_std: tuple = ()
    rms: tuple = ()
    n_points: tuple = ()
    covariance: tuple | None = None

    def index(self, name: str) -> int:
        """Position of the camera called ``name``.

        Parameters
        ----------
        name : str
            The ``name`` of one of :attr:`cameras`.

        Returns
        -------
        int
            ``i`` with ``cameras[i].name == name`` (also the position in the per-camera tuples).

        Raises
        ------
        SightlineError
            No camera has that name (the message lists the rig's names).
        """
        for i, c in enumerate(self.cameras):
            if c.name == name:
                return i
        raise SightlineError(f"no camera {name!r} in the rig; it has {', '.join(c.name for c in self.cameras)}")

    def camera(self, name: str) -> PosedCamera:
        """The posed camera called ``name``.

        Parameters
        ----------
        name : str
            Which camera (see :meth:`index`).

        Returns
        -------
        :class:`sightline.models.PosedCamera`
            Its calibrated model and ``cam_from_world`` in the target's frame.
        """
        return self.cameras[self.index(name)]

    def summary(self) -> dict:
        """A JSON-ready summary: per camera the model name, rms, points, center (and its std) and pose; whether
        the result holds the joint calibration covariance (``calibration_covariance``).

        Returns
        -------
        dict
        """
        return {"world": "target frame of the simultaneous view", "target": self.target.spec(),
                "calibration_covariance": self.covariance is not None,
                "cameras": [{"name": c.name, "model": c.model.name, "rms_px": rms, "points": n,
                             "center_mm": list(map(float, c.center)), "center_std_mm": list(map(float, cs)),
                             "rvec": list(map(float, c.cam_from_world.rvec)),
                             "tvec_mm": list(map(float, c.cam_from_world.t))}
                            for c, rms, n, cs in zip(self.cameras, self.rms, self.n_points, self.center_std)]}

    def to_dict(self) -> dict:
        """The JSON form (the common result protocol's name for :meth:`summary`).

        Returns
        -------
        dict
        """
        return self.summary()


def world_pose(model: CameraModel, target_points, pixels):
    """Extrinsics of one calibrated camera from one view of the target.

    Parameters
    ----------
    model : the calibrated camera model (held fixed).
    target_points : (N, 3) target points (mm, target frame = world).
    pixels : (N, 2) their detected pixels.

    Returns
    -------
    rvec : (3,) rotation vector of ``R_cam_world``.
    tvec : (3,) ``t_cam_world`` (mm).
    pose_std : (6,) std of ``(rvec, tvec)``.
    center_std : (3,) std of the camera center (mm).
    rms : reprojection rms (px).

    Raises
    ------
    DegenerateGeometryError : fewer than 4 points, or points the model cannot unproject.
    """
    P = np.asarray(target_points, float)
    px = np.asarray(pixels, float)
    if len(P) < 4:
        raise DegenerateGeometryError(f"a world pose needs at least 4 target points, got {len(P)}")
    xn = model.undistort_points(px)
    if not np.all(np.isfinite(xn)):
        raise DegenerateGeometryError("some world-view pixels cannot be unprojected by the camera model")
    R, t = pose_from_homography(np.eye(3), homography(P[:, :2], xn))

    def residuals(vals):
        p = vals["pose"]
        uv, J = model.project(P, p[:3], p[3:], jacobians=True)
        return (uv - px).reshape(-1), {"pose": J.pose.reshape(-1, 6)}

    problem = Problem([Block("pose", np.r_[rotvec_from_matrix(R), t], ("rx", "ry", "rz", "tx", "ty", "tz"))],
                      residuals, row_dim=2)
    res = problem.solve()
    pose = res.values["pose"]
    # the center's covariance by first-order propagation of the pose covariance: C = -R(r)^T t
    def center(p):
        return -matrix_from_rotvec(p[:3]).T @ p[3:]
    G = np.empty((3, 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = 1e-7 * max(1.0, abs(pose[i]))
        G[:, i] = (center(pose + e) - center(pose - e)) / (2 * e[i])
    cov = res.covariance
    cstd = np.sqrt(np.maximum(np.diag(G @ cov @ G.T), 0.0))
    return pose[:3].copy(), pose[3:].copy(), res.std["pose"].copy(), cstd, float(res.rms)


def _intrinsics_covariance(model: CameraModel, cov):
    """``(names, matrix)`` of a camera file's ``covariance`` (dict or pair), checked against ``model``."""
    names, mat = (cov["names"], cov["matrix"]) if isinstance(cov, dict) else cov
    names = tuple(str(n) for n in names)
    mat = np.asarray(mat, float).reshape(len(names), len(names)) if len(names) else np.zeros((0, 0))
    bad = [n for n in names if n not in model.param_names]
    if bad:
        raise SightlineError(f"intrinsics covariance names {', '.join(bad)} are not parameters of the "
                             f"{model.name} model ({', '.join(model.param_names)})")
    if not np.all(np.isfinite(mat)):
        raise SightlineError("the intrinsics covariance has non-finite entries (an unobservable parameter)")
    return names, mat


def world_pose_covariance(model: CameraModel, target_points, pixels, cam_from_world: Pose, intrinsics_covariance):
    """Joint first-order covariance of a camera's intrinsics and of its world pose solved with them held.

    The pose minimises the reprojection error with the intrinsics ``θ`` fixed at their calibrated
    values, so to first order ``δpose = G δθ + e``, ``G = −(J_pᵀJ_p)⁻¹J_pᵀJ_θ`` (``J_p``, ``J_θ`` the
    Jacobians of the world view's pixels w.r.t. the pose ``(rvec, t)`` and the free intrinsics), ``e``
    the pixel noise's share, ``Cov e = σ̂² (J_pᵀJ_p)⁻¹`` (σ̂ from the view's residuals; the world view's
    noise is independent of the calibration views the intrinsics came from).

    Parameters
    ----------
    model : the camera model (the calibrated intrinsics).
    target_points : (N, 3) target points (world frame).
    pixels : (N, 2) their detected pixels.
    cam_from_world : the solved pose (linearisation point; ``rvec`` as :attr:`Pose.rvec`).
    intrinsics_covariance : ``(names, matrix)`` or ``{"names", "matrix"}`` of the free intrinsics (a
        camera file's ``covariance``).

    Returns
    -------
    names : tuple of str, the intrinsics' names then ``pose.rx … pose.tz``.
    covariance : (q + 6, q + 6) joint covariance ``[[Σ_θ, Σ_θ Gᵀ], [G Σ_θ, G Σ_θ Gᵀ + Cov e]]``.
    G : (6, q) the pose's gain on the intrinsics.
    conditional : (6, 6) ``Cov e``, the pose's covariance with the intrinsics exact.

    Raises
    ------
    SightlineError : covariance names that are not the model's parameters, or non-finite entries.
    DegenerateGeometryError : too few points, or a view that does not determine the pose.
    """
    names, S = _intrinsics_covariance(model, intrinsics_covariance)
    P = np.asarray(target_points, float).reshape(-1, 3)
    px = np.asarray(pixels, float).reshape(-1, 2)
    if len(P) < 4 or len(px) != len(P):
        raise DegenerateGeometryError(f"a world pose covariance needs at least 4 target points with pixels, got "
                                      f"{len(P)} points and {len(px)} pixels")
    uv, J = model.project(P, cam_from_world.rvec, cam_from_world.t, jacobians=True)
    r = (uv - px).reshape(-1)
    Jp = J.pose.reshape(-1, 6)
    cols = [model.param_names.index(n) for n in names]
    Jth = J.intrinsics[:, :, cols].reshape(len(r), len(cols))
    N = Jp.T @ Jp
    if not np.all(np.isfinite(N)) or np.linalg.cond(N) > 1e14:
        raise DegenerateGeometryError("the world view does not determine the camera pose")
    Ni = np.linalg.inv(N)
    dof = len(r) - 6
    s2 = float(r @ r) / dof if dof > 0 else float("nan")
    cond = s2 * 0.5 * (Ni + Ni.T)
    G = -Ni @ (Jp.T @ Jth)
    SG = S @ G.T
    C = np.block([[S, SG], [SG.T, G @ SG + cond]])
    return names + tuple(f"pose.{c}" for c in ("rx", "ry", "rz", "tx", "ty", "tz")), 0.5 * (C + C.T), G, cond


def calibrate_rig(cameras, views, target, names=None, covariances=None) -> RigCalibration:
    """Put calibrated cameras into one world frame from one simultaneous view of the target.

    Parameters
    ----------
    cameras : sequence of CameraModel (intrinsics, held fixed).
    views : sequence of :class:`sightline.observations.View`, one per camera (same target, same pose),
        with the same id labelling in every camera.
    target : the planar target (its frame becomes the world frame).
    names : camera names (default ``cam1, cam2, …``).
    covariances : optional, per camera the covariance of its free intrinsics (a camera file's
        ``covariance``: ``{"names", "matrix"}`` or ``(names, matrix)``); with it the result holds the joint
        covariance of every camera's intrinsics and pose (:func:`world_pose_covariance`; cameras
        independent). An entry None (no covariance for that camera) leaves the result's covariance None.

    Returns
    -------
    :class:`RigCalibration`

    Raises
    ------
    SightlineError : no cameras, different numbers of cameras and views (or names, or covariances), repeated
        names, a covariance that does not fit its camera's model or is not finite.
    DegenerateGeometryError : a view with too few points.
    """
    cameras, views = list(cameras), list(views)
    if len(cameras) != len(views):
        raise SightlineError(f"{len(cameras)} cameras but {len(views)} world views; give one view per camera")
    if not cameras:
        raise SightlineError("a rig needs at least one camera")
    names = [f"cam{i + 1}" for i in range(len(cameras))] if names is None else [str(n) for n in names]
    if len(names) != len(cameras):
        raise SightlineError(f"{len(names)} names for {len(cameras)} cameras; give one name per camera")
    if len(set(names)) != len(names):
        raise SightlineError(f"camera names repeat ({', '.join(names)}); each camera needs its own name")
    covs = [None] * len(cameras) if covariances is None else list(covariances)
    if len(covs) != len(cameras):
        raise SightlineError(f"{len(covs)} covariances for {len(cameras)} cameras; give one per camera (or none)")
    out, pstd, cstd, rmss, npts = [], [], [], [], []
    cnames, blocks = [], []
    for name, model, view, cov in zip(names, cameras, views, covs):
        r, t, ps, cs, rms = world_pose(model, target.points(view.ids), view.pixels)
        out.append(PosedCamera(model, Pose.from_rvec(r, t), name))
        pstd.append(ps)
        cstd.append(cs)
        rmss.append(rms)
        npts.append(len(view))
        if cov is not None:
            n, C, _, _ = world_pose_covariance(model, target.points(view.ids), view.pixels, out[-1].cam_from_world,
                                               cov)
            cnames += [f"{name}.{x}" for x in n]
            blocks.append(C)
    joint = None
    if covariances is not None and all(c is not None for c in covs):
        M = np.zeros((len(cnames), len(cnames)))
        k = 0
        for C in blocks:                        # cameras independent: block diagonal
            M[k:k + len(C), k:k + len(C)] = C
            k += len(C)
        joint = (tuple(cnames), M)
    return RigCalibration(tuple(out), target, tuple(pstd), tuple(cstd), tuple(rmss), tuple(npts), joint)


def rig_covariance_matrix(covariance):
    """``(names, matrix)`` of a rig covariance pair, checked: a finite square matrix over its names.

    Parameters
    ----------
    covariance : (names, matrix)
        Names ``"<camera>.<parameter>"`` / ``"<camera>.pose.<component>"`` and their covariance.

    Returns
    -------
    names : tuple of str; matrix : (n, n) ndarray.

    Raises
    ------
    SightlineError : the matrix is not finite or not n x n for its n names.
    """
    names = tuple(str(n) for n in covariance[0])
    S = np.asarray(covariance[1], float)
    if S.shape != (len(names), len(names)) or not np.all(np.isfinite(S)):
        raise SightlineError(f"the rig covariance must be a finite {len(names)}x{len(names)} matrix")
    return names, S


def rig_with_parameter_moved(cameras, name: str, h: float) -> list:
    """The rig's cameras with one named parameter moved by ``h`` (for central differences through a solve).

    Parameters
    ----------
    cameras : sequence of PosedCamera
        The rig (its cameras' names are the names' prefixes).
    name : str
        ``"<camera>.<parameter>"`` (an intrinsic) or ``"<camera>.pose.<component>"`` (``rx ry rz tx ty tz``
        of the pose vector of ``cam_from_world``).
    h : float
        The step.

    Returns
    -------
    list of PosedCamera
        The other cameras unchanged.
    """
    cam, rest = name.split(".", 1)
    cs = list(cameras)
    k = [c.name for c in cs].index(cam)
    if rest.startswith("pose."):
        v = cs[k].cam_from_world.vector.copy()
        v[("rx", "ry", "rz", "tx", "ty", "tz").index(rest[5:])] += h
        cs[k] = cs[k].with_pose(Pose.from_vector(v))
    else:
        cs[k] = cs[k].with_model(cs[k].model.replace(**{rest: cs[k].model.get(rest) + h}))
    return cs


def refined_rig_covariance(cameras, covariance, pixels, refinement=None, **refine_options):
    """Joint covariance of the intrinsics and the extrinsics :func:`sightline.calibrate.rig_refine.refine_rig`
    re-solves, from the covariance of the rig it started from.

    ``refine_rig`` holds the intrinsics and a similarity gauge (the gauge camera's six extrinsics and one
    baseline component of the farthest camera) at the input rig's values, so to first order its extrinsics
    move as ``δE = G δφ + e`` with ``φ`` every camera's intrinsics and the seven gauge values (the other
    input extrinsics are only start values); ``G`` by central differences of the whole re-solve (step: each
    parameter's std), ``Cov e`` the solve's own covariance of the free extrinsics (σ̂-scaled, the
    correspondences' noise, independent of the calibration). Then ``Cov(θ, E) = [[Σ_θθ, Σ_θφ Gᵀ],
    [G Σ_φθ, G Σ_φφ Gᵀ + Cov e]]``.

    Parameters
    ----------
    cameras : the input rig's K :class:`~sightline.models.PosedCamera` (named as in ``covariance``).
    covariance : ``(names, matrix)`` of the input rig (:attr:`RigCalibration.covariance`, a rig file's
        ``covariance``).
    pixels : (M, K, 2) the correspondences ``refine_rig`` is given.
    refinement : the :class:`~sightline.calibrate.rig_refine.RigRefinement` of these inputs (default:
        computed here).
    **refine_options : the options ``refine_rig`` was run with (``max_points``, ``seed``, ``gauge_camera``,
        ``fix_scale``, ``loss``, ``loss_scale``, ``max_residual``, ``min_points``).

    Returns
    -------
    names : tuple of str (the input's intrinsics, then ``"<camera>.pose.<component>"`` of every camera);
    matrix : the joint covariance, for the refined cameras (``refinement.cameras``).

    Raises
    ------
    SightlineError : a covariance whose names do not cover the gauge's values or are not the cameras'.
    """
    from sightline.calibrate.rig_refine import refine_rig

    cams = list(cameras)
    names, S = rig_covariance_matrix(covariance)
    if refinement is None:
        refinement = refine_rig(cams, pixels, **refine_options)
    K = len(cams)
    cnames = [c.name for c in cams]
    g = int(refine_options.get("gauge_camera", 0))
    fixed = [f"{cnames[g]}.pose.{c}" for c in ("rx", "ry", "rz", "tx", "ty", "tz")]
    if refine_options.get("fix_scale", True):               # as refine_rig picks it
        C = [c.center for c in cams]
        far = int(np.argmax([np.linalg.norm(C[k] - C[g]) if k != g else -1 for k in range(K)]))
        base = cams[far].cam_from_world.R @ (C[far] - C[g])
        fixed.append(f"{cnames[far]}.pose.t{'xyz'[int(np.argmax(np.abs(base)))]}")
    intr = [i for i, n in enumerate(names) if ".pose." not in n]
    missing = [n for n in fixed if n not in names]
    if missing or any(n.split(".", 1)[0] not in cnames for n in names):
        raise SightlineError(f"the rig covariance must name the rig's cameras and hold the gauge's values "
                             f"({', '.join(missing) or 'unknown camera names'})")
    phi = intr + [names.index(n) for n in fixed]

    def solve(j, h):
        cs = rig_with_parameter_moved(cams, names[j], h)
        return np.concatenate([c.cam_from_world.vector for c in refine_rig(cs, pixels, **refine_options).cameras])

    G = np.zeros((6 * K, len(phi)))
    for col, j in enumerate(phi):
        h = float(np.sqrt(S[j, j]))
        if h > 0:
            G[:, col] = (solve(j, h) - solve(j, -h)) / (2 * h)
    res = refinement.engine
    cond = np.zeros((6 * K, 6 * K))
    pos = {f"extrinsics.cam{k}_{c}": 6 * k + i for k in range(K)
           for i, c in enumerate(("rx", "ry", "rz", "tx", "ty", "tz"))}
    ix = [pos[n] for n in res.covariance_names if n in pos]
    sel = [i for i, n in enumerate(res.covariance_names) if n in pos]
    cond[np.ix_(ix, ix)] = np.asarray(res.covariance, float)[np.ix_(sel, sel)]
    Spp, Spi = S[np.ix_(phi, phi)], S[np.ix_(phi, intr)]
    See = G @ Spp @ G.T + cond
    Sei = G @ Spi
    out = np.block([[S[np.ix_(intr, intr)], Sei.T], [Sei, See]])
    onames = tuple(names[i] for i in intr) + tuple(f"{n}.pose.{c}" for n in cnames
                                                   for c in ("rx", "ry", "rz", "tx", "ty", "tz"))
    return onames, 0.5 * (out + out.T)
