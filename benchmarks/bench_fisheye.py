"""Fisheye calibration from rendered images: sightline's ``fisheye`` vs ``cv2.fisheye.calibrate``.

Per seed: 14 random views (``sightline.synth.views.random_views``, board filling 20–50 % of the
image, tilt 10–50°) of a 9 × 6 checkerboard (25 mm) through a known Kannala–Brandt camera,
640 × 480, f = 210 px (image corners 109° off the axis: a 218° diagonal field), rendered with
``render_target`` (supersample 3, blur 0.7 px, noise 1 grey level), written as PNG and detected
with ``sightline.detect.detect_images`` (OpenCV's chessboard finder + sightline's sub-pixel
refinement). ``--scenario periphery`` puts every board's middle 50–95° off the optical axis instead
(facing the camera within 30°, all corners in the image), where a fisheye calibration earns its
keep and where part of a board may lie beyond 90°. Both calibrators get the same detected corners:

* sightline: ``calibrate_camera(obs, "fisheye")`` (closed-form wide-angle start, then the engine);
* OpenCV: ``cv2.fisheye.calibrate`` with ``CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW`` and
  criteria (COUNT + EPS, 100, 1e-10), once with ``CALIB_CHECK_COND`` (OpenCV's recommended
  flags) and once without.

A run *converges* when it returns without an exception, with finite values and an rms below
1 px. Its error against the truth is the rms over a grid of rays (every 2° up to the widest
observed ray, 16 azimuths) of the distance between their true and estimated pixels, next to the
focal-length and principal-point errors. Failures are counted by OpenCV's error message.

Usage::

    python benchmarks/bench_fisheye.py                   # 20 seeds (~6 minutes on 1 core)
    python benchmarks/bench_fisheye.py --scenario periphery   # boards 50–95° off the axis
    python benchmarks/bench_fisheye.py --seeds 3 --json out.json
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import machine  # noqa: E402
from _peak import peak_rss_mb, reset_peak  # noqa: E402
from sightline.calibrate import calibrate_camera  # noqa: E402
from sightline.detect.images import detect_images  # noqa: E402
from sightline.errors import SightlineError  # noqa: E402
from sightline.models import CameraModel  # noqa: E402
from sightline.synth.render import render_target, true_pixels  # noqa: E402
from sightline.synth.views import random_views  # noqa: E402
from sightline.targets import Checkerboard  # noqa: E402

SIZE = (640, 480)
TARGET = Checkerboard(9, 6, 25.0)
TRUTH = dict(fx=210.0, fy=211.0, cx=322.0, cy=238.0, k1=-0.02, k2=0.004, k3=-0.001, k4=0.0002)


def periphery_views(model, target, n, seed, angle_deg=(50.0, 95.0), distance=(200.0, 350.0), tilt_deg=30.0):
    """Views with the board's middle 50–95° off the optical axis (the lens's periphery), facing the
    camera within ``tilt_deg``, rolled at random; kept when every corner is in the image."""
    from sightline.geometry import Pose, rotvec_from_matrix
    from sightline.geometry.rotations import matrix_from_rotvec

    rng = np.random.default_rng(seed)
    mid = np.array([(target.cols - 1) * target.spacing / 2, (target.rows - 1) * target.spacing / 2, 0.0])
    out = []
    while len(out) < n:
        a, phi = np.deg2rad(rng.uniform(*angle_deg)), rng.uniform(0, 2 * np.pi)
        c = rng.uniform(*distance) * np.array([np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), np.cos(a)])
        z = c / np.linalg.norm(c)
        x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], 1) @ matrix_from_rotvec(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
        axis = rng.normal(size=3)
        axis -= axis @ z * z
        R = matrix_from_rotvec(np.deg2rad(rng.uniform(0, tilt_deg)) * axis / np.linalg.norm(axis)) @ R
        pose = Pose.from_rvec(rotvec_from_matrix(R), c - R @ mid)
        if len(true_pixels(model, pose, target, margin=8.0)[0]) == target.n_features:
            out.append(pose)
    return out


def model_error(est: CameraModel, truth: CameraModel, theta_max: float) -> float:
    """Rms pixel distance of true and estimated projections over rays up to ``theta_max`` rad."""
    th = np.arange(0.0, theta_max + 1e-9, np.deg2rad(2.0))
    ph = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    T, P = np.meshgrid(th, ph)
    rays = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    d = est.project(rays) - truth.project(rays)
    e = np.sqrt(np.mean(np.sum(d * d, -1)))
    return float(e) if np.isfinite(e) else float("inf")


def _cv_message(exc) -> str:
    """OpenCV's error, shortened: the function and the first line of the explanation (view numbers as N)."""
    import re

    text = str(exc)
    fn = re.search(r"in function '(?:[^']*::)?([A-Za-z_]+)\(", text)
    lines = [ln.lstrip("> ").strip() for ln in text.splitlines()[1:] if ln.strip()]
    head = lines[0] if lines else text.split("error:", 1)[-1].strip()
    head = re.sub(r"\d+", "N", head)
    return (fn.group(1) + ": " if fn else "") + head


