"""A line-laser projector in the simulator: a light sheet with a Gaussian profile on planar faces.

The laser is a plane ``n · X + d = 0`` in the camera frame (``|n| = 1``, mm) whose irradiance falls
off across the sheet as ``exp(−s² / (2 σ²))``, ``s = n · X + d`` the signed distance of a lit point
from the sheet's mid-plane and ``σ`` the sheet's half-thickness (``sheet_sigma``, mm). The stripe an
object shows is this irradiance times the object's reflectance, seen through any camera model.

Scenes are lists of :class:`Face` (a planar patch with its pose, bounds and reflectance ``color(x,
y)``); :func:`step_block` and :func:`gauge_bar` build test objects with known lengths.

Photometry, in order (the same chain as :func:`sightline.synth.render.render_target`): per pixel the
mean over ``supersample²`` sub-samples of the ambient reflectance ``ρ`` and of the laser term
``ρ_l · G(s)`` (``ρ_l = black + (white − black) · ρ``, the ink's reflectance) → gray
``255 · (ambient · (black + (white − black) · ρ̄) + laser · mean(ρ_l G))`` → Gaussian blur →
additive Gaussian noise → clip → quantize. The target image of a calibration pose reuses
:func:`~sightline.synth.render.render_coverage` for the ambient part; only the laser term is cast
here, and only for pixels whose center ray lands within a few sheet widths of the sheet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sightline.errors import SightlineError
from sightline.geometry.pose import Pose
from sightline.geometry.rotations import rotvec_from_matrix
from sightline.synth.render import render_coverage, sample_offsets, sensor_response


@dataclass(frozen=True)
class Face:
    """A planar patch: face frame ``(x, y, 0)``, pose ``p_cam = cam_from_face.R P + cam_from_face.t``.

    Parameters
    ----------
    cam_from_face : :class:`~sightline.geometry.Pose`, camera ← face.
    bounds : (xmin, xmax, ymin, ymax) in the face frame (mm); ``None`` = unbounded plane.
    color : reflectance function ``color(x, y) -> [0, 1]`` on the face (default white).
    name : a label.
    """

    cam_from_face: Pose
    bounds: tuple | None = None
    color: Callable | None = field(default=None, compare=False)
    name: str = "face"

    def reflectance(self, x, y):
        if self.color is None:
            return np.ones(np.broadcast(x, y).shape)
        return np.asarray(self.color(x, y), float)


def _check_plane(normal, offset):
    n = np.asarray(normal, float).reshape(3)
    nn = np.linalg.norm(n)
    if not np.isfinite(nn) or nn < 1e-12 or not np.isfinite(offset):
        raise SightlineError(f"the light plane needs a finite non-zero normal and offset, got {normal}, {offset}")
    return n / nn, float(offset) / nn


#: exact full-frame rays of one model at sub-sample offsets: (model, {(dx, dy): (H·W, 3) rays}); one model at a time
_RAYS: list = [None, {}]


def _frame_rays(model, dx: float, dy: float) -> np.ndarray:
    """Exact ``unproject`` of every pixel center shifted by ``(dx, dy)`` px, flattened row-major (H·W, 3), cached.

    Every image of a simulation with one camera casts the same sub-sample rays; through a lens the
    iterative undistortion dominated the laser renders (≈ 90 % of a Liu lens trial), so each offset
    is unprojected once per model (≈ 31 MB per offset at 1280 × 1024) and read-only thereafter.

    Parameters
    ----------
    model : CameraModel
    dx, dy : sub-pixel offset from the pixel centers.

    Returns
    -------
    ndarray
        (H·W, 3) read-only rays.
    """
    if _RAYS[0] is None or _RAYS[0] != model:
        _RAYS[0], _RAYS[1] = model, {}
    key = (float(dx), float(dy))
    r = _RAYS[1].get(key)
    if r is None:
        w, h = model.image_size
        U, V = np.meshgrid(np.arange(w, dtype=float) + key[0], np.arange(h, dtype=float) + key[1])
        r = model.unproject(np.stack([U.ravel(), V.ravel()], -1))
        r.setflags(write=False)
        if len(_RAYS[1]) >= 40:
            _RAYS[1].clear()
        _RAYS[1][key] = r
    return r


def _cast(model, faces, pixels_u, pixels_v, rays=None):
    """Nearest face hit for pixel positions (flattened): (X_cam (n, 3), reflectance (n,), hit (n,));
    ``rays`` (n, 3) are the pixels' rays when known (:func:`_frame_rays`)."""
    uv = np.stack([pixels_u, pixels_v], -1)
    rays = model.unproject(uv) if rays is None else rays
    n = len(uv)
    best = np.full(n, np.inf)
    X = np.full((n, 3), np.nan)
    refl = np.ones(n)
    for f in faces:
        R = f.cam_from_face.R
        t = f.cam_from_face.t
        m = R[:, 2]                                  # face normal in the camera frame
        den = rays @ m
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (m @ t) / den                      # ray λ·r meets m·(X − t) = 0
        P = lam[:, None] * rays
        loc = (P - t) @ R                            # face coordinates
        ok = np.isfinite(lam) & (lam > 0) & (lam < best)
        if f.bounds is not None:
            x0, x1, y0, y1 = f.bounds
            ok &= (loc[:, 0] >= x0) & (loc[:, 0] <= x1) & (loc[:, 1] >= y0) & (loc[:, 1] <= y1)
        if not ok.any():
            continue
        best[ok] = lam[ok]
        X[ok] = P[ok]
        refl[ok] = f.reflectance(loc[ok, 0], loc[ok, 1])
    return X, refl, np.isfinite(best)


