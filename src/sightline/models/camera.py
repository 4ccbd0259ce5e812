"""Immutable camera models: ``project`` (with analytic Jacobians) and ``unproject``.

A :class:`CameraModel` is a value: a registered model name, its parameter vector (named by the
registry) and the image size. Change it with :meth:`CameraModel.replace`, which returns a copy.

Jacobian layout (docs/conventions.md): for N points the pixel Jacobians have shape (N, 2, k), rows
(u, v); pose columns are ``(r_x, r_y, r_z, t_x, t_y, t_z)`` with ``r`` the rotation vector of
``R_cam_world``; intrinsic columns follow ``param_names`` (intrinsics, projection, distortion, sensor).

Every model is the composition of its registered stages (:mod:`sightline.models.protocols`); the
untilted pinhole radial–tangential models take a fused element-wise kernel
(:mod:`sightline.models.fused`) that computes the same numbers faster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline._docs import fill
from sightline.errors import ModelError, ShapeError
from sightline.geometry.arrays import check_number, real_array
from sightline.geometry.rotations import matrix_from_rotvec, rotate_with_jacobian
from sightline.models import fused
from sightline.models.registry import ModelSpec, get_spec


@dataclass(frozen=True)
class ProjectionJacobians:
    """Jacobians of projected pixels (N, 2, ·).

    Parameters
    ----------
    points : ndarray, shape (..., 2, 3)
        d pixels / d points (pixels per unit of length), w.r.t. world points if a pose was given, else camera points.
    pose : ndarray, shape (..., 2, 6), or None
        d pixels / d (rvec, t) (pixels per radian, per unit of length); None without a pose.
    intrinsics : ndarray, shape (..., 2, P)
        d pixels / d model parameters, in ``param_names`` order.
    """

    points: np.ndarray      #: (..., 2, 3) w.r.t. the 3D points (world if a pose is given, else camera)
    pose: np.ndarray | None  #: (..., 2, 6) w.r.t. (rvec, t); None without a pose
    intrinsics: np.ndarray  #: (..., 2, P) w.r.t. the model parameters in ``param_names`` order


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A camera model value.

    Parameters
    ----------
    name : registered model name (see :data:`sightline.models.MODELS`).
    params : (P,) parameter vector in the order of ``param_names``.
    image_size : (width, height) in pixels.
    """

    name: str
    params: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self):
        spec = get_spec(self.name)
        p = np.array(self.params, dtype=float).reshape(-1)
        if p.shape[0] != spec.n_params:
            raise ModelError(f"model {self.name!r} has {spec.n_params} parameters "
                             f"({' '.join(spec.param_names)}), got {p.shape[0]}")
        if not np.all(np.isfinite(p)):
            bad = ", ".join(f"{n} = {v}" for n, v in zip(spec.param_names, p.tolist()) if not np.isfinite(v))
            raise ModelError(f"model {self.name!r}: parameters must be finite, got {bad}")
        for n in ("fx", "fy"):                      # the one place a focal length is checked
            if n in spec.param_names and not p[spec.param_names.index(n)] > 0:
                raise ModelError(f"model {self.name!r}: {n} must be > 0 px, got {p[spec.param_names.index(n)]:g}")
        p.setflags(write=False)
        object.__setattr__(self, "params", p)
        try:
            w, h = self.image_size
            wh = (int(w), int(h))
            ok = all(float(v) == i for v, i in zip((w, h), wh)) and min(wh) >= 1
        except (TypeError, ValueError, OverflowError):
            ok = False
        if not ok:
            raise ModelError(f"model {self.name!r}: image_size must be two integers >= 1 (width, height), got "
                             f"{self.image_size!r}")
        object.__setattr__(self, "image_size", wh)

    # ---------------------------------------------------------------- construction
    @classmethod
    def create(cls, name: str, image_size, **values) -> "CameraModel":
        """Build a model from named values; unnamed parameters are 0 (fx, fy must be given).

        Parameters
        ----------
        name : str
            A registered model name.
        image_size : (int, int)
            ``(width, height)`` in pixels.
        **values : float
            Named parameters (``fx``, ``fy`` required, pixels); ``cx``, ``cy`` default to the image center
            ``((w - 1) / 2, (h - 1) / 2)``.

        Returns
        -------
        CameraModel
            The new model.

        Raises
        ------
        ModelError
            If ``name`` is not registered, ``fx`` or ``fy`` is missing, or a value names no parameter of the model.
        """
        spec = get_spec(name)
        if not np.all(np.isfinite(real_array(image_size, "image_size", shape=(2,)))):   # None, strings: ShapeError
            raise ModelError(f"image_size must be finite, got {tuple(image_size)}")
        for k, v in values.items():
            check_number(v, k)
        missing = [n for n in ("fx", "fy") if n not in values]
        if missing:
            raise ModelError(f"CameraModel.create({name!r}) needs {' and '.join(missing)}")
        unknown = set(values) - set(spec.param_names)
        if unknown:
            raise ModelError(f"model {name!r} has no parameter(s) {sorted(unknown)}; it has {' '.join(spec.param_names)}")
        if "cx" not in values:
            values["cx"] = (image_size[0] - 1) / 2
        if "cy" not in values:
            values["cy"] = (image_size[1] - 1) / 2
        return cls(name, np.array([float(values.get(n, 0.0)) for n in spec.param_names]), tuple(image_size))

    @property
    def spec(self) -> ModelSpec:
        """The model's registered :class:`~sightline.models.registry.ModelSpec`."""
        return get_spec(self.name)

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameter names, in the order of ``params``."""
        return self.spec.param_names

    def get(self, name: str) -> float:
        """The value of one named parameter.

        Parameters
        ----------
        name : str
            A parameter name of the model.

        Returns
        -------
        float
            Its value (pixels for fx fy cx cy skew, radians for tilt angles, dimensionless coefficients).

        Raises
        ------
        ModelError
            If the model has no such parameter.
        """
        try:
            return float(self.params[self.param_names.index(name)])
        except ValueError:
            raise ModelError(f"model {self.name!r} has no parameter {name!r}") from None

    def as_dict(self) -> dict[str, float]:
        """The parameters as ``{name: value}``, in the order of ``params``."""
        return dict(zip(self.param_names, map(float, self.params)))

    def replace(self, params=None, image_size=None, **values) -> "CameraModel":
        """A copy with a new parameter vector and/or some named parameters changed.

        Parameters
        ----------
        params : array_like, shape (P,), optional
            A new parameter vector (default: this model's).
        image_size : (int, int), optional
            A new ``(width, height)`` in pixels.
        **values : float
            Named parameters to set, applied after ``params``.

        Returns
        -------
        CameraModel
            The changed copy (this model stays as it is).

        Raises
        ------
        ModelError
            If a value names no parameter of the model, or the vector has the wrong length.
        """
        p = np.array(self.params if params is None else params, float)
        names = self.param_names
        for k, v in values.items():
            if k not in names:
                raise ModelError(f"model {self.name!r} has no parameter {k!r}")
            p[names.index(k)] = v
        return CameraModel(self.name, p, self.image_size if image_size is None else image_size)

    def convert(self, name: str) -> "CameraModel":
        """The same camera in another registered model, keeping shared parameters (others 0).

        Distortion coefficients keep their values only between models whose distortion stages mean
        the same thing: a non-zero coefficient of the Scheimpflug model's perpendicular-plane
        polynomial (measured → ideal) is not an OpenCV coefficient (ideal → distorted) of the same
        name, nor is a fisheye ``k1`` (a polynomial in the angle) OpenCV's ``k1``; such a conversion
        raises :class:`ModelError` (fit one model to the other instead:
        :func:`sightline.calibrate.scheimpflug.fit_model`).

        Between projections the conversion keeps ``fx fy cx cy skew``, so both models agree to first
        order at the principal point: a pinhole becomes a ``ds`` camera exactly (ξ = α = 0 is the
        pinhole), and an equidistant ``fisheye`` with k1..k4 = 0 (θ for tan θ) — the first-order
        start from which calibration refines a fisheye after Zhang's pinhole initialisation.

        Parameters
        ----------
        name : str
            The registered model to convert to.

        Returns
        -------
        CameraModel
        """
        spec = get_spec(name)
        d = self.as_dict()
        src = self.spec.distortion
        if type(src) is not type(spec.distortion):
            clash = [n for n in src.names if n in spec.param_names and d[n] != 0.0]
            if clash:
                raise ModelError(f"cannot convert {self.name!r} to {name!r} by copying {' '.join(clash)}: the two "
                                 f"distortion models differ; fit one to the other (calibrate.scheimpflug.fit_model)")
        return CameraModel(name, np.array([d.get(n, 0.0) for n in spec.param_names]), self.image_size)

    # ---------------------------------------------------------------- conveniences
    @property
    def K(self) -> np.ndarray:
        """The 3×3 camera matrix [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]."""
        fx, fy, cx, cy, s = self.params[:5]
        return np.array([[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def opencv_distortion(self) -> np.ndarray:
        """The model's OpenCV distortion-coefficient vector, as its registry entry lays it out.

        ``ModelSpec.opencv_layout`` names the entries: ``k1 k2 p1 p2 k3`` (5, every untilted
        pinhole model up to ``opencv5``), ``k1 k2 p1 p2 k3 k4 k5 k6`` (8, ``opencv8``), the
        14-vector ``k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 τx τy`` that ``cv2.projectPoints`` reads as
        CALIB_TILTED_MODEL (``opencv-tilted``), or the 4-vector ``k1 k2 k3 k4`` of ``cv2.fisheye``
        (``fisheye``); coefficients the model lacks are 0.

        Returns
        -------
        (n,) array

        Raises
        ------
        ModelError
            OpenCV has no coefficient vector for this model (``scheimpflug``, ``ds``).
        """
        layout = self.spec.opencv_layout
        if not layout:
            raise ModelError(f"model {self.name!r} has no OpenCV distortion-coefficient vector")
        d = self.as_dict()
        return np.array([d.get(k, 0.0) for k in layout])

    def _stage_params(self):
        si, sp, sd, ss = self.spec.slices
        return self.params[si], self.params[sp], self.params[sd], self.params[ss]

    # ---------------------------------------------------------------- projection
    def project(self, points, rvec=None, tvec=None, jacobians: bool = False):
        """Project 3D points to pixels.

        Parameters
        ----------
        points : (..., 3) points in the world/target frame if a pose is given, else in the camera frame.
        rvec, tvec : (..., 3) optional pose ``R_cam_world`` (rotation vector) and ``t_cam_world``,
            broadcast against ``points``.
        jacobians : also return :class:`ProjectionJacobians`.

        Returns
        -------
        pixels : (..., 2); points the projection does not see give NaN (for the pinhole: at or behind
            the camera, z ≤ 0; see each projection's ``visible``).
        """
        P = real_array(points, "points", last=3)
        if rvec is None and tvec is not None:
            rvec = np.zeros(3)
        has_pose = rvec is not None
        if has_pose:
            rvec = real_array(rvec, "rvec", last=3)
            tvec = np.zeros(3) if tvec is None else real_array(tvec, "tvec", last=3)
            try:
                shape = np.broadcast_shapes(P.shape, rvec.shape, tvec.shape)
            except ValueError:
                raise ShapeError(f"points {P.shape}, rvec {rvec.shape} and tvec {tvec.shape} do not broadcast "
                                 "(one pose (3,) or one per point (..., 3))") from None
            P = np.broadcast_to(P, shape)
            if jacobians:
                q, dq_dr, R = rotate_with_jacobian(rvec, P)
            else:
                R = matrix_from_rotvec(rvec.reshape(-1, 3)).reshape(rvec.shape[:-1] + (3, 3))
                q = np.einsum("...ij,...j->...i", R, P)
            q = q + tvec
        else:
            q = P
        spec = self.spec
        if fused.supports(spec):
            # element-wise kernel for untilted radial-tangential models (same numbers, much faster)
            lead = q.shape[:-1]
            uv, dq, J_intr = fused.project_camera_points(spec, self.params, q.reshape(-1, 3), jacobians)
            uv = uv.reshape(lead + (2,))
            if not jacobians:
                return uv
            dq = dq.reshape(lead + (2, 3))
            J_intr = J_intr.reshape(lead + (2, -1))
        else:
            uv, dq, J_intr = self._project_staged(q, jacobians)
            if not jacobians:
                return uv
        if has_pose:
            J_pts = dq @ R
            J_pose = np.concatenate([dq @ dq_dr, dq], axis=-1)
        else:
            J_pts, J_pose = dq, None
        return uv, ProjectionJacobians(J_pts, J_pose, J_intr)

    def _project_staged(self, q, jacobians: bool):
        """The stage-by-stage composition: pixels, d uv/dq (..., 2, 3), d uv/dparams (..., 2, P)."""
        pi, pp, pd, ps = self._stage_params()
        spec = self.spec
        with np.errstate(divide="ignore", invalid="ignore"):
            x, Jn, Jn_p = spec.projection.forward(q, pp)
        xd, Jd_x, Jd_p = spec.distortion.forward(x, pd)
        xs, Js_x, Js_p = spec.sensor.forward(xd, ps)
        uv, Ji_x, Ji_p = spec.intrinsics.forward(xs, pi)
        hidden = ~spec.projection.visible(q, pp)
        if np.any(hidden):
            uv = np.where(hidden[..., None], np.nan, uv)
        if not jacobians:
            return uv, None, None
        A = Ji_x @ Js_x                      # d uv / d xd
        B = A @ Jd_x                         # d uv / d x
        dq = B @ Jn                          # d uv / d q  (..., 2, 3)
        blocks = [Ji_p, B @ Jn_p] if pp.size else [Ji_p]
        J_intr = np.concatenate(blocks + [A @ Jd_p, Ji_x @ Js_p], axis=-1)
        return uv, dq, J_intr

    @fill
    def unproject(self, pixels) -> np.ndarray:
        """Unit rays in the camera frame through pixels.

        The inverse of :meth:`project` for points in the camera frame, up to their distance.

        %(pixels_in)s

        Returns
        -------
        (..., 3) array
            Unit rays (for wide projections also with ``z ≤ 0``); NaN where undistortion fails or the
            pixel is the image of no ray.
        """
        uv = real_array(pixels, "pixels")
        if uv.shape[-1:] != (2,):
            raise ShapeError(f"pixels must be (..., 2), got {uv.shape}")
        pi, pp, pd, ps = self._stage_params()
        spec = self.spec
        xs = spec.intrinsics.inverse(uv, pi)
        xd = spec.sensor.inverse(xs, ps)
        x = spec.distortion.inverse(xd, pd)
        return spec.projection.inverse(x, pp)

    @fill
    def undistort_points(self, pixels) -> np.ndarray:
        """Normalized undistorted pinhole coordinates (..., 2) of pixels (like ``cv2.undistortPoints``).

        The camera-frame point ``(x, y, 1)`` of such coordinates projects back to the pixel.

        %(pixels_in)s

        Returns
        -------
        (..., 2) array
            ``(r_x / r_z, r_y / r_z)`` of the rays; NaN for rays at or beyond 90° (``r_z ≤ 0``).
        """
        r = self.unproject(pixels)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = r[..., :2] / r[..., 2:]
        if np.any(r[..., 2] <= 0):
            out[r[..., 2] <= 0] = np.nan
        return out

    # ---------------------------------------------------------------- files
    def to_dict(self) -> dict:
        """The file form ``{"model", "image_size", "parameters": {name: value}}``."""
        return {"model": self.name, "image_size": list(self.image_size), "parameters": self.as_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraModel":
        """Read the file form :meth:`to_dict` writes.

        Parameters
        ----------
        d : dict
            A decoded camera model entry, as :meth:`to_dict` writes it.

        Returns
        -------
        CameraModel
            The model ``d`` describes, every parameter checked to be a finite number.

        Raises
        ------
        ModelError
            If the model is unknown, a parameter is missing or unknown, or a key is missing or malformed.
        """
        try:
            spec = get_spec(d["model"])
            params = d["parameters"]
            missing = [n for n in spec.param_names if n not in params]
            if missing:
                raise ModelError(f"model {spec.name!r}: missing parameter(s) {missing}")
            extra = set(params) - set(spec.param_names)
            if extra:
                raise ModelError(f"model {spec.name!r}: unknown parameter(s) {sorted(extra)}")
            vals = []
            for n in spec.param_names:
                v = params[n]
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ModelError(f"model {spec.name!r}: parameter {n} must be a number, got {v!r}")
                vals.append(float(v))
            size = d["image_size"]
            if not isinstance(size, (list, tuple)) or len(size) != 2:
                raise ModelError(f"model {spec.name!r}: image_size must be [width, height], got {size!r}")
            if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in size):
                raise ModelError(f"model {spec.name!r}: image_size must be two integers, got {size!r}")
            return cls(spec.name, np.array(vals), tuple(size))
        except (KeyError, TypeError, AttributeError) as exc:
            raise ModelError(f"malformed camera model: missing or bad {exc}") from None

    def __eq__(self, other):
        return (isinstance(other, CameraModel) and self.name == other.name and self.image_size == other.image_size
                and np.array_equal(self.params, other.params))

    def __hash__(self):
        return hash((self.name, self.image_size, self.params.tobytes()))

    def __repr__(self):
        vals = ", ".join(f"{k}={v:.6g}" for k, v in self.as_dict().items())
        return f"CameraModel({self.name!r}, {self.image_size}, {vals})"
