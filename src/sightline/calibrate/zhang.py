"""Zhang's closed-form calibration from plane-to-image homographies (initial values).

Z. Zhang, "A flexible new technique for camera calibration", PAMI 2000: each view's homography
``H ≃ K [r1 r2 t]`` gives two linear constraints on ``B = K⁻ᵀ K⁻¹``; three or more views in
general position determine ``K``. Distortion is ignored here (0); the engine refines everything.
"""

from __future__ import annotations

import numpy as np

from sightline.errors import DegenerateGeometryError, TooFewViewsError
from sightline.geometry.arrays import checked


@checked(src="rows2", dst="rows2")
def homography(src, dst) -> np.ndarray:
    """The homography ``dst ≃ H src`` from n ≥ 4 point pairs (n, 2), by normalized DLT.

    One set of :func:`homographies`.

    Parameters
    ----------
    src, dst : (n, 2) array_like
        Corresponding points (e.g. target x, y in mm and pixels).

    Returns
    -------
    ndarray
        (3, 3) homography, ``H[2, 2] = 1``.

    Raises
    ------
    DegenerateGeometryError : fewer than 4 points or (nearly) collinear points.
    """
    return homographies([src], [dst])[0]


def _vs(H, i, j):
    """:func:`_v` of a stack of homographies (V, 3, 3): (V, 6)."""
    h_i, h_j = H[:, :, i], H[:, :, j]
    return np.stack([h_i[:, 0] * h_j[:, 0], h_i[:, 0] * h_j[:, 1] + h_i[:, 1] * h_j[:, 0], h_i[:, 1] * h_j[:, 1],
                     h_i[:, 2] * h_j[:, 0] + h_i[:, 0] * h_j[:, 2], h_i[:, 2] * h_j[:, 1] + h_i[:, 1] * h_j[:, 2],
                     h_i[:, 2] * h_j[:, 2]], axis=-1)


@checked(homographies="array", image_size="vec2")
def zhang_intrinsics(homographies, image_size, zero_skew: bool = True) -> np.ndarray:
    """Camera matrix K (3×3) from ≥ 3 homographies (≥ 2 with ``zero_skew``).

    The homographies are first expressed in normalized pixel coordinates (centred on the image,
    unit scale) so the linear system is well conditioned.

    Parameters
    ----------
    homographies : sequence of (3, 3) array_like
        Target-plane → image homographies, one per view.
    image_size : (W, H)
        Image size in pixels (for the normalization).
    zero_skew : bool
        Add the constraint ``skew = 0`` (then 2 views suffice).

    Returns
    -------
    ndarray
        (3, 3) camera matrix, ``K[2, 2] = 1``.

    Raises
    ------
    TooFewViewsError : too few homographies.
    DegenerateGeometryError : the views do not determine K (parallel target planes, ...).
    """
    Hs = [np.asarray(H, float) for H in homographies]
    need = 2 if zero_skew else 3
    if len(Hs) < need:
        raise TooFewViewsError(f"Zhang's method needs at least {need} views, got {len(Hs)}")
    w, h = image_size
    s = 2.0 / (w + h)
    T = np.array([[s, 0, -s * (w - 1) / 2], [0, s, -s * (h - 1) / 2], [0, 0, 1.0]])
    Hn = T @ np.array(Hs).reshape(-1, 3, 3)              # all views at once (rows as _v builds them)
    Hn = Hn / np.sqrt(np.sum(Hn[:, :, :2] ** 2, axis=(1, 2)))[:, None, None]
    V = np.empty((2 * len(Hs) + bool(zero_skew), 6))
    V[0:2 * len(Hs):2] = _vs(Hn, 0, 1)
    V[1:2 * len(Hs):2] = _vs(Hn, 0, 0) - _vs(Hn, 1, 1)
    if zero_skew:
        V[-1] = np.array([0, 1.0, 0, 0, 0, 0]) * np.sqrt(len(Hs))
    _, sv, vt = np.linalg.svd(V, full_matrices=len(V) < 6)       # (not the (2V, 2V) U of many views)
    # with fewer rows than the 6 unknowns (2 views, zero skew: 5 rows) svd returns only 5 singular values;
    # the 6th is 0 (the null vector vt[-1]), so pad it, or sv[-2] would test the wrong one
    sv = np.r_[sv, np.zeros(V.shape[1] - len(sv))]
    # the smallest singular value should be alone near zero; a second small one means the views
    # do not determine B (e.g. all targets parallel to each other)
    if sv[-2] < 1e-3 * sv[0]:
        raise DegenerateGeometryError(
            "the views do not determine the intrinsics: the target planes are (nearly) parallel to each other "
            "(or all tilted about one axis); tilt the target differently between images")
    b = vt[-1]
    B11, B12, B22, B13, B23, B33 = b
    den = B11 * B22 - B12**2
    if abs(den) < 1e-300 or B11 == 0:
        raise DegenerateGeometryError("Zhang's system is degenerate (views too similar)")
    v0 = (B12 * B13 - B11 * B23) / den
    lam = B33 - (B13**2 + v0 * (B12 * B13 - B11 * B23)) / B11
    alpha2 = lam / B11
    beta2 = lam * B11 / den
    if not (alpha2 > 0 and beta2 > 0):
        raise DegenerateGeometryError(
            "Zhang's closed form gave no valid camera (views nearly parallel or too few points)")
    alpha, beta = np.sqrt(alpha2), np.sqrt(beta2)
    gamma = -B12 * alpha2 * beta / lam
    u0 = gamma * v0 / beta - B13 * alpha2 / lam
    Kn = np.array([[alpha, gamma, u0], [0, beta, v0], [0, 0, 1.0]])
    K = np.linalg.solve(T, Kn)
    return K / K[2, 2]