def laser_term(model, faces, normal, offset, *, sheet_sigma: float = 0.3, supersample: int = 4,
               black: float = 0.1, white: float = 0.9, sampling: str = "rotated",
               ambient_faces: bool = False):
    """Per-pixel laser irradiance × reflectance (and optionally the ambient reflectance) of a scene.

    Parameters
    ----------
    model : CameraModel
    faces : list of :class:`Face`.
    normal, offset : the light plane ``n · X + d = 0`` (camera frame, mm).
    sheet_sigma : the sheet's Gaussian half-thickness σ (mm).
    supersample, sampling : as in :func:`sightline.synth.render.render_coverage`.
    black, white : reflectance of ink 0 and 1 (as fractions of full scale).
    ambient_faces : also return the anti-aliased ambient reflectance of the faces.

    Returns
    -------
    laser : (H, W) mean of ``ρ_l · exp(−s² / 2σ²)`` over each pixel (0 … 1).
    ambient : (H, W) mean reflectance ρ of the faces (1 where no face is hit), only with
        ``ambient_faces``.
    """
    n, d = _check_plane(normal, offset)
    if not sheet_sigma > 0:
        raise SightlineError(f"sheet_sigma must be > 0 mm, got {sheet_sigma!r}")
    w, h = model.image_size
    U, V = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    U, V = U.ravel(), V.ravel()
    out = np.zeros(w * h)
    Xc, _, hit = _cast(model, faces, U, V, _frame_rays(model, 0.0, 0.0))
    s = Xc @ n + d
    # the sheet is σ thick; a pixel's footprint on a face is about depth / f (more on oblique faces):
    # cast sub-samples only where the center ray lands within a wide margin of the sheet
    foot = np.where(hit, np.abs(Xc[:, 2]) / max(abs(model.get("fx")), 1e-9), 0.0)
    cand = hit & (np.abs(s) < 6 * sheet_sigma + 12 * foot)
    idx = np.nonzero(cand)[0]
    offsets = sample_offsets(supersample, sampling)
    for dx, dy in offsets:
        X, refl, hit_s = _cast(model, faces, U[idx] + dx, V[idx] + dy, _frame_rays(model, dx, dy)[idx])
        s = np.where(hit_s, X @ n + d, np.inf)
        ink = black + (white - black) * refl
        out[idx] += np.where(hit_s, ink * np.exp(-0.5 * (s / sheet_sigma) ** 2), 0.0)
    out = (out / len(offsets)).reshape(h, w)
    if not ambient_faces:
        return out
    # ambient reflectance of the faces: a cheaper 2 × 2 sub-sampling (edges only need anti-aliasing)
    amb = np.zeros(w * h)
    offs = sample_offsets(min(int(supersample), 2), sampling)
    for dx, dy in offs:
        _, refl, hit_s = _cast(model, faces, U + dx, V + dy, _frame_rays(model, dx, dy))
        amb += np.where(hit_s, refl, 1.0)
    return out, (amb / len(offs)).reshape(h, w)


def _photometry(c_ambient, laser, *, ambient, power, black, white, blur, noise, rng, dtype):
    img = 255.0 * (ambient * (black + (white - black) * c_ambient) + power * laser)
    return sensor_response(img, blur=blur, noise=noise, rng=rng, dtype=dtype)


