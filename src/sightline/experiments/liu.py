"""Liu et al. 2018, Table 2 in simulation: known 100 mm and 200 mm segments measured with the sensor.

The paper calibrates a camera + line laser from 20 images of its concentric-circle target and 20
images with the stripe through the circle center, then measures two known segments (100 mm and
200 mm) ten times in all and reports the relative length errors: mean 0.17 % with its vanishing-point
calibration, 0.34 % with Zhang's intrinsics and the same light-plane method. (Its own table is not
self-consistent: 99.60 → 0.4 % and 100.88 → 0.12 % cannot both hold; we quote its averages.)

Here every image is rendered (:mod:`sightline.synth`, anti-aliased, blurred, noisy, 8-bit) and the
full pipeline runs: detection of the target and the stripe, calibration, measurement of the marks on
the stripe. Every choice the paper leaves open is in :data:`CHOICES` and printed by ``sightline
reproduce liu``. Nothing is tuned to the paper's figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import SightlineError

PAPER = {"vanishing": {"mean_relative_error_pct": 0.17}, "zhang": {"mean_relative_error_pct": 0.34},
         "segments_mm": [100.0] * 5 + [200.0] * 5,
         "vanishing_mm": [99.60, 99.86, 100.88, 100.23, 100.11, 199.89, 200.21, 199.90, 199.89, 200.12],
         "zhang_mm": [100.40, 99.36, 99.48, 100.32, 100.15, 200.15, 199.12, 199.42, 199.89, 200.16],
         "note": "the paper's per-row errors do not all match its lengths (e.g. 100.88 mm listed as 0.12 %)"}

CAMERA = {"model": "pinhole", "image_size": (1280, 1024), "fx": 2000.0, "fy": 2004.0, "cx": 645.3, "cy": 508.7}
TARGET_SPEC = "concentric:25,50,75,100:width=2"
LASER_ORIGIN = (0.0, -200.0, 0.0)
LASER_NORMAL = (0.02, 0.948, -0.317)
SHEET_SIGMA_MM = 0.3
RENDER = {"supersample": 4, "blur": 0.8, "noise": 1.0}
N_TARGET, N_STRIPE, N_SEGMENTS = 20, 20, 10
MAX_TRIALS = 3

CHOICES = {
    "camera": "pinhole 1280x1024 px, fx 2000, fy 2004, (cx, cy) = (645.3, 508.7) px, no distortion (the paper assumes "
              "negligible distortion; its intrinsics are not legible in the text)",
    "target": f"{TARGET_SPEC}: circles of radius 25, 50, 75, 100 mm and the two diameters, lines 2 mm wide, black "
              "(0.1) on white (0.9)",
    "laser": "light plane through (0, -200, 0) mm in the camera frame (200 mm above the lens), normal ∝ (0.02, 0.948, "
             "-0.317): it crosses the optical axis at ≈ 600 mm; Gaussian sheet σ = 0.3 mm",
    "target_views": f"{N_TARGET} laser-off images, target tilted 25–50° about golden-angle-spread axes, rolled ±30°, "
                    "filling 50–70 % of the image diagonal (≈ 0.5–0.7 m away)",
    "stripe_views": f"{N_STRIPE} laser-on images with the circle center on the light sheet (as the paper requires), "
                    "0.45–0.65 m deep, tilt 20–45°, any roll but ≥ 15° between the stripe and a diameter; ambient 0.35, "
                    "laser peak 0.6 of full scale",
    "render": "4×4 anti-aliasing, Gaussian blur σ 0.8 px, Gaussian noise σ 1 gray level, 8-bit",
    "segments": f"{N_SEGMENTS} segments of 100 mm and {N_SEGMENTS} of 200 mm: a white bar with two dark 4 mm marks "
                "L apart, the laser running along it, its center at a random point of the sheet 0.5–0.6 m deep and "
                "±40 mm across, tilted ±30° about the bar; length = distance between the mark centers, each the "
                "mean of its two triangulated edge points (half-level crossings of the stripe height)",
    "vanishing": "the paper's method: linear vanishing-point intrinsics (LSQ vanishing points over all circles, "
                 "homogeneous linear system) and extrinsics, light-plane normal from the stripe vanishing points, "
                 "offset from the stripe points on the posed target (stripe-view poses from the vanishing points, "
                 "refined with the camera fixed)",
    "vanishing_refined": "the same after bundle adjustment of intrinsics and poses (engine)",
    "zhang_vanishing_plane": "the paper's comparison: Zhang's intrinsics (sightline calibrate_camera, pinhole) and the "
                             "same vanishing light-plane method",
    "standard": "the issue's standard route: Zhang's intrinsics and a plane fitted to the stripe points of all poses",
    "trials": f"each trial is a full simulation (≈ 60 renders); at most {MAX_TRIALS} are run whatever --trials asks; "
              "the table shows trial 0, the summary the mean over trials",
}

METHODS = {"vanishing": ("vanishing-linear", "vanishing"), "vanishing_refined": ("vanishing", "vanishing"),
           "zhang_vanishing_plane": ("zhang", "vanishing"), "standard": ("zhang", "fit")}


@dataclass(frozen=True)
class SegmentMeasurement:
    """One known segment measured with a calibrated sensor.

    Parameters
    ----------
    standard_mm : float
        The segment's true length, mm.
    measured_mm : float
        The distance between the triangulated mark centers.
    relative_error_pct : float
        ``100 |measured − standard| / standard``.
    """

    standard_mm: float
    measured_mm: float
    relative_error_pct: float

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
        """
        return {"standard_mm": self.standard_mm, "measured_mm": self.measured_mm,
                "relative_error_pct": self.relative_error_pct}


