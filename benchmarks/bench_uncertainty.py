"""Projection uncertainty vs Monte Carlo, and the cross-validation verdict over seeds.

**Monte Carlo** (default). The benchmark camera of ``_common.py`` (opencv5 640 × 480, k1 = −0.28,
k3 = 0; calibrated with k3 fixed) sees a 9 × 6 board in ``--views`` seeded random poses. The
corners are projected exactly; each trial adds fresh Gaussian noise (``--sigma`` px per
coordinate), calibrates, and follows the points of a grid of pixels, at range ``--distance``
along the true rays, through the re-calibration exactly as the uncertainty defines it (fixed in
the boards' frames, mapped back through the trial's poses, averaged, projected with the trial's
intrinsics: :func:`sightline.calibrate.uncertainty.project_fixed_points`). The sample covariance of
those projections over the trials, per cell, is compared with the prediction: the first-order
covariance at the truth (a solve of the noise-free corners, scaled to ``--sigma``) and, as a user
gets it, from the first noisy trial with its own σ̂. Reported: the ratio of the Monte Carlo std
to the predicted one per cell (rms over the two coordinates, and worst direction), with the
sampling error of a std from N trials, about 1/sqrt(2N) (2.2 % at 1000, 5 % at 200).

**Cross-validation** (``--crossval``). Seeds of projections with noise through an opencv8 truth
(k1 −0.3, k2 0.12, k3 −0.02, k4 0.05, small tangential terms), 20 views, cross-validated with a
model that lacks terms (radial1: expected ``model-error``) and with the right one (opencv8:
expected ``consistent``); the noise for the prediction is measured without a model
(:func:`sightline.calibrate.uncertainty.pixel_noise`).

Usage::

    python benchmarks/bench_uncertainty.py                          # 1000 trials, at infinity and 1000 mm
    python benchmarks/bench_uncertainty.py --trials 200 --quick
    python benchmarks/bench_uncertainty.py --crossval --seeds 20 --noises 0.1,0.25
    python benchmarks/bench_uncertainty.py --crossval --truth opencv5 --seeds 40 --noises 0.2
    python benchmarks/bench_uncertainty.py --next-view
    python benchmarks/bench_uncertainty.py --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import board, machine, random_poses, true_camera  # noqa: E402
from _peak import peak_rss_mb  # noqa: E402
from sightline.calibrate import calibrate_camera  # noqa: E402
from sightline.calibrate import uncertainty as U  # noqa: E402
from sightline.observations import Observations, View  # noqa: E402


def monte_carlo(views=12, sigma=0.3, trials=1000, distance=None, grid=(8, 6), seed=5, noise_seed=0, log=print):
    """Monte Carlo spread vs predicted std per grid cell (module docstring); returns a dict."""
    cam, tgt = true_camera(), board()
    rng = np.random.default_rng(seed)
    rv, tv = random_poses(rng, views, cam, tgt)
    P = tgt.points()
    clean = np.stack([cam.project(P, r, t) for r, t in zip(rv, tv)])

    def obs_of(px):
        return Observations(tgt, cam.image_size, tuple(View(f"v{i:03d}", tgt.ids, px[i]) for i in range(views)))

    truth_solve = U.solve_covariance(calibrate_camera(obs_of(clean), "opencv5", fix=("k3",)))
    truth_solve = U.SolveCovariance(truth_solve.model, truth_solve.names, truth_solve.covariance, truth_solve.rvecs,
                                    truth_solve.tvecs, truth_solve.gain, truth_solve.conditional,
                                    max(truth_solve.sigma, 1e-300)).scaled(sigma)
    pix = U.grid_pixels(cam.image_size, grid).reshape(-1, 2)
    C_truth = U.projection_covariance(truth_solve, pix, distance)
    ray = cam.unproject(pix)
    if distance is None:
        pts = np.c_[ray, np.zeros(len(ray))]
    else:
        pts = ray * distance
    nrng = np.random.default_rng(noise_seed)
    Q, first, t_cal, t_unc = [], None, [], []
    for i in range(trials):
        o = obs_of(clean + nrng.normal(0.0, sigma, clean.shape))
        t0 = time.perf_counter()
        cal = calibrate_camera(o, "opencv5", fix=("k3",))
        t_cal.append(time.perf_counter() - t0)
        if first is None:
            t0 = time.perf_counter()
            first = U.projection_covariance(cal, pix, distance)
            U.projection_uncertainty(cal, distance, (16, 12))
            t_unc.append(time.perf_counter() - t0)
            first_sigma = cal.sigma
        Q.append(U.project_fixed_points(cal, pts, rv, tv))
    Q = np.array(Q)
    dQ = Q - Q.mean(0)
    C_mc = np.einsum("tni,tnj->nij", dQ, dQ) / (trials - 1)
    out = {"views": views, "sigma_px": sigma, "trials": trials, "distance": distance, "grid": list(grid),
           "seed": seed, "noise_seed": noise_seed, "first_trial_sigma_hat": float(first_sigma),
           "calibration_s_median": float(np.median(t_cal)), "uncertainty_16x12_s": float(t_unc[0]),
           "sampling_error": float(1 / np.sqrt(2 * trials))}
    for how in ("rms", "worst"):
        pred = U.std_of_covariance(C_truth, how)
        mc = U.std_of_covariance(C_mc, how)
        ratio = (mc / pred).reshape(grid[1], grid[0])
        ratio_first = (mc / U.std_of_covariance(first, how)).reshape(grid[1], grid[0])
        out[how] = {"predicted_px": pred.reshape(grid[1], grid[0]).tolist(),
                    "mc_px": mc.reshape(grid[1], grid[0]).tolist(),
                    "ratio": ratio.tolist(), "ratio_min": float(ratio.min()), "ratio_median": float(np.median(ratio)),
                    "ratio_max": float(ratio.max()), "within_10pct": bool(np.all(np.abs(ratio - 1) <= 0.10)),
                    "ratio_first_trial_min": float(ratio_first.min()),
                    "ratio_first_trial_median": float(np.median(ratio_first)),
                    "ratio_first_trial_max": float(ratio_first.max())}
    # what omitting the poses' coupling would predict (the intrinsics alone, camera frame fixed)
    M, Jk, Jg = U.projection_jacobians(truth_solve, pix, distance)
    C_intr = Jg @ truth_solve.covariance @ np.swapaxes(Jg, 1, 2)
    r_intr = U.std_of_covariance(C_mc, "rms") / U.std_of_covariance(C_intr, "rms")
    out["ratio_if_intrinsics_only"] = {"min": float(r_intr.min()), "median": float(np.median(r_intr)),
                                       "max": float(r_intr.max())}
    where = "infinity" if distance is None else f"{distance:g} mm"
    log(f"distance {where}: MC/predicted std (rms) min {out['rms']['ratio_min']:.3f} median "
        f"{out['rms']['ratio_median']:.3f} max {out['rms']['ratio_max']:.3f}; worst-direction "
        f"{out['worst']['ratio_min']:.3f}..{out['worst']['ratio_max']:.3f}; within ±10 %: "
        f"{out['rms']['within_10pct'] and out['worst']['within_10pct']}")
    return out


def ratio_table(grid_ratio) -> str:
    """A Markdown table of per-cell ratios (rows = image rows of cells)."""
    r = np.asarray(grid_ratio)
    head = "| row \\ col | " + " | ".join(str(j) for j in range(r.shape[1])) + " |"
    sep = "|---:|" + "---:|" * r.shape[1]
    rows = [f"| {i} | " + " | ".join(f"{x:.3f}" for x in row) + " |" for i, row in enumerate(r)]
    return "\n".join([head, sep] + rows)


def crossval_seeds(seeds=20, noise=0.1, views=20, fits=("radial1", "opencv8"), truth_name="opencv8", log=print):
    """Cross-validation verdicts over seeds (module docstring); returns a dict.

    ``truth_name="opencv5"``: the benchmark's opencv5 camera instead, fitted with opencv5 (k3 fixed,
    the right model: the false-alarm rate and mean(ratio²) of the null).
    """
    from sightline.calibrate.crossval import cross_validate
    from sightline.models import CameraModel
    from sightline.synth import random_views, synthetic_observations
    from sightline.targets import Checkerboard

    truth = CameraModel.create("opencv8", (640, 480), fx=520.0, fy=522.0, cx=322.5, cy=236.0, k1=-0.3, k2=0.12,
                               p1=0.001, p2=-0.0008, k3=-0.02, k4=0.05, k5=0.0, k6=0.0)
    expect = {"radial1": "model-error", "opencv8": "consistent"}
    if truth_name == "opencv5":
        truth, expect = true_camera(), {"radial1": "model-error", "opencv5": "consistent"}
    tgt = Checkerboard(9, 6, 30.0)
    rows = []
    t0 = time.perf_counter()
    for s in range(seeds):
        obs, _ = synthetic_observations(truth, tgt, random_views(truth, tgt, views, s), noise=noise, seed=1000 + s)
        for m in fits:
            cv = cross_validate(obs, m, fix=("k3",) if m == "opencv5" else ())
            rows.append({"seed": s, "model": m, "verdict": cv.verdict, "ratio": cv.ratio, "p_value": cv.p_value,
                         "diff_rms_px": cv.diff_rms_px, "expected_rms_px": cv.expected_rms_px,
                         "noise_px": cv.noise_px, "residual_sigma_ratio": cv.residual_sigma_ratio,
                         "neighbour_correlation": cv.neighbour_correlation, "expected": expect.get(m)})
    elapsed = time.perf_counter() - t0
    summary = {}
    for m in fits:
        rs = [r for r in rows if r["model"] == m]
        summary[m] = {"right": sum(r["verdict"] == r["expected"] for r in rs), "of": len(rs),
                      "verdicts": {v: sum(r["verdict"] == v for r in rs) for v in {r["verdict"] for r in rs}},
                      "median_ratio": float(np.median([r["ratio"] for r in rs if r["ratio"] is not None])),
                      "mean_ratio_sq": float(np.mean([r["ratio"] ** 2 for r in rs if r["ratio"] is not None]))}
        log(f"noise {noise} px, {m}: {summary[m]['right']}/{summary[m]['of']} as expected ({expect.get(m)}); "
            f"verdicts {summary[m]['verdicts']}, median ratio {summary[m]['median_ratio']:.2f}, "
            f"mean ratio² {summary[m]['mean_ratio_sq']:.2f}")
    return {"truth": truth_name, "noise_px": noise, "views": views, "seeds": seeds, "rows": rows, "summary": summary,
            "seconds": elapsed}


def next_view_benchmark(n_new=3, sigma=0.2, n_random=10, seed=7, log=print):
    """Suggested views vs random well-spread views (``--next-view``).

    Start: the 5 of 40 random views (:func:`sightline.synth.random_views`) whose boards are nearest
    the image centre, calibrated from noisy corners. Add ``n_new`` views suggested by
    :func:`sightline.calibrate.nextview.next_views`, or ``n_new`` random well-spread views
    (``n_random`` draws); simulate their noisy corners through the truth, recalibrate on all views
    and measure the worst-cell projection std at infinity (16 × 12 cells, noise ``sigma``).
    """
    from sightline.calibrate.nextview import next_views
    from sightline.geometry import Pose
    from sightline.synth import random_views, synthetic_observations
    from sightline.targets import Checkerboard

    cam, tgt = true_camera(), Checkerboard(9, 6, 30.0)
    pool = random_views(cam, tgt, 40, seed)
    centre = np.array([(cam.image_size[0] - 1) / 2, (cam.image_size[1] - 1) / 2])
    dist = [np.linalg.norm(cam.project(tgt.points().mean(0), p.rvec, p.t) - centre) for p in pool]
    start = [pool[i] for i in np.argsort(dist)[:5]]
    rng = np.random.default_rng(seed + 1)

    def worst(poses):
        obs, _ = synthetic_observations(cam, tgt, poses, noise=sigma, seed=rng)
        cal = calibrate_camera(obs, "opencv5", fix=("k3",))
        _, st = U.projection_uncertainty(cal, None, (16, 12), sigma=sigma)
        return st["max_px"], st["median_px"], cal

    w0, m0, cal0 = worst(start)
    t0 = time.perf_counter()
    cur, sug = next_views(cal0, tgt, n_new)
    t_suggest = time.perf_counter() - t0
    ws, ms, _ = worst(start + [Pose.from_rvec(s.candidate.rvec, s.candidate.tvec) for s in sug])
    rand = [worst(start + random_views(cam, tgt, n_new, 100 + k))[:2] for k in range(n_random)]
    rw = [r[0] for r in rand]
    out = {"start_views": 5, "new_views": n_new, "sigma_px": sigma, "start_max_px": w0, "start_median_px": m0,
           "predicted_max_px_after": sug[-1].max_px, "suggested_max_px": ws, "suggested_median_px": ms,
           "random_max_px": rw, "random_max_px_median": float(np.median(rw)), "random_max_px_best": float(min(rw)),
           "suggest_seconds": t_suggest, "suggestions": [s.to_dict() for s in sug]}
    log(f"worst-cell std at infinity: start {w0:.3f} px; +{n_new} suggested {ws:.3f} px (predicted "
        f"{sug[-1].max_px:.3f}); +{n_new} random: median {np.median(rw):.3f}, best {min(rw):.3f} of {n_random} "
        f"draws; suggesting took {t_suggest:.1f} s")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--noise-seed", type=int, default=0)
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--sigma", type=float, default=0.3)
    ap.add_argument("--distances", default="inf,1000", help="comma-separated; inf = infinity")
    ap.add_argument("--quick", action="store_true", help="one distance (infinity)")
    ap.add_argument("--crossval", action="store_true", help="run the cross-validation seeds instead")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--noises", default="0.1,0.25")
    ap.add_argument("--truth", choices=["opencv8", "opencv5"], default="opencv8")
    ap.add_argument("--next-view", action="store_true", help="suggested vs random views instead")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out = {"machine": machine()}
    if a.next_view:
        out["next_view"] = [next_view_benchmark(seed=s) for s in (7, 8, 9)]
    elif a.crossval:
        fits = ("radial1", "opencv5") if a.truth == "opencv5" else ("radial1", "opencv8")
        out["crossval"] = [crossval_seeds(a.seeds, float(n), fits=fits, truth_name=a.truth)
                           for n in a.noises.split(",")]
    else:
        ds = ["inf"] if a.quick else a.distances.split(",")
        out["monte_carlo"] = []
        for d in ds:
            dist = None if d.strip().lower() == "inf" else float(d)
            r = monte_carlo(a.views, a.sigma, a.trials, dist, noise_seed=a.noise_seed)
            out["monte_carlo"].append(r)
            print(ratio_table(r["rms"]["ratio"]))
    out["peak_rss_mb"] = peak_rss_mb()
    print(f"\npeak RSS of this run: {out['peak_rss_mb']:.0f} MB")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