def render_target_stripe(model, cam_from_target, target, normal, offset, *, sheet_sigma: float = 0.3,
                         ambient: float = 0.35, power: float = 0.6, supersample: int = 4, blur: float = 0.0,
                         noise: float = 0.0, black: float = 0.1, white: float = 0.9, seed=None,
                         dtype=np.uint8) -> np.ndarray:
    """A calibration image: the target in pose ``cam_from_target`` lit by ambient light and the laser.

    Parameters
    ----------
    model : CameraModel
    cam_from_target : Pose, camera ← target (mm).
    target : planar target with ``color(x, y)`` (e.g. :class:`~sightline.targets.concentric.ConcentricTarget`).
    normal, offset : light plane ``n · X + d = 0``, camera frame.
    sheet_sigma : sheet half-thickness σ, mm.
    ambient : ambient illumination scale (1 = the exposure of :func:`render_target`); kept low so
        the stripe does not saturate on white.
    power : laser peak on white ink, as a fraction of 255 · (white reflectance).
    supersample, blur, noise, black, white, seed, dtype : as in :func:`render_target`.

    Returns
    -------
    (H, W) image.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    c = render_coverage(model, cam_from_target, target, supersample=supersample)
    face = Face(cam_from_target, None, target.color, "target")
    las = laser_term(model, [face], normal, offset, sheet_sigma=sheet_sigma, supersample=supersample,
                     black=black, white=white)
    return _photometry(c, las, ambient=ambient, power=power, black=black, white=white, blur=blur, noise=noise,
                       rng=rng, dtype=dtype)


def render_scene_stripe(model, faces, normal, offset, *, sheet_sigma: float = 0.3, ambient: float = 0.35,
                        power: float = 0.6, supersample: int = 4, blur: float = 0.0, noise: float = 0.0,
                        black: float = 0.1, white: float = 0.9, seed=None, dtype=np.uint8) -> np.ndarray:
    """A measurement image of a scene of :class:`Face` objects under ambient light and the laser.

    Same parameters as :func:`render_target_stripe`; pixels that see no face are white background.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    las, amb = laser_term(model, faces, normal, offset, sheet_sigma=sheet_sigma, supersample=supersample,
                          black=black, white=white, ambient_faces=True)
    return _photometry(amb, las, ambient=ambient, power=power, black=black, white=white, blur=blur, noise=noise,
                       rng=rng, dtype=dtype)


# ------------------------------------------------------------------------------------------ test objects
def _frame(origin, x_axis, normal_hint):
    """The pose camera ← face of a face frame at ``origin`` with x along ``x_axis`` and z ≈ ``normal_hint``."""
    x = np.asarray(x_axis, float)
    x = x / np.linalg.norm(x)
    z = np.asarray(normal_hint, float)
    z = z - (z @ x) * x
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    return Pose.from_rvec(rotvec_from_matrix(R), origin)


def stripe_line(normal, offset, point_hint, along_hint=(1.0, 0.0, 0.0)):
    """A point on the light plane near ``point_hint`` and the plane's unit direction nearest ``along_hint``."""
    n, d = _check_plane(normal, offset)
    p = np.asarray(point_hint, float)
    p = p - (p @ n + d) * n
    a = np.asarray(along_hint, float)
    a = a - (a @ n) * n
    return p, a / np.linalg.norm(a)


def gauge_bar(normal, offset, center, length: float, *, tilt_deg: float = 20.0, mark_width: float = 4.0,
              bar_width: float = 40.0, along=(1.0, 0.0, 0.0), name: str = "gauge"):
    """A flat white bar carrying two dark marks ``length`` apart, placed so the laser runs along it.

    The bar lies in a plane through the light sheet's line nearest ``center`` (camera frame, mm);
    its x axis is that line (so the stripe runs exactly along x), its normal is tilted by ``tilt_deg``
    out of the camera's view direction about x. The marks are dark bands ``mark_width`` wide across the
    bar, centred at ``x = 0`` and ``x = length``: the distance between the mark centers along the
    stripe is exactly ``length``.

    Returns
    -------
    face : :class:`Face`; points : (2, 3) camera-frame mark centers on the stripe (the truth).
    """
    p, a = stripe_line(normal, offset, center, along)
    p = p - 0.5 * length * a
    # normal: towards the camera, turned about the bar axis by tilt_deg
    view = -(p + 0.5 * length * a)
    view = view - (view @ a) * a
    view = view / np.linalg.norm(view)
    side = np.cross(a, view)
    t = np.radians(tilt_deg)
    z_face = -(np.cos(t) * view + np.sin(t) * side)     # face z points away from the camera (into it)
    cam_from_face = _frame(p, a, z_face)
    hw = 0.5 * mark_width

    def color(x, y):
        dark = (np.abs(x) <= hw) | (np.abs(x - length) <= hw)
        return np.where(dark, 0.0, 1.0)

    m = 20.0 + mark_width
    face = Face(cam_from_face, (-m, length + m, -0.5 * bar_width, 0.5 * bar_width), color, name)
    return face, np.stack([p, p + length * a])


