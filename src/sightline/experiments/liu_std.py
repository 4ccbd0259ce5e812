"""Is the laser sensor's std honest? z = (calibrated − truth) / std over seeds (issue 14).

The set-up of the laser tests (``tests/test_laser_fixtures.py``: a 640 × 480 pinhole camera, fx 800,
``concentric:20,40,60:width=1.5``, a light plane crossing the optical axis near 400 mm, 3 × 3
anti-aliasing, blur 0.7 px, noise 1 grey level), with ``n_views`` target views and ``n_views`` stripe
views per seed. Each seed is calibrated with :func:`sightline.calibrate.light_plane.calibrate_sensor`
(the vanishing route with bundle adjustment, and the standard route: Zhang + fitted plane), and

* the camera: z of fx, fy, cx, cy with the sensor's std (per-view, :func:`view_cluster_covariance`)
  and with the engine's std (every feature an independent error: ``camera_std_iid``);
* the light plane: z of the normal along the two tangent directions of the calibrated normal and of
  the offset, with the plane's covariance (per-view errors plus the camera's uncertainty).

An honest std gives RMS z ≈ 1; with 6 seeds × 4 parameters RMS z itself scatters by about ±15 %.
"""

from __future__ import annotations

import numpy as np

from sightline.calibrate.light_plane import _tangent_basis

#: the set-up (tests/test_laser_fixtures.py)
CAMERA = {"image_size": (640, 480), "fx": 800.0, "fy": 802.0, "cx": 322.5, "cy": 236.0}
TARGET_SPEC = "concentric:20,40,60:width=1.5"
NORMAL = (0.02, 0.958, -0.287)
LASER_ORIGIN = (0.0, -120.0, 0.0)
RENDER = {"supersample": 3, "blur": 0.7, "noise": 1.0}
SHEET_SIGMA_MM = 0.25
ROUTES = {"vanishing": ("vanishing", "vanishing"), "standard": ("zhang", "fit")}
#: target (and stripe) views per seed
N_VIEWS = 20
#: RMS z counted as honest
HONEST = (0.9, 1.1)


def _setup():
    from sightline.models import CameraModel
    from sightline.targets import parse_target

    c = CAMERA
    cam = CameraModel.create("pinhole", c["image_size"], fx=c["fx"], fy=c["fy"], cx=c["cx"], cy=c["cy"])
    n = np.asarray(NORMAL, float)
    n = n / np.linalg.norm(n)
    return cam, parse_target(TARGET_SPEC), n, float(-n @ np.asarray(LASER_ORIGIN))


def simulate(seed: int, n_views: int = 20, tick=None):
    """Rendered and detected target and stripe views of one seed.

    Parameters
    ----------
    seed : poses and noise.
    n_views : target views, and as many stripe views.
    tick : ``tick(label)`` before each image (``label`` names it), or None.

    Returns
    -------
    tuple
        ``(target_views, stripe_views)``.
    """
    from sightline.detect.concentric import detect_concentric
    from sightline.detect.stripe import detect_stripe_view
    from sightline.synth import random_views, render_target
    from sightline.synth.laser import poses_with_stripe_through_center, render_target_stripe

    cam, target, n, d = _setup()
    tick = tick or (lambda label: None)
    tv = []
    for i, pose in enumerate(random_views(cam, target, n_views, seed, tilt_range_deg=(30, 50), fill=(0.55, 0.7))):
        tick(f"seed {seed}: target image {i + 1}/{n_views}")
        img = render_target(cam, pose, target, seed=1000 * seed + i, **RENDER)
        tv.append(detect_concentric(img, target, sigma=1.5).view(f"target_{i:02d}"))
    sv = []
    poses = poses_with_stripe_through_center(cam, target, n, d, n_views, 7919 + seed, depth=(330, 450),
                                             tilt_deg=(25, 45))
    for i, pose in enumerate(poses):
        tick(f"seed {seed}: stripe image {i + 1}/{n_views}")
        img = render_target_stripe(cam, pose, target, n, d, sheet_sigma=SHEET_SIGMA_MM, seed=500000 + 1000 * seed + i,
                                   **RENDER)
        sv.append(detect_stripe_view(img, target, f"stripe_{i:02d}", sigma=1.5))
    return tv, sv