@dataclass(frozen=True)
class LiuMethodResult:
    """One calibration route of one trial (a key of :data:`METHODS`).

    Parameters
    ----------
    camera, plane : str
        The camera and light-plane methods (:func:`sightline.calibrate.light_plane.calibrate_sensor`).
    mean_relative_error_pct : float
        Mean over the segments.
    segments : tuple of SegmentMeasurement
    intrinsics, intrinsics_error, intrinsics_std : dict
        fx, fy, cx, cy: estimated, minus the truth, standard deviation (px).
    light_plane : dict
        The calibrated plane (:meth:`LightPlane.to_dict`).
    normal_error_deg, offset_error_mm : float
        The plane against the truth.
    warnings : tuple of str
    model : str
        The camera model fitted (``pinhole``, or ``opencv5`` for the distortion routes).
    """

    camera: str
    plane: str
    mean_relative_error_pct: float
    segments: tuple
    intrinsics: dict
    intrinsics_error: dict
    intrinsics_std: dict
    light_plane: dict
    normal_error_deg: float
    offset_error_mm: float
    warnings: tuple
    model: str = "pinhole"

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
        """
        return {"camera": self.camera, "plane": self.plane, "mean_relative_error_pct": self.mean_relative_error_pct,
                "segments": [r.to_dict() for r in self.segments], "intrinsics": dict(self.intrinsics),
                "intrinsics_error": dict(self.intrinsics_error), "intrinsics_std": dict(self.intrinsics_std),
                "light_plane": dict(self.light_plane), "normal_error_deg": self.normal_error_deg,
                "offset_error_mm": self.offset_error_mm, "warnings": list(self.warnings), "model": self.model}


@dataclass(frozen=True)
class LiuResult:
    """The simulation (:func:`reproduce`).

    Parameters
    ----------
    setup : dict
        Choices, camera, target, the true light plane, trials requested, seed.
    trials : tuple of dict
        Per trial: method name -> :class:`LiuMethodResult`.
    lens : dict or None
        Through a real lens (:mod:`sightline.experiments.liu_lens`): every route's error in one trial
        (``routes``) and over seeds (``study``).
    std_check : dict or None
        :func:`sightline.experiments.liu_std.std_check`: RMS z of the sensor's std.
    """

    setup: dict
    trials: tuple = ()
    lens: dict | None = None
    std_check: dict | None = None

    def to_dict(self) -> dict:
        """The JSON form (``sightline reproduce liu --json``): trial 0 per method, means over trials.

        Returns
        -------
        dict
        """
        t0 = self.trials[0]
        out = {k: t0[k].to_dict() for k in METHODS}
        for k in METHODS:
            out[k]["mean_over_trials_pct"] = float(np.mean([t[k].mean_relative_error_pct for t in self.trials]))
        out["paper"] = PAPER
        out["trials_run"] = len(self.trials)
        out["setup"] = self.setup
        if self.lens is not None:
            out["lens"] = self.lens
        if self.std_check is not None:
            out["std_check"] = self.std_check
        return out


def _camera():
    from sightline.models import CameraModel

    c = CAMERA
    return CameraModel.create(c["model"], c["image_size"], fx=c["fx"], fy=c["fy"], cx=c["cx"], cy=c["cy"])


#: issue 14: a real lens for the Liu simulation (experiments.liu_lens), opencv5 coefficients (normalised coordinates)
LENS = {"k1": -0.12, "k2": 0.10, "p1": 3e-4, "p2": -2e-4, "k3": 0.0}
LENS_METHODS = {"vanishing": ("vanishing-linear", "vanishing"),
                "vanishing_refined": ("vanishing", "vanishing"),
                "vanishing_refined_distortion": ("vanishing", "vanishing", "opencv5"),
                "zhang_vanishing_plane": ("zhang", "vanishing"),
                "standard": ("zhang", "fit"),
                "standard_distortion": ("zhang", "fit", "opencv5")}


def lens_camera():
    """The experiment's camera with :data:`LENS` distortion.

    Returns
    -------
    CameraModel (``opencv5``)
    """
    from sightline.models import CameraModel

    c = CAMERA
    return CameraModel.create("opencv5", c["image_size"], fx=c["fx"], fy=c["fy"], cx=c["cx"], cy=c["cy"], **LENS)


def corner_distortion_px() -> float:
    """How far the lens moves the image corner (px).

    Returns
    -------
    float
    """
    from sightline.models import CameraModel

    c = CAMERA
    pin = CameraModel.create("pinhole", c["image_size"], fx=c["fx"], fy=c["fy"], cx=c["cx"], cy=c["cy"])
    cam = lens_camera()
    w, h = c["image_size"]
    ray = pin.unproject(np.array([[0.0, 0.0], [w - 1.0, h - 1.0]]))
    return float(np.max(np.linalg.norm(cam.project(ray) - pin.project(ray), axis=-1)))


def _laser():
    n = np.asarray(LASER_NORMAL, float)
    n = n / np.linalg.norm(n)
    return n, float(-n @ np.asarray(LASER_ORIGIN))


def simulate(seed: int, cam=None, render=None, tick=None):
    """The renders of one trial, detected: target views, stripe views and the segments' mark edges.

    Parameters
    ----------
    seed : the trial's seed (poses, segments and image noise all draw from it).
    cam : the rendering camera (default the pinhole :data:`CAMERA`).
    render : overrides of :data:`RENDER`.
    tick : ``tick(label)`` before each image (``label`` names it), or None.

    Returns
    -------
    tuple
        ``(target_views, stripe_views, segments)``, ``segments`` a list of ``(length_mm, edges)``.
    """
    rset = RENDER if render is None else {**RENDER, **render}
    from sightline.detect.concentric import detect_concentric
    from sightline.detect.stripe import detect_stripe_view
    from sightline.measure.laser import mark_edges
    from sightline.synth import random_views, render_target
    from sightline.synth.laser import gauge_bar, poses_with_stripe_through_center, render_scene_stripe, \
        render_target_stripe
    from sightline.targets import parse_target

    cam = _camera() if cam is None else cam
    target = parse_target(TARGET_SPEC)
    n, d = _laser()
    rng = np.random.default_rng(seed)
    tick = tick or (lambda label: None)

    tviews = []
    for i, pose in enumerate(random_views(cam, target, N_TARGET, rng, tilt_range_deg=(25, 50), fill=(0.5, 0.7))):
        tick(f"target image {i + 1}/{N_TARGET}")
        img = render_target(cam, pose, target, seed=rng, **rset)
        tviews.append(detect_concentric(img, target).view(f"target_{i:02d}"))
    sviews = []
    for i, pose in enumerate(poses_with_stripe_through_center(cam, target, n, d, N_STRIPE, rng,
                                                               depth=(450, 650), tilt_deg=(20, 45))):
        tick(f"stripe image {i + 1}/{N_STRIPE}")
        img = render_target_stripe(cam, pose, target, n, d, sheet_sigma=SHEET_SIGMA_MM, seed=rng, **rset)
        sviews.append(detect_stripe_view(img, target, f"stripe_{i:02d}"))
    segs = []
    for j, L in enumerate([100.0] * N_SEGMENTS + [200.0] * N_SEGMENTS):
        tick(f"segment image {j + 1}/{2 * N_SEGMENTS}")
        c = np.array([rng.uniform(-40, 40), 0.0, rng.uniform(500, 600)])
        face, truth = gauge_bar(n, d, c, L, tilt_deg=rng.uniform(-30, 30))
        img = render_scene_stripe(cam, [face], n, d, sheet_sigma=SHEET_SIGMA_MM, seed=rng, **rset)
        e = mark_edges(img)
        if len(e) != 2:
            raise SightlineError(f"segment image shows {len(e)} marks instead of 2")
        segs.append((L, e))
    return tviews, sviews, segs


def calibrate_routes(cam, data, methods=None, tick=None) -> dict:
    """Every route of ``methods`` calibrated on one trial's detections, and the segments measured.

    Parameters
    ----------
    cam : the true (rendering) camera, for the errors.
    data : :func:`simulate`'s ``(target_views, stripe_views, segments)``.
    methods : route -> ``(camera, plane)`` or ``(camera, plane, model)`` (default :data:`METHODS`).
    tick : ``tick(label)`` before each route (``label``: ``"calibrate ROUTE"``), or None.

    Returns
    -------
    dict
        route -> :class:`LiuMethodResult`.
    """
    from sightline.calibrate.light_plane import calibrate_sensor
    from sightline.measure.laser import LaserSensor, marks_from_edges
    from sightline.targets import parse_target

    methods = METHODS if methods is None else methods
    tick = tick or (lambda label: None)
    target = parse_target(TARGET_SPEC)
    n, d = _laser()
    tviews, sviews, segs = data
    out = {}
    truth_params = cam.as_dict()
    for name, (cm, pm, *mm) in methods.items():
        tick(f"calibrate {name}")
        sc = calibrate_sensor(tviews, sviews, target, cam.image_size, camera=cm, plane=pm,
                              model=mm[0] if mm else "pinhole")
        sensor = LaserSensor(sc.camera, sc.light.plane.normal, sc.light.plane.offset)
        rows = []
        for L, e in segs:
            M = marks_from_edges(sensor, e)
            m = float(np.linalg.norm(M[1] - M[0]))
            rows.append(SegmentMeasurement(L, m, 100 * abs(m - L) / L))
        p = sc.camera.as_dict()
        out[name] = LiuMethodResult(
            camera=cm, plane=pm,
            mean_relative_error_pct=float(np.mean([r.relative_error_pct for r in rows])),
            segments=tuple(rows),
            intrinsics={k2: float(p[k2]) for k2 in ("fx", "fy", "cx", "cy")},
            intrinsics_error={k2: float(p[k2] - truth_params[k2]) for k2 in ("fx", "fy", "cx", "cy")},
            intrinsics_std={k2: float(sc.camera_std.get(k2, 0.0)) for k2 in ("fx", "fy", "cx", "cy")},
            light_plane=sc.light.plane.to_dict(),
            normal_error_deg=sc.light.plane.angle_deg(n),
            offset_error_mm=float(sc.light.plane.offset - d),
            warnings=tuple(sc.light.warnings),
            model=mm[0] if mm else "pinhole",
        )
    return out


def _trial(seed: int, progress, base: int, total: int, cam=None, methods=None, render=None):
    """One full simulation; ``cam`` (default :func:`_camera`) renders, ``methods`` (default :data:`METHODS`,
    values ``(camera, plane)`` or ``(camera, plane, model)``) calibrate; ``render`` overrides :data:`RENDER`."""
    cam = _camera() if cam is None else cam
    k = base

    def tick(label):                    # before each step: ``k`` steps are done, ``label`` runs now
        nonlocal k
        if progress:
            progress(k, total, label)
        k += 1

    return calibrate_routes(cam, simulate(seed, cam, render, tick), methods, tick)


def _error_pct(route) -> float:
    """A route's mean relative error (%): a :class:`~sightline.experiments.liu.LiuMethodResult` or its dict."""
    return float(route["mean_relative_error_pct"] if isinstance(route, dict) else route.mean_relative_error_pct)