@checked(K="mat3", H="mat3")
def pose_from_homography(K, H):
    """Target→camera pose (R (3×3), t (3,)) of a planar target from its homography and K.

    ``R`` is the closest rotation to ``[r1 r2 r1×r2]``; the sign is chosen so the target is in
    front of the camera (t_z > 0).

    Parameters
    ----------
    K : (3, 3) camera matrix.
    H : (3, 3) target-plane → image homography.

    Returns
    -------
    (ndarray, ndarray)
        ``R`` (3, 3) and ``t`` (3,) of ``cam_from_target`` (``Pose(R, t)``).
    """
    R, t = poses_from_homographies(K, [H])
    return R[0], t[0]


def _normalizers(p):
    """Hartley normalizations (V, 3, 3) of point sets (V, n, 2)."""
    c = p.mean(1)
    d = np.sqrt(((p - c[:, None, :]) ** 2).sum(-1)).mean(1)
    s = np.sqrt(2) / np.maximum(d, 1e-12)
    T = np.zeros((len(p), 3, 3))
    T[:, 0, 0] = s
    T[:, 1, 1] = s
    T[:, 0, 2] = -s * c[:, 0]
    T[:, 1, 2] = -s * c[:, 1]
    T[:, 2, 2] = 1.0
    return T


def homographies(src, dst) -> np.ndarray:
    """Homographies (V, 3, 3) of V point sets at once (normalized DLT, like :func:`homography`).

    Sets of equal size are solved together (the 9×9 normal matrices and their smallest
    eigenvectors, batched); degenerate sets raise as in :func:`homography`.

    Parameters
    ----------
    src, dst : sequences of (n_v, 2) array_like
        Corresponding point sets, one pair per view.

    Returns
    -------
    ndarray
        (V, 3, 3) homographies, each with ``H[2, 2] = 1``.
    """
    src = [np.asarray(a, float) for a in src]
    dst = [np.asarray(a, float) for a in dst]
    out = np.empty((len(src), 3, 3))
    sizes = np.array([len(a) for a in src])
    for n in sorted(set(sizes.tolist())):      # (np.unique would import numpy.ma, 8 ms)
        idx = np.flatnonzero(sizes == n)
        if n < 4:
            raise DegenerateGeometryError(f"a homography needs at least 4 points, got {n}")
        S = np.stack([src[i] for i in idx])
        D = np.stack([dst[i] for i in idx])
        Ts, Td = _normalizers(S), _normalizers(D)
        s = S @ Ts[:, :2, :2].transpose(0, 2, 1) + Ts[:, None, :2, 2]
        d = D @ Td[:, :2, :2].transpose(0, 2, 1) + Td[:, None, :2, 2]
        sv = np.linalg.svd(s - s.mean(1, keepdims=True), compute_uv=False)
        if np.any(sv[:, 1] < 1e-6 * sv[:, 0]):
            raise DegenerateGeometryError("the target points are collinear; a homography is undetermined")
        sh = np.concatenate([s, np.ones(s.shape[:2] + (1,))], axis=-1)
        # AᵀA of the DLT rows [sh, 0, −d_x sh] and [0, sh, −d_y sh] from four weighted moments of sh
        # (Σ w sh shᵀ for w = 1, d_x, d_y, d_x² + d_y²) instead of the (k, 2n, 9) matrix A itself
        dx, dy = d[..., :1], d[..., 1:2]
        wsh = np.concatenate([sh, dx * sh, dy * sh, (dx * dx + dy * dy) * sh], axis=-1)   # (k, n, 12)
        mom = np.swapaxes(sh, 1, 2) @ wsh                       # (k, 3, 12)
        S0, Sx, Sy, Sr = (mom[:, :, 3 * i:3 * i + 3] for i in range(4))
        N = np.zeros((len(idx), 9, 9))
        N[:, 0:3, 0:3] = S0
        N[:, 3:6, 3:6] = S0
        N[:, 0:3, 6:9] = -Sx
        N[:, 6:9, 0:3] = -np.swapaxes(Sx, 1, 2)
        N[:, 3:6, 6:9] = -Sy
        N[:, 6:9, 3:6] = -np.swapaxes(Sy, 1, 2)
        N[:, 6:9, 6:9] = Sr
        _, vecs = np.linalg.eigh(N)
        Hn = vecs[:, :, 0].reshape(-1, 3, 3)
        H = np.linalg.solve(Td, Hn @ Ts)
        out[idx] = H / H[:, 2:3, 2:3]
    return out


