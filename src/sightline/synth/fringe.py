"""Fringe-projection simulator: a projector as an inverse camera, analytic scenes, exact truth.

A **projector** is a :class:`~sightline.models.CameraModel` with a pose (``R_proj_world``,
``t_proj_world``) used backwards: a scene point ``X`` is lit by the projector pixel
``PosedCamera.project(X)``. A **unit** (:class:`FringeUnit`) is a list of posed cameras plus one
projector, all :class:`sightline.models.PosedCamera` (the projector's ``cam_from_world`` is
projector ← world). Scenes are analytic (:class:`Plane`, :class:`Sphere`, :class:`Box`, combined in a
:class:`Scene` with a reflectance function), ray-cast from every camera pixel center:

1. the camera ray through the pixel (``unproject``) hits the nearest surface (camera occlusion);
2. the hit point is lit only if the segment to the projector center is free (projector shadow), the
   surface faces the projector, and the point projects inside the projector image;
3. the frame's pattern is looked up at the point's projector coordinate — as a continuous function
   (an ideal projector, see :meth:`sightline.targets.fringe_patterns.PatternSet.value`) so the truth is exact;
4. photometry ``255 · albedo · (ambient + gain · cos(incidence) · pattern^γ)``, then defocus blur
   (Gaussian, px), additive Gaussian noise (grey levels), clipping and quantisation.

The exact ground truth per camera pixel (:class:`PixelTruth`) is the projector coordinate of the
surface point seen at the pixel center, that point, and the masks (hit, lit).

World frame: the calibration target's (docs/conventions.md): ``z`` points *into* the base plane
``z = 0``, cameras and projector sit at ``z < 0``; objects standing on the plane occupy ``z < 0``.

:func:`demo_unit` builds a stand-in unit from ``opencv5`` cameras (four on a circle, oblique, and a
projector above) for tests and the benchmark; the Scheimpflug unit of :mod:`sightline.synth.fringe_rig`
is used by ``reproduce fringe`` when present.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from sightline.errors import SightlineError
from sightline.geometry import Pose, rotvec_from_matrix
from sightline.models import CameraModel, PosedCamera
from sightline.models.raytable import ray_table
from sightline.targets.fringe_patterns import PatternSet
from sightline.synth.render import sensor_response


def unit_from_rig(rig, projector_size=(1280, 800), *, distance: float | None = None,
                  projector_field_mm: float | None = None, distortion: bool = True) -> FringeUnit:
    """Add a projector to a camera rig (e.g. :class:`sightline.synth.fringe_rig.FringeRig`).

    The projector stands above the rig's ``look_at`` point (default: the world origin) at
    ``distance`` (default: the cameras' mean distance to it), looking straight down (+z), covering
    ``projector_field_mm`` across (default: 1.2 × the cameras' footprint estimated from the first
    camera's field of view).
    """
    cams = [_posed(c, f"cam{i}") for i, c in enumerate(rig.cameras)]
    look = np.asarray(getattr(rig, "look_at", np.zeros(3)), float)
    if distance is None:
        distance = float(np.mean([np.linalg.norm(c.center - look) for c in cams]))
    if projector_field_mm is None:
        m = cams[0].model
        projector_field_mm = 1.2 * m.image_size[0] * distance / m.get("fx")
    pw, ph = projector_size
    fp = pw * distance / projector_field_mm
    pd = dict(k1=0.03, k2=-0.01, p1=1e-4, p2=2e-4, k3=0.0) if distortion else {}
    pm = CameraModel.create("opencv5", (pw, ph), fx=fp, fy=fp, cx=(pw - 1) / 2 + 5.0, cy=(ph - 1) / 2 + 20.0, **pd)
    projector_from_world = look_at(look + [0.0, 0.0, -distance], look, up=(0.0, -1.0, 0.0))
    names = tuple(c.name for c in cams)
    return FringeUnit(tuple(cams), PosedCamera(pm, projector_from_world, "projector"), names)


def _posed(c, default_name: str) -> PosedCamera:
    """``c`` (a :class:`PosedCamera`) named ``default_name`` when it has no name."""
    if not isinstance(c, PosedCamera):
        raise SightlineError(f"a fringe unit holds PosedCamera objects, got {type(c).__name__}")
    return c if c.name else PosedCamera(c.model, c.cam_from_world, default_name)


@dataclass(frozen=True)
class FringeUnit:
    """Cameras and one projector, all posed in the world frame.

    Parameters
    ----------
    cameras : :class:`sightline.models.PosedCamera` per camera (``cam_from_world``).
    projector : :class:`sightline.models.PosedCamera` whose pose is projector ← world.
    names : camera names (default: the cameras' names, else ``cam0, cam1, …``).
    """

    cameras: tuple
    projector: PosedCamera
    names: tuple = ()

    def __post_init__(self):
        cams = tuple(_posed(c, f"cam{i}") for i, c in enumerate(self.cameras))
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "projector", _posed(self.projector, "projector"))
        names = tuple(self.names) or tuple(c.name for c in cams)
        if len(names) != len(cams):
            raise SightlineError(f"{len(names)} names for {len(cams)} cameras")
        object.__setattr__(self, "names", names)


def look_at(center, target, up=(0.0, 0.0, -1.0)):
    """The pose ``cam_from_world`` of a camera at ``center`` looking at ``target`` (world mm).

    Parameters
    ----------
    center : (3,) camera center, world mm.
    target : (3,) the point looked at, world mm (on the optical axis, +z).
    up : (3,) world direction the image's −y (up) leans toward.

    Returns
    -------
    Pose
        Built from its rotation vector (which it keeps).
    """
    C = np.asarray(center, float)
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])                       # rows: camera axes in the world
    return Pose.from_rvec(rotvec_from_matrix(R), -R @ C)


def demo_unit(camera_size=(1024, 1024), projector_size=(1280, 800), *, distance: float = 300.0,
              view_deg: float = 30.0, field_mm: float = 40.0, projector_field_mm: float = 64.0,
              distortion: bool = True) -> FringeUnit:
    """A stand-in four-camera + projector unit built from ``opencv5`` models.

    Four cameras on a circle around the world ``z`` axis at ``view_deg`` from the vertical, each at
    ``distance`` mm from the origin and looking at it, with a field of about ``field_mm`` across;
    the projector straight above at the same distance covering ``projector_field_mm`` across.
    """
    w, h = camera_size
    f = w * distance / field_mm
    a = np.radians(view_deg)
    cams = []
    for i, az in enumerate(np.radians([0.0, 90.0, 180.0, 270.0])):
        C = distance * np.array([np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), -np.cos(a)])
        cam_from_world = look_at(C, (0.0, 0.0, 0.0), up=(-np.cos(az), -np.sin(az), 0.0))
        d = dict(k1=-0.08 + 0.01 * i, k2=0.05, p1=2e-4, p2=-1e-4, k3=0.0) if distortion else {}
        m = CameraModel.create("opencv5", (w, h), fx=f * (1 + 0.002 * i), fy=f * (1 + 0.002 * i),
                               cx=(w - 1) / 2 + 3.0 * i, cy=(h - 1) / 2 - 2.0 * i, **d)
        cams.append(PosedCamera(m, cam_from_world, f"cam{i}"))
    pw, ph = projector_size
    fp = pw * distance / projector_field_mm
    pd = dict(k1=0.03, k2=-0.01, p1=1e-4, p2=2e-4, k3=0.0) if distortion else {}
    pm = CameraModel.create("opencv5", (pw, ph), fx=fp, fy=fp, cx=(pw - 1) / 2 + 5.0, cy=(ph - 1) / 2 + 20.0, **pd)
    projector_from_world = look_at((0.0, 0.0, -distance), (0.0, 0.0, 0.0), up=(0.0, -1.0, 0.0))
    return FringeUnit(tuple(cams), PosedCamera(pm, projector_from_world, "projector"))


# ====================================================================== scenes
_EPS = 1e-9


@dataclass(frozen=True)
class Plane:
    """The plane ``n · X + offset = 0``; its visible side is the one ``n`` points away from."""

    normal: tuple = (0.0, 0.0, 1.0)
    offset: float = 0.0

    def intersect(self, O, D):
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        den = D @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -(O @ n + self.offset) / den
        t = np.where((np.abs(den) > _EPS) & (t > _EPS), t, np.inf)
        return t, np.broadcast_to(n, D.shape)


@dataclass(frozen=True)
class Sphere:
    center: tuple
    radius: float

    def intersect(self, O, D):
        c = np.asarray(self.center, float)
        oc = O - c
        b = np.einsum("...i,...i->...", oc, D)
        cc = np.einsum("...i,...i->...", oc, oc) - self.radius ** 2
        dd = np.einsum("...i,...i->...", D, D)
        disc = b * b - dd * cc
        sq = np.sqrt(np.maximum(disc, 0))
        t1 = (-b - sq) / dd
        t2 = (-b + sq) / dd
        t = np.where(t1 > _EPS, t1, np.where(t2 > _EPS, t2, np.inf))
        t = np.where(disc >= 0, t, np.inf)
        with np.errstate(invalid="ignore"):
            N = (O + np.where(np.isfinite(t), t, 0)[..., None] * D - c) / self.radius
        return t, N


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``lo ≤ X ≤ hi`` (mm)."""

    lo: tuple
    hi: tuple

    def intersect(self, O, D):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / D
            ta = (lo - O) * inv
            tb = (hi - O) * inv
        tmin = np.minimum(ta, tb)
        tmax = np.maximum(ta, tb)
        tmin = np.where(np.isnan(tmin), -np.inf, tmin)
        tmax = np.where(np.isnan(tmax), np.inf, tmax)
        t0 = tmin.max(-1)
        t1 = tmax.min(-1)
        axis = tmin.argmax(-1)
        hit = (t1 >= t0) & (t1 > _EPS)
        t = np.where(hit, np.where(t0 > _EPS, t0, t1), np.inf)
        N = np.zeros(D.shape)
        sgn = -np.sign(np.take_along_axis(D, axis[..., None], -1))[..., 0]
        np.put_along_axis(N, axis[..., None], sgn[..., None], -1)
        return t, N


@dataclass(frozen=True)
class Scene:
    """Primitives plus a reflectance ``albedo(X) -> (...,)`` in 0..1 (default 1)."""

    primitives: tuple
    albedo: Callable | None = None
    name: str = "scene"
    truth: dict = field(default_factory=dict)   #: the scene's defining numbers (sphere center/radius, …)

    def intersect(self, O, D):
        """Nearest hit along rays ``O + t D``: t (...,) (inf: none), unit normal facing the ray, primitive id."""
        best = np.full(D.shape[:-1], np.inf)
        N = np.zeros(D.shape)
        pid = np.full(D.shape[:-1], -1)
        for i, p in enumerate(self.primitives):
            t, n = p.intersect(O, D)
            closer = t < best
            best = np.where(closer, t, best)
            N = np.where(closer[..., None], n, N)
            pid = np.where(closer, i, pid)
        # orient the normal toward the ray origin
        flip = np.einsum("...i,...i->...", N, D) > 0
        N = np.where(flip[..., None], -N, N)
        return best, N, pid

    def reflectance(self, X):
        if self.albedo is None:
            return np.ones(X.shape[:-1])
        return np.asarray(self.albedo(X), float)


def plane_scene(z: float = 0.0) -> Scene:
    """The base plane ``z = z0`` (mm)."""
    return Scene((Plane((0.0, 0.0, 1.0), -z),), name="plane", truth={"plane": [0.0, 0.0, 1.0, -z]})


def sphere_scene(radius: float = 10.0, center_xy=(0.0, 0.0), on_plane: bool = True) -> Scene:
    """A sphere standing on the base plane (center at ``z = −radius``)."""
    c = (float(center_xy[0]), float(center_xy[1]), -float(radius))
    prims = (Sphere(c, float(radius)),) + ((Plane(),) if on_plane else ())
    return Scene(prims, name="sphere", truth={"center": list(c), "radius": float(radius)})


def step_scene(height: float = 5.0, size=(16.0, 16.0), center_xy=(0.0, 0.0)) -> Scene:
    """A rectangular block of ``height`` mm standing on the base plane (a step object)."""
    cx, cy = center_xy
    lo = (cx - size[0] / 2, cy - size[1] / 2, -float(height))
    hi = (cx + size[0] / 2, cy + size[1] / 2, 0.0)
    return Scene((Box(lo, hi), Plane()), name="step", truth={"box_lo": list(lo), "box_hi": list(hi)})


def dot_grid_scene(target, origin_xy=None) -> Scene:
    """A planar dot target (``targets.DotGrid``) on the plane ``z = 0``, centred at the origin by default."""
    if origin_xy is None:
        origin_xy = (-(target.cols - 1) * target.pitch / 2, -(target.rows - 1) * target.pitch / 2)
    ox, oy = origin_xy

    def albedo(X):
        return 0.05 + 0.95 * np.asarray(target.color(X[..., 0] - ox, X[..., 1] - oy), float)

    return Scene((Plane(),), albedo=albedo, name="dots", truth={"origin_xy": [ox, oy]})


# ====================================================================== rendering
@dataclass
class PixelTruth:
    """Exact truth for one camera, per pixel center (H, W)."""

    u: np.ndarray        #: projector x of the seen point (NaN where nothing lit is seen)
    v: np.ndarray        #: projector y
    points: np.ndarray   #: (H, W, 3) world point seen (NaN where the ray misses)
    hit: np.ndarray      #: the ray hits the scene
    lit: np.ndarray      #: … and the point is lit by the projector (not in its shadow, inside its image)

    @property
    def shadow(self) -> np.ndarray:
        """Pixels seeing the scene but not lit by the projector."""
        return self.hit & ~self.lit


def _surface(cam: PosedCamera, scene: Scene, unit: FringeUnit, rays_cam):
    R = cam.cam_from_world.R
    C = cam.center
    D = rays_cam @ R                                   # world directions (R^T r)
    O = np.broadcast_to(C, D.shape)
    t, N, _ = scene.intersect(O, D)
    hit = np.isfinite(t)
    X = np.where(hit[..., None], C + np.where(hit, t, 0)[..., None] * D, np.nan)
    # lighting from the projector
    P = unit.projector
    Cp = P.center
    L = Cp - np.where(hit[..., None], X, 0)
    dist = np.linalg.norm(L, axis=-1)
    Ld = L / np.maximum(dist, 1e-12)[..., None]
    cosi = np.einsum("...i,...i->...", N, Ld)
    # shadow: anything between X and the projector (offset the start to leave the surface)
    start = np.where(hit[..., None], X, 0) + 1e-6 * Ld
    ts, _, _ = scene.intersect(start, Ld)
    free = ~(ts < dist - 2e-6)
    uvp = P.project(np.where(hit[..., None], X, 0))
    pw, ph = P.model.image_size
    inside = np.isfinite(uvp).all(-1) & (uvp[..., 0] >= -0.5) & (uvp[..., 0] <= pw - 0.5) & \
        (uvp[..., 1] >= -0.5) & (uvp[..., 1] <= ph - 0.5)
    lit = hit & free & (cosi > 1e-3) & inside
    return X, hit, lit, uvp, np.clip(cosi, 0, 1), scene.reflectance(np.where(hit[..., None], X, 0))


@dataclass
class FringeRender:
    """Rendered frames and exact truth for every camera."""

    images: list       #: per camera: frame name -> (H, W) image
    truth: list        #: per camera: :class:`PixelTruth`
    settings: dict


def render_fringe(unit: FringeUnit, scene: Scene, patterns: PatternSet, *, frames: Sequence[str] | None = None,
                  ambient: float = 0.08, gain: float = 0.8, gamma: float = 1.0, blur: float = 0.0,
                  noise: float = 0.0, seed=None, dtype=np.uint8, supersample: int = 1,
                  cameras: Sequence[int] | None = None, response: Callable | None = None,
                  drive: Callable | None = None) -> FringeRender:
    """Render the fringe frames of ``patterns`` on ``scene`` as seen by the unit's cameras.

    Parameters
    ----------
    unit : the cameras and the projector.
    scene : what they look at.
    patterns : the projected :class:`~sightline.targets.fringe_patterns.PatternSet` (its
        ``frame_names`` and ``value(name, u, v) -> 0..1``).
    frames : which frames (default all of ``patterns.frame_names``).
    ambient, gain : photometry, fractions of 255: ``albedo · (ambient + gain · cos i · pattern^γ)``.
    gamma : the projector's response exponent γ (1: linear).
    blur : Gaussian defocus blur std (camera px); 0 none.
    noise : additive Gaussian noise std (grey levels of 255).
    seed : noise seed (int or Generator).
    dtype : ``uint8``, ``uint16`` (×257) or a float type (0..255, not quantised).
    supersample : sub-samples per pixel and axis for the intensities (truth is at the pixel center).
    cameras : indices of the cameras to render (default all).
    response : the projector's response ``g`` (0..1 → 0..1, e.g. a
        :class:`~sightline.models.response.ProjectorResponse`), used instead of ``pattern^γ``.
    drive : what the projector is driven with for a pattern value (0..1 → 0..1), before ``response``
        or γ: e.g. the pre-distortion ``g⁻¹`` quantised to 8 bits. Default: the pattern itself.

    Returns
    -------
    :class:`FringeRender`.
    """
    for name, val in (("blur", blur), ("noise", noise), ("ambient", ambient), ("gain", gain)):
        if not (np.isfinite(val) and val >= 0):
            raise SightlineError(f"{name} must be a finite number ≥ 0, got {val!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    names = tuple(frames) if frames is not None else tuple(patterns.frame_names)
    idx = range(len(unit.cameras)) if cameras is None else cameras
    images, truths = [], []
    dtype = np.dtype(dtype)
    for ci in idx:
        cam = unit.cameras[ci]
        rays = ray_table(cam.model).pixel_rays(int(supersample))
        subs = [_surface(cam, scene, unit, rays[s]) for s in range(rays.shape[0])]
        X, hit, lit, uvp, _, _ = subs[len(subs) // 2] if supersample % 2 else _surface(
            cam, scene, unit, ray_table(cam.model).pixel_rays(1)[0])
        tu = np.where(lit, uvp[..., 0], np.nan)
        tv = np.where(lit, uvp[..., 1], np.nan)
        truths.append(PixelTruth(tu, tv, X, hit, lit))
        # per sub-sample, what every frame uses: the lit projector coordinates (0 elsewhere) and gain · cos i
        lit_uv = [(np.where(ls, uvs[..., 0], 0), np.where(ls, uvs[..., 1], 0)) for _, _, ls, uvs, _, _ in subs]
        gain_cos = [gain * cs for _, _, _, _, cs, _ in subs]
        out = {}
        for fname in names:
            acc = 0.0
            for (Xs, hs, ls, uvs, cs, alb), (lu, lv), gc in zip(subs, lit_uv, gain_cos):
                pat = np.where(ls, patterns.value(fname, lu, lv), 0.0)
                if drive is not None:
                    pat = drive(pat)
                if response is not None:
                    pat = response(pat)
                elif gamma != 1.0:
                    pat = pat ** gamma
                acc = acc + np.where(hs, alb * (ambient + gc * pat), 0.0)
            out[fname] = sensor_response(255.0 * acc / len(subs), blur=blur, noise=noise, rng=rng, dtype=dtype)
        del subs, lit_uv, gain_cos
        images.append(out)
    settings = {"ambient": ambient, "gain": gain, "gamma": gamma if response is None else None,
                "response": getattr(response, "source", None) if response is not None else None,
                "predistorted": drive is not None, "blur_px": blur, "noise_grey": noise,
                "dtype": str(dtype), "supersample": supersample, "scene": scene.name,
                "projector": "ideal: the continuous pattern function at the lit point's projector coordinate"}
    return FringeRender(images, truths, settings)


__all__ = ["PosedCamera", "FringeUnit", "unit_from_rig", "look_at", "demo_unit", "Plane", "Sphere", "Box", "Scene",
           "plane_scene", "sphere_scene", "step_scene", "dot_grid_scene", "PixelTruth", "FringeRender",
           "render_fringe"]
