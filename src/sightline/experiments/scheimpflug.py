"""Paper 003 §3 on the simulated four-camera unit: stepwise vs joint Scheimpflug calibration, world frame,
dot-center bias and model conversion.

:func:`calibration_study` renders ``views`` dot-target images per camera (synth.fringe_rig), detects
the dots (bias-corrected), calibrates each camera stepwise and jointly, then puts the cameras in
the world frame from one simultaneous view, with the stepwise intrinsics. It also measures the
dot-center bias at 40° tilt with and without correction, fits OpenCV's tilted model to the paper's
model, and repeats the calibration on exact-projection observations with the principal point
moved off the sensor center (the stepwise strategy's start assumes it at the center).
``sightline reproduce scheimpflug``; the fringe experiment reports it under ``calibration``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CalibrationStudy:
    cameras: list
    world: list
    dot_bias: dict
    conversion: dict
    offset_pp: dict
    settings: dict

    def to_dict(self) -> dict:
        return {"settings": self.settings, "cameras": self.cameras, "world": self.world, "dot_bias": self.dot_bias,
                "conversion": self.conversion, "principal_point_off_center": self.offset_pp}


def _errors(model, truth):
    d, t = model.as_dict(), truth.as_dict()
    return {"f_rel_pct": 100 * (0.5 * (d["fx"] + d["fy"]) / t["fx"] - 1), "cx_px": d["cx"] - t["cx"],
            "cy_px": d["cy"] - t["cy"], "alpha_s_deg": float(np.degrees(d["alpha_s"] - t["alpha_s"])),
            "beta_s_deg": float(np.degrees(d["beta_s"] - t["beta_s"]))}


def _cal_entry(cal, truth):
    s = cal.summary()
    std = {k: (float(np.degrees(v)) if k in ("alpha_s", "beta_s") else float(v)) for k, v in cal.std.items()}
    return {"errors": _errors(cal.model, truth), "rms_px": cal.rms, "std": std, "std_units": "deg for tilts",
            "correlations": s["correlations"], "parameters": cal.model.as_dict(),
            "steps": [{"name": st.name, "rms_px": st.rms, "iterations": st.iterations} for st in cal.steps]}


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


def dot_bias_study(model, target, tilt_deg=40.0, n=6, noise=1.0, seed=0, distance=None):
    """Raw and corrected dot-center errors (px) against the exact projections, target tilted ``tilt_deg``."""
    from scipy.spatial.transform import Rotation

    from sightline.detect.dots import detect_dots
    from sightline.synth import render_target, true_pixels

    rng = np.random.default_rng(seed)
    c3 = np.array([(target.cols - 1) * target.pitch / 2, (target.rows - 1) * target.pitch / 2, 0.0])
    dist = distance if distance is not None else 0.8 * model.get("fx") * target.pitch * target.cols / model.image_size[0]
    raw, cor = [], []
    for k in range(n):
        a = 2 * np.pi * k / n + 0.3
        R = Rotation.from_rotvec(np.radians(tilt_deg) * np.array([np.cos(a), np.sin(a), 0.0]))
        t = np.array([0.0, 0.0, dist]) - R.apply(c3)
        img = render_target(model, R.as_rotvec(), t, target, supersample=4, blur=0.8, noise=noise, seed=rng)
        det = detect_dots(img, target)
        _, tp = true_pixels(model, R.as_rotvec(), t, target)
        order = [int(np.argmin(np.linalg.norm(det.raw - p, axis=1))) for p in tp]
        raw.append(np.linalg.norm(det.raw[order] - tp, axis=1))
        cor.append(np.linalg.norm(det.pixels[order] - tp, axis=1))
    raw, cor = np.concatenate(raw), np.concatenate(cor)
    return {"tilt_deg": tilt_deg, "views": n, "noise": noise, "raw_rms_px": float(np.sqrt(np.mean(raw**2))),
            "corrected_rms_px": float(np.sqrt(np.mean(cor**2))), "raw_max_px": float(raw.max()),
            "corrected_max_px": float(cor.max()),
            "ratio": float(np.sqrt(np.mean(raw**2)) / np.sqrt(np.mean(cor**2)))}


def calibration_study(n_cameras: int = 4, views: int = 40, seed: int = 0, noise: float = 1.0, supersample: int = 3,
                      progress=None, tilt_guess_deg=(3.0, 0.0)) -> CalibrationStudy:
    """The full study (a few minutes: ``views × n_cameras`` rendered images). See the module docstring."""
    from sightline.calibrate.rig import calibrate_rig
    from sightline.calibrate.scheimpflug import calibrate_scheimpflug, fit_model
    from sightline.detect.dots import detect_dots
    from sightline.errors import TargetNotFoundError
    from sightline.observations import Observations, View
    from sightline.synth import true_pixels
    from sightline.synth.fringe_rig import calibration_poses, four_camera_rig, render_views, world_images

    rig = four_camera_rig(n_cameras=n_cameras)
    guess = tuple(np.radians(tilt_guess_deg))
    out, models = [], []
    n_steps = n_cameras + 1
    for i, cam in enumerate(rig.cameras):
        poses = calibration_poses(rig, i, views, seed=seed + 10 * i)
        imgs = render_views(cam.model, poses, rig.target, noise=noise, supersample=supersample, seed=seed + 10 * i + 1)
        vs = []
        rejected = 0
        for k, img in enumerate(imgs):
            try:
                det = detect_dots(img, rig.target)
            except TargetNotFoundError:
                rejected += 1
                continue
            _, tp = true_pixels(cam.model, *poses[k], rig.target)
            vs.append(View(f"{cam.name}_{k:02d}", _labelled(det, rig.target, tp), det.pixels))
        obs = Observations(rig.target, cam.model.image_size, tuple(vs))
        step = calibrate_scheimpflug(obs, "stepwise", tilt_guess=guess)
        joint = calibrate_scheimpflug(obs, "joint", tilt_guess=guess)
        models.append(step.model)
        out.append({"name": cam.name, "truth": cam.model.as_dict(), "views": len(vs), "rejected_views": rejected,
                    "stepwise": _cal_entry(step, cam.model), "joint": _cal_entry(joint, cam.model)})
        if progress:
            progress(i + 1, n_steps, cam.name)
    # the world frame from one simultaneous view, with the stepwise intrinsics
    wimgs = world_images(rig, noise=noise, supersample=supersample, seed=seed + 99)
    wviews = []
    for cam, img in zip(rig.cameras, wimgs):
        det = detect_dots(img, rig.target)
        _, tp = true_pixels(cam.model, cam.rvec, cam.tvec, rig.target)
        wviews.append(View(cam.name, _labelled(det, rig.target, tp), det.pixels))
    world = []
    for label, ms in (("stepwise intrinsics", models), ("true intrinsics", [c.model for c in rig.cameras])):
        res = calibrate_rig(ms, wviews, rig.target, [c.name for c in rig.cameras])
        for c, t in zip(res.cameras, rig.cameras):
            world.append({"intrinsics": label, "name": c.name, "center_error_mm": float(np.linalg.norm(c.center - t.center)),
                          "center_error_xyz_mm": list(map(float, c.center - t.center)),
                          "center_std_mm": list(map(float, c.center_std)), "rms_px": c.rms})
    if progress:
        progress(n_steps, n_steps, "world")
    bias = dot_bias_study(rig.cameras[0].model.replace(alpha_s=0.0, beta_s=0.0, k1=0.0, k2=0.0, p1=0.0, p2=0.0),
                          rig.target, 40.0, n=6, noise=noise, seed=seed + 7)
    fit = fit_model(rig.cameras[0].model, "opencv-tilted")
    conv = {"from": "scheimpflug (cam1 truth)", "to": "opencv-tilted", "rms_px": fit.rms_px, "max_px": fit.max_px,
            "tau_deg": [float(np.degrees(fit.model.get("tau_x"))), float(np.degrees(fit.model.get("tau_y")))],
            "model": fit.model.as_dict()}
    # principal point off the sensor center: exact projections + Gaussian noise at the measured rms
    cam = rig.cameras[0]
    off = cam.model.replace(cx=cam.model.get("cx") + 6.0, cy=cam.model.get("cy") - 4.0)
    rng = np.random.default_rng(seed + 5)
    sigma = out[0]["stepwise"]["rms_px"] / np.sqrt(2)
    vs = []
    for k, (r, t) in enumerate(calibration_poses(rig, 0, views, seed=seed)):
        ids, tp = true_pixels(off, r, t, rig.target)
        vs.append(View(f"v{k}", ids, tp + rng.normal(0, sigma, tp.shape)))
    obs = Observations(rig.target, off.image_size, tuple(vs))
    offset = {"truth_offset_px": [6.0, -4.0], "noise_px": float(sigma),
              "stepwise": _cal_entry(calibrate_scheimpflug(obs, "stepwise", tilt_guess=guess), off),
              "joint": _cal_entry(calibrate_scheimpflug(obs, "joint", tilt_guess=guess), off)}
    settings = {"rig": rig.to_dict(), "views_per_camera": views, "noise_grey": noise, "supersample": supersample,
                "tilt_guess_deg": list(tilt_guess_deg), "seed": seed}
    return CalibrationStudy(out, world, bias, conv, offset, settings)


def reproduce(trials: int = 1, seed: int = 0, progress=None):
    """``sightline reproduce scheimpflug`` (``trials`` is unused: one full study)."""
    return calibration_study(seed=seed, progress=progress)


def format_table(result) -> str:
    d = result.to_dict()
    lines = ["camera  strategy   df%      dcx px   dcy px   dalpha°   dbeta°    rms px   corr(alpha_s,cy)"]
    for c in d["cameras"]:
        for s in ("stepwise", "joint"):
            e = c[s]["errors"]
            lines.append(f"{c['name']:<7} {s:<9} {e['f_rel_pct']:+.4f} {e['cx_px']:+8.3f} {e['cy_px']:+8.3f} "
                         f"{e['alpha_s_deg']:+.4f} {e['beta_s_deg']:+.4f} {c[s]['rms_px']:.4f} "
                         f"{c[s]['correlations']['alpha_s/cy']:+.4f}")
    for w in d["world"]:
        lines.append(f"world ({w['intrinsics']}) {w['name']}: center error {w['center_error_mm']:.4f} mm")
    b = d["dot_bias"]
    lines.append(f"dot bias at {b['tilt_deg']}°: raw {b['raw_rms_px']:.4f} px, corrected {b['corrected_rms_px']:.4f} px "
                 f"(x{b['ratio']:.1f})")
    c = d["conversion"]
    lines.append(f"scheimpflug -> opencv-tilted: rms {c['rms_px']:.2e} px, max {c['max_px']:.2e} px")
    return "\n".join(lines)