def summarize_lens(trials: list) -> dict:
    """Mean relative errors per route and the vanishing − standard gap over trials.

    Parameters
    ----------
    trials : per seed, route -> :class:`LiuMethodResult` (or its dict), every route of :data:`LENS_METHODS`.

    Returns
    -------
    dict : ``routes`` (route -> mean, std, standard error over seeds, per-seed values, in %),
    ``gap_pct`` (``vanishing − standard`` and ``vanishing_refined − standard_distortion``: mean,
    standard error, per seed), ``seeds``.
    """
    n = len(trials)
    routes = {}
    for k in LENS_METHODS:
        v = np.array([_error_pct(t[k]) for t in trials])
        routes[k] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if n > 1 else 0.0,
                     "sem": float(v.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0, "per_seed": v.tolist()}
    gaps = {}
    for a, b in (("vanishing", "standard"), ("vanishing", "standard_distortion"),
                 ("vanishing_refined", "standard"), ("vanishing_refined_distortion", "standard_distortion")):
        d = np.array(routes[a]["per_seed"]) - np.array(routes[b]["per_seed"])
        gaps[f"{a}-{b}"] = {"mean": float(d.mean()), "sem": float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0,
                            "per_seed": d.tolist()}
    return {"routes": routes, "gap_pct": gaps, "seeds": n}


