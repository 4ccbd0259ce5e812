"""Joint calibration of N ≥ 2 devices (cameras, projectors) that observe the same planar board.

One engine problem (:mod:`sightline.calibrate.engine`) holds

* every device's intrinsics (one global block per device, its own model; any parameter may be
  fixed, or the whole block when the intrinsics are given);
* the board pose of every view, ``first_from_board`` (the per-item block, eliminated by the Schur
  complement);
* each further device's pose relative to the first, ``device_from_first`` (a global 6-vector
  block: rotation vector, translation). For two devices this is OpenCV's ``stereoCalibrate``
  ``R, T`` (``x2 = R x1 + T``).

A point ``p`` of view ``k`` seen by device ``d`` projects to ``π_d(R_d (R_k p + t_k) + t_d)``.
Views are matched across the devices by name (:func:`match_views`); a view seen by only some
devices takes part for those. Points may carry a standard deviation (px; e.g. a projector corner's
from its local homography fit): residuals are divided by it, so the solve is weighted, while the
reported rms values are the plain pixel ones (OpenCV's definition). The same board point seen by two
devices may also carry a joint 4 × 4 covariance (``joint``: a projector corner computed from the
camera corner shares that corner's error): the four residuals of the pair are whitened together by
the inverse Cholesky factor of that covariance.

Start: each device alone (:func:`sightline.calibrate.calibrate_camera`, or PnP with given
intrinsics), then the median of the per-view relative poses.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate import engine
from sightline.calibrate.camera import MIN_POINTS_PER_VIEW, POSE_COLUMNS, calibrate_camera
from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.errors import DegenerateGeometryError, ModelError, SightlineError, TooFewViewsError
from sightline.geometry import Pose
from sightline.geometry.rotations import matrix_from_rotvec, rotate_with_jacobian, rotvec_from_matrix
from sightline.models import CameraModel, get_spec
from sightline.observations import Observations


class ViewMatchError(SightlineError):
    """The view names of the observation files do not match across the devices."""


@dataclass(frozen=True)
class DeviceCalibration:
    """One device of a :class:`StereoCalibration`.

    Parameters
    ----------
    name : the device's name.
    model : its calibrated (or given) model.
    std : parameter name -> standard deviation (0 for fixed parameters).
    rms : reprojection rms of its points, px (unweighted).
    fixed : parameters held fixed.
    n_views, n_points : views and points of this device in the solve.
    """

    name: str
    model: CameraModel
    std: dict
    rms: float
    fixed: tuple
    n_views: int
    n_points: int

    def to_dict(self) -> dict:
        """JSON-ready: ``name, model, image_size, parameters, std, fixed, rms_px, n_views, n_points``."""
        return {"name": self.name, "model": self.model.name, "image_size": list(self.model.image_size),
                "parameters": self.model.as_dict(), "std": {k: float(v) for k, v in self.std.items()},
                "fixed": list(self.fixed), "rms_px": float(self.rms), "n_views": self.n_views,
                "n_points": self.n_points}


@dataclass(frozen=True)
class DevicePose:
    """A device's pose relative to the first device.

    Parameters
    ----------
    name : the device's name.
    pose : ``device_from_first`` (identity for the first device).
    std : (6,) standard deviations of ``(r_x, r_y, r_z, t_x, t_y, t_z)`` (rotation vector, radians;
        translation in the board's unit); zeros for the first device.
    """

    name: str
    pose: Pose
    std: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready: ``name, R, t, rvec, std``."""
        return {"name": self.name, "R": self.pose.R.tolist(), "t": self.pose.t.tolist(),
                "rvec": self.pose.rvec.tolist(), "std": [float(s) for s in self.std]}


@dataclass(frozen=True)
class StereoCalibration:
    """The result of :func:`calibrate_stereo`.

    Parameters
    ----------
    devices : per device, a :class:`DeviceCalibration`.
    poses : per device, a :class:`DevicePose` (``device_from_first``).
    view_names : the matched views (keys) in the solve.
    board_poses : per view, ``first_from_board``.
    board_pose_std : (V, 6) their standard deviations.
    rms : reprojection rms over every point of every device, px (unweighted; OpenCV's definition).
    per_view_rms : (V,) px, over every device's points of that view.
    sigma : σ̂ of the (weighted) residuals; with stds given it is the factor the stds were off by.
    residuals : (N, 2) unweighted residuals, px; ``device_index``, ``view_index`` say whose.
    device_index, view_index : (N,) ndarray of int
        Device (position in ``devices``) and matched view (position in ``view_names``) of each residual.
    iterations : int
        Engine iterations of the joint solve.
    converged : bool
        Whether the engine met its tolerance.
    covariance : ndarray
        Covariance of the free parameters of every device and pose, named by ``covariance_names``.
    covariance_names : tuple of str
        ``"<device>.<parameter>"`` for intrinsics, ``"<device>.pose.<component>"`` for the relative poses.
    engine : EngineResult
        The engine's raw result.
    """

    devices: tuple
    poses: tuple
    view_names: tuple
    board_poses: tuple
    board_pose_std: np.ndarray
    rms: float
    per_view_rms: np.ndarray
    sigma: float
    residuals: np.ndarray
    device_index: np.ndarray
    view_index: np.ndarray
    iterations: int
    converged: bool
    covariance: np.ndarray
    covariance_names: tuple
    engine: EngineResult = field(repr=False, default=None)

    def device(self, name: str) -> DeviceCalibration:
        """The device called ``name``.

        Parameters
        ----------
        name : str
            A device name given to :func:`calibrate_stereo` (``names``).

        Returns
        -------
        DeviceCalibration
            That device's model, std and rms.

        Raises
        ------
        SightlineError
            No device has that name (the message lists those there are).
        """
        for d in self.devices:
            if d.name == name:
                return d
        raise SightlineError(f"no device {name!r}; devices: {', '.join(d.name for d in self.devices)}")

    def to_dict(self) -> dict:
        """JSON-ready: ``devices[].{name,model,parameters,std,rms_px}``, ``poses[].{name,R,t,std}``, ``rms_px``,
        per-view rms, the board poses and, when finite, ``covariance: {names, matrix}`` (the joint covariance of
        every device's free intrinsics and relative pose; names as :attr:`covariance_names`)."""
        d = {"devices": [d.to_dict() for d in self.devices], "poses": [p.to_dict() for p in self.poses],
                "rms_px": float(self.rms), "sigma": float(self.sigma),
                "views": [{"name": n, "rms_px": float(r), "first_from_board": {"rvec": b.rvec.tolist(),
                                                                               "t": b.t.tolist()}}
                          for n, r, b in zip(self.view_names, self.per_view_rms, self.board_poses)],
                "converged": bool(self.converged), "iterations": int(self.iterations)}
        cov = np.asarray(self.covariance if self.covariance is not None else np.zeros((0, 0)), float)
        if cov.size and cov.shape == (len(self.covariance_names),) * 2 and np.all(np.isfinite(cov)):
            d["covariance"] = {"names": list(self.covariance_names), "matrix": cov.tolist()}
        return d


# ------------------------------------------------------------------------------------------ matching
_TRAILING_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def _stem(name: str) -> str:
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    return base.rsplit(".", 1)[0] if "." in base else base


def match_views(observations) -> tuple[list[str], list[dict]]:
    """Match views across devices by name.

    Names match exactly (``view_03.png`` in every file) when at least one name is common to every
    device and another; else by their file stem; else by the last number in the name
    (``left03.jpg`` ↔ ``right03.jpg``), when that number is unique within each file.

    Parameters
    ----------
    observations : one :class:`Observations` per device.

    Returns
    -------
    keys : the matched view keys (sorted), each seen by at least one device.
    per_device : per device, a dict key -> :class:`View`.

    Raises
    ------
    ViewMatchError : some device shares no view with the first device under any rule.
    """
    rules = (lambda n: n, _stem, lambda n: (lambda m: m.group(1).lstrip("0") or "0" if m else None)(
        _TRAILING_NUMBER.search(_stem(n))))
    for rule in rules:
        per = []
        ok = True
        for obs in observations:
            keys = [rule(v.name) for v in obs.views]
            if any(k is None for k in keys) or len(set(keys)) != len(keys):
                ok = False
                break
            per.append(dict(zip(keys, obs.views)))
        if not ok:
            continue
        if all(set(per[0]) & set(p) for p in per[1:]):
            keys = sorted(set().union(*per), key=_natural)
            return keys, per
    names = [", ".join(v.name for v in obs.views[:3]) + ("…" if len(obs.views) > 3 else "") for obs in observations]
    raise ViewMatchError("the view names match nothing across the observation files (by name, file stem or number): "
                         + "; ".join(f"file {i + 1}: {n}" for i, n in enumerate(names)))


def _natural(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


# ------------------------------------------------------------------------------------------ start
def _pnp(model: CameraModel, obs: Observations, view):
    """Pose of the board in a view with known intrinsics (PnP on undistorted normalized points)."""
    import cv2

    x = model.undistort_points(view.pixels)
    pts = obs.target.points(view.ids)
    ok = np.all(np.isfinite(x), axis=1)
    if ok.sum() < 4:
        raise DegenerateGeometryError(f"view {view.name!r}: fewer than 4 points undistort")
    good, r, t = cv2.solvePnP(pts[ok].astype(np.float64), x[ok].astype(np.float64), np.eye(3), None,
                              flags=cv2.SOLVEPNP_ITERATIVE)
    if not good:
        raise DegenerateGeometryError(f"view {view.name!r}: no board pose found")
    return np.r_[r.reshape(3), t.reshape(3)]


def _median_pose(vectors) -> np.ndarray:
    """Robust mean of 6-vector poses: the rotation closest to the median rotation vector, median translation."""
    v = np.asarray(vectors, float)
    R = matrix_from_rotvec(v[:, :3])
    ref = R[int(np.argmin([np.sum(np.linalg.norm(rotvec_from_matrix(R @ Ri.T), axis=-1)) for Ri in R]))]
    d = rotvec_from_matrix(R @ ref.T)                       # small rotations about the most central one
    return np.r_[rotvec_from_matrix(matrix_from_rotvec(np.median(d, axis=0)) @ ref), np.median(v[:, 3:], axis=0)]


def _compose_vec(a, b):
    """6-vector of ``a ∘ b`` (each a 6-vector pose)."""
    Ra, Rb = matrix_from_rotvec(a[:3]), matrix_from_rotvec(b[:3])
    return np.r_[rotvec_from_matrix(Ra @ Rb), Ra @ b[3:] + a[3:]]


def _invert_vec(a):
    R = matrix_from_rotvec(a[:3])
    return np.r_[rotvec_from_matrix(R.T), -R.T @ a[3:]]


# ------------------------------------------------------------------------------------------ solve
def calibrate_stereo(observations, names=None, model="opencv5", fix=(), free=(), intrinsics=None, point_std=None,
                     loss: str = "linear", loss_scale: float = 1.0, solver: str = "lm",
                     initial=None, joint=None) -> StereoCalibration:
    """Calibrate N ≥ 2 devices jointly from views of one planar board.

    Parameters
    ----------
    observations : sequence of :class:`Observations`, one per device (the first is the reference frame).
    names : device names (default ``cam0, cam1, …``).
    model : model name for every device, or a sequence of names (one per device).
    fix : parameter names held fixed for every device (e.g. ``("k3",)``), or a sequence of such lists.
    free : model defaults to release (e.g. ``("skew",)``), for every device.
    intrinsics : optional sequence (one per device) of :class:`CameraModel` or ``None``; a given model is held
        fixed (its own model name overrides ``model``).
    point_std : optional sequence (one per device) of ``None`` or a dict view name -> (n,) standard deviations
        (px) of that view's points; residuals are divided by them.
    loss, loss_scale : robust loss, as in :func:`calibrate_camera`.
    solver : ``"lm"`` (the engine's) or ``"scipy"``.
    initial : optional sequence (one per device) of starting models or ``None`` (parameters in ``fix`` hold
        their values, e.g. a projector's focal length for a profile).
    joint : optional sequence of ``(i, j, covariances)``: ``covariances`` a dict view name (device ``j``'s) ->
        (n, 4, 4), for each of device ``j``'s n points of that view the covariance of
        ``(x_i, y_i, x_j, y_j)``, the same board point (same id) in device ``i`` and in device ``j``, px². The
        four residuals of such a pair are whitened together (inverse Cholesky factor, device ``i``'s first);
        it takes the place of ``point_std`` for both points. A point of ``j`` that device ``i`` does not see in
        that view is whitened by the lower-right 2 × 2 block alone. A point may be in one pair only.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    SightlineError : fewer than two devices, different boards, bad names or std.
    ViewMatchError : views that match nothing across the files.
    TooFewViewsError : a device with free intrinsics and fewer than 3 usable views.
    """
    with engine.blas_threads():
        return _calibrate_stereo(observations, names, model, fix, free, intrinsics, point_std, loss, loss_scale,
                                 solver, initial, joint)


def _per_device(x, n, what, is_scalar):
    if is_scalar(x):
        return [x] * n
    x = list(x)
    if len(x) != n:
        raise SightlineError(f"{what}: {len(x)} entries for {n} devices")
    return x


class _Whitener:
    """Residual pairs whitened by 2 × 2 matrices per point, and device ``j`` rows mixed with their paired device
    ``i`` rows (``joint`` of :func:`calibrate_stereo`); ``w`` (N,) scalar weights where no matrix is given."""

    def __init__(self, w, own_rows, own, pair_a, pair_b, cross):
        self.w = w
        self.rows = np.asarray(own_rows, dtype=np.int64)          # rows with a 2 × 2 whitening matrix
        self.own = np.asarray(own, float).reshape(-1, 2, 2)
        self.a = np.asarray(pair_a, dtype=np.int64)               # device i rows of the pairs
        self.b = np.asarray(pair_b, dtype=np.int64)               # device j rows of the pairs
        self.cross = np.asarray(cross, float).reshape(-1, 2, 2)   # L⁻¹ lower-left block
        pos = np.full(len(w), -1)
        pos[self.rows] = np.arange(len(self.rows))
        self.own_b = self.own[pos[self.b]]

    def apply(self, e):
        """Whitened copy of ``e`` (N, 2) or (N, 2, p)."""
        out = e * self.w.reshape((-1,) + (1,) * (e.ndim - 1))
        if self.rows.size:
            out[self.rows] = np.einsum("kij,kj...->ki...", self.own, e[self.rows])
        if self.a.size:
            out[self.b] += np.einsum("kij,kj...->ki...", self.cross, e[self.a])
        return out

    def invert(self, r):
        """The plain residuals (N, 2) from whitened ones ``r`` (N, 2)."""
        e = r / self.w[:, None]
        if self.rows.size:
            e[self.rows] = np.linalg.solve(self.own, r[self.rows][..., None])[..., 0]
        if self.a.size:
            rb = r[self.b] - np.einsum("kij,kj->ki", self.cross, e[self.a])
            e[self.b] = np.linalg.solve(self.own_b, rb[..., None])[..., 0]
        return e


def _joint_whitener(joint, D, names, keys, per, start, w):
    """A :class:`_Whitener` for ``joint`` (see :func:`calibrate_stereo`); ``start[(i, key)]`` is the first row of
    device i's points of that view."""
    own_rows, own, pa, pb, cross = [], [], [], [], []
    for entry in joint:
        try:
            i, j, covs = entry
            i, j = int(i), int(j)
        except (TypeError, ValueError):
            raise SightlineError("joint: each entry must be (i, j, {view name: (n, 4, 4) covariances})") from None
        if not (0 <= i < D and 0 <= j < D and i != j):
            raise SightlineError(f"joint: device indices ({i}, {j}) must be two different devices of 0..{D - 1}")
        for k in keys:
            vj = per[j].get(k)
            if vj is None or vj.name not in covs:
                continue
            C = np.asarray(covs[vj.name], float)
            if C.shape != (len(vj), 4, 4) or not np.all(np.isfinite(C)):
                raise SightlineError(f"joint: device {names[j]!r}, view {vj.name!r}: need ({len(vj)}, 4, 4) finite "
                                     f"covariances, got shape {C.shape}")
            C = 0.5 * (C + np.swapaxes(C, 1, 2))
            vi = per[i].get(k)
            row_i = {} if vi is None else {int(d): start[(i, k)] + n for n, d in enumerate(vi.ids)}
            for n, d in enumerate(vj.ids):
                rb = start[(j, k)] + n
                ra = row_i.get(int(d))
                try:
                    if ra is None:
                        own_rows.append(rb)
                        own.append(np.linalg.inv(np.linalg.cholesky(C[n, 2:, 2:])))
                        continue
                    Linv = np.linalg.inv(np.linalg.cholesky(C[n]))
                except np.linalg.LinAlgError:
                    raise SightlineError(f"joint: device {names[j]!r}, view {vj.name!r}, point {int(d)}: the "
                                         "covariance is not positive definite") from None
                own_rows += [ra, rb]
                own += [Linv[:2, :2], Linv[2:, 2:]]
                pa.append(ra)
                pb.append(rb)
                cross.append(Linv[2:, :2])
    if len(set(own_rows)) != len(own_rows):
        raise SightlineError("joint: a point is in more than one pair")
    return _Whitener(w, own_rows, own, pa, pb, cross)


def _calibrate_stereo(observations, names, model, fix, free, intrinsics, point_std, loss, loss_scale, solver,
                      initial=None, joint=None):
    obs = list(observations)
    D = len(obs)
    if D < 2:
        raise SightlineError(f"a stereo calibration needs at least 2 devices, got {D}")
    names = [f"cam{i}" for i in range(D)] if names is None else [str(n) for n in names]
    if len(names) != D or len(set(names)) != D:
        raise SightlineError(f"need {D} distinct device names, got {names}")
    t0 = obs[0].target.to_dict()
    for i, o in enumerate(obs[1:], 1):
        if o.target.to_dict() != t0:
            raise SightlineError(f"device {names[i]!r} observed target {o.target.spec()}, device {names[0]!r} "
                                 f"{obs[0].target.spec()}: all devices must observe the same board")
    models = _per_device(model, D, "model", lambda v: isinstance(v, str))
    fix = (fix,) if isinstance(fix, str) else fix
    fixes = _per_device(fix, D, "fix", lambda v: len(v) == 0 or isinstance(next(iter(v)), str))
    given = [None] * D if intrinsics is None else _per_device(intrinsics, D, "intrinsics", lambda v: False)
    starts = [None] * D if initial is None else _per_device(initial, D, "initial", lambda v: False)
    stds = [None] * D if point_std is None else _per_device(point_std, D, "point_std", lambda v: False)
    for i in range(D):
        if given[i] is not None:
            models[i] = given[i].name
            if tuple(given[i].image_size) != tuple(obs[i].image_size):
                raise SightlineError(f"device {names[i]!r}: the given intrinsics are for {given[i].image_size[0]}x"
                                     f"{given[i].image_size[1]} but its observations are {obs[i].image_size[0]}x"
                                     f"{obs[i].image_size[1]}")
        spec = get_spec(models[i])
        bad = [p for p in list(fixes[i]) + list(free) if p not in spec.param_names]
        if bad:
            raise ModelError(f"model {models[i]!r} has no parameter(s) {', '.join(bad)}; "
                             f"it has {' '.join(spec.param_names)}")
    # usable views only
    usable = [Observations(o.target, o.image_size, tuple(v for v in o.views if len(v) >= MIN_POINTS_PER_VIEW))
              for o in obs]
    keys, per = match_views(usable)
    kidx = {k: j for j, k in enumerate(keys)}

    # ---- start: each device alone
    cams, fixed_names, dev_poses = [], [], []
    for i in range(D):
        spec = get_spec(models[i])
        if given[i] is not None:
            cam = given[i]
            fixed_names.append(tuple(cam.param_names))
            vp = {k: _pnp(cam, usable[i], v) for k, v in per[i].items()}
        else:
            if len(per[i]) < 3:
                raise TooFewViewsError(f"device {names[i]!r}: calibrating its intrinsics needs at least 3 usable "
                                       f"views, got {len(per[i])} (give its intrinsics to hold them fixed)")
            cal = calibrate_camera(usable[i], models[i], fix=fixes[i], free=free, loss=loss, loss_scale=loss_scale,
                                   initial=starts[i])
            cam = cal.model
            fixed_names.append(tuple(cal.fixed))
            inv = {v.name: k for k, v in per[i].items()}
            vp = {inv[n]: p.vector for n, p in zip(cal.view_names, cal.poses)}
        cams.append(cam)
        dev_poses.append(vp)
    rel = [np.zeros(6)]
    for i in range(1, D):
        common = [k for k in dev_poses[i] if k in dev_poses[0]]
        if not common:
            raise ViewMatchError(f"device {names[i]!r} shares no usable view with device {names[0]!r}")
        rel.append(_median_pose([_compose_vec(dev_poses[i][k], _invert_vec(dev_poses[0][k])) for k in common]))
    board = np.zeros((len(keys), 6))
    for k, j in kidx.items():
        for i in range(D):
            if k in dev_poses[i]:
                board[j] = _compose_vec(_invert_vec(rel[i]), dev_poses[i][k]) if i else dev_poses[i][k]
                break

    # ---- rows, grouped by view
    dev_l, view_l, pts_l, px_l, w_l = [], [], [], [], []
    start, n_rows = {}, 0
    for k in keys:
        for i in range(D):
            v = per[i].get(k)
            if v is None:
                continue
            n = len(v)
            start[(i, k)] = n_rows
            n_rows += n
            dev_l.append(np.full(n, i))
            view_l.append(np.full(n, kidx[k]))
            pts_l.append(usable[i].target.points(v.ids))
            px_l.append(v.pixels)
            s = None if stds[i] is None else stds[i].get(v.name)
            if s is None:
                w_l.append(np.ones(n))
            else:
                s = np.asarray(s, float).reshape(-1)
                if s.shape != (n,) or not np.all(np.isfinite(s) & (s > 0)):
                    raise SightlineError(f"device {names[i]!r}, view {v.name!r}: point_std must be {n} positive "
                                         "numbers")
                w_l.append(1.0 / s)
    dev = np.concatenate(dev_l)
    vidx = np.concatenate(view_l)
    P = np.concatenate(pts_l)
    px = np.concatenate(px_l)
    w = np.concatenate(w_l)
    N = len(dev)
    rows_of = [np.flatnonzero(dev == i) for i in range(D)]
    npar = [len(c.param_names) for c in cams]
    white = _joint_whitener(joint, D, names, keys, per, start, w) if joint else None

    def residuals(vals):
        bp = vals["board"]
        x, dx_dr, _ = rotate_with_jacobian(bp[vidx, :3], P)
        x = x + bp[vidx, 3:]
        uv = np.empty((N, 2))
        Jb = np.empty((N, 2, 6))
        J = {"board": None}
        for i in range(D):
            rows = rows_of[i]
            xi = x[rows]
            if i:
                q, dq_drd, Rd = rotate_with_jacobian(vals[f"r{i}"][:3], xi)
                q = q + vals[f"r{i}"][3:]
            else:
                q = xi
            m = cams[i].replace(vals[f"d{i}"])
            u, Jp = m.project(q, jacobians=True)
            uv[rows] = u
            dq = Jp.points                                           # (n, 2, 3)
            dqx = dq @ Rd if i else dq                               # d uv / d x
            Jb[rows, :, :3] = dqx @ dx_dr[rows]
            Jb[rows, :, 3:] = dqx
            Ji = np.zeros((N, 2, npar[i]))
            Ji[rows] = Jp.intrinsics
            J[f"d{i}"] = (Ji * w[:, None, None] if white is None else white.apply(Ji)).reshape(-1, npar[i])
            if i:
                Jr = np.zeros((N, 2, 6))
                Jr[rows, :, :3] = dq @ dq_drd
                Jr[rows, :, 3:] = dq
                J[f"r{i}"] = (Jr * w[:, None, None] if white is None else white.apply(Jr)).reshape(-1, 6)
        if white is not None:
            J["board"] = white.apply(Jb).reshape(-1, 6)
            return white.apply(uv - px).reshape(-1), J
        J["board"] = (Jb * w[:, None, None]).reshape(-1, 6)
        return ((uv - px) * w[:, None]).reshape(-1), J

    blocks = [Block(f"d{i}", cams[i].params, cams[i].param_names) for i in range(D)]
    blocks += [Block(f"r{i}", rel[i], POSE_COLUMNS) for i in range(1, D)]
    blocks.append(Block("board", board, POSE_COLUMNS, per_item=True))
    problem = Problem(blocks, residuals, row_items={"board": np.repeat(vidx, 2)}, row_dim=2, groups=vidx)
    fix_all = [f"d{i}.{p}" for i in range(D) for p in fixed_names[i]]
    res = problem.solve(fix=fix_all, loss=loss, loss_scale=loss_scale, solver=solver, ftol=1e-12)
    if res.n_free and not (np.all(np.isfinite(res.covariance)) and res.sigma == res.sigma):
        raise DegenerateGeometryError("the stereo calibration is undetermined (too few points for the free parameters)")
    r = res.residuals.reshape(-1, 2) / w[:, None] if white is None else white.invert(res.residuals.reshape(-1, 2))
    e2 = (r**2).sum(1)
    devices, poses = [], []
    for i in range(D):
        m = cams[i].replace(res.values[f"d{i}"])
        rows = rows_of[i]
        devices.append(DeviceCalibration(
            name=names[i], model=m, std=dict(zip(m.param_names, map(float, res.std[f"d{i}"]))),
            rms=float(np.sqrt(e2[rows].mean())) if rows.size else float("nan"), fixed=fixed_names[i],
            n_views=len(np.unique(vidx[rows])), n_points=int(rows.size)))
        if i:
            poses.append(DevicePose(names[i], Pose.from_vector(res.values[f"r{i}"]), res.std[f"r{i}"].copy()))
        else:
            poses.append(DevicePose(names[0], Pose.identity(), np.zeros(6)))
    V = len(keys)
    cnt = np.bincount(vidx, minlength=V)
    per_view = np.sqrt(np.bincount(vidx, weights=e2, minlength=V) / np.maximum(cnt, 1))
    cov_names = []
    for n in res.covariance_names:
        b, c = n.split(".", 1)
        cov_names.append(f"{names[int(b[1:])]}.{c}" if b[0] == "d" else f"{names[int(b[1:])]}.pose.{c}")
    return StereoCalibration(
        devices=tuple(devices), poses=tuple(poses), view_names=tuple(keys),
        board_poses=tuple(Pose.from_vector(b) for b in res.values["board"]),
        board_pose_std=res.std["board"].copy(), rms=float(np.sqrt(e2.mean())), per_view_rms=per_view,
        sigma=res.sigma, residuals=r, device_index=dev, view_index=vidx, iterations=res.iterations,
        converged=res.converged, covariance=res.covariance, covariance_names=tuple(cov_names), engine=res)