def step_block(normal, offset, center, steps=(20.0, 30.0, 25.0), heights=(0.0, 10.0, 20.0), *,
               depth: float = 60.0, along=(1.0, 0.0, 0.0), tilt_deg: float = 20.0):
    """A staircase block whose treads (lengths ``steps``, heights ``heights``, mm) the laser crosses.

    Treads are faces parallel to each other, the k-th raised by ``heights[k]`` toward the camera and
    ``steps[k]`` long along the stripe direction; risers join them. Returns the faces and the
    (K + 1, ) tread boundary x positions (face frame of the lowest tread).
    """
    if len(steps) != len(heights):
        raise SightlineError(f"step_block needs one height per step, got {len(steps)} steps, {len(heights)} heights")
    p, a = stripe_line(normal, offset, center, along)
    view = -p - (-p @ a) * a
    view = view / np.linalg.norm(view)
    side = np.cross(a, view)
    tt = np.radians(tilt_deg)
    z_face = -(np.cos(tt) * view + np.sin(tt) * side)
    x0 = p - 0.5 * float(np.sum(steps)) * a
    base = _frame(x0, a, z_face)
    R = base.R
    faces = []
    edges = np.concatenate([[0.0], np.cumsum(steps)])
    for k, (L, hk) in enumerate(zip(steps, heights)):
        t_k = base.t - hk * R[:, 2]                  # raised toward the camera (−z of the face)
        faces.append(Face(Pose.from_rvec(base.rvec, t_k), (edges[k], edges[k + 1], -0.5 * depth, 0.5 * depth), None,
                          f"tread{k}"))
    for k in range(len(steps) - 1):                  # risers: planes x = edges[k+1] between the two heights
        lo, hi = sorted((heights[k], heights[k + 1]))
        Rr = R @ np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])   # riser frame: x = −face z, z = face x
        origin = base.t + edges[k + 1] * R[:, 0]
        faces.append(Face(Pose.from_rvec(rotvec_from_matrix(Rr), origin), (lo, hi, -0.5 * depth, 0.5 * depth), None,
                          f"riser{k}"))
    return faces, edges


def poses_with_stripe_through_center(model, target, normal, offset, n: int, seed, *, depth=(450.0, 650.0),
                                     tilt_deg=(15.0, 40.0), margin: float = 20.0, max_tries: int = 2000):
    """Target poses (as in Liu's procedure) in which the light sheet passes through the circle center.

    The center is placed on the sheet (a random point of the sheet's trace at a random depth), the
    target is tilted by a random angle about a random in-plane axis and rolled, and kept if the whole
    printed target is in view.

    Returns
    -------
    list of Pose
        ``cam_from_target`` per view.
    """
    from scipy.spatial.transform import Rotation

    from sightline.synth.views import board_in_view

    nn, d = _check_plane(normal, offset)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    out = []
    phi0 = rng.uniform(0, 2 * np.pi)
    w, h = model.image_size
    for i in range(int(n)):
        for _ in range(max_tries):
            z = rng.uniform(*depth)
            u = rng.uniform(0.3 * w, 0.7 * w)
            ray = model.unproject(np.array([u, (h - 1) / 2.0]))
            # move along the image column until the ray meets the sheet at depth ~z: solve for v
            vs = np.linspace(-0.2 * h, 1.2 * h, 281)
            rays = model.unproject(np.stack([np.full_like(vs, u), vs], -1))
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = -d / (rays @ nn)
            depths = lam * rays[:, 2]
            k = np.nanargmin(np.abs(depths - z))
            if not (np.isfinite(lam[k]) and lam[k] > 0):
                continue
            O = lam[k] * rays[k]
            del ray
            phi = phi0 + i * np.pi * (3 - np.sqrt(5)) + rng.uniform(-0.2, 0.2)
            theta = np.radians(rng.uniform(*tilt_deg))
            psi = rng.uniform(-np.pi, np.pi)
            rot = Rotation.from_rotvec(theta * np.array([np.cos(phi), np.sin(phi), 0.0])) * \
                Rotation.from_rotvec([0.0, 0.0, psi])
            pose = Pose.from_rvec(rot.as_rotvec(), O)
            # keep the stripe at least 15° (in the target plane) away from both diameters
            Rm = rot.as_matrix()
            g = np.cross(nn, Rm[:, 2])
            g = Rm.T @ (g / max(np.linalg.norm(g), 1e-12))
            a = np.degrees(np.arctan2(abs(g[1]), abs(g[0])))
            if min(a, 90 - a) < 15:
                continue
            if board_in_view(model, pose, target, margin):
                out.append(pose)
                break
        else:
            raise SightlineError(f"could not place target pose {i} with the stripe through its center in "
                                 f"{max_tries} tries; widen the depth range or use a smaller target")
    return out