def lens_study(seeds: int = 10, seed: int = 0, progress=None, render=None, base: int = 0, total: int = 0) -> dict:
    """:func:`sightline.experiments.liu_lens.lens_trial` over ``seeds`` seeds (``seed + 1000 k``), summarised.

    Parameters
    ----------
    seeds : number of simulations (≥ 1).
    seed : base seed.
    progress : ``cb(done, total, label)`` or None.
    render : overrides of the rendering settings (:func:`lens_trial`).
    base, total : progress offset and total (default: this study's own).

    Returns
    -------
    dict : :func:`summarize_lens` plus ``lens``, ``corner_distortion_px`` and the trials' routes (trial 0 in full).
    """
    per = N_TARGET + N_STRIPE + 2 * N_SEGMENTS + len(LENS_METHODS)
    total = total or base + int(seeds) * per
    trials = [_trial(seed + 1000 * k, progress, base + k * per, total, cam=lens_camera(), methods=LENS_METHODS,
                     render=render) for k in range(int(seeds))]
    out = summarize_lens(trials)
    out.update(lens=dict(LENS), corner_distortion_px=corner_distortion_px(), trial0=trials[0],
               note="pinhole routes cannot model the lens; *_distortion routes fit opencv5")
    return out


#: seeds of the lens study and of the std check that ``sightline reproduce liu`` runs by default
LENS_SEEDS, STD_SEEDS = 10, 6


