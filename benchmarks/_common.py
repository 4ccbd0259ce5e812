"""Shared helpers for the benchmarks: a seeded synthetic planar-calibration set; timing per image.

The observations are exact projections of a checkerboard's inner corners through a known camera
plus i.i.d. Gaussian pixel noise. Poses are drawn here (not from :mod:`sightline.synth`) so the
benchmarks depend only on the stable core (models, targets, observations, calibrate):

* orientation: the board starts fronto-parallel (target axes = camera axes), is rolled about the
  optical axis by a uniform angle in [-180°, 180°), then tilted by a uniform angle in
  ``tilt_deg`` (default 10–45°) about a uniformly random axis in the sensor plane;
* distance and position: a fill fraction ``f`` is drawn uniformly in ``fill`` (default 0.30–0.80);
  the board center is put at the depth where the fronto-parallel board would span ``f`` of the
  image (the larger of its width and height fractions) and at a random image position; the view is
  kept only if the whole printed board (outer squares included, distortion applied) lies inside
  the image with a 4 px margin and the projected inner-corner bounding box spans between 30 % and
  80 % of the image (larger of the two axis fractions). Otherwise it is drawn again.

Poses map target → camera: ``p_cam = R(rvec) @ P + tvec`` (``R_cam_target``, as cv2.calibrateCamera).
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
from scipy.spatial.transform import Rotation

from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.targets import Checkerboard

IMAGE_SIZE = (640, 480)
#: the true camera of both benchmarks (opencv5, k3 = 0 so that "k3 fixed at 0" is the true model)
TRUE_PARAMS = dict(fx=520.0, fy=522.0, cx=322.5, cy=236.0, k1=-0.28, k2=0.09, p1=0.0012, p2=-0.0008, k3=0.0)
REPORTED = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")


def true_camera() -> CameraModel:
    return CameraModel.create("opencv5", IMAGE_SIZE, **TRUE_PARAMS)


def board() -> Checkerboard:
    """9 × 6 inner corners, 30 mm squares."""
    return Checkerboard(9, 6, 30.0)


def _outline(target: Checkerboard, per_edge: int = 12) -> np.ndarray:
    x0, x1, y0, y1 = target.extent
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    xs = np.concatenate([x0 + (x1 - x0) * s, np.full_like(s, x1), x1 - (x1 - x0) * s, np.full_like(s, x0)])
    ys = np.concatenate([np.full_like(s, y0), y0 + (y1 - y0) * s, np.full_like(s, y1), y1 - (y1 - y0) * s])
    return np.stack([xs, ys, np.zeros_like(xs)], -1)


def random_poses(rng: np.random.Generator, n: int, cam: CameraModel, target: Checkerboard,
                 tilt_deg=(10.0, 45.0), fill=(0.30, 0.80), margin: float = 4.0, max_tries: int = 10000):
    """``n`` random well-spread poses (rvecs (n, 3), tvecs (n, 3)); see the module docstring."""
    w, h = cam.image_size
    fx, fy, cx, cy = (cam.get(k) for k in ("fx", "fy", "cx", "cy"))
    corners = target.points()
    c0 = corners.mean(0)
    span_x = np.ptp(corners[:, 0])
    span_y = np.ptp(corners[:, 1])
    outline = _outline(target) - c0
    local = corners - c0
    rv, tv = [], []
    tries = 0
    while len(rv) < n:
        tries += 1
        if tries > max_tries:
            raise RuntimeError("could not place the board; check the camera and the fill range")
        roll = rng.uniform(-np.pi, np.pi)
        tilt = np.deg2rad(rng.uniform(*tilt_deg))
        phi = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        R = Rotation.from_rotvec(axis * tilt) * Rotation.from_rotvec([0.0, 0.0, roll])
        f = rng.uniform(*fill)
        # fronto-parallel spans: a rolled board's bounding box, approximately
        ex = abs(np.cos(roll)) * span_x + abs(np.sin(roll)) * span_y
        ey = abs(np.sin(roll)) * span_x + abs(np.cos(roll)) * span_y
        z = max(fx * ex / (f * w), fy * ey / (f * h))
        u, v = rng.uniform(0, w), rng.uniform(0, h)
        center = np.array([(u - cx) / fx * z, (v - cy) / fy * z, z])
        Rm = R.as_matrix()
        q = outline @ Rm.T + center
        if not np.all(q[:, 2] > 0):
            continue
        uv = cam.project(q)
        if not np.isfinite(uv).all():
            continue
        if uv.min() < margin or uv[:, 0].max() > w - 1 - margin or uv[:, 1].max() > h - 1 - margin:
            continue
        # distortion must not fold the outline back: the outline stays within the monotonic zone
        x = q[:, :2] / q[:, 2:]
        if (x**2).sum(1).max() > 1.0:
            continue
        uvc = cam.project(local @ Rm.T + center)
        frac = max(np.ptp(uvc[:, 0]) / w, np.ptp(uvc[:, 1]) / h)
        if not (fill[0] <= frac <= fill[1]):
            continue
        rv.append(R.as_rotvec())
        # target origin is corner 0: t = center − R c0
        tv.append(center - Rm @ c0)
    return np.array(rv), np.array(tv)


def synthetic_observations(seed: int, n_views: int, sigma: float = 0.3, cam: CameraModel | None = None,
                           target: Checkerboard | None = None):
    """(Observations, rvecs, tvecs, clean pixels (V, N, 2)) for ``n_views`` seeded random views."""
    cam = true_camera() if cam is None else cam
    target = board() if target is None else target
    rng = np.random.default_rng(seed)
    rvecs, tvecs = random_poses(rng, n_views, cam, target)
    P = target.points()
    clean = np.stack([cam.project(P, r, t) for r, t in zip(rvecs, tvecs)])
    noisy = clean + rng.normal(0.0, sigma, clean.shape)
    views = tuple(View(f"v{i:04d}", target.ids, noisy[i]) for i in range(n_views))
    return Observations(target, cam.image_size, views), rvecs, tvecs, clean


def opencv_inputs(obs: Observations):
    """(object points, image points) lists in the float32 layout cv2.calibrateCamera wants."""
    objp = [obs.target.points(v.ids).astype(np.float32).reshape(-1, 1, 3) for v in obs.views]
    imgp = [v.pixels.astype(np.float32).reshape(-1, 1, 2) for v in obs.views]
    return objp, imgp


def opencv_params(K, dist) -> dict:
    d = np.asarray(dist, float).reshape(-1)
    return dict(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], k1=d[0], k2=d[1], p1=d[2], p2=d[3],
                k3=d[4] if d.size > 4 else 0.0)


def machine() -> dict:
    """What ran the benchmark: CPU model, core count, library versions, thread settings."""
    import cv2
    import scipy

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:  # `nproc` itself obeys OMP_NUM_THREADS, which --threads sets; count the usable CPUs instead
        nproc = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        nproc = os.cpu_count()
    return {
        "cpu": cpu, "nproc": nproc, "python": platform.python_version(), "numpy": np.__version__,
        "scipy": scipy.__version__, "opencv": cv2.__version__, "cv2_threads": cv2.getNumThreads(),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def time_per_image(images, methods: dict, repeats: int) -> dict:
    """Wall and CPU seconds of each method on each image, each timed after a call of its own.

    Per image, each method of ``methods`` (name → callable of the image) runs once untimed and
    then ``repeats`` times timed, before the next method's turn: as in a loop over images, a
    method is timed in the state its own previous call left. Alternating the methods call by
    call would charge each with what the other leaves behind: a call right after
    ``findChessboardCornersSB`` (its thread pool, the caches it filled) runs about 15 % slower,
    one after our detector does not (docs/benchmarks.md, section 7).

    Returns
    -------
    dict
        ``{name: {"wall": (n_images, repeats), "cpu": (n_images, repeats)}}`` in seconds; CPU is
        ``process_time`` (every thread of the process).
    """
    out = {name: {"wall": np.zeros((len(images), repeats)), "cpu": np.zeros((len(images), repeats))}
           for name in methods}
    for i, g in enumerate(images):
        for name, method in methods.items():
            method(g)
            for k in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                method(g)
                out[name]["wall"][i, k] = time.perf_counter() - t0
                out[name]["cpu"][i, k] = time.process_time() - c0
    return out
