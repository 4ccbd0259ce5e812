"""Tsai 1987 (coplanar and non-coplanar), with Reg Willson's camera model and parameter names.

Willson's model (the reference implementation, v3.0b3), world → pixels:

    R = RPY(Rx, Ry, Rz) = Rz(Rz) Ry(Ry) Rx(Rx)     (sightline convention "tsai"; r7 = −sin Ry)
    (xc, yc, zc) = R (xw, yw, zw) + (Tx, Ty, Tz)
    Xu = f xc / zc,  Yu = f yc / zc                  undistorted sensor coordinates, mm
    Xu = Xd (1 + κ1 (Xd² + Yd²)),  same for Yu     distortion in the *inverse* direction
    Xf = Xd sx / dpx + Cx,  Yf = Yd / dpy + Cy      pixels

``dpx = dx · Ncx / Nfx``, ``dpy = dy`` (sensor constants, mm). Distortion is defined from distorted
to undistorted coordinates, unlike OpenCV's stages, so the model lives here as its own residual;
projecting to pixels needs the inverse (solved by Newton on the radius, :meth:`TsaiCamera.project`).

Stages (Tsai 1987, as Willson implements them):

1. ``Xd, Yd`` from the pixels with the given ``Cx, Cy, sx``;
2. radial alignment constraint, linear: coplanar ``[Yd xw, Yd yw, Yd, −Xd xw, −Xd yw] · U = Xd`` (5
   unknowns) or non-coplanar (7 unknowns, gives ``sx`` too); ``|Ty|`` from U, its sign from the point
   farthest from the center, R from its first two rows (coplanar: ``r3, r6`` by orthonormality,
   ``r6`` sign from ``r1 r4 + r2 r5``), third row the cross product;
3. approximate ``f, Tz`` linear (κ1 = 0); coplanar with ``f < 0``: the other orthonormal solution;
4. ``basic``: ``f, Tz, κ1`` by nonlinear least squares;
5. ``full``: every parameter (``Rx Ry Rz Tx Ty Tz κ1 f Cx Cy``, and ``sx`` for non-coplanar data).

The nonlinear steps minimise, like Willson's code, the squared distance in *undistorted sensor
coordinates* (mm) between ``f (xc, yc)/zc`` and the undistorted observed point; they run through
the refinement engine. ``rms`` in the result is measured in pixels (distorted image, forward model).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sightline._docs import fill
from sightline.calibrate.engine import Block, Problem
from sightline.calibrate.result import EngineCovariance
from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError
from sightline.geometry import Pose, euler_from_matrix

PARAMS = ("Rx", "Ry", "Rz", "Tx", "Ty", "Tz", "kappa1", "f", "Cx", "Cy", "sx")
OPTIMIZE = ("none", "basic", "full")


@dataclass(frozen=True)
class TsaiSensor:
    """Willson's camera constants: sensor elements and pitch; ``dpx = dx Ncx / Nfx`` unless given.

    Parameters
    ----------
    Ncx : float
        Sensor elements in x.
    Nfx : float
        Pixels in a frame row.
    dx, dy : float
        Element pitch, mm.
    dpx, dpy : float, optional
        Effective pixel pitch, mm.
    """

    Ncx: float
    Nfx: float
    dx: float
    dy: float
    dpx: float | None = None
    dpy: float | None = None

    def __post_init__(self):
        for k in ("Ncx", "Nfx", "dx", "dy"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise SightlineError(f"sensor constant {k} must be positive, got {v!r}")
        if self.dpx is None:
            object.__setattr__(self, "dpx", self.dx * self.Ncx / self.Nfx)
        if self.dpy is None:
            object.__setattr__(self, "dpy", self.dy)

    def as_dict(self):
        """The constants as a dict.

        Returns
        -------
        dict
        """
        return {"Ncx": self.Ncx, "Nfx": self.Nfx, "dx": self.dx, "dy": self.dy, "dpx": self.dpx, "dpy": self.dpy}


def _rot_and_derivatives(Rx, Ry, Rz):
    """R = Rz Ry Rx and its derivatives w.r.t. (Rx, Ry, Rz)."""
    ca, sa, cb, sb, cg, sg = np.cos(Rx), np.sin(Rx), np.cos(Ry), np.sin(Ry), np.cos(Rz), np.sin(Rz)
    X = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Y = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Z = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    dX = np.array([[0, 0, 0], [0, -sa, -ca], [0, ca, -sa]])
    dY = np.array([[-sb, 0, cb], [0, 0, 0], [-cb, 0, -sb]])
    dZ = np.array([[-sg, -cg, 0], [cg, -sg, 0], [0, 0, 0]])
    return Z @ Y @ X, (Z @ Y @ dX, Z @ dY @ X, dZ @ Y @ X)


@dataclass(frozen=True)
class TsaiCamera:
    """A camera in Willson's model (see the module docstring).

    Parameters
    ----------
    sensor : TsaiSensor
        The camera constants (sensor elements and pitch), known before calibration.
    Cx, Cy : float
        Image center, px.
    sx : float
        Horizontal scale factor.
    f : float
        Effective focal length, mm.
    kappa1 : float
        Radial distortion, 1/mm².
    Tx, Ty, Tz : float
        ``T_cam_world``, mm.
    Rx, Ry, Rz : float
        Willson's rotation angles, rad.
    """

    sensor: TsaiSensor
    Cx: float
    Cy: float
    sx: float
    f: float
    kappa1: float
    Tx: float
    Ty: float
    Tz: float
    Rx: float
    Ry: float
    Rz: float

    @property
    def R(self) -> np.ndarray:
        """R_cam_world (Willson's r1 … r9)."""
        return _rot_and_derivatives(self.Rx, self.Ry, self.Rz)[0]

    @property
    def T(self) -> np.ndarray:
        """T_cam_world (Tx, Ty, Tz), mm."""
        return np.array([self.Tx, self.Ty, self.Tz])

    @property
    def cam_from_world(self) -> Pose:
        """The pose ``p_cam = R p_world + T``."""
        return Pose(self.R, self.T)

    def vector(self) -> np.ndarray:
        """The parameters in :data:`PARAMS` order.

        Returns
        -------
        ndarray
            (11,)
        """
        return np.array([getattr(self, k) for k in PARAMS], float)

    def with_vector(self, x) -> "TsaiCamera":
        """A copy with the parameters of a :meth:`vector`.

        Parameters
        ----------
        x : (11,) array_like

        Returns
        -------
        TsaiCamera
        """
        return replace(self, **dict(zip(PARAMS, map(float, x))))

    def as_dict(self) -> dict:
        """Willson's parameters by name.

        Returns
        -------
        dict
        """
        return {k: float(getattr(self, k)) for k in ("f", "kappa1", "Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Cx", "Cy", "sx")}

    @fill
    def undistorted_sensor(self, points_world) -> np.ndarray:
        """(Xu, Yu) (N, 2), mm, of world points.

        %(tsai_points_world)s

        Returns
        -------
        ndarray
        """
        q = np.asarray(points_world, float).reshape(-1, 3) @ self.R.T + self.T
        return self.f * q[:, :2] / q[:, 2:3]

    @fill
    def project(self, points_world) -> np.ndarray:
        """Pixels (Xf, Yf) (N, 2) of world points: the distortion inverted by Newton on the radius.

        %(tsai_points_world)s

        Returns
        -------
        ndarray
            (N, 2) px.
        """
        U = self.undistorted_sensor(points_world)
        Ru = np.hypot(U[:, 0], U[:, 1])
        Rd = Ru.copy()
        k = self.kappa1
        for _ in range(50):
            g = Rd * (1 + k * Rd**2) - Ru
            dg = 1 + 3 * k * Rd**2
            step = g / np.where(np.abs(dg) > 1e-12, dg, 1e-12)
            Rd = Rd - step
            if np.all(np.abs(step) < 1e-15 * np.maximum(1.0, Ru)):
                break
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(Ru > 0, Rd / Ru, 1.0)
        Xd, Yd = U[:, 0] * s, U[:, 1] * s
        return np.stack([Xd * self.sx / self.sensor.dpx + self.Cx, Yd / self.sensor.dpy + self.Cy], -1)


@dataclass(frozen=True)
class TsaiResult(EngineCovariance):
    """The result of :func:`calibrate_tsai` (a :class:`sightline.calibrate.result.CalibrationResult`, one view).

    Parameters
    ----------
    camera : TsaiCamera
        The calibrated camera (also :attr:`model`; its pose :attr:`TsaiCamera.cam_from_world`).
    coplanar : bool
    optimize : str
        ``none``, ``basic`` or ``full``.
    rms, mean, max : float
        Pixel errors of the distorted image: sqrt(mean |r|²), mean and max distance, px.
    rms_undistorted_mm : float
        The quantity the nonlinear steps minimise (rms over points, mm).
    residuals : ndarray
        (N, 2) projected − observed, px.
    std : dict
        Parameter -> standard deviation (0 for fixed), from the last engine step.
    iterations : int
    converged : bool
    initial : TsaiCamera
        After the linear stages.
    engine : EngineResult or None
        The last engine step's result (None with ``optimize="none"``).
    """

    camera: TsaiCamera
    coplanar: bool
    optimize: str
    rms: float                 #: px, distorted image, sqrt(mean |r|²) over points
    mean: float                #: px, mean distance
    max: float                 #: px
    rms_undistorted_mm: float  #: the quantity the nonlinear steps minimise (rms over points, mm)
    residuals: np.ndarray      #: (N, 2) projected − observed, px
    std: dict                  #: parameter -> standard deviation (0 for fixed), from the last engine step
    iterations: int
    converged: bool
    initial: TsaiCamera = field(repr=False, default=None)   #: after the linear stages
    engine: object = field(repr=False, default=None)

    rejected = ()                  #: Tsai's method rejects nothing

    @property
    def model(self) -> TsaiCamera:
        """The calibrated camera."""
        return self.camera

    @property
    def per_view_rms(self) -> np.ndarray:
        """(1,) the pixel rms (one view)."""
        return np.array([self.rms])

    def to_dict(self) -> dict:
        """A JSON-ready summary: Willson's parameters, the errors, std, the sensor.

        Returns
        -------
        dict
        """
        d = self.camera.as_dict()
        d.update({"rms": self.rms, "mean_error_px": self.mean, "max_error_px": self.max,
                  "rms_undistorted_mm": self.rms_undistorted_mm, "coplanar": self.coplanar,
                  "optimize": self.optimize, "std": self.std, "iterations": self.iterations,
                  "converged": self.converged, "sensor": self.camera.sensor.as_dict()})
        return d


def pixel_errors(camera: TsaiCamera, points_world, pixels):
    """(residuals (N, 2), rms, mean, max) of the forward model in pixels.

    Parameters
    ----------
    camera : TsaiCamera
    points_world : (N, 3) mm.
    pixels : (N, 2) px.

    Returns
    -------
    tuple
    """
    r = camera.project(points_world) - np.asarray(pixels, float)
    e = np.hypot(r[:, 0], r[:, 1])
    return r, float(np.sqrt(np.mean(e**2))), float(e.mean()), float(e.max())


# ------------------------------------------------------------------------------------------ linear stages
def _distorted_sensor(pixels, sensor, Cx, Cy, sx):
    p = np.asarray(pixels, float)
    return sensor.dpx * (p[:, 0] - Cx) / sx, sensor.dpy * (p[:, 1] - Cy)


def _lstsq(M, b, what):
    if np.linalg.matrix_rank(M) < M.shape[1]:
        raise DegenerateGeometryError(f"Tsai's {what} system is rank deficient: the points do not determine it "
                                      "(too few, collinear, or through the image center)")
    return np.linalg.lstsq(M, b, rcond=None)[0]


def _approx_f_Tz(R, Ty, P, Yd):
    M = np.stack([P @ R[1] + Ty, -Yd], -1)
    b = (P @ R[2]) * Yd
    return _lstsq(M, b, "approximate f, Tz")


def _coplanar_linear(P, Xd, Yd):
    xw, yw = P[:, 0], P[:, 1]
    M = np.stack([Yd * xw, Yd * yw, Yd, -Xd * xw, -Xd * yw], -1)
    U = _lstsq(M, Xd, "radial alignment")
    r1p, r2p, Txp, r4p, r5p = U
    eps = 1e-8
    if abs(r1p) < eps and abs(r2p) < eps:
        Ty2 = 1 / (r4p**2 + r5p**2)
    elif abs(r4p) < eps and abs(r5p) < eps:
        Ty2 = 1 / (r1p**2 + r2p**2)
    elif abs(r1p) < eps and abs(r4p) < eps:
        Ty2 = 1 / (r2p**2 + r5p**2)
    elif abs(r2p) < eps and abs(r5p) < eps:
        Ty2 = 1 / (r1p**2 + r4p**2)
    else:
        Sr = r1p**2 + r2p**2 + r4p**2 + r5p**2
        D = (r1p * r5p - r4p * r2p) ** 2
        Ty2 = (Sr - np.sqrt(max(Sr**2 - 4 * D, 0.0))) / (2 * D)
    far = int(np.argmax(Xd**2 + Yd**2))
    Ty = np.sqrt(Ty2)
    x = (r1p * P[far, 0] + r2p * P[far, 1] + Txp) * Ty
    y = (r4p * P[far, 0] + r5p * P[far, 1] + 1.0) * Ty
    if np.signbit(x) != np.signbit(Xd[far]) or np.signbit(y) != np.signbit(Yd[far]):
        Ty = -Ty
    r1, r2, Tx, r4, r5 = U[0] * Ty, U[1] * Ty, U[2] * Ty, U[3] * Ty, U[4] * Ty
    r3 = np.sqrt(max(1 - r1**2 - r2**2, 0.0))
    r6 = np.sqrt(max(1 - r4**2 - r5**2, 0.0))
    if not np.signbit(r1 * r4 + r2 * r5):
        r6 = -r6
    a, b = np.array([r1, r2, r3]), np.array([r4, r5, r6])
    R = np.stack([a, b, np.cross(a, b)])
    f, Tz = _approx_f_Tz(R, Ty, P, Yd)
    if f < 0:
        R[0, 2], R[1, 2], R[2, 0], R[2, 1] = -R[0, 2], -R[1, 2], -R[2, 0], -R[2, 1]
        f, Tz = _approx_f_Tz(R, Ty, P, Yd)
        if f < 0:
            raise DegenerateGeometryError("Tsai coplanar: f < 0 for both rotation solutions (a handedness problem "
                                          "with the data: check the world axes and the pixel axes)")
    return R, np.array([Tx, Ty, Tz]), f


def _noncoplanar_linear(P, Xd, Yd):
    xw, yw, zw = P.T
    M = np.stack([Yd * xw, Yd * yw, Yd * zw, Yd, -Xd * xw, -Xd * yw, -Xd * zw], -1)
    a = _lstsq(M, Xd, "non-coplanar radial alignment")
    Ty_abs = 1 / np.linalg.norm(a[4:7])
    far = int(np.argmax(Xd**2 + Yd**2))
    Ty = Ty_abs
    for _ in range(2):
        sx = np.linalg.norm(a[0:3]) * abs(Ty)
        r123 = a[0:3] * Ty / sx
        Tx = a[3] * Ty / sx
        r456 = a[4:7] * Ty
        x = r123 @ P[far] + Tx
        y = r456 @ P[far] + Ty
        if np.signbit(x) == np.signbit(Xd[far]) and np.signbit(y) == np.signbit(Yd[far]):
            break
        Ty = -Ty
    R = np.stack([r123, r456, np.cross(r123, r456)])
    U_, _, Vt = np.linalg.svd(R)
    R = U_ @ Vt                                   # nearest orthonormal matrix
    f, Tz = _approx_f_Tz(R, Ty, P, Yd)
    if f < 0:
        raise DegenerateGeometryError("Tsai non-coplanar: f < 0 (a handedness problem with the data: check the world "
                                      "axes and the pixel axes)")
    return R, np.array([Tx, Ty, Tz]), f, sx


# ------------------------------------------------------------------------------------------ nonlinear stages
def _problem(cam0: TsaiCamera, P, pixels):
    s = cam0.sensor
    px = np.asarray(pixels, float)

    def residuals(vals):
        x = vals["tsai"]
        Rx, Ry, Rz, Tx, Ty, Tz, k1, f, Cx, Cy, sx = x
        R, dR = _rot_and_derivatives(Rx, Ry, Rz)
        q = P @ R.T + np.array([Tx, Ty, Tz])
        xc, yc, zc = q.T
        Xu1, Yu1 = f * xc / zc, f * yc / zc
        Xd = s.dpx * (px[:, 0] - Cx) / sx
        Yd = s.dpy * (px[:, 1] - Cy)
        r2 = Xd**2 + Yd**2
        fac = 1 + k1 * r2
        Xu2, Yu2 = Xd * fac, Yd * fac
        n = len(P)
        J = np.zeros((n, 2, len(PARAMS)))
        # d(Xu1, Yu1)/dq
        dq = np.zeros((n, 2, 3))
        dq[:, 0, 0] = f / zc
        dq[:, 0, 2] = -f * xc / zc**2
        dq[:, 1, 1] = f / zc
        dq[:, 1, 2] = -f * yc / zc**2
        for i in range(3):
            J[:, :, i] = np.einsum("nij,nj->ni", dq, P @ dR[i].T)
        J[:, :, 3:6] = dq
        J[:, 0, 7] = xc / zc
        J[:, 1, 7] = yc / zc
        # minus d(Xu2, Yu2)
        J[:, 0, 6] = -Xd * r2
        J[:, 1, 6] = -Yd * r2
        a11 = fac + 2 * k1 * Xd**2
        a12 = 2 * k1 * Xd * Yd
        a22 = fac + 2 * k1 * Yd**2
        dXd_dCx, dYd_dCy, dXd_dsx = -s.dpx / sx, -s.dpy, -Xd / sx
        J[:, 0, 8] = -a11 * dXd_dCx
        J[:, 1, 8] = -a12 * dXd_dCx
        J[:, 0, 9] = -a12 * dYd_dCy
        J[:, 1, 9] = -a22 * dYd_dCy
        J[:, 0, 10] = -a11 * dXd_dsx
        J[:, 1, 10] = -a12 * dXd_dsx
        r = np.stack([Xu1 - Xu2, Yu1 - Yu2], -1)
        return r.reshape(-1), {"tsai": J.reshape(-1, len(PARAMS))}

    return Problem([Block("tsai", cam0.vector(), PARAMS)], residuals, row_dim=2)


def calibrate_tsai(points_world, pixels, sensor: TsaiSensor, center, sx: float = 1.0, *, optimize: str = "full",
                   coplanar: bool | None = None, solver: str = "lm", fix_center: bool = False) -> TsaiResult:
    """Tsai's calibration from point correspondences.

    Parameters
    ----------
    points_world : (N, 3) mm. For coplanar data every ``zw`` must be 0 (Willson's requirement).
    pixels : (N, 2) ``(Xf, Yf)``.
    sensor : the camera constants. center : ``(Cx, Cy)`` initial (and, below ``full``, fixed) image center.
    center : (Cx, Cy)
        Image center in frame-buffer px: the start of the ``full`` optimisation, held fixed otherwise.
    sx : horizontal scale factor (fixed for coplanar data; the non-coplanar linear stage estimates it).
    optimize : ``none`` (linear stages only), ``basic`` (f, Tz, κ1) or ``full`` (everything).
    coplanar : force the variant; default: coplanar when every ``zw`` is 0.
    solver : str, default ``"lm"``
        The engine's solver for the nonlinear stages (``lm`` or ``scipy``).
    fix_center : bool, default False
        Hold ``Cx, Cy`` at ``center`` in the ``full`` step too (every other parameter free): the fair
        full optimisation when the image center is known, as in Echigo's simulation.

    Returns
    -------
    TsaiResult
    """
    P = np.asarray(points_world, float)
    px = np.asarray(pixels, float)
    if P.ndim != 2 or P.shape[1] != 3 or px.shape != (len(P), 2):
        raise ShapeError(f"expected (N, 3) world points and (N, 2) pixels, got {P.shape} and {px.shape}")
    if optimize not in OPTIMIZE:
        raise SightlineError(f"optimize must be one of {', '.join(OPTIMIZE)}, got {optimize!r}")
    planar = bool(np.all(P[:, 2] == 0))
    if coplanar is None:
        coplanar = planar
    if coplanar and not planar:
        raise DegenerateGeometryError("coplanar Tsai calibration needs every world point on z = 0")
    need = 5 if coplanar else 7
    if len(P) < need + 1:
        raise DegenerateGeometryError(f"Tsai's {'coplanar' if coplanar else 'non-coplanar'} method needs more than "
                                      f"{need} points, got {len(P)}")
    if not coplanar:
        Q = P - P.mean(0)
        sv = np.linalg.svd(Q, compute_uv=False)
        if sv[2] < 1e-6 * sv[0]:
            raise DegenerateGeometryError("the points are coplanar: use the coplanar variant (world z = 0)")
    Cx, Cy = map(float, center)
    Xd, Yd = _distorted_sensor(px, sensor, Cx, Cy, sx)
    if coplanar:
        R, T, f = _coplanar_linear(P, Xd, Yd)
    else:
        R, T, f, sx = _noncoplanar_linear(P, Xd, Yd)
    Rx, Ry, Rz = euler_from_matrix(R, "tsai")
    cam = TsaiCamera(sensor, Cx, Cy, float(sx), float(f), 0.0, *map(float, T), float(Rx), float(Ry), float(Rz))
    initial = cam
    std = {k: 0.0 for k in PARAMS}
    it, ok = 0, True
    prob = _problem(cam, P, px)
    res = None
    if optimize in ("basic", "full"):
        res = prob.solve(fix=[k for k in PARAMS if k not in ("f", "Tz", "kappa1")], solver=solver)
        cam = cam.with_vector(res.values["tsai"])
        it += res.iterations
    if optimize == "full":
        fix = ["sx"] if coplanar else []
        if fix_center:
            fix += ["Cx", "Cy"]
        res = prob.solve(fix=fix, values={"tsai": cam.vector()}, solver=solver)
        cam = cam.with_vector(res.values["tsai"])
        it += res.iterations
    if res is not None:
        std = dict(zip(PARAMS, map(float, res.std["tsai"])))
        ok = res.converged
        rms_mm = float(np.sqrt(np.sum(res.residuals**2) / len(P)))
    else:
        r, _ = prob.residuals({"tsai": cam.vector()})
        rms_mm = float(np.sqrt(np.sum(r**2) / len(P)))
    if not (cam.f > 0 and np.all(P @ cam.R[2] + cam.Tz > 0)):
        raise DegenerateGeometryError("Tsai: the solution puts points behind the camera (f or Tz ≤ 0)")
    r, rms, mean, mx = pixel_errors(cam, P, px)
    return TsaiResult(cam, coplanar, optimize, rms, mean, mx, rms_mm, r, std, it, ok, initial, res)


def camera_from_parameters(d: dict, sensor: TsaiSensor) -> TsaiCamera:
    """A :class:`TsaiCamera` from a dict with Willson's names (Cx Cy sx f kappa1 Tx Ty Tz Rx Ry Rz).

    Parameters
    ----------
    d : dict
    sensor : TsaiSensor

    Returns
    -------
    TsaiCamera
    """
    try:
        return TsaiCamera(sensor, *(float(d[k]) for k in ("Cx", "Cy", "sx", "f", "kappa1", "Tx", "Ty", "Tz",
                                                            "Rx", "Ry", "Rz")))
    except KeyError as e:
        raise SightlineError(f"Tsai parameters: missing {e}") from None


__all__ = ["TsaiSensor", "TsaiCamera", "TsaiResult", "calibrate_tsai", "pixel_errors", "camera_from_parameters",
           "PARAMS"]
