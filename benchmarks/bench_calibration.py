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
    python benchmarks/bench_calibration.py --process-only --process-repeats 5   # whole processes (docs §9)

The whole-process table (``--process``, ``--process-only``) times ``sightline calibrate obs.json``
against a script calling ``cv2.calibrateCamera`` on the same file, alternated, each command run once
untimed first; by default both read compiled modules from a bytecode cache, as installed packages
do (``--process-bytecode none``: the environment's own setting).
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
from sightline.targets import Checkerboard  # noqa: E402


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


def _board(spec):
    """A checkerboard from ``CxR`` inner corners: 9x6 (30 mm squares, the default) or e.g. 13x12 (20 mm)."""
    c, r = (int(x) for x in spec.lower().split("x"))
    return Checkerboard(c, r, 30.0 if (c, r) == (9, 6) else 20.0)


def run(sizes, repeats, seed, sigma, k3, opencv_cap, big_repeats, log=print, board="9x6"):
    fix = ("k3",) if k3 == "fixed" else ()
    flags = cv2.CALIB_FIX_K3 if k3 == "fixed" else 0
    target = _board(board)
    # warm-up: imports, first-call allocations
    obs, *_ = synthetic_observations(seed, 10, sigma, target=target)
    _ours(obs, fix)
    _opencv(*opencv_inputs(obs), flags)
    rows = []
    for n in sizes:
        obs, *_ = synthetic_observations(seed + n, n, sigma, target=target)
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
        # peak Python-side memory of one more (untimed) solve: tracemalloc sees numpy's arrays,
        # not OpenCV's C++ allocations, so there is no OpenCV column (the whole-process table has both)
        import tracemalloc

        tracemalloc.start()
        _ours(obs, fix)
        peak_ours = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        p_ours = r.model.as_dict()
        p_cv = opencv_params(cvres[1], cvres[2])
        row = {
            "views": n, "board": board, "points": int(sum(len(v) for v in obs.views)),
            "repeats_ours": len(t_ours), "repeats_opencv": len(t_cv), "opencv_capped": capped,
            "ours_s": statistics.median(t_ours), "opencv_s": statistics.median(t_cv),
            "ours_cpu_s": statistics.median(c_ours), "opencv_cpu_s": statistics.median(c_cv),
            "ours_all_s": t_ours, "opencv_all_s": t_cv,
            "ours_rms": float(r.rms), "opencv_rms": float(cvres[0]), "ours_peak_mb": peak_ours / 1e6,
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


# ------------------------------------------------------------------------------- whole processes
#: the OpenCV peer as a whole process: read the same observations file, call cv2.calibrateCamera, write the camera
OPENCV_SCRIPT = r"""
import json, sys
import numpy as np
import cv2
d = json.load(open(sys.argv[1]))
t = d["target"]
cols, rows, sq = t["cols"], t["rows"], t["square"]
grid = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * sq
board = np.concatenate([grid, np.zeros((len(grid), 1))], 1).astype(np.float32)
objp = [board[np.asarray(v["ids"])].reshape(-1, 1, 3) for v in d["views"]]
imgp = [np.asarray(v["pixels"], np.float32).reshape(-1, 1, 2) for v in d["views"]]
flags = cv2.CALIB_FIX_K3 if sys.argv[3] == "fixed" else 0
rms, K, dist, _, _ = cv2.calibrateCamera(objp, imgp, tuple(d["image_size"]), None, None, flags=flags)
json.dump({"rms": rms, "K": K.tolist(), "dist": dist.ravel().tolist()}, open(sys.argv[2], "w"))
"""


#: runs a module or script as ``python -m``/``python script`` would, and writes the process's peak resident size
#: (VmHWM, reset at exec, unlike ru_maxrss, which Linux carries over from the forking parent) to $HWM_FILE at exit
HWM_WRAPPER = r"""
import atexit, os, runpy, sys
def _hwm():
    with open("/proc/self/status") as f:
        kb = next(int(l.split()[1]) for l in f if l.startswith("VmHWM"))
    with open(os.environ["HWM_FILE"], "w") as f:
        f.write(str(kb))
atexit.register(_hwm)
kind, target = sys.argv[1], sys.argv[2]
sys.argv = [target] + sys.argv[3:]
runpy.run_module(target, run_name="__main__", alter_sys=True) if kind == "-m" else runpy.run_path(target, run_name="__main__")
"""


def _hwm_run(cmd, hwm_file, env=None):
    """(wall s, CPU s, peak resident MB) of ``cmd`` (``[python, wrapper, -m|script, ...]``) as a subprocess.

    CPU: user + system time of the child, all its threads (what a loaded machine disturbs least).
    """
    import resource
    import subprocess

    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       env={**(os.environ if env is None else env), "HWM_FILE": hwm_file})
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    if r.returncode != 0:
        raise RuntimeError(f"{cmd[2:5]} failed: {r.stderr.decode()}")
    with open(hwm_file) as f:
        return wall, cpu, int(f.read()) / 1024


def _process_env(bytecode, tmp):
    """The environment of both processes: ``bytecode="cache"`` gives them a bytecode cache in ``tmp``
    (``PYTHONPYCACHEPREFIX``, written by an untimed first run of each), as an installed package has
    one (pip compiles on install); ``"none"`` leaves the environment's own setting (a source tree
    with ``PYTHONDONTWRITEBYTECODE=1`` compiles every module it imports, each run)."""
    if bytecode == "none":
        return dict(os.environ)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = os.path.join(tmp, "pycache")
    return env


def run_process(boards, n_views, repeats, seed, sigma, k3, log=print, bytecode="cache"):
    """Whole-process rows: ``sightline calibrate obs.json -o cam.json`` vs the OpenCV script, same file.

    ``bytecode``: ``cache`` (both processes read compiled modules, as installed packages do) or ``none``
    (see :func:`_process_env`). Either way each command runs once untimed first.
    """
    import tempfile

    from sightline.io import read_camera, write_observations

    fix = "k3" if k3 == "fixed" else ""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = _process_env(bytecode, tmp)
        script = os.path.join(tmp, "cv_calibrate.py")
        with open(script, "w") as f:
            f.write(OPENCV_SCRIPT)
        wrapper = os.path.join(tmp, "hwm.py")
        with open(wrapper, "w") as f:
            f.write(HWM_WRAPPER)
        hwm = os.path.join(tmp, "hwm.txt")
        for board in boards:
            obs, *_ = synthetic_observations(seed + n_views, n_views, sigma, target=_board(board))
            path = os.path.join(tmp, f"obs_{board}.json")
            write_observations(path, obs)
            ours = [sys.executable, wrapper, "-m", "sightline", "calibrate", path, "-o", os.path.join(tmp, "cam.json"),
                    "--model", "opencv5"] + (["--fix", fix] if fix else [])
            theirs = [sys.executable, wrapper, "script", script, path, os.path.join(tmp, "cv.json"), k3]
            t_ours, t_cv, m_ours, m_cv, c_ours, c_cv = [], [], [], [], [], []
            load0 = os.getloadavg()[0]
            _hwm_run(ours, hwm, env)         # untimed: the bytecode cache (if any) and the file in the OS cache
            _hwm_run(theirs, hwm, env)
            for _ in range(repeats):        # alternated, so that a load change hits both
                t, c, m = _hwm_run(ours, hwm, env)
                t_ours.append(t)
                c_ours.append(c)
                m_ours.append(m)
                t, c, m = _hwm_run(theirs, hwm, env)
                t_cv.append(t)
                c_cv.append(c)
                m_cv.append(m)
            cam = read_camera(os.path.join(tmp, "cam.json")).model
            with open(os.path.join(tmp, "cv.json")) as f:
                cv = json.load(f)
            p_cv = opencv_params(np.array(cv["K"]), np.array(cv["dist"]))
            row = {"board": board, "views": n_views, "points": int(sum(len(v) for v in obs.views)),
                   "file_mb": os.path.getsize(path) / 1e6, "repeats": repeats, "bytecode": bytecode,
                   "load_before": load0, "load_after": os.getloadavg()[0],
                   "ours_s": statistics.median(t_ours), "opencv_s": statistics.median(t_cv),
                   "ours_all_s": t_ours, "opencv_all_s": t_cv,
                   "ours_cpu_s": statistics.median(c_ours), "opencv_cpu_s": statistics.median(c_cv),
                   "ours_peak_mb": max(m_ours), "opencv_peak_mb": max(m_cv),
                   "fx_ours_minus_opencv": float(cam.get("fx") - p_cv["fx"]), "opencv_rms": cv["rms"]}
            row["ratio"] = row["ours_s"] / row["opencv_s"]
            row["cpu_ratio"] = row["ours_cpu_s"] / row["opencv_cpu_s"]
            rows.append(row)
            log(f"  {board} x {n_views} views, whole process (bytecode {bytecode}): ours {row['ours_s']:.3f} s, "
                f"OpenCV script {row['opencv_s']:.3f} s (ratio {row['ratio']:.2f}; CPU {row['cpu_ratio']:.2f}), "
                f"load {load0:.1f} -> {row['load_after']:.1f}")
    return rows


def process_table(rows) -> str:
    out = ["| bytecode | load | board | views | points | file MB | sightline calibrate s | OpenCV script s | ours/OpenCV "
           "| CPU ours s | CPU OpenCV s | CPU ours/OpenCV | peak RSS ours MB | peak RSS OpenCV MB "
           "| fx ours − OpenCV px | runs |",
           "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['bytecode']} | {r['load_before']:.1f} → {r['load_after']:.1f} "
                   f"| {r['board']} | {r['views']} | {r['points']} | {r['file_mb']:.1f} | {r['ours_s']:.3f} "
                   f"| {r['opencv_s']:.3f} | **{r['ratio']:.2f}** | {r['ours_cpu_s']:.3f} | {r['opencv_cpu_s']:.3f} "
                   f"| {r['cpu_ratio']:.2f} | {r['ours_peak_mb']:.0f} | {r['opencv_peak_mb']:.0f} "
                   f"| {r['fx_ours_minus_opencv']:+.2e} | {r['repeats']} |")
    return "\n".join(out)


def table(rows) -> str:
    out = ["| board | views | ours s | ours ms/view | OpenCV s | OpenCV ms/view | ours/OpenCV | CPU ours s | CPU OpenCV s "
           "| CPU ours/OpenCV | rms ours px | rms OpenCV px "
           "| fx err ours px | fx err OpenCV px | fx std (ours) px | max |Δ|/std ours−OpenCV | ours iterations | repeats (ours/OpenCV) "
           "| ours peak MB (tracemalloc) |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        zmax = max(abs(v) for v in r["ours_vs_opencv_z"].values())
        cap = " (capped)" if r["opencv_capped"] else ""
        out.append(f"| {r['board']} | {r['views']} | {r['ours_s']:.3f} | {1e3 * r['ours_s_per_view']:.2f} | {r['opencv_s']:.3f} "
                   f"| {1e3 * r['opencv_s_per_view']:.2f} | **{r['ratio']:.2f}** | {r['ours_cpu_s']:.3f} "
                   f"| {r['opencv_cpu_s']:.3f} | {r['ours_cpu_s'] / r['opencv_cpu_s']:.2f} | {r['ours_rms']:.5f} "
                   f"| {r['opencv_rms']:.5f} | {r['ours_err']['fx']:+.4f} | {r['opencv_err']['fx']:+.4f} "
                   f"| {r['ours_std']['fx']:.4f} | {zmax:.1e} | {r['ours_iterations']} | {r['repeats_ours']}/{r['repeats_opencv']}{cap} "
                   f"| {r['ours_peak_mb']:.0f} |")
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
    ap.add_argument("--boards", default="9x6", help="comma-separated boards for the in-process table, e.g. 9x6,13x12")
    ap.add_argument("--process", action="store_true",
                    help="also the whole-process table: sightline calibrate vs an OpenCV script, 640 views, "
                         "9x6 and 13x12 boards, median of --process-repeats")
    ap.add_argument("--process-only", action="store_true", help="the whole-process table only")
    ap.add_argument("--process-views", type=int, default=640)
    ap.add_argument("--process-repeats", type=int, default=3)
    ap.add_argument("--process-bytecode", default="cache",
                    help="comma-separated: cache (both processes read compiled modules, as installed packages do; "
                         "the default) and/or none (the environment's own setting, e.g. a source tree under "
                         "PYTHONDONTWRITEBYTECODE=1 compiles each module every run)")
    ap.add_argument("--threads", type=int, default=None,
                    help="BLAS threads for numpy and cv2.setNumThreads for OpenCV (default: both libraries' defaults)")
    a = ap.parse_args(argv)
    if a.threads is not None:
        cv2.setNumThreads(a.threads)
    sizes = [10, 40, 160] if a.quick else [int(s) for s in a.sizes.split(",") if s.strip()]
    repeats = 2 if a.quick else a.repeats
    info = machine()
    print(f"# calibration benchmark: opencv5 (k3 {a.k3}), boards {a.boards}, sigma {a.sigma} px, seed {a.seed}")
    print(f"# {info['cpu']}, nproc {info['nproc']}, numpy {info['numpy']}, scipy {info['scipy']}, "
          f"opencv {info['opencv']} ({info['cv2_threads']} threads), load avg {os.getloadavg()[0]:.2f}")
    t0 = time.perf_counter()
    rows, prows = [], []
    if not a.process_only:
        for b in a.boards.split(","):
            rows += run(sizes, repeats, a.seed, a.sigma, a.k3, a.opencv_cap, a.big_repeats, board=b.strip())
    if a.process or a.process_only:
        for bc in a.process_bytecode.split(","):
            if bc.strip() not in ("cache", "none"):
                ap.error(f"--process-bytecode: cache or none, got {bc!r}")
            prows += run_process(("9x6", "13x12"), a.process_views, a.process_repeats, a.seed, a.sigma, a.k3,
                                 bytecode=bc.strip())
    total = time.perf_counter() - t0
    if prows:
        print()
        print("Whole processes (wall, median; peak RSS the largest of the runs):")
        print()
        print(process_table(prows))
    if not rows:
        print(f"load avg after: {os.getloadavg()[0]:.2f}; total {total:.1f} s")
        _write_json(a, info, total, rows, prows)
        return prows
    print()
    print(table(rows))
    print()
    print("Parameter error vs truth (ours / OpenCV), with our reported std:")
    print()
    print(error_table(rows))
    for b in dict.fromkeys(r["board"] for r in rows):
        br = [r for r in rows if r["board"] == b]
        if len(br) > 1:
            a0, a1 = br[0], br[-1]
            growth = (a1["ours_s"] / a0["ours_s"]) / (a1["views"] / a0["views"])
            print(f"\nours ({b}): time grows {a1['ours_s'] / a0['ours_s']:.1f}x for {a1['views'] / a0['views']:.0f}x "
                  f"views (per-view cost ratio {growth:.2f}; 1 = linear)")
    print(f"load avg after: {os.getloadavg()[0]:.2f}; total {total:.1f} s")
    _write_json(a, info, total, rows, prows)
    return rows


def _write_json(a, info, total, rows, prows):
    """Write the run's figures to ``a.json`` (where given): arguments, machine, total time and both tables' rows."""
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"benchmark": "calibration", "args": vars(a), "machine": info, "total_s": total,
                       "rows": rows, "process_rows": prows}, f, indent=1, default=float)


if __name__ == "__main__":
    main()
