"""Wide-angle stages: the equidistant projection, Kannala–Brandt's polynomial, and the double sphere.

* ``fisheye`` (OpenCV's ``cv2.fisheye``, Kannala–Brandt with k1–k4) = :class:`Equidistant`
  projection + :class:`KannalaBrandtDistortion`. The equidistant projection maps a point at angle
  ``θ`` from the optical axis to ``x = θ (q_x, q_y) / ρ`` (``ρ = √(q_x² + q_y²)``), so ``|x| = θ``;
  the distortion scales it radially, ``x_d = x (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``, which is
  OpenCV's ``θ_d = θ (1 + k1 θ² + …)`` along the same direction. With the intrinsics stage
  ``u = fx x_d + skew y_d + cx`` this is ``cv2.fisheye.projectPoints`` with ``alpha = skew / fx``.
  Unlike OpenCV's ``θ = atan(r)`` (defined for ``q_z > 0`` only) the angle is ``atan2(ρ, q_z)``, so
  points beyond 90° project too.
* ``ds`` (Usenko, Demmel, Cremers, "The Double Sphere Camera Model", 3DV 2018; Kalibr's ``ds``) =
  :class:`DoubleSphere` projection with parameters ``xi`` (ξ) and ``alpha`` (α), no distortion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.models.protocols import Distortion, Projection


# ---------------------------------------------------------------------------------------------- equidistant
@dataclass(frozen=True)
class Equidistant(Projection):
    """The equidistant projection ``x = θ (q_x, q_y) / ρ``, ``θ = atan2(ρ, q_z)``; no parameters.

    Visible everywhere except on the negative optical axis (``θ = π``, where the direction is
    undefined) and at the center of projection.
    """

    names: tuple[str, ...] = ()

    def forward(self, q, p):
        """Normalized equidistant coordinates ``θ (q_x, q_y) / ρ`` and their Jacobians; see
        :meth:`.Projection.forward`."""
        q = np.asarray(q, float)
        X, Y, Z = q[..., 0], q[..., 1], q[..., 2]
        rho2 = X * X + Y * Y
        rho = np.sqrt(rho2)
        d2 = rho2 + Z * Z
        theta = np.arctan2(rho, Z)
        on_axis = rho == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            safe = np.where(on_axis, 1.0, rho)
            s = np.where(on_axis, 1.0 / Z, theta / safe)
            # c = (ds/dρ) / ρ = (z/d² − s) / ρ², with its limit −2 / (3 z³) on the axis
            c = np.where(on_axis, -2.0 / (3.0 * Z**3), (Z / np.where(d2 > 0, d2, 1.0) - s) / np.where(on_axis, 1.0, rho2))
            J = np.empty(q.shape[:-1] + (2, 3))
            J[..., 0, 0] = s + X * X * c
            J[..., 0, 1] = X * Y * c
            J[..., 0, 2] = -X / d2
            J[..., 1, 0] = X * Y * c
            J[..., 1, 1] = s + Y * Y * c
            J[..., 1, 2] = -Y / d2
        return np.stack([s * X, s * Y], -1), J, np.zeros(q.shape[:-1] + (2, 0))

    def visible(self, q, p):
        """Points off the negative optical axis and off the center; see :meth:`.Projection.visible`."""
        q = np.asarray(q, float)
        return (q[..., 0] * q[..., 0] + q[..., 1] * q[..., 1] > 0) | (q[..., 2] > 0)

    def inverse(self, x, p):
        """Unit rays ``(sin θ · x / θ, cos θ)`` with ``θ = |x|``; NaN for ``θ > π``; see :meth:`.Projection.inverse`."""
        x = np.asarray(x, float)
        theta = np.sqrt((x * x).sum(-1))
        sinc = np.sinc(theta / np.pi)                   # sin θ / θ, 1 at θ = 0
        ray = np.concatenate([x * sinc[..., None], np.cos(theta)[..., None]], axis=-1)
        ray[~(theta <= np.pi)] = np.nan
        return ray


# ---------------------------------------------------------------------------------------------- Kannala–Brandt
@dataclass(frozen=True)
class KannalaBrandtDistortion(Distortion):
    """OpenCV's fisheye polynomial on equidistant coordinates: ``x_d = x (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``.

    ``θ = |x|`` is the angle from the optical axis (the :class:`Equidistant` projection comes first).
    Invertible for ``θ ≤ θ_max``, the first angle where ``dθ_d/dθ = 1 + 3 k1 θ² + … + 9 k4 θ⁸``
    reaches 0 (capped at π); :meth:`inverse` is NaN beyond ``θ_d(θ_max)``.

    Parameters
    ----------
    names : tuple of str, optional
        The active coefficients, ``k1 k2 k3 k4`` (dimensionless, per power of θ in radians), the order of ``p``.
    """

    names: tuple[str, ...] = ("k1", "k2", "k3", "k4")

    @staticmethod
    def max_angle(p) -> float:
        """``θ_max``: the largest angle up to which ``θ_d(θ)`` increases (≤ π).

        Parameters
        ----------
        p : (4,) array
            k1 k2 k3 k4.

        Returns
        -------
        float
        """
        k1, k2, k3, k4 = (float(v) for v in p)
        roots = np.roots([9 * k4, 7 * k3, 5 * k2, 3 * k1, 1.0])   # in s = θ²; np.roots drops leading zeros
        s = [r.real for r in roots if abs(r.imag) <= 1e-9 * abs(r) and r.real > 0]
        return float(min([np.pi] + [np.sqrt(v) for v in s]))

    def forward(self, x, p):
        """Distorted coordinates and their Jacobians: ``J_x = g I + 2 g' x xᵀ`` with ``g = 1 + k1 θ² + …``,
        ``g' = dg/dθ²``; ``J_p`` columns ``x θ^{2i}``, i = 1..4; see :meth:`.PlaneStage.forward`."""
        k1, k2, k3, k4 = p
        x = np.asarray(x, float)
        X, Y = x[..., 0], x[..., 1]
        t2 = X * X + Y * Y
        t4 = t2 * t2
        t6 = t4 * t2
        t8 = t4 * t4
        g = 1 + k1 * t2 + k2 * t4 + k3 * t6 + k4 * t8
        dg = k1 + 2 * k2 * t2 + 3 * k3 * t4 + 4 * k4 * t6
        Jx = np.empty(x.shape[:-1] + (2, 2))
        Jx[..., 0, 0] = g + 2 * dg * X * X
        Jx[..., 0, 1] = 2 * dg * X * Y
        Jx[..., 1, 0] = Jx[..., 0, 1]
        Jx[..., 1, 1] = g + 2 * dg * Y * Y
        Jp = np.empty(x.shape[:-1] + (2, 4))
        for i, t in enumerate((t2, t4, t6, t8)):
            Jp[..., 0, i] = X * t
            Jp[..., 1, i] = Y * t
        return np.stack([X * g, Y * g], -1), Jx, Jp

    def inverse(self, xd, p, iterations: int = 100, tol: float = 1e-15):
        """Undistort: Newton on ``θ (1 + k1 θ² + …) = θ_d``, kept inside its bracket (bisection fallback).

        Parameters
        ----------
        xd : (..., 2) array
            Distorted coordinates (``|x_d| = θ_d``).
        p : (4,) array
            k1 k2 k3 k4.
        iterations : int
            At most this many steps.
        tol : float
            Relative step at which a point has converged.

        Returns
        -------
        (..., 2) array
            ``θ x_d / θ_d``; NaN where ``θ_d > θ_d(θ_max)`` (no preimage on the monotonic branch).
        """
        xd = np.asarray(xd, float)
        k1, k2, k3, k4 = (float(v) for v in p)
        td = np.sqrt((xd * xd).sum(-1))
        if not np.any(np.asarray(p) != 0):
            return xd.copy()

        def f(t):
            t2 = t * t
            return t * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

        def df(t):
            t2 = t * t
            return 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))

        t_max = self.max_angle(p)
        ok = np.isfinite(td) & (td <= f(t_max))
        lo = np.zeros_like(td)
        hi = np.full_like(td, t_max)
        t = np.where(ok, np.minimum(td, t_max), 0.0)
        done = ~ok
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for _ in range(iterations):
                r = f(t) - td
                lo = np.where(r < 0, t, lo)
                hi = np.where(r > 0, t, hi)
                tn = t - r / df(t)
                out = ~((tn >= lo) & (tn <= hi))
                tn = np.where(out, 0.5 * (lo + hi), tn)
                step = np.abs(tn - t)
                t = np.where(done, t, tn)
                done |= step <= tol * (1 + t)
                if done.all():
                    break
            good = ok & (np.abs(f(t) - td) <= 1e-12 * (1 + td))
            scale = np.where(td > 0, t / np.where(td > 0, td, 1.0), 1.0)
        x = xd * scale[..., None]
        x[~good] = np.nan
        return x