def z_scores(sc, cam, n_true, d_true) -> dict:
    """z of one calibration: camera (per-view and engine std) and light plane.

    Parameters
    ----------
    sc : :class:`~sightline.calibrate.light_plane.SensorCalibration`.
    cam : the true camera.
    n_true, d_true : the true light plane.

    Returns
    -------
    dict
        ``camera`` and ``camera_iid``: fx, fy, cx, cy -> z; ``plane``: ``normal_1``, ``normal_2``, ``offset`` -> z.
    """
    t, p = cam.as_dict(), sc.camera.as_dict()
    keys = ("fx", "fy", "cx", "cy")
    out = {"camera": {k: float((p[k] - t[k]) / sc.camera_std[k]) for k in keys},
           "camera_iid": {k: float((p[k] - t[k]) / sc.camera_std_iid[k]) for k in keys}}
    pl = sc.light.plane
    C = pl.covariance
    n = np.asarray(pl.normal, float)
    e = np.r_[n - n_true, pl.offset - d_true]
    e1, e2 = _tangent_basis(n)
    z = {}
    for name, u in (("normal_1", np.r_[e1, 0.0]), ("normal_2", np.r_[e2, 0.0]), ("offset", np.r_[0, 0, 0, 1.0])):
        z[name] = float(u @ e / np.sqrt(max(u @ C @ u, 1e-300)))
    out["plane"] = z
    return out


def _rms(values) -> float:
    v = np.asarray(list(values), float)
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def summarize(per_seed: list) -> dict:
    """RMS z per route, group and parameter over seeds.

    Parameters
    ----------
    per_seed : list of {route: :func:`z_scores`}.

    Returns
    -------
    dict
        route -> group -> ``{"rms_z", "max_abs_z", "per_parameter": {name: rms}}``, plus ``honest``
        (each route's camera and plane RMS z within :data:`HONEST`) and ``seeds``.
    """
    out = {"seeds": len(per_seed), "honest_range": list(HONEST)}
    ok = True
    for route in ROUTES:
        r = {}
        for group in ("camera", "camera_iid", "plane"):
            zs = [s[route][group] for s in per_seed]
            names = list(zs[0])
            allz = [z[k] for z in zs for k in names]
            r[group] = {"rms_z": _rms(allz), "max_abs_z": float(np.max(np.abs(allz))),
                        "per_parameter": {k: _rms(z[k] for z in zs) for k in names}}
            if group != "camera_iid":
                ok &= HONEST[0] <= r[group]["rms_z"] <= HONEST[1]
        out[route] = r
    out["honest"] = bool(ok)
    return out


def std_check(seeds: int = 6, n_views: int = 20, seed: int = 0, progress=None, base: int = 0, total: int = 0) -> dict:
    """The check over ``seeds`` seeds (``seed``, ``seed + 1``, …) of ``n_views`` + ``n_views`` views.

    Parameters
    ----------
    seeds : number of seeds (≥ 2).
    n_views : target and stripe views per seed.
    seed : the first seed.
    progress : ``cb(done, total, label)`` or None.
    base, total : progress offset and total.

    Returns
    -------
    dict
        :func:`summarize` plus ``n_views``, ``first_seed`` and ``per_seed`` (the z values).
    """
    from sightline.calibrate.light_plane import calibrate_sensor

    cam, target, n, d = _setup()
    k = base

    def tick(label):                    # before each step: ``k`` steps are done, ``label`` runs now
        nonlocal k
        if progress:
            progress(k, total or k + 1, label)
        k += 1

    per_seed = []
    for s in range(int(seed), int(seed) + int(seeds)):
        tv, sv = simulate(s, n_views, tick)
        tick(f"seed {s}: std check calibrations")
        per_seed.append({route: z_scores(calibrate_sensor(tv, sv, target, cam.image_size, camera=cm, plane=pm),
                                         cam, n, d) for route, (cm, pm) in ROUTES.items()})
    out = summarize(per_seed)
    out.update(n_views=int(n_views), first_seed=int(seed), per_seed=per_seed)
    return out


__all__ = ["CAMERA", "TARGET_SPEC", "ROUTES", "HONEST", "N_VIEWS", "simulate", "z_scores", "summarize", "std_check"]