def reproduce(trials: int = 1, seed: int = 0, progress=None, lens: bool = True, lens_seeds: int = LENS_SEEDS,
              std_seeds: int = STD_SEEDS) -> LiuResult:
    """Run the simulation (at most :data:`MAX_TRIALS` trials); see the module docstring.

    Parameters
    ----------
    trials : pinhole simulations (at most :data:`MAX_TRIALS`).
    seed : base seed.
    progress : ``cb(done, total, label)`` or None.
    lens : also run the real lens of :mod:`sightline.experiments.liu_lens` (key ``lens``: ``routes``, the
        trial of seed ``seed``, every route; ``study``, :func:`~sightline.experiments.liu_lens.summarize`
        over ``lens_seeds`` seeds ``seed + 1000 k``: each route's mean ± standard error and the gaps).
    lens_seeds : seeds of the lens study (≥ 1; 1 = the trial alone).
    std_seeds : seeds of the std check (:func:`sightline.experiments.liu_std.std_check`, key ``std_check``;
        0 skips it).

    Returns
    -------
    LiuResult
    """
    n_trials = max(1, min(int(trials), MAX_TRIALS))
    per = N_TARGET + N_STRIPE + 2 * N_SEGMENTS + len(METHODS)
    n_lens = max(1, int(lens_seeds)) if lens else 0
    per_lens = N_TARGET + N_STRIPE + 2 * N_SEGMENTS + len(LENS_METHODS)
    n_std = max(0, int(std_seeds))
    from sightline.experiments import liu_std

    total = n_trials * per + n_lens * per_lens + n_std * (2 * liu_std.N_VIEWS + 1)
    n, d = _laser()
    setup = {"choices": CHOICES, "camera": dict(CAMERA, image_size=list(CAMERA["image_size"])),
             "target": TARGET_SPEC, "light_plane_truth": {"normal": n.tolist(), "offset": d},
             "trials_requested": int(trials), "seed": int(seed)}
    trials = tuple(_trial(seed + 1000 * t, progress, t * per, total) for t in range(n_trials))
    lens_result = None
    if lens:
        study = lens_study(n_lens, seed, progress, base=n_trials * per, total=total)
        tr = study.pop("trial0")
        lens_result = {"lens": dict(LENS), "corner_distortion_px": corner_distortion_px(),
                       "routes": {k: {"mean_relative_error_pct": v.mean_relative_error_pct, "model": v.model,
                                      "intrinsics_error": v.intrinsics_error,
                                      "normal_error_deg": v.normal_error_deg, "offset_error_mm": v.offset_error_mm}
                                  for k, v in tr.items()},
                       "study": {k: study[k] for k in ("routes", "gap_pct", "seeds")}}
    std = None
    if n_std:
        std = liu_std.std_check(n_std, liu_std.N_VIEWS, seed, progress, n_trials * per + n_lens * per_lens, total)
    return LiuResult(setup, trials, lens_result, std)


