"""A fused, element-wise projection kernel for the untilted radial–tangential models.

:meth:`CameraModel.project` composes its stages with small stacked matrix products, which is
general (any stage order, tilted sensors) but spends most of its time in numpy's per-matrix
overhead. For the models whose sensor stage is the identity and whose distortion is OpenCV's
polynomial/rational model — the common case in calibration's inner loop — this module computes the
same pixels and Jacobians with element-wise formulas over (N,) arrays, several times faster.
``tests/test_models.py`` checks it against the staged composition for every model it serves.
"""

from __future__ import annotations

import numpy as np

from sightline.models.stages import OPENCV_DISTORTION_ORDER, IdentitySensor, Pinhole, RadTanDistortion


def supports(spec) -> bool:
    """Whether the fused kernel computes this model (pinhole projection, radial–tangential, no tilt).

    Parameters
    ----------
    spec : ModelSpec
        The registry entry of the model (:attr:`CameraModel.spec`).

    Returns
    -------
    bool
        False for a model that must be computed stage by stage (fisheye, ``ds``, a tilted sensor).
    """
    return (isinstance(spec.projection, Pinhole) and isinstance(spec.sensor, IdentitySensor)
            and isinstance(spec.distortion, RadTanDistortion))


def project_camera_points(spec, params, q, jacobians: bool, out=None):
    """Pixels (N, 2) of camera-frame points q (N, 3), and optionally d uv/dq (N, 2, 3), d uv/dparams (N, 2, P).

    Points at or behind the camera (z ≤ 0) give NaN pixels (and meaningless Jacobians), silently.

    Parameters
    ----------
    spec : ModelSpec
        A spec for which :func:`supports` holds (pinhole, OpenCV radial–tangential distortion, no sensor tilt).
    params : ndarray, shape (P,)
        The model parameters in the spec's order (``fx fy cx cy skew`` then the active distortion coefficients).
    q : ndarray, shape (N, 3)
        Camera-frame points.
    jacobians : bool
        Whether to compute the Jacobians.
    out : tuple of ndarray, optional
        ``(uv, J_q, J_p)`` arrays of the shapes below (views into a larger array are fine; an entry
        may be None) to write the results into instead of new arrays: the calibration's residual
        function writes its Jacobian straight into the array the normal equations read.

    Returns
    -------
    uv : ndarray, shape (N, 2)
        Pixels.
    J_q : ndarray, shape (N, 2, 3)
        d uv / dq; None unless ``jacobians``.
    J_p : ndarray, shape (N, 2, P)
        d uv / d params; None unless ``jacobians``.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _project(spec, params, q, jacobians, out or (None, None, None))


def _project(spec, params, q, jacobians, out=(None, None, None)):
    fx, fy, cx, cy, s = params[:5]
    dist = dict.fromkeys(OPENCV_DISTORTION_ORDER, 0.0)
    names = spec.distortion.names
    dist.update(zip(names, params[5:5 + len(names)]))
    k1, k2, p1, p2, k3, k4, k5, k6 = (dist[n] for n in OPENCV_DISTORTION_ORDER)
    rational = bool(k4 or k5 or k6) or any(n in names for n in ("k4", "k5", "k6"))
    X, Y, Z = q[:, 0], q[:, 1], q[:, 2]
    iz = 1.0 / Z
    x = X * iz
    y = Y * iz
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    r4 = r2 * r2
    r6 = r4 * r2
    num = 1 + k1 * r2 + k2 * r4 + k3 * r6
    if rational:
        den = 1 + k4 * r2 + k5 * r4 + k6 * r6
        iden = 1.0 / den
        rad = num * iden
    else:
        rad = num
    two_xx, two_yy = 2 * xx, 2 * yy            # shared below (each product and sum as written out before)
    u2 = r2 + two_xx
    w2 = r2 + two_yy
    xd = x * rad + 2 * p1 * xy + p2 * u2
    yd = y * rad + p1 * w2 + 2 * p2 * xy
    N = len(q)
    uv = np.empty((N, 2)) if out[0] is None else out[0]
    # with skew 0 (the usual case) its products are skipped: fx * xd + 0 * yd is fx * xd (up to the sign of a zero)
    if s:
        uv[:, 0] = fx * xd + s * yd + cx
    else:
        np.multiply(xd, fx, out=uv[:, 0])
        uv[:, 0] += cx
    np.multiply(yd, fy, out=uv[:, 1])
    uv[:, 1] += cy
    behind = ~(Z > 0)
    if behind.any():
        uv[behind] = np.nan
    if not jacobians:
        return uv, None, None
    dnum = k1 + 2 * k2 * r2 + 3 * k3 * r4
    if rational:
        dden = k4 + 2 * k5 * r2 + 3 * k6 * r4
        drad = (dnum * den - num * dden) * iden * iden
    else:
        drad = dnum
    two_xy = 2 * xy
    a00 = rad + two_xx * drad + 2 * p1 * y + 6 * p2 * x
    a01 = two_xy * drad + 2 * p1 * x + 2 * p2 * y          # = a10 (d xd/dy = d yd/dx)
    a11 = rad + two_yy * drad + 6 * p1 * y + 2 * p2 * x
    b00 = (fx * a00 + s * a01) if s else fx * a00
    b01 = (fx * a01 + s * a11) if s else fx * a01
    b10 = fy * a01
    b11 = fy * a11
    Jq = np.empty((N, 2, 3)) if out[1] is None else out[1]
    for i, (bx, by) in enumerate(((b00, b01), (b10, b11))):
        np.multiply(bx, iz, out=Jq[:, i, 0])
        np.multiply(by, iz, out=Jq[:, i, 1])
        t = bx * x
        t += by * y
        np.negative(t, out=t)
        np.multiply(t, iz, out=Jq[:, i, 2])
    P = len(params)
    if out[2] is None:
        Jp = np.zeros((N, 2, P))
    else:                                   # only the entries that stay 0 below
        Jp = out[2]
        for i, j in ((0, 1), (1, 0), (1, 2), (0, 3), (1, 4)):
            Jp[:, i, j] = 0.0
        Jp[:, :, 5 + len(names):] = 0.0
    Jp[:, 0, 0] = xd
    Jp[:, 1, 1] = yd
    Jp[:, 0, 2] = 1.0
    Jp[:, 1, 3] = 1.0
    Jp[:, 0, 4] = yd
    powers = {"k1": r2, "k2": r4, "k3": r6, "k4": r2, "k5": r4, "k6": r6}
    for i, n in enumerate(names):
        if n in ("p1", "p2") or (rational and n[0] == "k") or s:
            if n == "p1":
                gx, gy = two_xy, w2
            elif n == "p2":
                gx, gy = u2, two_xy
            elif n in ("k4", "k5", "k6"):
                gx, gy = -x * rad * powers[n], -y * rad * powers[n]
            else:
                gx, gy = x * powers[n], y * powers[n]
            if n[0] == "k" and rational:        # (the scale is 1 otherwise)
                gx, gy = gx * iden, gy * iden
            if s:
                Jp[:, 0, 5 + i] = fx * gx + s * gy
            else:
                np.multiply(gx, fx, out=Jp[:, 0, 5 + i])
            np.multiply(gy, fy, out=Jp[:, 1, 5 + i])
        else:                                   # k1 k2 k3 without the rational scale: fx x r^2k, fy y r^2k in place
            col = Jp[:, :, 5 + i]
            np.multiply(x, powers[n], out=col[:, 0])
            np.multiply(y, powers[n], out=col[:, 1])
            col[:, 0] *= fx
            col[:, 1] *= fy
    return uv, Jq, Jp