def poses_from_homographies(K, Hs):
    """Batched :func:`pose_from_homography`.

    Parameters
    ----------
    K : (3, 3) camera matrix.
    Hs : (V, 3, 3) homographies.

    Returns
    -------
    (ndarray, ndarray)
        Rotations (V, 3, 3) and translations (V, 3) of each view's ``cam_from_target``.
    """
    A = np.linalg.solve(K[None], np.asarray(Hs, float))
    lam = 1.0 / np.linalg.norm(A[:, :, 0], axis=1)
    lam = np.where(A[:, 2, 2] * lam < 0, -lam, lam)
    r1 = lam[:, None] * A[:, :, 0]
    r2 = lam[:, None] * A[:, :, 1]
    t = lam[:, None] * A[:, :, 2]
    R = np.stack([r1, r2, np.cross(r1, r2)], axis=2)
    U, _, Vt = np.linalg.svd(R)
    D = np.ones((len(R), 3))
    D[:, 2] = np.linalg.det(U @ Vt)
    return (U * D[:, None, :]) @ Vt, t


#: widest ray (degrees off the optical axis) a wide-angle start uses for its homographies
WIDE_START_MAX_ANGLE_DEG = 75.0


def wide_angle_start(guess, board_points, pixels, focals=None):
    """Closed-form start of a wide-angle (fisheye, double-sphere) camera: a 1-D search over the focal length.

    Zhang's method needs pinhole images of the plane. A wide lens's pixels are unwarped with a
    *guess* model (an equidistant ``fisheye`` with k1–k4 = 0, or a ``ds`` with ξ = 0, α = ½; the
    principal point at the image center, ``fx = fy = f``) into pinhole coordinates ``tan θ`` (rays
    within :data:`WIDE_START_MAX_ANGLE_DEG` of the axis), where each view's homography gives its pose
    (``K = I``); the pose's board points are projected back through the guess and ``f`` is the
    value that minimises the median over views of the rms reprojection error: a log-spaced scan of
    ``focals``, then a golden-section search around the best node.

    Parameters
    ----------
    guess : callable
        ``guess(f) -> CameraModel``, the guess model at focal length ``f`` px.
    board_points : sequence of (n_v, 2) arrays
        Board coordinates of each view's features.
    pixels : sequence of (n_v, 2) arrays
        Their detected pixels.
    focals : (k,) array, optional
        Candidate focal lengths (px); default 40 values log-spaced over ``[0.1, 3] × `` the
        image half-diagonal.

    Returns
    -------
    f : float
        The best focal length (px).
    Rs : (V, 3, 3) array
        Rotations ``R_cam_board`` at ``f``.
    ts : (V, 3) array
        Translations at ``f``.

    Raises
    ------
    DegenerateGeometryError
        No focal length leaves 4 features per view within the angle limit.
    """
    board_points = [np.asarray(p, float) for p in board_points]
    pixels = [np.asarray(p, float) for p in pixels]
    m0 = guess(1.0)
    w, h = m0.image_size
    if focals is None:
        focals = 0.5 * np.hypot(w, h) * np.geomspace(0.1, 3.0, 40)
    cos_max = np.cos(np.deg2rad(WIDE_START_MAX_ANGLE_DEG))
    # every view's pixels (and board points on z = 0) in one array: one unproject / project call per focal length
    # (the stages are element-wise, so the numbers are those of one call per view)
    bounds = np.cumsum([len(uv) for uv in pixels])[:-1]    # np.split's view boundaries
    all_pixels = np.concatenate(pixels) if pixels else np.zeros((0, 2))
    board_xyz = [np.c_[P, np.zeros(len(P))] for P in board_points]

    def fit(f):
        m = guess(f)
        src, dst = [], []
        rays = m.unproject(all_pixels)
        with np.errstate(invalid="ignore"):
            in_range = np.isfinite(rays).all(-1) & (rays[:, 2] > cos_max)
        for P, r, ok in zip(board_points, np.split(rays, bounds), np.split(in_range, bounds)):
            if ok.sum() < 4:
                return np.inf, None, None
            src.append(P[ok])
            dst.append(r[ok, :2] / r[ok, 2:])
        try:
            Hs = homographies(src, dst)
        except DegenerateGeometryError:
            return np.inf, None, None
        Rs, ts = poses_from_homographies(np.eye(3), Hs)
        # the homography's sign puts the board origin in front (t_z > 0); a board seen near 90° may
        # have its origin beyond 90° (t_z < 0) while the features used are in front: flip those
        for k, P in enumerate(src):
            z = P @ Rs[k][2, :2] + ts[k][2]
            if np.median(z) < 0:
                Rs[k][:, :2] *= -1.0
                ts[k] *= -1.0
        q = [P @ R.T + t for P, R, t in zip(board_xyz, Rs, ts)]
        with np.errstate(invalid="ignore", divide="ignore"):
            e = np.nan_to_num(np.sum((m.project(np.concatenate(q) if q else np.zeros((0, 3))) - all_pixels) ** 2, -1), nan=1e12)
        rms = [np.sqrt(np.mean(ev)) for ev in np.split(e, bounds)]
        return float(np.median(rms)), Rs, ts

    costs = np.array([fit(f)[0] for f in focals])
    if not np.isfinite(costs).any():
        raise DegenerateGeometryError("no focal length of the wide-angle guess leaves 4 features per view "
                                      f"within {WIDE_START_MAX_ANGLE_DEG}° of the axis")
    k = int(np.argmin(costs))
    lo, hi = np.log(focals[max(k - 1, 0)]), np.log(focals[min(k + 1, len(focals) - 1)])
    g = (np.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = fit(np.exp(a))[0], fit(np.exp(b))[0]
    for _ in range(40):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = fit(np.exp(a))[0]
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = fit(np.exp(b))[0]
    f = float(np.exp(0.5 * (lo + hi)))
    cost, Rs, ts = fit(f)
    if Rs is None or cost > costs[k]:
        f = float(focals[k])
        cost, Rs, ts = fit(f)
    return f, Rs, ts