def format_table(result: LiuResult) -> str:
    d = result.to_dict()
    v, s = d["vanishing"], d["standard"]
    vr, z = d["vanishing_refined"], d["zhang_vanishing_plane"]
    lines = ["Liu et al. 2018, Table 2 in simulation (trial 0): measured length (mm) and relative error",
             f"{'L':>5} | {'vanishing':>17} | {'vanishing+BA':>17} | {'zhang+vp plane':>17} | {'standard (fit)':>17}"]
    for i in range(len(v["segments"])):
        row = [f"{v['segments'][i]['standard_mm']:5.0f}"]
        for m in (v, vr, z, s):
            r = m["segments"][i]
            row.append(f"{r['measured_mm']:9.3f} {r['relative_error_pct']:6.3f} %")
        lines.append(" | ".join(row))
    lines.append(f"{'mean':>5} | " + " | ".join(f"{m['mean_relative_error_pct']:15.3f} %" for m in (v, vr, z, s)))
    lines.append(f"paper: vanishing {PAPER['vanishing']['mean_relative_error_pct']} %, Zhang "
                 f"{PAPER['zhang']['mean_relative_error_pct']} %")
    if d["trials_run"] > 1:
        lines.append(f"mean over {d['trials_run']} trials: " + ", ".join(
            f"{k} {d[k]['mean_over_trials_pct']:.3f} %" for k in METHODS))
    if d.get("lens"):
        lines.append(f"through a real lens (opencv5, {d['lens']['corner_distortion_px']:.1f} px at the corners), "
                     "mean relative error: " + ", ".join(f"{k} {v['mean_relative_error_pct']:.3f} %"
                                                         for k, v in d["lens"]["routes"].items()))
        st = d["lens"].get("study")
        if st and st["seeds"] > 1:
            lines.append(f"  over {st['seeds']} seeds (mean ± standard error, %): " + ", ".join(
                f"{k} {v['mean']:.3f} ± {v['sem']:.3f}" for k, v in st["routes"].items()))
            lines.append("  gap (per seed, then mean ± standard error, %): " + ", ".join(
                f"{k} {v['mean']:+.3f} ± {v['sem']:.3f}" for k, v in st["gap_pct"].items()))
    sc = d.get("std_check")
    if sc:
        lo, hi = sc["honest_range"]
        lines.append(f"std check, RMS z over {sc['seeds']} seeds × {sc['n_views']} + {sc['n_views']} views "
                     f"(honest: {lo}–{hi}): " + "; ".join(
                         f"{r} camera {sc[r]['camera']['rms_z']:.2f} (engine's independent-feature std "
                         f"{sc[r]['camera_iid']['rms_z']:.2f}), light plane {sc[r]['plane']['rms_z']:.2f}"
                         for r in ("vanishing", "standard")) + f" -> {'honest' if sc['honest'] else 'NOT honest'}")
    lines.append("calibration vs truth (trial 0):")
    for k in METHODS:
        e, sd = d[k]["intrinsics_error"], d[k]["intrinsics_std"]
        lines.append(f"  {k:>22}: dfx {e['fx']:+.2f} dfy {e['fy']:+.2f} dcx {e['cx']:+.2f} dcy {e['cy']:+.2f} px "
                     f"(std {sd['fx']:.2f} {sd['fy']:.2f} {sd['cx']:.2f} {sd['cy']:.2f}); normal "
                     f"{d[k]['normal_error_deg']:.4f}° (std {d[k]['light_plane']['normal_std_deg']:.4f}°), offset "
                     f"{d[k]['offset_error_mm']:+.3f} mm")
    return "\n".join(lines)
