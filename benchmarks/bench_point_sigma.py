"""Per-point 3D sigma (pixel noise + calibration covariance) vs Monte Carlo re-calibrations (issue 16 item 4).

**procam** — the camera + projector unit of :mod:`sightline.synth.procam` (opencv5 800×600 camera,
opencv5 512×384 projector 160 mm beside it, 9×7 × 20 mm board 420–560 mm away), 6 board poses; the
corners are projected exactly, each trial adds fresh Gaussian noise (camera 0.1 px, projector 0.3 px,
the stds the solve is weighted with), re-runs the joint solve
(:func:`sightline.calibrate.stereo.calibrate_stereo`, k3 fixed) and triangulates the same camera
pixel + projector pixel pairs (a 3×3 grid of points on a tilted plane, exact under the true unit) with
a fresh camera pixel noise of ``--pixel`` px (two-ray mode). Predicted: the std of the first trial's
calibration (as a user gets it from the file): pixel share (:func:`cloud_sigma`) + calibration share
(:func:`calibration_point_covariance` of the solve's covariance).

**columns** — the same unit and re-calibrations as **procam**, the column-only scan: the same 9 camera
pixels' rays intersected with the projector column surfaces of the true points' columns
(:func:`sightline.measure.triangulate.column_surface_points`), each trial with a fresh uniform column
error over ±``--pixel``/2 projector px (1: a Gray code's quantisation, std 1/√12) and the pixel exact;
predicted by :func:`sightline.measure.triangulate.column_surface_covariance`.

**projector** — the rig of **rig** (3 cameras, the first calibration seed 100) and an opencv5 800×600
projector beside it (tests/test_point_sigma_projector.py): ``calibrate_projector`` from 2000 points around
the grid triangulated by the rig from exact + ``--pixel`` px correspondences, the projector coordinates
exact; each trial re-calibrates the rig, draws fresh scan noise, re-calibrates the projector and
triangulates the same 9 bundles (3 cameras + the projector's ray, exact pixels). Predicted by
:func:`sightline.calibrate.projector.projector_covariance`; also without the coupling and with the
projector exact.

**laser** — the sensor of tests/test_laser_fixtures.py (pinhole 640×480, concentric 20/40/60 mm target,
7 target views, 4 stripe views, vanishing camera + BA, vanishing light plane); the features, stripe
crossings and stripe centers are exact projections plus 0.1 px noise, each trial re-calibrates
(:func:`sightline.calibrate.light_plane.calibrate_sensor`) and triangulates 5 fixed pixels along a
stripe with fresh 0.1 px noise; predicted from the first trial's joint covariance
(:attr:`sightline.calibrate.light_plane.SensorCalibration.sensor_covariance`) + the pixel share.

**rig** — the multi-camera rig of tests/test_point_sigma_rig.py (3 opencv5 640×480 cameras 620–680 mm
in front of a 7×7 × 20 mm dot grid, 350 mm apart): each camera calibrated alone from 6 checkerboard views
(:func:`sightline.calibrate.camera.calibrate_camera`, k3 fixed; corners exact + 0.2 px), then the rig's
poses from one simultaneous view of the grid (:func:`sightline.calibrate.rig.calibrate_rig`, intrinsics
held; dots exact + 0.2 px); each trial re-calibrates every camera and re-solves the rig with fresh noise
and triangulates the same 3-camera pixel bundles of 9 points (exact under the true rig) with a fresh
``--pixel`` px noise. Predicted from the first calibration's joint covariance (the rig file's
``covariance``). Also reported: the predictions without the pose–intrinsics coupling (each block's
marginal alone), and from the poses' covariance conditional on exact intrinsics alone (what the
fixed-intrinsics solve reports by itself). And ``refine-rig``: each trial's rig refined
(:func:`sightline.calibrate.rig_refine.refine_rig`, gauge: the first camera + one baseline component)
on 300 fresh correspondences (random points around the grid, exact + 0.1 px), the same bundles
triangulated; predicted by :func:`sightline.calibrate.rig.refined_rig_covariance` from the first
calibration and its refinement.

Reported per point: Monte Carlo rms 3D spread (sqrt of the trace of the sample covariance) / the
predicted sigma, for the calibration alone (no pixel noise) and for the total; and the ratio against
the pixel-only sigma (what the PLY carried before). Sampling error of a std from N trials ≈ 1/sqrt(2N).

Usage::

    python benchmarks/bench_point_sigma.py                  # procam and laser, 300 trials
    python benchmarks/bench_point_sigma.py --part rig
    python benchmarks/bench_point_sigma.py --part columns
    python benchmarks/bench_point_sigma.py --part projector
    python benchmarks/bench_point_sigma.py --part laser --trials 100 --json out.json
    python benchmarks/bench_point_sigma.py --predict-seed 101    # the prediction from another noisy calibration
    python benchmarks/bench_point_sigma.py --part laser --laser-method standard
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))     # the simulators the tests use (one copy)
sys.path.insert(0, HERE)

from _peak import peak_rss_mb, reset_peak  # noqa: E402 (benchmarks/_peak.py, beside this script)


def _stats(r):
    r = np.asarray(r, float)
    return {"min": float(r.min()), "median": float(np.median(r)), "max": float(r.max())}


def _spread(X):
    return np.sqrt(((X - X.mean(0)) ** 2).sum(-1).mean(0))


def _ratios(s_cal, s_pix, s_tot, mc_c, mc_t):
    """The predicted sigmas (calibration, pixel, total) and the Monte Carlo / predicted ratios of a part."""
    return {"predicted_calibration_mm": _stats(s_cal), "predicted_pixel_mm": _stats(s_pix),
            "predicted_total_mm": _stats(s_tot),
            "ratio_calibration": _stats(mc_c / s_cal), "ratio_total": _stats(mc_t / s_tot),
            "ratio_total_vs_pixel_only": _stats(mc_t / s_pix),
            "per_point_total": [float(x) for x in mc_t / s_tot]}


def _procam_scene(seed):
    """The camera + projector unit, its board corners (6 poses), the true devices and 9 points of a tilted plane."""
    from test_point_sigma_calibration import _corners

    from sightline.geometry import Pose
    from sightline.models import PosedCamera
    from sightline.synth.procam import ProcamUnit

    unit = ProcamUnit()
    corners = _corners(unit, 6, seed)
    truth = (PosedCamera(unit.camera, Pose.identity(), "camera"),
             PosedCamera(unit.projector, unit.projector_from_camera, "projector"))
    g = np.linspace(-1, 1, 3)
    gx, gy = np.meshgrid(g, g)
    X0 = np.c_[70 * gx.ravel(), 55 * gy.ravel(), 500 + 40 * gx.ravel() + 25 * gy.ravel()]
    return unit, corners, truth, X0


def procam(trials, pixel, seed=1, predict_seed=100):
    from test_point_sigma_calibration import _calibrate, _corr, _devices

    from sightline.measure.triangulate import calibration_point_covariance, cloud_sigma, triangulate

    unit, corners, truth, X0 = _procam_scene(seed)
    pc, pp = truth[0].project(X0), truth[1].project(X0)
    first = _calibrate(unit, corners, np.random.default_rng(predict_seed))
    cam, prj = _devices(first)
    cloud = triangulate(_corr(pc, pp), [cam], projector=prj, table=False)
    cal = (first.covariance_names, first.covariance)
    s_cal = np.sqrt(np.trace(calibration_point_covariance(cloud, [cam, prj], *cal), axis1=1, axis2=2))
    s_tot = cloud_sigma(cloud, [cam], pixel, projector=prj, calibration=cal)[0]
    s_pix = cloud_sigma(cloud, [cam], pixel, projector=prj)[0]
    rng = np.random.default_rng(7)
    Xc, Xt = [], []
    t0 = time.perf_counter()
    for k in range(trials):
        c, p = _devices(_calibrate(unit, corners, np.random.default_rng(1000 + k)))
        Xc.append(triangulate(_corr(pc, pp), [c], projector=p, table=False).points)
        Xt.append(triangulate(_corr(pc + pixel * rng.standard_normal(pc.shape), pp), [c], projector=p,
                              table=False).points)
    dt = (time.perf_counter() - t0) / trials
    mc_c, mc_t = _spread(np.array(Xc)), _spread(np.array(Xt))
    return {"points": len(X0), "trials": trials, "pixel_px": pixel, "sigma_hat": float(first.sigma),
            **_ratios(s_cal, s_pix, s_tot, mc_c, mc_t), "seconds_per_trial": dt}


def columns(trials, column, seed=1, predict_seed=100):
    from test_point_sigma_calibration import _calibrate, _devices

    from sightline.measure.triangulate import column_surface_covariance, column_surface_points

    unit, corners, truth, X0 = _procam_scene(seed)
    pc, col = truth[0].project(X0), truth[1].project(X0)[:, 0]
    first = _calibrate(unit, corners, np.random.default_rng(predict_seed))
    cam, prj = _devices(first)
    X = column_surface_points(cam, prj, pc, col)
    std = column / np.sqrt(12)                        # the column's noise: uniform over ±column/2 (a Gray code's unit)
    pcov, ccov = column_surface_covariance(cam, prj, pc, X, std, first.covariance_names, first.covariance)
    s_cal = np.sqrt(np.trace(ccov, axis1=1, axis2=2))
    s_pix = np.sqrt(np.trace(pcov, axis1=1, axis2=2))
    s_tot = np.sqrt(s_cal ** 2 + s_pix ** 2)
    rng = np.random.default_rng(8)
    Xc, Xt = [], []
    t0 = time.perf_counter()
    for k in range(trials):
        c, p = _devices(_calibrate(unit, corners, np.random.default_rng(1000 + k)))
        Xc.append(column_surface_points(c, p, pc, col))
        Xt.append(column_surface_points(c, p, pc, col + column * rng.uniform(-0.5, 0.5, col.shape)))
    dt = (time.perf_counter() - t0) / trials
    mc_c, mc_t = _spread(np.array(Xc)), _spread(np.array(Xt))
    return {"points": len(X0), "trials": trials, "column_px": column, "column_std_px": std,
            "sigma_hat": float(first.sigma), **_ratios(s_cal, s_pix, s_tot, mc_c, mc_t), "seconds_per_trial": dt}


def projector(trials, pixel, predict_seed=100, n_scan=2000):
    from test_point_sigma_projector import PSIZE, _corr, projector_scene
    from test_point_sigma_rig import calibrate_once, rig_scene

    from sightline.calibrate.projector import calibrate_projector, projector_covariance
    from sightline.measure.triangulate import calibration_point_covariance, triangulate

    scene = rig_scene(n_cameras=3, n_views=6)
    proj, px, q = projector_scene(scene, n_scan)
    first = calibrate_once(scene, np.random.default_rng(predict_seed))
    cams = list(first.cameras)
    noisy = px + pixel * np.random.default_rng(200).standard_normal(px.shape)

    def points_of(cs, nz=noisy):
        return triangulate(_corr(nz, q), cs, table=False).points

    pc = calibrate_projector(points_of(cams), q, PSIZE)
    t1 = time.perf_counter()
    names, C = projector_covariance(cams, first.covariance, points_of, q, pc, PSIZE)
    dt_cov = time.perf_counter() - t1
    qt = proj.project(scene["points"])
    cl = triangulate(_corr(scene["pixels"], qt), cams, projector=pc.projector, table=False)
    devs = cams + [pc.projector]

    def share(M):
        return np.sqrt(np.trace(calibration_point_covariance(cl, devs, names, M), axis1=1, axis2=2))

    P = len(first.covariance[0])
    s_cal = share(C)
    unc = C.copy()
    unc[:P, P:] = unc[P:, :P] = 0
    s_unc = share(unc)
    rig_only = C.copy()
    rig_only[P:, :] = rig_only[:, P:] = 0
    s_rig = share(rig_only)                                  # the projector's parameters exact
    Xs = []
    t0 = time.perf_counter()
    for k in range(trials):
        r = list(calibrate_once(scene, np.random.default_rng(1000 + k), covariance=False).cameras)
        nz = px + pixel * np.random.default_rng(5000 + k).standard_normal(px.shape)
        p = calibrate_projector(points_of(r, nz), q, PSIZE).projector
        Xs.append(triangulate(_corr(scene["pixels"], qt), r, projector=p, table=False).points)
    dt = (time.perf_counter() - t0) / trials
    mc = _spread(np.array(Xs))
    return {"points": len(s_cal), "cameras": len(cams), "trials": trials, "scan_pixel_px": pixel,
            "scan_points": n_scan, "projector_rms_px": float(pc.rms),
            "predicted_calibration_mm": _stats(s_cal), "ratio_calibration": _stats(mc / s_cal),
            "ratio_calibration_vs_uncoupled": _stats(mc / s_unc),
            "ratio_calibration_vs_projector_exact": _stats(mc / s_rig),
            "covariance_seconds": dt_cov, "seconds_per_trial": dt,
            "per_point_total": [float(x) for x in mc / s_cal]}


def laser(trials, pixel, predict_seed=100, method=("vanishing", "vanishing")):
    from test_point_sigma_laser import calibrate_once, laser_scene

    from sightline.measure.laser import calibration_point_covariance, point_sigma

    scene = laser_scene()
    sensor, sc = calibrate_once(scene, np.random.default_rng(predict_seed), camera=method[0], plane=method[1])
    px = np.c_[np.linspace(60, 580, 5), np.full(5, 240.0)]
    X = sensor.points(px)
    ok = np.isfinite(X).all(1)
    px, X = px[ok], X[ok]
    cov = sc.sensor_covariance
    s_cal = np.sqrt(np.trace(calibration_point_covariance(sensor, X, *cov), axis1=1, axis2=2))
    s_tot = point_sigma(sensor, X, pixel, cov)[0]
    s_pix = point_sigma(sensor, X, pixel)[0]
    rng = np.random.default_rng(9)
    Xc, Xt = [], []
    t0 = time.perf_counter()
    for k in range(trials):
        s, _ = calibrate_once(scene, np.random.default_rng(1000 + k), covariance=False, camera=method[0],
                              plane=method[1])
        Xc.append(s.points(px))
        Xt.append(s.points(px + pixel * rng.standard_normal(px.shape)))
    dt = (time.perf_counter() - t0) / trials
    mc_c, mc_t = _spread(np.array(Xc)), _spread(np.array(Xt))
    return {"points": len(X), "trials": trials, "pixel_px": pixel, "names": list(cov[0]), "method": list(method),
            **_ratios(s_cal, s_pix, s_tot, mc_c, mc_t), "seconds_per_trial": dt}


def rig(trials, pixel, predict_seed=100, refine_points=300, refine_pixel=0.1):
    from test_point_sigma_rig import calibrate_once, corr, refine_correspondences, rig_scene

    from sightline.calibrate.rig import refined_rig_covariance
    from sightline.calibrate.rig_refine import refine_rig
    from sightline.measure.triangulate import calibration_point_covariance, cloud_sigma, triangulate

    scene = rig_scene(n_cameras=3, n_views=6)
    first = calibrate_once(scene, np.random.default_rng(predict_seed))
    names, C = first.covariance
    cams = list(first.cameras)
    cloud = triangulate(corr(scene["pixels"]), cams, table=False)

    def share(M):
        return np.sqrt(np.trace(calibration_point_covariance(cloud, cams, names, M), axis1=1, axis2=2))

    s_cal = share(C)
    s_pix = cloud_sigma(cloud, cams, pixel)[0]
    s_tot = cloud_sigma(cloud, cams, pixel, calibration=(names, C))[0]
    pose = np.array([".pose." in n for n in names])
    same = np.array([n.split(".")[0] for n in names])
    same = same[:, None] == same[None]
    s_unc = share(np.where(pose[:, None] != pose[None], 0.0, C))
    cond = np.zeros_like(C)                        # the pose block less G Σθ Gᵀ, G = Σ_pθ Σθ⁻¹, per camera
    for cam in cams:
        i = [k for k, n in enumerate(names) if n.startswith(f"{cam.name}.") and ".pose." not in n]
        p = [k for k, n in enumerate(names) if n.startswith(f"{cam.name}.pose.")]
        G = C[np.ix_(p, i)] @ np.linalg.inv(C[np.ix_(i, i)])
        cond[np.ix_(p, p)] = C[np.ix_(p, p)] - G @ C[np.ix_(i, p)]
    assert np.all(cond[~same] == 0)
    s_cond = share(cond)
    # refine-rig on feature-level correspondences (exact + refine_pixel px), its covariance through the re-solve
    cpx = refine_correspondences(scene, refine_points)
    rnoisy = cpx + refine_pixel * np.random.default_rng(200).standard_normal(cpx.shape)
    t1 = time.perf_counter()
    ref = refine_rig(cams, rnoisy, max_points=refine_points)
    rnames, rC = refined_rig_covariance(cams, (names, C), rnoisy, ref, max_points=refine_points)
    dt_cov = time.perf_counter() - t1
    rcams = list(ref.cameras)
    rcloud = triangulate(corr(scene["pixels"]), rcams, table=False)
    s_ref = np.sqrt(np.trace(calibration_point_covariance(rcloud, rcams, rnames, rC), axis1=1, axis2=2))
    rng = np.random.default_rng(11)
    Xc, Xt, Xr = [], [], []
    t0 = time.perf_counter()
    for k in range(trials):
        r = list(calibrate_once(scene, np.random.default_rng(1000 + k), covariance=False).cameras)
        Xc.append(triangulate(corr(scene["pixels"]), r, table=False).points)
        noisy = scene["pixels"] + pixel * rng.standard_normal(scene["pixels"].shape)
        Xt.append(triangulate(corr(noisy), r, table=False).points)
        if refine_points:
            nz = cpx + refine_pixel * np.random.default_rng(5000 + k).standard_normal(cpx.shape)
            rf = list(refine_rig(r, nz, max_points=refine_points).cameras)
            Xr.append(triangulate(corr(scene["pixels"]), rf, table=False).points)
    dt = (time.perf_counter() - t0) / trials
    mc_c, mc_t, mc_r = _spread(np.array(Xc)), _spread(np.array(Xt)), _spread(np.array(Xr))
    return {"points": len(s_cal), "cameras": len(cams), "trials": trials, "pixel_px": pixel,
            "world_rms_px": [float(x) for x in first.rms], **_ratios(s_cal, s_pix, s_tot, mc_c, mc_t),
            "ratio_calibration_vs_uncoupled": _stats(mc_c / s_unc),
            "ratio_calibration_vs_pose_conditional": _stats(mc_c / s_cond),
            "refine_points": refine_points, "refine_pixel_px": refine_pixel,
            "refined_predicted_calibration_mm": _stats(s_ref), "refined_ratio_calibration": _stats(mc_r / s_ref),
            "refined_covariance_seconds": dt_cov, "seconds_per_trial": dt}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=["procam", "columns", "laser", "rig", "projector", "both"], default="both",
                    help="both: procam and laser")
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--pixel", type=float, default=None,
                    help="scan pixel noise, px (procam 0.2, laser 0.1, rig 0.2, projector 0.2; columns: the width "
                         "of the decoded column's uniform error, projector px, 1)")
    ap.add_argument("--predict-seed", type=int, default=100,
                    help="noise seed of the calibration the prediction comes from (the trials use 1000 + k)")
    ap.add_argument("--laser-method", choices=["vanishing", "standard"], default="vanishing",
                    help="vanishing: Liu's camera + BA and vanishing plane (calibrate-laser's default); standard: "
                         "Zhang's camera and a fitted plane")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out = {}

    def part(fn, *args, **kw):
        reset_peak()                       # each part's peak resident size (the process's, from here)
        r = fn(*args, **kw)
        r["peak_rss_mb"] = peak_rss_mb()
        return r

    if a.part in ("procam", "both"):
        out["procam"] = part(procam, a.trials, a.pixel or 0.2, predict_seed=a.predict_seed)
    if a.part in ("laser", "both"):
        method = ("vanishing", "vanishing") if a.laser_method == "vanishing" else ("zhang", "fit")
        out["laser"] = part(laser, a.trials, a.pixel or 0.1, predict_seed=a.predict_seed, method=method)
    if a.part == "columns":
        out["columns"] = part(columns, a.trials, a.pixel or 1.0, predict_seed=a.predict_seed)
    if a.part == "projector":
        out["projector"] = part(projector, a.trials, a.pixel or 0.2, predict_seed=a.predict_seed)
    if a.part == "rig":
        out["rig"] = part(rig, a.trials, a.pixel or 0.2, predict_seed=a.predict_seed)
    for k, r in out.items():
        print(f"{k}: {r['trials']} trials, {r['points']} points, {r['seconds_per_trial'] * 1000:.0f} ms/trial, "
              f"peak RSS {r['peak_rss_mb']:.0f} MB")
        for key in ("predicted_calibration_mm", "predicted_pixel_mm", "predicted_total_mm", "ratio_calibration",
                    "ratio_total", "ratio_total_vs_pixel_only", "ratio_calibration_vs_uncoupled",
                    "ratio_calibration_vs_pose_conditional", "ratio_calibration_vs_projector_exact",
                    "refined_predicted_calibration_mm",
                    "refined_ratio_calibration"):
            if key not in r:
                continue
            s = r[key]
            print(f"  {key:28s} {s['min']:.4g} / {s['median']:.4g} / {s['max']:.4g}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
