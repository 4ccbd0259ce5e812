"""Paper 003 §3 on the simulated four-camera unit: stepwise vs joint Scheimpflug calibration, world frame,
dot-center bias and model conversion.

:func:`calibration_study` renders ``views`` dot-target images per camera (synth.fringe_rig; the true
principal points :data:`PP_OFFSETS_PX` off the sensor center, as real lenses are), detects the dots
(bias-corrected; a view whose grid is not found is reported under ``rejected_views`` and left out),
calibrates each camera with every strategy (stepwise, paper, joint), then puts the cameras in the
world frame from one rendered simultaneous view with each strategy's and the true intrinsics; the
same again with the principal points at the sensor center (``centered``, the paper's assumption). It also measures
the dot-center bias at 40° tilt with and without correction, fits OpenCV's tilted model to the
paper's model, repeats camera 1 on exact projections + noise, compares view designs on rendered
images (``view_design``: does a design separate tilt from principal point?) and the mechanism
(the same design without and with 10× lens distortion), and sums up the issue's acceptance
(``acceptance``). ``sightline reproduce scheimpflug``; the fringe experiment reports it under
``calibration``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate.scheimpflug import STRATEGIES, equivalent_pinhole
from sightline.errors import SightlineError


@dataclass(frozen=True)
class CalibrationStudy:
    """Paper 003's study in the simulator (:func:`calibration_study`).

    Parameters
    ----------
    cameras : list of dict
        Per camera: the strategies' calibrations against the truth.
    world : list of dict
        The rig's world poses against the truth.
    dot_bias, conversion, offset_pp, settings : dict
        The dot-center bias, the model conversion, the off-center principal point case, the settings.
    extra : dict
        Acceptance summary, view-design study, world rejections (top-level keys of the JSON).
    """

    cameras: list
    world: list
    dot_bias: dict
    conversion: dict
    offset_pp: dict
    settings: dict

    extra: dict = field(default_factory=dict)   #: acceptance summary, view-design study, world rejections

    def to_dict(self) -> dict:
        """The JSON form (``sightline reproduce scheimpflug --json``).

        Returns
        -------
        dict
        """
        return {"settings": self.settings, "cameras": self.cameras, "world": self.world, "dot_bias": self.dot_bias,
                "conversion": self.conversion, "principal_point_off_center": self.offset_pp, **self.extra}


def _errors(model, truth):
    d, t = model.as_dict(), truth.as_dict()
    e, et = equivalent_pinhole(model)[0], equivalent_pinhole(truth)[0]
    return {"f_rel_pct": 100 * (0.5 * (d["fx"] + d["fy"]) / t["fx"] - 1), "cx_px": d["cx"] - t["cx"],
            "cy_px": d["cy"] - t["cy"], "alpha_s_deg": float(np.degrees(d["alpha_s"] - t["alpha_s"])),
            "beta_s_deg": float(np.degrees(d["beta_s"] - t["beta_s"])),
            # the identifiable part: the equivalent untilted pinhole (ScheimpflugTilt.equivalent_pinhole)
            "equivalent_f_rel_pct": float(100 * (0.5 * (e[0] + e[1]) / et[0] - 1)),
            "equivalent_cx_px": float(e[2] - et[2]), "equivalent_cy_px": float(e[3] - et[3])}


def _cal_entry(cal, truth):
    s = cal.to_dict()

    def deg(d):
        return {k: (float(np.degrees(v)) if k in ("alpha_s", "beta_s") else float(v)) for k, v in d.items()}

    std = deg(cal.std)
    return {"errors": _errors(cal.model, truth), "rms_px": cal.rms, "std": std, "std_units": "deg for tilts",
            "equivalent_pinhole": s["equivalent_pinhole"],
            "correlations": s["correlations"], "parameters": cal.model.as_dict(),
            "steps": [{"name": st.name, "rms_px": st.rms, "iterations": st.iterations,
                       "std_given_frozen": deg(st.std)} for st in cal.steps]}


def _labelled(det, target, truth_pixels):
    """The quarter turn of the symmetric grid that matches the known layout (the user's rig drawing)."""
    from sightline.detect.dots import turn_ids

    best = None
    for k in range(4):
        ids = turn_ids(target, det.ids, k)
        e = np.abs(det.pixels[np.argsort(ids)] - truth_pixels).max()
        if best is None or e < best[0]:
            best = (e, ids)
    return best[1]


def _fit_distance(model, target, R, c3, dist, margin=8.0):
    """The pose ``cam_from_target`` at the smallest depth >= ``dist`` (steps of 5 %) with the tilted target wholly in view."""
    from sightline.geometry import Pose
    from sightline.synth.views import board_in_view

    for _ in range(60):
        pose = Pose.from_rvec(R.as_rotvec(), np.array([0.0, 0.0, dist]) - R.apply(c3))
        if board_in_view(model, pose, target, margin):
            return pose
        dist *= 1.05
    raise SightlineError(f"cannot place the {target.kind} target in view of the {model.image_size} image")


def dot_bias_study(model, target, tilt_deg=40.0, n=6, noise=1.0, seed=0, distance=None):
    """Raw and corrected dot-center errors (px) against the exact projections, target tilted ``tilt_deg``.

    ``distance`` (target unit) is where the target center is put on the optical axis; None: where the
    untilted target spans 80 % of the image height. A view the tilted target does not fit in is
    moved back (5 % steps) until it does; a view whose grid is not found is reported, not fatal.
    """
    from scipy.spatial.transform import Rotation

    from sightline.detect.dots import detect_dots
    from sightline.errors import TargetNotFoundError
    from sightline.synth import render_target, true_pixels

    rng = np.random.default_rng(seed)
    c3 = np.array([(target.cols - 1) * target.pitch / 2, (target.rows - 1) * target.pitch / 2, 0.0])
    x0, x1, y0, y1 = target.extent
    dist0 = distance if distance is not None else model.get("fy") * max(x1 - x0, y1 - y0) / (0.8 * model.image_size[1])
    raw, cor, rejected, depths = [], [], [], []
    for k in range(n):
        a = 2 * np.pi * k / n + 0.3
        R = Rotation.from_rotvec(np.radians(tilt_deg) * np.array([np.cos(a), np.sin(a), 0.0]))
        pose = _fit_distance(model, target, R, c3, dist0)
        depths.append(float(pose.t[2] + R.apply(c3)[2]))
        img = render_target(model, pose, target, supersample=4, blur=0.8, noise=noise, seed=rng)
        try:
            det = detect_dots(img, target)
        except TargetNotFoundError as exc:
            rejected.append({"view": k, "reason": str(exc)})
            continue
        _, tp = true_pixels(model, pose, target)
        order = [int(np.argmin(np.linalg.norm(det.raw - p, axis=1))) for p in tp]
        raw.append(np.linalg.norm(det.raw[order] - tp, axis=1))
        cor.append(np.linalg.norm(det.pixels[order] - tp, axis=1))
    if not raw:
        raise SightlineError(f"the dot grid was found in none of the {n} bias views: {rejected[0]['reason']}")
    raw, cor = np.concatenate(raw), np.concatenate(cor)
    return {"tilt_deg": tilt_deg, "views": n - len(rejected), "rejected_views": rejected, "noise": noise,
            "depth_range": [min(depths), max(depths)],
            "raw_rms_px": float(np.sqrt(np.mean(raw**2))),
            "corrected_rms_px": float(np.sqrt(np.mean(cor**2))), "raw_max_px": float(raw.max()),
            "corrected_max_px": float(cor.max()),
            "ratio": float(np.sqrt(np.mean(raw**2)) / np.sqrt(np.mean(cor**2)))}


#: the true principal points of the study's cameras, px from the sensor center (a lens is never centered)
PP_OFFSETS_PX = ((6.0, -4.0), (-5.0, 3.0), (4.0, 5.0), (-3.0, -6.0))
#: sub-samples per pixel and axis of the study's renders. At 3 the renderer's own edge quantization
#: (0.02 px on noise-free dots) biases the calibrated equivalent focal length by 0.014-0.019 % (about
#: 0.04 mm of camera center in the world frame); at 6 it is 0.008 px (tests/test_dots.py).
SUPERSAMPLE = 6
#: acceptance of issue 6 (stepwise, 40 rendered views per camera)
ACCEPTANCE = {"tilt_deg": 0.05, "principal_point_px": 1.0, "f_rel_pct": 0.1, "world_center_mm": 0.05}
#: view designs compared (calibration_poses keywords): the standard one and large, varied tilts and depths
DESIGNS = {"standard: tilt 5-40 deg, depth 0.9-1.1 WD": {"tilt_range_deg": (5.0, 40.0), "depth_range": (0.9, 1.1)},
           "large tilts 30-50 deg about all in-plane axes, depth 0.6-1.4 WD":
               {"tilt_range_deg": (30.0, 50.0), "depth_range": (0.6, 1.4), "margin": 10.0}}


def _render_detect(job):
    """Worker: render one view (cropped ray tracing) and detect its dots → (k, ids, pixels) or (k, reason)."""
    from sightline.detect.dots import detect_dots
    from sightline.errors import TargetNotFoundError
    from sightline.synth import true_pixels
    from sightline.synth.fringe_rig import render_views

    k, model, pose, target, noise, supersample, seed = job
    img = render_views(model, [pose], target, noise=noise, supersample=supersample, seed=seed, crop=True)[0]
    try:
        det = detect_dots(img, target)
    except TargetNotFoundError as exc:
        return k, None, str(exc)
    _, tp = true_pixels(model, pose, target)
    ids = _labelled(det, target, tp)
    err = np.abs(det.pixels[np.argsort(ids)] - tp).max()
    if err > 0.5:
        return k, None, f"dots found but not labelled like the target (max error {err:.2f} px)"
    return k, ids, det.pixels


def _map(fn, jobs, workers):
    if workers <= 1 or len(jobs) < 4:
        return [fn(j) for j in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    import signal

    with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"),      # Ctrl-C: the parent alone
                             initializer=signal.signal, initargs=(signal.SIGINT, signal.SIG_IGN)) as ex:
        return list(ex.map(fn, jobs, chunksize=max(1, len(jobs) // (4 * workers))))


def rendered_observations(model, poses, target, name, *, noise=1.0, supersample=3, seed=0, workers=1):
    """Render ``poses`` through ``model``, detect the dots (bias-corrected): (Observations, rejected list).

    A view whose grid is not found (or not labelled as the target) is reported in ``rejected`` as
    ``{"view", "reason"}`` and left out; the others are labelled by the known layout.
    """
    from sightline.observations import Observations, View

    seeds = np.random.SeedSequence(seed).spawn(len(poses))
    jobs = [(k, model, p, target, noise, supersample, np.random.default_rng(s)) for k, (p, s) in
            enumerate(zip(poses, seeds))]
    views, rejected = [], []
    for k, ids, px in sorted(_map(_render_detect, jobs, workers), key=lambda r: r[0]):
        if ids is None:
            rejected.append({"view": f"{name}_{k:02d}", "reason": px})
        else:
            views.append(View(f"{name}_{k:02d}", ids, px))
    return Observations(target, model.image_size, tuple(views),
                        tuple((r["view"], r["reason"]) for r in rejected)), rejected


def _world_entries(label, models, wviews, rig, names):
    from sightline.calibrate.rig import calibrate_rig

    res = calibrate_rig(models, wviews, rig.target, names)
    out = []
    for c, cstd, rms in zip(res.cameras, res.center_std, res.rms):
        t = rig.camera(c.name)
        out.append({"intrinsics": label, "name": c.name, "center_error_mm": float(np.linalg.norm(c.center - t.center)),
                    "center_error_xyz_mm": list(map(float, c.center - t.center)),
                    "center_std_mm": list(map(float, cstd)), "rms_px": rms})
    return out


def _calibrate_all(obs, truth, guess):
    """Every strategy on the same observations: ({strategy: ScheimpflugCalibration}, {strategy: entry})."""
    from sightline.calibrate.scheimpflug import calibrate_scheimpflug

    cals = {s: calibrate_scheimpflug(obs, s, tilt_guess=guess) for s in STRATEGIES}
    return cals, {s: _cal_entry(c, truth) for s, c in cals.items()}


def _projected_obs(model, poses, target, sigma, seed):
    from sightline.observations import Observations, View
    from sightline.synth import true_pixels

    rng = np.random.default_rng(seed)
    vs = []
    for k, pose in enumerate(poses):
        ids, tp = true_pixels(model, pose, target)
        vs.append(View(f"v{k}", ids, tp + rng.normal(0, sigma, tp.shape)))
    return Observations(target, model.image_size, tuple(vs))


def _acceptance(cameras, world):
    out = {}
    for s in STRATEGIES:
        e = [c[s]["errors"] for c in cameras]
        tilt = max(max(abs(x["alpha_s_deg"]), abs(x["beta_s_deg"])) for x in e)
        pp = max(np.hypot(x["cx_px"], x["cy_px"]) for x in e)
        f = max(abs(x["f_rel_pct"]) for x in e)
        wc = max(w["center_error_mm"] for w in world if w["intrinsics"] == f"{s} intrinsics")
        tilt, pp, f, wc = float(tilt), float(pp), float(f), float(wc)
        out[s] = {"max_tilt_error_deg": tilt, "max_principal_point_error_px": pp, "max_f_error_pct": f,
                  "max_world_center_error_mm": wc,
                  "tilt_met": bool(tilt <= ACCEPTANCE["tilt_deg"]),
                  "principal_point_met": bool(pp <= ACCEPTANCE["principal_point_px"]),
                  "f_met": bool(f <= ACCEPTANCE["f_rel_pct"]), "world_center_met": bool(wc <= ACCEPTANCE["world_center_mm"]),
                  "rms_px": [float(c[s]["rms_px"]) for c in cameras]}
    out["bounds"] = dict(ACCEPTANCE)
    return out


def _camera_pass(rig, views, seed, noise, supersample, guess, workers, tick=None, tick0=0, n_steps=1):
    """Render, detect and calibrate every camera of ``rig`` with every strategy; the world frame from one
    rendered simultaneous view with each strategy's and the true intrinsics: (cameras, world, world_rejected)."""
    from sightline.observations import View
    from sightline.synth.fringe_rig import calibration_poses

    out, models = [], {s: [] for s in STRATEGIES}
    for i, cam in enumerate(rig.cameras):
        if tick:                                    # before the step: tick0 + i done, this camera running
            tick(tick0 + i, n_steps, f"{cam.name}: render, detect, calibrate")
        poses = calibration_poses(rig, i, views, seed=seed + 10 * i)
        obs, rejected = rendered_observations(cam.model, poses, rig.target, cam.name, noise=noise,
                                              supersample=supersample, seed=seed + 10 * i + 1, workers=workers)
        cals, entry = _calibrate_all(obs, cam.model, guess)
        for st, c in cals.items():
            models[st].append(c.model)
        pp0 = ((cam.model.image_size[0] - 1) / 2, (cam.model.image_size[1] - 1) / 2)
        out.append({"name": cam.name, "truth": cam.model.as_dict(),
                    "truth_principal_point_offset_px": [cam.model.get("cx") - pp0[0], cam.model.get("cy") - pp0[1]],
                    "views": len(obs.views), "rejected_views": rejected, **entry})
    if tick:
        tick(tick0 + len(rig.cameras), n_steps, "world frame")
    wobs, wrej = [], []
    for i, cam in enumerate(rig.cameras):
        o, rej = rendered_observations(cam.model, [cam.cam_from_world], rig.target,
                                       f"{cam.name}_world",
                                       noise=noise, supersample=supersample, seed=seed + 99 + i, workers=1)
        wobs.append(o)
        wrej += [{"camera": cam.name, **r} for r in rej]
    keep = [i for i, o in enumerate(wobs) if o.views]
    wviews = [View(rig.cameras[i].name, wobs[i].views[0].ids, wobs[i].views[0].pixels) for i in keep]
    names = [rig.cameras[i].name for i in keep]
    world = []
    for label, ms in [(f"{st} intrinsics", models[st]) for st in STRATEGIES] + \
            [("true intrinsics", [c.model for c in rig.cameras])]:
        world += _world_entries(label, [ms[i] for i in keep], wviews, rig, names)
    return out, world, wrej


def calibration_study(n_cameras: int = 4, views: int = 40, seed: int = 0, noise: float = 1.0,
                      supersample: int = SUPERSAMPLE, progress=None, tilt_guess_deg=(3.0, 0.0),
                      principal_point_offsets_px=PP_OFFSETS_PX, design_study: bool = True, centered_pass: bool = True,
                      workers: int | None = None) -> CalibrationStudy:
    """The full study (≈ 4–5 min on 2 cores: ``2 × views × n_cameras`` rendered images and more). See the
    module docstring. ``principal_point_offsets_px``: the true principal points off the sensor center (None: at
    it); ``centered_pass``: repeat the cameras with the principal points at the sensor center (the paper's
    assumption; JSON ``centered``); ``design_study``: also compare view designs (40 more renders);
    ``workers``: render processes (default: the CPU count, at most 4)."""
    import os

    from sightline.calibrate.scheimpflug import fit_model
    from sightline.synth.fringe_rig import calibration_poses, four_camera_rig

    workers = min(4, os.cpu_count() or 1) if workers is None else int(workers)
    rig = four_camera_rig(n_cameras=n_cameras, principal_point_offsets_px=principal_point_offsets_px)
    guess = tuple(np.radians(tilt_guess_deg))
    n_steps = 2 * n_cameras + 3
    tick = progress or (lambda *a: None)
    out, world, wrej = _camera_pass(rig, views, seed, noise, supersample, guess, workers, tick, 0, n_steps)
    centered = None
    if centered_pass and principal_point_offsets_px is not None:
        crig = four_camera_rig(n_cameras=n_cameras, principal_point_offsets_px=None)
        c_out, c_world, c_wrej = _camera_pass(crig, views, seed, noise, supersample, guess, workers, tick,
                                              n_cameras, n_steps)
        centered = {"cameras": c_out, "world": c_world, "world_rejected_views": c_wrej,
                    "acceptance": _acceptance(c_out, c_world)}
    tick(2 * n_cameras + 1, n_steps, "dot bias, model conversion")
    base = rig.cameras[0].model
    bias = dot_bias_study(base.replace(alpha_s=0.0, beta_s=0.0, k1=0.0, k2=0.0, p1=0.0, p2=0.0,
                                       cx=(base.image_size[0] - 1) / 2, cy=(base.image_size[1] - 1) / 2),
                          rig.target, 40.0, n=6, noise=noise, seed=seed + 7, distance=rig.optics.working_distance_mm)
    fit = fit_model(rig.cameras[0].model, "opencv-tilted")
    conv = {"from": "scheimpflug (cam1 truth)", "to": "opencv-tilted", "rms_px": fit.rms_px, "max_px": fit.max_px,
            "tau_deg": [float(np.degrees(fit.model.get("tau_x"))), float(np.degrees(fit.model.get("tau_y")))],
            "model": fit.model.as_dict()}
    # exact projections + Gaussian noise at the rendered calibration's rms (no detector): the same cameras
    cam = rig.cameras[0]
    sigma = out[0]["stepwise"]["rms_px"] / np.sqrt(2)
    obs = _projected_obs(cam.model, calibration_poses(rig, 0, views, seed=seed), rig.target, sigma, seed + 5)
    offset = {"truth_offset_px": out[0]["truth_principal_point_offset_px"], "noise_px": float(sigma),
              "observations": "exact projections + Gaussian noise", **_calibrate_all(obs, cam.model, guess)[1]}
    tick(2 * n_cameras + 2, n_steps, "view designs")
    design = _design_study(rig, out, guess, views, noise, supersample, seed, workers) if design_study else None
    tick(n_steps, n_steps, "finished")
    settings = {"rig": rig.to_dict(), "views_per_camera": views, "noise_grey": noise, "supersample": supersample,
                "tilt_guess_deg": list(tilt_guess_deg), "seed": seed, "strategies": list(STRATEGIES),
                "principal_point_offsets_px": None if principal_point_offsets_px is None else
                [list(map(float, p)) for p in principal_point_offsets_px], "render": "cropped ray tracing",
                "acceptance": dict(ACCEPTANCE)}
    return CalibrationStudy(out, world, bias, conv, offset, settings,
                            {"world_rejected_views": wrej, "view_design": design, "acceptance": _acceptance(out, world),
                             "centered": centered})


def _design_study(rig, out, guess, views, noise, supersample, seed, workers, camera=1):
    """Does the view design separate tilt from principal point? Rendered views of one camera under each design
    of :data:`DESIGNS` (the standard one reuses the main study's camera), then the mechanism on exact
    projections + noise: the same large-tilt design without lens distortion and with 10× radial distortion."""
    from sightline.synth.fringe_rig import calibration_poses

    cam = rig.cameras[camera]
    res = {"camera": cam.name, "rendered": {}, "mechanism": {}}
    for k, (label, kw) in enumerate(DESIGNS.items()):
        if k == 0 and kw == {"tilt_range_deg": (5.0, 40.0), "depth_range": (0.9, 1.1)}:
            e = out[camera]
            res["rendered"][label] = {"views": e["views"], **{st: e[st] for st in STRATEGIES}}
            continue
        poses = calibration_poses(rig, camera, views, seed=seed + 500 + k, **kw)
        obs, rej = rendered_observations(cam.model, poses, rig.target, f"{cam.name}_d{k}", noise=noise,
                                         supersample=supersample, seed=seed + 600 + k, workers=workers)
        res["rendered"][label] = {"views": len(obs.views), "rejected_views": rej,
                                  **_calibrate_all(obs, cam.model, guess)[1]}
    kw = list(DESIGNS.values())[1]
    poses = calibration_poses(rig, camera, views, seed=seed + 501, **kw)
    sigma = out[camera]["stepwise"]["rms_px"] / np.sqrt(2)
    d = cam.model.as_dict()
    for label, m in (("as rendered (k1 0.12, k2 -0.4)", cam.model),
                     ("no lens distortion", cam.model.replace(k1=0.0, k2=0.0, k3=0.0, p1=0.0, p2=0.0)),
                     ("10x radial distortion", cam.model.replace(k1=10 * d["k1"], k2=10 * d["k2"]))):
        obs = _projected_obs(m, poses, rig.target, sigma, seed + 700)
        res["mechanism"][label] = {"noise_px": float(sigma), **_calibrate_all(obs, m, guess)[1]}
    return res


def reproduce(trials: int = 1, seed: int = 0, progress=None):
    """``sightline reproduce scheimpflug`` (``trials`` is unused: one full study)."""
    return calibration_study(seed=seed, progress=progress)


def format_table(result) -> str:
    d = result.to_dict()
    lines = []
    passes = [("principal points off center", d)]
    if d.get("centered"):
        passes.append(("principal points at the sensor center", d["centered"]))
    for title, p in passes:
        lines += [f"[{title}]", "camera  strategy   df%      dcx px   dcy px   dalpha°   dbeta°    rms px   "
                  "corr(alpha_s,cy)  equivalent pinhole: df%  dcx' dcy' px"]
        for c in p["cameras"]:
            for s in STRATEGIES:
                e = c[s]["errors"]
                lines.append(f"{c['name']:<7} {s:<9} {e['f_rel_pct']:+.4f} {e['cx_px']:+8.3f} {e['cy_px']:+8.3f} "
                             f"{e['alpha_s_deg']:+.4f} {e['beta_s_deg']:+.4f} {c[s]['rms_px']:.4f} "
                             f"{c[s]['correlations']['alpha_s/cy']:+.4f}           {e['equivalent_f_rel_pct']:+.4f} "
                             f"{e['equivalent_cx_px']:+.2f} {e['equivalent_cy_px']:+.2f}")
        for w in p["world"]:
            lines.append(f"world ({w['intrinsics']}) {w['name']}: center error {w['center_error_mm']:.4f} mm")
        acc = p.get("acceptance")
        if acc:
            for s in STRATEGIES:
                a = acc[s]
                lines.append(f"acceptance ({s}): tilt {a['max_tilt_error_deg']:.3f}° "
                             f"({'met' if a['tilt_met'] else 'MISSED'}), principal point "
                             f"{a['max_principal_point_error_px']:.2f} px ({'met' if a['principal_point_met'] else 'MISSED'}),"
                             f" f {a['max_f_error_pct']:.3f} % ({'met' if a['f_met'] else 'MISSED'}), world centers "
                             f"{a['max_world_center_error_mm']:.4f} mm ({'met' if a['world_center_met'] else 'MISSED'})")
    b = d["dot_bias"]
    lines.append(f"dot bias at {b['tilt_deg']}°: raw {b['raw_rms_px']:.4f} px, corrected {b['corrected_rms_px']:.4f} px "
                 f"(x{b['ratio']:.1f})")
    c = d["conversion"]
    lines.append(f"scheimpflug -> opencv-tilted: rms {c['rms_px']:.2e} px, max {c['max_px']:.2e} px")
    for _, p in passes:
        for c in p["cameras"]:
            for r in c["rejected_views"]:
                lines.append(f"rejected {r['view']}: {r['reason']}")
        for r in p.get("world_rejected_views", []):
            lines.append(f"rejected world view of {r['camera']}: {r['reason']}")
    vd = d.get("view_design")
    if vd:
        for group in ("rendered", "mechanism"):
            for label, e in vd[group].items():
                for s in STRATEGIES:
                    x = e[s]["errors"]
                    lines.append(f"{group} {vd['camera']} [{label}] {s}: dcx {x['cx_px']:+.2f} dcy {x['cy_px']:+.2f} px, "
                                 f"dalpha {x['alpha_s_deg']:+.3f}° dbeta {x['beta_s_deg']:+.3f}°, std cy "
                                 f"{e[s]['std']['cy']:.1f} px, corr(alpha_s,cy) {e[s]['correlations']['alpha_s/cy']:+.4f}")
    return "\n".join(lines)