# ---------------------------------------------------------------------------------------------- double sphere
@dataclass(frozen=True)
class DoubleSphere(Projection):
    """Usenko et al.'s double-sphere projection (parameters ``xi`` = ξ, ``alpha`` = α).

    ``d1 = |q|``, ``k = ξ d1 + q_z``, ``d2 = √(q_x² + q_y² + k²)``, ``x = (q_x, q_y) / (α d2 + (1 − α) k)``
    (paper eq. 40–43, before the intrinsics). Visible where ``q_z > −w2 d1`` with
    ``w1 = α / (1 − α)`` if α ≤ ½ else ``(1 − α) / α`` and ``w2 = (w1 + ξ) / √(2 w1 ξ + ξ² + 1)``
    (eq. 44–45); the closed-form inverse (eq. 46–50) is valid for ``r² ≤ 1 / (2α − 1)`` when α > ½.
    ξ = α = 0 is the pinhole.

    Parameters
    ----------
    names : tuple of str, optional
        The parameter names, ``xi alpha`` (dimensionless), the order of ``p``.
    """

    names: tuple[str, ...] = ("xi", "alpha")

    def forward(self, q, p):
        """Normalized coordinates and their Jacobians (``J_p`` columns d/dξ, d/dα); see :meth:`.Projection.forward`."""
        xi, al = p
        q = np.asarray(q, float)
        X, Y, Z = q[..., 0], q[..., 1], q[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            d1 = np.sqrt(X * X + Y * Y + Z * Z)
            k = xi * d1 + Z
            d2 = np.sqrt(X * X + Y * Y + k * k)
            den = al * d2 + (1 - al) * k
            iden = 1.0 / den
            xn, yn = X * iden, Y * iden
            # gradients (3-vectors, last axis) of d1, k, d2 and den with respect to q
            g1 = q / d1[..., None]
            gk = xi * g1
            gk[..., 2] += 1.0
            g2 = (np.stack([X, Y, np.zeros_like(X)], -1) + k[..., None] * gk) / d2[..., None]
            gden = al * g2 + (1 - al) * gk
            J = np.empty(q.shape[:-1] + (2, 3))
            J[..., 0, :] = -xn[..., None] * iden[..., None] * gden
            J[..., 1, :] = -yn[..., None] * iden[..., None] * gden
            J[..., 0, 0] += iden
            J[..., 1, 1] += iden
            dden_xi = al * k * d1 / d2 + (1 - al) * d1
            dden_al = d2 - k
            Jp = np.empty(q.shape[:-1] + (2, 2))
            Jp[..., 0, 0] = -xn * iden * dden_xi
            Jp[..., 1, 0] = -yn * iden * dden_xi
            Jp[..., 0, 1] = -xn * iden * dden_al
            Jp[..., 1, 1] = -yn * iden * dden_al
        return np.stack([xn, yn], -1), J, Jp

    @staticmethod
    def _w2(xi, al):
        w1 = al / (1 - al) if al <= 0.5 else (1 - al) / al
        return (w1 + xi) / np.sqrt(2 * w1 * xi + xi * xi + 1)

    def visible(self, q, p):
        """``q_z > −w2 |q|`` (paper eq. 44–45), and not the center; see :meth:`.Projection.visible`."""
        xi, al = (float(v) for v in p)
        q = np.asarray(q, float)
        d1 = np.sqrt((q * q).sum(-1))
        return (q[..., 2] > -self._w2(xi, al) * d1) & (d1 > 0)

    def inverse(self, x, p):
        """Unit rays through normalized coordinates (paper eq. 46–50); NaN where undefined or not visible;
        see :meth:`.Projection.inverse`."""
        xi, al = (float(v) for v in p)
        x = np.asarray(x, float)
        mx, my = x[..., 0], x[..., 1]
        r2 = mx * mx + my * my
        with np.errstate(invalid="ignore", divide="ignore"):
            ok = np.isfinite(r2) & ((al <= 0.5) | (r2 <= 1.0 / (2 * al - 1) if al > 0.5 else True))
            mz = (1 - al * al * r2) / (al * np.sqrt(1 - (2 * al - 1) * r2) + 1 - al)
            disc = mz * mz + (1 - xi * xi) * r2
            ok &= disc >= 0
            fac = (mz * xi + np.sqrt(disc)) / (mz * mz + r2)
            ray = np.stack([fac * mx, fac * my, fac * mz - xi], -1)
            ray = ray / np.linalg.norm(ray, axis=-1, keepdims=True)
        ok &= self.visible(ray, p)
        ray[~ok] = np.nan
        return ray