def opencv(obs, check_cond: bool):
    objp = [np.c_[obs.target.points(v.ids)[:, :2], np.zeros(len(v))].reshape(1, -1, 3).astype(np.float64)
            for v in obs.views]
    imgp = [v.pixels.reshape(1, -1, 2).astype(np.float64) for v in obs.views]
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    if check_cond:
        flags |= cv2.fisheye.CALIB_CHECK_COND
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    t0 = time.perf_counter()
    try:
        rms, K, D, _, _ = cv2.fisheye.calibrate(objp, imgp, SIZE, np.eye(3), np.zeros(4), flags=flags, criteria=crit)
    except cv2.error as exc:
        return None, _cv_message(exc), time.perf_counter() - t0
    dt = time.perf_counter() - t0
    d = D.ravel()
    if not (K[0, 0] > 0 and K[1, 1] > 0):                 # a diverged solve: no camera at all
        return None, f"diverged (fx {K[0, 0]:.3g}, fy {K[1, 1]:.3g} px; rms {rms:.3g} px)", dt
    est = CameraModel.create("fisheye", SIZE, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], skew=K[0, 1],
                             k1=d[0], k2=d[1], k3=d[2], k4=d[3])
    if not (np.isfinite(rms) and rms < 1.0 and np.all(np.isfinite(est.params))):
        return None, f"rms {rms:.3g} px", dt
    return (est, float(rms)), None, dt


def ours(obs):
    t0 = time.perf_counter()
    try:
        cal = calibrate_camera(obs, "fisheye")
    except SightlineError as exc:
        return None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0
    dt = time.perf_counter() - t0
    if not (cal.converged and cal.rms < 1.0):
        return None, f"not converged (rms {cal.rms:.3g} px)", dt
    return (cal.model, float(cal.rms)), None, dt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--views", type=int, default=14)
    ap.add_argument("--scenario", choices=("spread", "periphery"), default="spread",
                    help="spread: random_views over the image; periphery: boards 50-95° off the axis")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    truth = CameraModel.create("fisheye", SIZE, **TRUTH)
    methods = {"sightline": ours, "cv2.fisheye (CHECK_COND)": lambda o: opencv(o, True),
               "cv2.fisheye (no CHECK_COND)": lambda o: opencv(o, False)}
    rows = {k: [] for k in methods}
    detected = []
    for seed in range(a.seeds):
        if a.scenario == "spread":
            views = random_views(truth, TARGET, a.views, seed=seed, fill=(0.2, 0.5), tilt_range_deg=(10, 50))
        else:
            views = periphery_views(truth, TARGET, a.views, seed)
        with tempfile.TemporaryDirectory() as d:
            paths = []
            for i, pose in enumerate(views):
                p = os.path.join(d, f"v{i:02d}.png")
                cv2.imwrite(p, render_target(truth, pose, TARGET, supersample=3, blur=0.7, noise=1.0,
                                             seed=1000 * seed + i))
                paths.append(p)
            obs = detect_images(paths, TARGET)
        detected.append(len(obs.views))
        used = {v.name for v in obs.views}
        theta = max(np.arccos(np.clip(truth.unproject(true_pixels(truth, pose, TARGET)[1])[:, 2], -1, 1)).max()
                    for pose, name in zip(views, [os.path.basename(p) for p in paths]) if name in used)
        for k, fn in methods.items():
            reset_peak()
            res, why, dt = fn(obs)
            row = {"seed": seed, "views": len(obs.views), "theta_max_deg": float(np.degrees(theta)), "time_s": dt,
                   "peak_rss_mb": peak_rss_mb(), "converged": res is not None, "failure": why}
            if res is not None:
                est, rms = res
                row.update(rms_px=rms, model_error_px=model_error(est, truth, theta),
                           fx_error=est.get("fx") - truth.get("fx"),
                           c_error=float(np.hypot(est.get("cx") - truth.get("cx"), est.get("cy") - truth.get("cy"))))
            rows[k].append(row)
        print(f"seed {seed}: {len(obs.views)}/{a.views} views detected, widest ray {np.degrees(theta):.0f}°; "
              + "; ".join(f"{k}: " + (f"{r[-1]['model_error_px']:.3f} px" if r[-1]["converged"] else "FAILED")
                          for k, r in rows.items()), flush=True)
    print()
    print(f"detection: {sum(detected)}/{a.views * a.seeds} views "
          f"({100 * sum(detected) / (a.views * a.seeds):.0f} %) found by detect_images")
    print("| method | converged | model error px (median / max) | abs fx error px (median) "
          "| principal point error px (median) | rms px (median) | time s (median) | peak RSS MB (max) |")
    print("|---|---|---|---|---|---|---|---|")
    for k, r in rows.items():
        ok = [x for x in r if x["converged"]]
        med = (lambda key: f"{np.median([abs(x[key]) for x in ok]):.3f}") if ok else (lambda key: "–")
        err = f"{np.median([x['model_error_px'] for x in ok]):.3f} / {max(x['model_error_px'] for x in ok):.3f}" if ok else "–"
        print(f"| {k} | {len(ok)}/{len(r)} | {err} | {med('fx_error')} | {med('c_error')} | {med('rms_px')} "
              f"| {np.median([x['time_s'] for x in r]):.3f} | {max(x['peak_rss_mb'] for x in r):.0f} |")
    for k, r in rows.items():
        fails = collections.Counter(x["failure"] for x in r if not x["converged"])
        for why, n in fails.most_common():
            print(f"{k} failed {n}×: {why}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"machine": machine(), "truth": TRUTH, "detected": detected, "runs": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
