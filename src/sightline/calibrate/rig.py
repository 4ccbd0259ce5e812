"""A common world frame for a multi-camera unit (paper 003, §3.4).

One image of the target taken by every camera at once; per camera, the engine solves for the
extrinsics only (the intrinsics stay as calibrated): ``R_cam_world``, ``t_cam_world`` with the target
frame as the world frame. The camera-to-world transform is ``R_world_cam = R_cam_worldᵀ`` and the
camera center ``C = −R_cam_worldᵀ t_cam_world`` (mm, world frame).

Start values: the pose from the homography of the undistorted, untilted normalized coordinates
(``unproject`` of the pixels, so tilt and distortion are already removed), refined by the engine.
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
    """

    cameras: tuple
    target: object
    pose_std: tuple = ()
    center_std: tuple = ()
    rms: tuple = ()
    n_points: tuple = ()

    def index(self, name: str) -> int:
        """Position of the camera called ``name``.

        Parameters
        ----------
        name : a camera name.

        Returns
        -------
        int

        Raises
        ------
        SightlineError : no such camera.
        """
        for i, c in enumerate(self.cameras):
            if c.name == name:
                return i
        raise SightlineError(f"no camera {name!r} in the rig; it has {', '.join(c.name for c in self.cameras)}")

    def camera(self, name: str) -> PosedCamera:
        """The posed camera called ``name``.

        Parameters
        ----------
        name : a camera name.

        Returns
        -------
        :class:`sightline.models.PosedCamera`
        """
        return self.cameras[self.index(name)]

    def summary(self) -> dict:
        """A JSON-ready summary: per camera the model name, rms, points, center (and its std) and pose.

        Returns
        -------
        dict
        """
        return {"world": "target frame of the simultaneous view", "target": self.target.spec(),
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


def calibrate_rig(cameras, views, target, names=None) -> RigCalibration:
    """Put calibrated cameras into one world frame from one simultaneous view of the target.

    Parameters
    ----------
    cameras : sequence of CameraModel (intrinsics, held fixed).
    views : sequence of :class:`sightline.observations.View`, one per camera (same target, same pose),
        with the same id labelling in every camera.
    target : the planar target (its frame becomes the world frame).
    names : camera names (default ``cam1, cam2, …``).

    Returns
    -------
    :class:`RigCalibration`

    Raises
    ------
    SightlineError : no cameras, different numbers of cameras and views (or names), repeated names.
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
    out, pstd, cstd, rmss, npts = [], [], [], [], []
    for name, model, view in zip(names, cameras, views):
        r, t, ps, cs, rms = world_pose(model, target.points(view.ids), view.pixels)
        out.append(PosedCamera(model, Pose.from_rvec(r, t), name))
        pstd.append(ps)
        cstd.append(cs)
        rmss.append(rms)
        npts.append(len(view))
    return RigCalibration(tuple(out), target, tuple(pstd), tuple(cstd), tuple(rmss), tuple(npts))
