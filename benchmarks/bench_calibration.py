"""Calibration time vs cv2.calibrateCamera on identical synthetic observations.

A 9 × 6 checkerboard (30 mm) is seen through a known opencv5 640 × 480 camera (k3 = 0) in seeded,
well-spread random poses (tilt 10–45° about random in-plane axes, board filling 30–80 % of the
image, whole board in view; see ``_common.py``), with Gaussian pixel noise (0.3 px by default).
Both calibrators get the same observations (OpenCV's as float32, a ≤ 3e-5 px rounding) and the
same model: opencv5 with k3 held at 0 (``fix=("k3",)`` here, ``CALIB_FIX_K3`` there) and skew 0
(both defaults). Otherwise OpenCV runs with its default flags (its own initialisation) and
default criteria (COUNT + EPS, 30, DBL_EPSILON). ``--k3 free`` frees k3 in both instead.

Timed with ``time.perf_counter`` around the calibration call only (data conversion outside),
median over repeats; the first (warm-up) call of each is not timed. Reported next to the times:
each result's rms and its parameter errors against the truth, so that speed is not bought with
accuracy.

Usage::

    python benchmarks/bench_calibration.py                      # 10, 40, 160, 640 views
    python benchmarks/bench_calibration.py --quick              # < 1 minute
    python benchmarks/bench_calibration.py --sizes 10,40 --repeats 7 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

# ``--threads N`` must take effect before numpy loads its BLAS
if "--threads" in sys.argv[1:]:
    _n = sys.argv[sys.argv.index("--threads") + 1]
    for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_v] = _n

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import cv2  # noqa: E402

from _common import (IMAGE_SIZE, REPORTED, TRUE_PARAMS, machine, opencv_inputs, opencv_params,  # noqa: E402
                     synthetic_observations)
from sightline.calibrate import calibrate_camera  # noqa: E402


def _ours(obs, fix):
    t0 = time.perf_counter()
    c0 = time.process_time()
    r = calibrate_camera(obs, "opencv5", fix=fix)
    return time.perf_counter() - t0, time.process_time() - c0, r


def _opencv(objp, imgp, flags):
    t0 = time.perf_counter()
    c0 = time.process_time()
    rms, K, dist, _, _ = cv2.calibrateCamera(objp, imgp, IMAGE_SIZE, None, None, flags=flags)
    return time.perf_counter() - t0, time.process_time() - c0, (rms, K, dist)


def run(sizes, repeats, seed, sigma, k3, opencv_cap, big_repeats, log=print):
    fix = ("k3",) if k3 == "fixed" else ()
    flags = cv2.CALIB_FIX_K3 if k3 == "fixed" else 0
    # warm-up: imports, first-call allocations
    obs, *_ = synthetic_observations(seed, 10, sigma)
    _ours(obs, fix)
    _opencv(*opencv_inputs(obs), flags)
    rows = []
    for n in sizes:
        obs, *_ = synthetic_observations(seed + n, n, sigma)
        objp, imgp = opencv_inputs(obs)
        reps = repeats if n < 640 else min(repeats, big_repeats)
        t_ours, c_ours, t_cv, c_cv = [], [], [], []
        capped = False
        for _ in range(reps):
            t, c, r = _ours(obs, fix)
            t_ours.append(t)
            c_ours.append(c)
            if not capped:
                t, c, cvres = _opencv(objp, imgp, flags)
                t_cv.append(t)
                c_cv.append(c)
                # OpenCV's dense LM grows fast with the number of views: once one run passes the cap,
                # later repeats at this size are skipped (its median is then over fewer runs)
                capped = t > opencv_cap
        p_ours = r.model.as_dict()
        p_cv = opencv_params(cvres[1], cvres[2])
        row = {
            "views": n, "points": int(sum(len(v) for v in obs.views)),
            "repeats_ours": len(t_ours), "repeats_opencv": len(t_cv), "opencv_capped": capped,
            "ours_s": statistics.median(t_ours), "opencv_s": statistics.median(t_cv),
            "ours_cpu_s": statistics.median(c_ours), "opencv_cpu_s": statistics.median(c_cv),
            "ours_all_s": t_ours, "opencv_all_s": t_cv,
            "ours_rms": float(r.rms), "opencv_rms": float(cvres[0]),
            "ours_iterations": int(r.iterations), "ours_converged": bool(r.converged),
            "ours_err": {k: p_ours[k] - TRUE_PARAMS[k] for k in REPORTED + ("k3",)},
            "opencv_err": {k: float(p_cv[k] - TRUE_PARAMS[k]) for k in REPORTED + ("k3",)},
            "ours_std": {k: r.std[k] for k in REPORTED + ("k3",)},
        }
        row["ratio"] = row["ours_s"] / row["opencv_s"]
        row["ours_s_per_view"] = row["ours_s"] / n
        row["opencv_s_per_view"] = row["opencv_s"] / n
        # how far apart are the two solutions, in our reported standard deviations
        row["ours_vs_opencv_z"] = {k: (p_ours[k] - p_cv[k]) / r.std[k] for k in REPORTED if r.std[k] > 0}
        rows.append(row)
        log(f"  {n:4d} views: ours {row['ours_s']:.3f} s, OpenCV {row['opencv_s']:.3f} s "
            f"(ratio {row['ratio']:.2f}), rms {row['ours_rms']:.5f} / {row['opencv_rms']:.5f}")
    return rows


def table(rows) -> str:
    out = ["| views | ours s | ours ms/view | OpenCV s | OpenCV ms/view | ours/OpenCV | rms ours px | rms OpenCV px "
           "| fx err ours px | fx err OpenCV px | fx std (ours) px | max |Δ|/std ours−OpenCV | ours iterations | repeats (ours/OpenCV) |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        zmax = max(abs(v) for v in r["ours_vs_opencv_z"].values())
        cap = " (capped)" if r["opencv_capped"] else ""
        out.append(f"| {r['views']} | {r['ours_s']:.3f} | {1e3 * r['ours_s_per_view']:.2f} | {r['opencv_s']:.3f} "
                   f"| {1e3 * r['opencv_s_per_view']:.2f} | **{r['ratio']:.2f}** | {r['ours_rms']:.5f} "
                   f"| {r['opencv_rms']:.5f} | {r['ours_err']['fx']:+.4f} | {r['opencv_err']['fx']:+.4f} "
                   f"| {r['ours_std']['fx']:.4f} | {zmax:.1e} | {r['ours_iterations']} | {r['repeats_ours']}/{r['repeats_opencv']}{cap} |")
    return "\n".join(out)


def error_table(rows) -> str:
    keys = ("fx", "fy", "cx", "cy", "k1", "k2")
    out = ["| views | " + " | ".join(f"{k} err ours / OpenCV (std)" for k in keys) + " |",
           "|---:|" + "---:|" * len(keys)]
    for r in rows:
        cells = [f"{r['ours_err'][k]:+.3g} / {r['opencv_err'][k]:+.3g} ({r['ours_std'][k]:.2g})" for k in keys]
        out.append(f"| {r['views']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="10,40,160,640", help="comma-separated numbers of views")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per size (median reported)")
    ap.add_argument("--big-repeats", type=int, default=3, help="at most this many runs at ≥ 640 views")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--sigma", type=float, default=0.3, help="pixel noise, px")
    ap.add_argument("--k3", choices=("fixed", "free"), default="fixed",
                    help="k3 held at 0 in both (default) or free in both")
    ap.add_argument("--opencv-cap", type=float, default=60.0,
                    help="after an OpenCV run longer than this (s), skip its further repeats at that size")
    ap.add_argument("--quick", action="store_true", help="10, 40, 160 views, 2 repeats (< 1 minute)")
    ap.add_argument("--json", metavar="OUT", help="write the full results as JSON")
    ap.add_argument("--threads", type=int, default=None,
                    help="BLAS threads for numpy and cv2.setNumThreads for OpenCV (default: both libraries' defaults)")
    a = ap.parse_args(argv)
    if a.threads is not None:
        cv2.setNumThreads(a.threads)
    sizes = [10, 40, 160] if a.quick else [int(s) for s in a.sizes.split(",") if s.strip()]
    repeats = 2 if a.quick else a.repeats
    info = machine()
    print(f"# calibration benchmark: opencv5 (k3 {a.k3}), 9x6 board, sigma {a.sigma} px, seed {a.seed}")
    print(f"# {info['cpu']}, nproc {info['nproc']}, numpy {info['numpy']}, scipy {info['scipy']}, "
          f"opencv {info['opencv']} ({info['cv2_threads']} threads), load avg {os.getloadavg()[0]:.2f}")
    t0 = time.perf_counter()
    rows = run(sizes, repeats, a.seed, a.sigma, a.k3, a.opencv_cap, a.big_repeats)
    total = time.perf_counter() - t0
    print()
    print(table(rows))
    print()
    print("Parameter error vs truth (ours / OpenCV), with our reported std:")
    print()
    print(error_table(rows))
    if len(rows) > 1:
        a0, a1 = rows[0], rows[-1]
        growth = (a1["ours_s"] / a0["ours_s"]) / (a1["views"] / a0["views"])
        print(f"\nours: time grows {a1['ours_s'] / a0['ours_s']:.1f}x for {a1['views'] / a0['views']:.0f}x views "
              f"(per-view cost ratio {growth:.2f}; 1 = linear)")
    print(f"load avg after: {os.getloadavg()[0]:.2f}; total {total:.1f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"benchmark": "calibration", "args": vars(a), "machine": info, "total_s": total,
                       "rows": rows}, f, indent=1, default=float)
    return rows


if __name__ == "__main__":
    main()
