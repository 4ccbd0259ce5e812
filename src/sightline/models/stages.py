"""The stages a camera model is built from.

A pixel is made from a camera-frame point ``q`` in four steps::

    q (3) --projection--> x (2) --distortion--> x_d (2) --sensor--> x_s (2) --intrinsics--> (u, v)

* projection: the pinhole ``x = (q_x / q_z, q_y / q_z)`` (normalized image coordinates), or any
  :class:`~sightline.models.protocols.Projection` (the fisheyes of :mod:`sightline.models.fisheye`);
* distortion: OpenCV's radial–tangential (and rational) model on normalized coordinates;
* sensor: identity here; the tilted-sensor (Scheimpflug) stage plugs in at this point, as in
  OpenCV's ``CALIB_TILTED_MODEL`` which tilts after distortion;
* intrinsics: ``u = fx x_s + skew y_s + cx``, ``v = fy y_s + cy``.

Each parametrised stage maps (..., 2) → (..., 2) and returns its Jacobians with respect to its input
(..., 2, 2) and its own parameters (..., 2, k), in the order of ``names``. A stage also inverts
itself (``inverse``), exactly or iteratively. The projection maps (..., 3) → (..., 2) with
Jacobians (..., 2, 3) and (..., 2, k), and inverts to unit rays (..., 3). The protocols are in
:mod:`sightline.models.protocols`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.models.protocols import Distortion, PlaneStage, Projection, Sensor

#: every distortion coefficient the OpenCV-compatible stage knows, in OpenCV's order
OPENCV_DISTORTION_ORDER = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def pinhole_project(q):
    """Normalized coordinates (..., 2) and their Jacobian (..., 2, 3) w.r.t. camera points q (..., 3).

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Camera-frame points (any length unit); ``q_z = 0`` gives inf / NaN.

    Returns
    -------
    x : ndarray, shape (..., 2)
        Normalized image coordinates ``(q_x / q_z, q_y / q_z)`` (dimensionless).
    J : ndarray, shape (..., 2, 3)
        ``dx/dq`` (per unit of ``q``).
    """
    q = np.asarray(q, float)
    z = q[..., 2]
    iz = 1.0 / z
    x = q[..., 0] * iz
    y = q[..., 1] * iz
    zero = np.zeros_like(z)
    J = np.stack([np.stack([iz, zero, -x * iz], -1), np.stack([zero, iz, -y * iz], -1)], -2)
    return np.stack([x, y], -1), J


@dataclass(frozen=True)
class Pinhole(Projection):
    """The perspective projection ``x = (q_x / q_z, q_y / q_z)``, no parameters; visible where ``q_z > 0``."""

    names: tuple[str, ...] = ()

    def forward(self, q, p):
        """Normalized coordinates ``(q_x / q_z, q_y / q_z)`` and Jacobians (:func:`pinhole_project`); see
        :meth:`.Projection.forward`."""
        x, J = pinhole_project(q)
        return x, J, np.zeros(x.shape[:-1] + (2, 0))

    def visible(self, q, p):
        """``q_z > 0``; see :meth:`.Projection.visible`."""
        return np.asarray(q)[..., 2] > 0

    def inverse(self, x, p):
        """Unit rays ``(x, y, 1) / |(x, y, 1)|``; see :meth:`.Projection.inverse`."""
        ray = np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)
        return ray / np.linalg.norm(ray, axis=-1, keepdims=True)


@dataclass(frozen=True)
class NoDistortion(Distortion):
    """The identity distortion stage (no coefficients), for projections that model the lens themselves."""

    names: tuple[str, ...] = ()

    def forward(self, x, p):
        """The identity: ``x``, the unit Jacobian and an empty (..., 2, 0); see :meth:`.PlaneStage.forward`."""
        x = np.asarray(x, float)
        return x, np.broadcast_to(np.eye(2), x.shape[:-1] + (2, 2)), np.zeros(x.shape[:-1] + (2, 0))

    def inverse(self, xd, p):
        """The identity (a copy); see :meth:`.PlaneStage.inverse`."""
        return np.asarray(xd, float).copy()


@dataclass(frozen=True)
class Intrinsics(PlaneStage):
    """Affine pixel mapping: ``u = fx x + skew y + cx``, ``v = fy y + cy``.

    Parameters
    ----------
    names : tuple of str, optional
        The parameter names, in the order of ``p``: ``fx fy cx cy skew`` (pixels).
    """

    names: tuple[str, ...] = ("fx", "fy", "cx", "cy", "skew")

    def forward(self, x, p):
        """Pixels from sensor-plane normalized coordinates; J_x in pixels per normalized unit; see
        :meth:`.PlaneStage.forward`."""
        fx, fy, cx, cy, s = p
        u = fx * x[..., 0] + s * x[..., 1] + cx
        v = fy * x[..., 1] + cy
        shape = x.shape[:-1]
        Jx = np.zeros(shape + (2, 2))
        Jx[..., 0, 0] = fx
        Jx[..., 0, 1] = s
        Jx[..., 1, 1] = fy
        Jp = np.zeros(shape + (2, 5))
        Jp[..., 0, 0] = x[..., 0]
        Jp[..., 1, 1] = x[..., 1]
        Jp[..., 0, 2] = 1.0
        Jp[..., 1, 3] = 1.0
        Jp[..., 0, 4] = x[..., 1]
        return np.stack([u, v], -1), Jx, Jp

    def inverse(self, uv, p):
        """Sensor-plane normalized coordinates of pixels (exact); see :meth:`.PlaneStage.inverse`."""
        fx, fy, cx, cy, s = p
        y = (uv[..., 1] - cy) / fy
        x = (uv[..., 0] - cx - s * y) / fx
        return np.stack([x, y], -1)


@dataclass(frozen=True)
class RadTanDistortion(Distortion):
    """OpenCV's distortion with a chosen subset of ``k1 k2 p1 p2 k3 k4 k5 k6`` active.

    ``x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶) + 2 p1 x y + p2 (r² + 2x²)``,
    ``y_d = y (…) + p1 (r² + 2y²) + 2 p2 x y``, with ``r² = x² + y²`` — exactly ``cv::projectPoints``.
    Inactive coefficients are zero.

    Parameters
    ----------
    names : tuple of str, optional
        The active coefficients, a subset of ``OPENCV_DISTORTION_ORDER`` in any order (the order of ``p``).
    """

    names: tuple[str, ...] = ("k1", "k2", "p1", "p2", "k3")

    def _full(self, p):
        c = dict.fromkeys(OPENCV_DISTORTION_ORDER, 0.0)
        c.update(zip(self.names, p))
        return c

    def forward(self, x, p):
        """Distort normalized coordinates, with Jacobians; see :meth:`.PlaneStage.forward`."""
        return self._distort(x, p, True)

    def _distort(self, x, p, params):
        """:meth:`forward`; ``params`` False: ``(xd, Jx, None)``, without the parameter Jacobian."""
        c = self._full(p)
        k1, k2, p1, p2, k3, k4, k5, k6 = (c[n] for n in OPENCV_DISTORTION_ORDER)
        X, Y = x[..., 0], x[..., 1]
        r2 = X * X + Y * Y
        r4 = r2 * r2
        r6 = r4 * r2
        num = 1 + k1 * r2 + k2 * r4 + k3 * r6
        den = 1 + k4 * r2 + k5 * r4 + k6 * r6
        rad = num / den
        xd = X * rad + 2 * p1 * X * Y + p2 * (r2 + 2 * X * X)
        yd = Y * rad + p1 * (r2 + 2 * Y * Y) + 2 * p2 * X * Y
        # d rad / d r2
        dnum = k1 + 2 * k2 * r2 + 3 * k3 * r4
        dden = k4 + 2 * k5 * r2 + 3 * k6 * r4
        drad = (dnum * den - num * dden) / (den * den)
        Jx = np.empty(x.shape[:-1] + (2, 2))
        Jx[..., 0, 0] = rad + X * drad * 2 * X + 2 * p1 * Y + p2 * 6 * X
        Jx[..., 0, 1] = X * drad * 2 * Y + 2 * p1 * X + p2 * 2 * Y
        Jx[..., 1, 0] = Y * drad * 2 * X + p1 * 2 * X + 2 * p2 * Y
        Jx[..., 1, 1] = rad + Y * drad * 2 * Y + p1 * 6 * Y + 2 * p2 * X
        if not params:
            return np.stack([xd, yd], -1), Jx, None
        cols = {
            "k1": (X * r2 / den, Y * r2 / den),
            "k2": (X * r4 / den, Y * r4 / den),
            "k3": (X * r6 / den, Y * r6 / den),
            "k4": (-X * rad * r2 / den, -Y * rad * r2 / den),
            "k5": (-X * rad * r4 / den, -Y * rad * r4 / den),
            "k6": (-X * rad * r6 / den, -Y * rad * r6 / den),
            "p1": (2 * X * Y, r2 + 2 * Y * Y),
            "p2": (r2 + 2 * X * X, 2 * X * Y),
        }
        Jp = np.empty(x.shape[:-1] + (2, len(self.names)))
        for i, n in enumerate(self.names):
            Jp[..., 0, i], Jp[..., 1, i] = cols[n]
        return np.stack([xd, yd], -1), Jx, Jp

    def inverse(self, xd, p, iterations: int = 50, tol: float = 1e-15):
        """Undistort by Newton's method on the 2×2 system; NaN where it does not converge.

        Parameters
        ----------
        xd : array_like, shape (..., 2)
            Distorted normalized coordinates (dimensionless).
        p : array_like, shape (k,)
            The active coefficients, in the order of ``names``.
        iterations : int, optional
            Most Newton steps.
        tol : float, optional
            Relative step size at which a point counts as converged.

        Returns
        -------
        ndarray, shape (..., 2)
            Undistorted normalized coordinates; NaN where Newton's method did not converge, the Jacobian is not
            positive or the root lies past the fold of the radial map.
        """
        xd = np.asarray(xd, float)
        if not self.names or not np.any(np.asarray(p) != 0):
            return xd.copy()
        flat = xd.reshape(-1, 2)
        x = flat.copy()
        todo = np.arange(len(x))                       # the points not converged yet: only they take more steps
        for _ in range(iterations):
            xa, ta = x[todo], flat[todo]
            f, J, _ = self._distort(xa, p, False)
            r = f - ta
            det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                dx0 = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
                dx1 = (-J[..., 1, 0] * r[..., 0] + J[..., 0, 0] * r[..., 1]) / det
            step = np.stack([dx0, dx1], -1)
            xa = xa - step
            x[todo] = xa
            todo = todo[~(np.abs(step).max(-1) <= tol * (1 + np.abs(xa).max(-1)))]
            if not len(todo):
                break
        x = x.reshape(xd.shape)
        f, J, _ = self._distort(x, p, False)
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        # A root past the fold of the radial map r·rad(r²) is not a preimage of the ray: where rad < 0 the point
        # is mirrored through the center, and there det J can still be > 0 (two negative factors). Keep only
        # roots where the radial factor and the radial map's slope d(r·rad)/dr = rad + 2 r² rad' are positive.
        c = self._full(p)
        r2 = (x * x).sum(-1)
        num = 1 + c["k1"] * r2 + c["k2"] * r2**2 + c["k3"] * r2**3
        den = 1 + c["k4"] * r2 + c["k5"] * r2**2 + c["k6"] * r2**3
        dnum = c["k1"] + 2 * c["k2"] * r2 + 3 * c["k3"] * r2**2
        dden = c["k4"] + 2 * c["k5"] * r2 + 3 * c["k6"] * r2**2
        with np.errstate(invalid="ignore"):
            rad = num / den
            slope = rad + 2 * r2 * (dnum * den - num * dden) / (den * den)
            folded = ~((den > 0) & (rad > 0) & (slope > 0))
        bad = (~np.isfinite(x).all(-1) | (np.abs(f - xd).max(-1) > 1e-9 * (1 + np.abs(xd).max(-1))) | (det <= 0)
               | folded)
        x[bad] = np.nan
        return x


@dataclass(frozen=True)
class IdentitySensor(Sensor):
    """An untilted sensor: the stage the Scheimpflug (tilted-sensor) model replaces; no parameters."""

    names: tuple[str, ...] = ()

    def forward(self, x, p):
        """The identity, with the unit Jacobian and an empty parameter Jacobian; see :meth:`.PlaneStage.forward`."""
        J = np.broadcast_to(np.eye(2), x.shape[:-1] + (2, 2))
        return x, J, np.zeros(x.shape[:-1] + (2, 0))

    def inverse(self, x, p):
        """The identity (a copy); see :meth:`.PlaneStage.inverse`."""
        return np.asarray(x, float).copy()


# ---------------------------------------------------------------------------------------------- tilted sensors
#: OpenCV's full 14-coefficient vector (``CALIB_TILTED_MODEL``): k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 τx τy
OPENCV_TILTED_ORDER = OPENCV_DISTORTION_ORDER + ("s1", "s2", "s3", "s4", "tau_x", "tau_y")


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]), np.array([[0.0, 0, 0], [0, -s, -c], [0, c, -s]])


def _rot_y(b):
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]]), np.array([[-s, 0, c], [0, 0.0, 0], [-c, 0, -s]])


def _apply_homography(x, H, dH):
    """``x_s = dehom(H [x, y, 1])`` (..., 2) with Jacobians w.r.t. x (..., 2, 2) and the k parameters of dH (k, 3, 3)."""
    xh = np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)
    v = xh @ H.T
    iw = 1.0 / v[..., 2]
    out = v[..., :2] * iw[..., None]
    # d out / d v  (..., 2, 3)
    D = np.zeros(x.shape[:-1] + (2, 3))
    D[..., 0, 0] = iw
    D[..., 1, 1] = iw
    D[..., :, 2] = -out * iw[..., None]
    Jx = D @ H[:, :2]
    Jp = np.stack([np.einsum("...ij,...j->...i", D, xh @ d.T) for d in dH], axis=-1) if len(dH) else \
        np.zeros(x.shape[:-1] + (2, 0))
    return out, Jx, Jp


@dataclass(frozen=True)
class OpenCVTilt(Sensor):
    """OpenCV's tilted sensor (``CALIB_TILTED_MODEL``), applied after distortion, before the camera matrix.

    ``x_s = dehom(T(τx, τy) [x_d, y_d, 1])`` with ``T = P_z R``, ``R = R_y(τy) R_x(τx)`` in OpenCV's
    sign convention (``R_x = [[1,0,0],[0,c,s],[0,-s,c]]``, ``R_y = [[c,0,-s],[0,1,0],[s,0,c]]``) and
    ``P_z = [[R22, 0, -R02], [0, R22, -R12], [0, 0, 1]]`` — ``computeTiltProjectionMatrix`` of OpenCV.
    Angles in radians.

    Parameters
    ----------
    names : tuple of str, optional
        The parameter names, ``tau_x tau_y`` (radians).
    """

    names: tuple[str, ...] = ("tau_x", "tau_y")

    @staticmethod
    def matrices(p):
        """T (3, 3) and dT/dτx, dT/dτy (2, 3, 3).

        Parameters
        ----------
        p : array_like, shape (2,)
            ``(τx, τy)`` in radians.

        Returns
        -------
        T : ndarray, shape (3, 3)
            The tilt homography.
        dT : ndarray, shape (2, 3, 3)
            Its derivatives w.r.t. τx and τy (per radian).
        """
        tx, ty = p
        Rx, dRx = _rot_x(tx)
        Ry, dRy = _rot_y(ty)
        # OpenCV's rotations are the transposes (inverse sense) of the active ones above
        Rx, dRx, Ry, dRy = Rx.T, dRx.T, Ry.T, dRy.T
        R = Ry @ Rx
        dR = (Ry @ dRx, dRy @ Rx)

        def pz(M):
            return np.array([[M[2, 2], 0, -M[0, 2]], [0, M[2, 2], -M[1, 2]], [0, 0, 0.0]])

        P = pz(R)
        P[2, 2] = 1.0
        T = P @ R
        dT = np.stack([pz(d) @ R + P @ d for d in dR])
        return T, dT

    def forward(self, x, p):
        """Apply the tilt homography ``T``, with Jacobians (``J_p`` columns ``tau_x tau_y``); see
        :meth:`.PlaneStage.forward`."""
        T, dT = self.matrices(p)
        return _apply_homography(np.asarray(x, float), T, dT)

    def inverse(self, xs, p):
        """Apply ``T⁻¹`` (exact); see :meth:`.PlaneStage.inverse`."""
        T, _ = self.matrices(p)
        out, _, _ = _apply_homography(np.asarray(xs, float), np.linalg.inv(T), ())
        return out


@dataclass(frozen=True)
class ScheimpflugTilt(Sensor):
    """The Scheimpflug sensor of Steger/Walch et al. (paper 003 §3.2), in normalized units.

    A sensor point ``(a, b)`` (pixels, relative to the principal point ``(cx, cy)``) lies at
    ``R_S [a, b, 0]ᵀ + (0, 0, f)ᵀ`` in the camera frame, ``R_S = R_x(αS) R_y(βS)`` (active rotations
    about the tilted sensor's x then y axis, radians). Its ray meets the perpendicular plane ``z = f``
    at ``f · dehom(M [a/f, b/f, 1])`` with ``M = [r1 r2 e3]`` (the first two columns of ``R_S`` and the
    optical axis). So, on normalized coordinates, the stage is the homography
    ``x_s = dehom(M⁻¹ [x, y, 1])``, followed by ``u = f x_s + cx`` (the intrinsics stage).

    Parameters
    ----------
    names : tuple of str, optional
        The parameter names ``alpha_s beta_s``: the tilt αS about the sensor's x axis and βS about its y axis
        (radians).
    """

    names: tuple[str, ...] = ("alpha_s", "beta_s")

    @staticmethod
    def matrices(p):
        """M (3, 3) and dM/dαS, dM/dβS (2, 3, 3).

        ``M`` maps the tilted sensor to the perpendicular plane; :meth:`forward` applies its inverse.

        Parameters
        ----------
        p : array_like, shape (2,)
            The tilt angles ``(αS, βS)``, radians.

        Returns
        -------
        M : ndarray, shape (3, 3)
            ``[r1 r2 e3]``.
        dM : ndarray, shape (2, 3, 3)
            Its derivatives w.r.t. αS and βS (per radian).
        """
        a, b = p
        Rx, dRx = _rot_x(a)
        Ry, dRy = _rot_y(b)
        R = Rx @ Ry
        M = R.copy()
        M[:, 2] = (0.0, 0.0, 1.0)
        dM = np.stack([dRx @ Ry, Rx @ dRy])
        dM[:, :, 2] = 0.0
        return M, dM

    def forward(self, x, p):
        """Apply ``M⁻¹``: perpendicular plane → tilted sensor, with Jacobians; see :meth:`.PlaneStage.forward`."""
        M, dM = self.matrices(p)
        Mi = np.linalg.inv(M)
        dMi = np.stack([-Mi @ d @ Mi for d in dM])
        return _apply_homography(np.asarray(x, float), Mi, dMi)

    def inverse(self, xs, p):
        """Apply ``M`` (exact): tilted sensor → perpendicular plane; see :meth:`.PlaneStage.inverse`."""
        M, _ = self.matrices(p)
        out, _, _ = _apply_homography(np.asarray(xs, float), M, ())
        return out

    @staticmethod
    def equivalent_pinhole(fx, fy, cx, cy, alpha_s, beta_s):
        """The untilted pinhole that projects exactly like the tilted sensor when there is no distortion.

        The sensor plane through ``(0, 0, f)`` with normal ``n = R_S e3`` is a plane at distance
        ``f n_z`` from the center of projection whose pixel axes are ``R_S e1, R_S e2``; so
        ``K M⁻¹ = K' R_Sᵀ`` exactly, with ``K'`` zero-skew: ``fx' = fx R33``, ``fy' = fy R33``,
        ``cx' = cx − fx R31``, ``cy' = cy − fy R32`` (``R3j`` the last row of ``R_S``), in a camera
        frame rotated by ``R_Sᵀ``. A camera rotation is absorbed by every view's pose, so without
        distortion the tilt is not observable at all: only ``(fx', fy', cx', cy')`` are, and the
        tilt is fixed only through the distortion, which is centered on ``(cx, cy)``.

        Returns ``(fx', fy', cx', cy')``, ``R_S`` (3, 3) and the Jacobian (4, 6) of the four w.r.t.
        ``(fx, fy, cx, cy, αS, βS)``.

        Parameters
        ----------
        fx, fy, cx, cy : float
            The tilted camera's focal lengths and principal point (pixels).
        alpha_s, beta_s : float
            The sensor tilt angles (radians).

        Returns
        -------
        pinhole : ndarray, shape (4,)
            ``(fx', fy', cx', cy')`` in pixels.
        R_S : ndarray, shape (3, 3)
            The sensor rotation.
        J : ndarray, shape (4, 6)
            ``d pinhole / d (fx, fy, cx, cy, αS, βS)`` (angles per radian).
        """
        Rx, dRx = _rot_x(alpha_s)
        Ry, dRy = _rot_y(beta_s)
        R = Rx @ Ry
        r3, da, db = R[2], (dRx @ Ry)[2], (Rx @ dRy)[2]
        out = np.array([fx * r3[2], fy * r3[2], cx - fx * r3[0], cy - fy * r3[1]])
        J = np.zeros((4, 6))
        J[0, 0], J[1, 1] = r3[2], r3[2]
        J[2, 0], J[3, 1] = -r3[0], -r3[1]
        J[2, 2], J[3, 3] = 1.0, 1.0
        J[0, 4:] = fx * np.array([da[2], db[2]])
        J[1, 4:] = fy * np.array([da[2], db[2]])
        J[2, 4:] = -fx * np.array([da[0], db[0]])
        J[3, 4:] = -fy * np.array([da[1], db[1]])
        return out, R, J


@dataclass(frozen=True)
class PerpendicularPlaneDistortion(Distortion):
    """Paper 003's distortion on the perpendicular plane, which maps the *measured* point to the ideal one.

    The paper back-projects a pixel through the tilted sensor to the perpendicular plane (``x̃``) and
    corrects it there: ``x = x̃ (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x̃ ỹ + p2 (r² + 2x̃²)``,
    ``y = ỹ (…) + p1 (r² + 2ỹ²) + 2 p2 x̃ ỹ`` (OpenCV's tangential convention), here on *normalized*
    coordinates: ``r² = (x̃² + ỹ²) / f²`` with ``x̃`` in pixels (the paper prints ``/f``, which is not
    dimensionless). The polynomial is the undistortion map, so :meth:`inverse` evaluates it and
    :meth:`forward` (ideal → measured, needed to project) inverts it by Newton's method, with Jacobians
    from the implicit function theorem: ``dx̃/dx = J⁻¹``, ``dx̃/dk = −J⁻¹ ∂D/∂k`` (J = ∂D/∂x̃ at x̃).
    NaN where the polynomial has no admissible preimage (past its fold).

    Parameters
    ----------
    names : tuple of str, optional
        The active coefficients, a subset of ``k1 k2 k3 p1 p2`` (the order of ``p``).
    """

    names: tuple[str, ...] = ("k1", "k2", "k3", "p1", "p2")

    @property
    def _poly(self):
        return RadTanDistortion(self.names)

    def forward(self, x, p):
        """Measured from ideal coordinates by Newton's method, with implicit-function Jacobians; NaN past
        the fold; see :meth:`.PlaneStage.forward`."""
        x = np.asarray(x, float)
        poly = self._poly
        xt = poly.inverse(x, p)
        _, J, Jp = poly.forward(xt, p)
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            Ji = np.stack([np.stack([J[..., 1, 1], -J[..., 0, 1]], -1),
                           np.stack([-J[..., 1, 0], J[..., 0, 0]], -1)], -2) / det[..., None, None]
        return xt, Ji, -(Ji @ Jp)

    def inverse(self, xt, p):
        """Ideal from measured coordinates: the paper's polynomial, evaluated; NaN where its Jacobian is not
        positive; see :meth:`.PlaneStage.inverse`."""
        xt = np.asarray(xt, float)
        x, J, _ = self._poly.forward(xt, p)
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        x = x.copy()
        x[~(det > 0)] = np.nan
        return x
