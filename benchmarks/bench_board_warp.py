"""Board warp: sightline's ``--board-warp`` vs mrcal's ``calobject_warp`` on the same observations.

Per seed: a 10 × 7 checkerboard (30 mm squares, a 270 × 180 mm corner grid) warped by a known
parabola ``z = w_x (1 − x_n²) + w_y (1 − y_n²)`` (mrcal's ``calobject_warp``, default
``w = (1.2, −0.8)`` mm) is projected through a known radtan4 camera (1280 × 960, k1 k2 p1 p2; mrcal's
``LENSMODEL_OPENCV4``) in 20 random views (``sightline.synth.views.random_views``) with 0.3 px
Gaussian noise. Both solvers get these pixels:

* sightline: ``calibrate_camera(obs, "radtan4", board_warp=True)`` (intrinsics, poses and warp
  jointly, from its own closed-form start);
* mrcal: ``mrcal.optimize`` with ``do_optimize_calobject_warp=True``, regularisation and outlier
  rejection off (so both minimise the same sum of squared reprojection errors), seeded with
  sightline's *flat-board* solution (intrinsics and poses) and a zero warp. mrcal runs in Debian's
  ``python3-mrcal`` under ``/usr/bin/python3`` (a subprocess; the arrays travel as an .npz file).

Reported per seed: both warps, sightline's std, their difference in sightline's σ, and the
intrinsics of both. Also the flat-board sightline solve (no warp) and its largest intrinsic
z-score against the truth, to show the bias a warped board causes. Peak memory per seed: this
process's peak resident size over the seed's two sightline solves (reset before each seed) and the
mrcal process's own (its ``VmHWM``, which it reports).

Usage::

    python benchmarks/bench_board_warp.py                 # 5 seeds
    python benchmarks/bench_board_warp.py --seeds 10 --warp 0.5 0.5 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import machine  # noqa: E402
from _peak import peak_rss_mb, reset_peak  # noqa: E402 (benchmarks/_peak.py, beside this script)
from sightline.calibrate import calibrate_camera  # noqa: E402
from sightline.calibrate.camera import board_warp_basis  # noqa: E402
from sightline.models import CameraModel  # noqa: E402
from sightline.observations import Observations, View  # noqa: E402
from sightline.synth.views import random_views  # noqa: E402
from sightline.targets import Checkerboard  # noqa: E402

TARGET = Checkerboard(10, 7, 30.0)
TRUTH = dict(fx=1000.0, fy=1002.0, cx=645.0, cy=478.0, k1=-0.2, k2=0.08, p1=0.0005, p2=-0.0003)
NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")
MRCAL_PYTHON = "/usr/bin/python3"

MRCAL_SCRIPT = r"""
import json, sys
import numpy as np
import mrcal
d = np.load(sys.argv[1])
intr = np.ascontiguousarray(d["intrinsics"][None, :], dtype=float)
frames = np.ascontiguousarray(d["frames"], dtype=float)
obs = np.ascontiguousarray(d["observations"], dtype=float)
n = len(frames)
idx = np.c_[np.arange(n), np.zeros(n), -np.ones(n)].astype(np.int32)
warp = np.zeros(2)
stats = mrcal.optimize(intr, np.zeros((0, 6)), frames, None, obs, idx, None, None, "LENSMODEL_OPENCV4",
                       imagersizes=np.array([d["imagersize"]], dtype=np.int32),
                       calobject_warp=warp, do_optimize_intrinsics_core=True,
                       do_optimize_intrinsics_distortions=True, do_optimize_extrinsics=False,
                       do_optimize_frames=True, do_optimize_calobject_warp=True,
                       calibration_object_spacing=float(d["spacing"]), do_apply_outlier_rejection=False,
                       do_apply_regularization=False, verbose=False)
with open("/proc/self/status") as f:
    hwm_kb = next(int(l.split()[1]) for l in f if l.startswith("VmHWM"))
print(json.dumps({"warp": warp.tolist(), "intrinsics": intr[0].tolist(),
                  "rms_px": float(stats["rms_reproj_error__pixels"]), "mrcal": getattr(mrcal, "__version__", "?"),
                  "peak_rss_mb": hwm_kb * 1024 / 1e6}))
"""


def observations(seed, warp, n, noise):
    cam = CameraModel.create("radtan4", (1280, 960), **TRUTH)
    rng = np.random.default_rng(1000 + seed)
    views = []
    for i, pose in enumerate(random_views(cam, TARGET, n, seed=seed)):
        P = TARGET.points()
        P[:, 2] += board_warp_basis(TARGET, TARGET.ids) @ warp
        uv = cam.project(P, pose.rvec, pose.t)
        views.append(View(f"v{i:02d}", TARGET.ids, uv + rng.normal(0, noise, uv.shape)))
    return cam, Observations(TARGET, cam.image_size, tuple(views))


def run_mrcal(flat, obs):
    H, W = TARGET.rows, TARGET.cols
    o = np.ones((len(obs.views), H, W, 3))
    for k, v in enumerate(obs.views):
        o[k].reshape(-1, 3)[v.ids, :2] = v.pixels          # row-major ids = mrcal's (H, W) grid
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "in.npz")
        np.savez(path, intrinsics=np.array([flat.model.get(k) for k in NAMES]), frames=np.array([np.r_[p.rvec, p.t] for p in flat.poses]),
                 observations=o, imagersize=np.array(obs.image_size), spacing=TARGET.square)
        out = subprocess.run([MRCAL_PYTHON, "-c", MRCAL_SCRIPT, path], capture_output=True, text=True, timeout=300)
    if out.returncode:
        raise RuntimeError(f"mrcal failed: {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--noise", type=float, default=0.3)
    ap.add_argument("--warp", type=float, nargs=2, default=(1.2, -0.8))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    warp = np.array(a.warp)
    rows = []
    print("| seed | sightline w_x ± σ (mm) | mrcal w_x | Δ/σ | sightline w_y ± σ (mm) | mrcal w_y | Δ/σ "
          "| max abs Δ intrinsics / σ | flat-board max abs z | warp z vs truth | peak RSS sightline / mrcal MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for seed in range(a.seeds):
        cam, obs = observations(seed, warp, a.views, a.noise)
        reset_peak()
        flat = calibrate_camera(obs, "radtan4")
        ours = calibrate_camera(obs, "radtan4", board_warp=True)
        peak = peak_rss_mb()
        mr = run_mrcal(flat, obs)
        w, s, wm = ours.board_warp, ours.board_warp_std, np.array(mr["warp"])
        dw = (wm - w) / s
        di = max(abs(mr["intrinsics"][i] - ours.model.get(k)) / ours.std[k] for i, k in enumerate(NAMES))
        zflat = max(abs(flat.model.get(k) - cam.get(k)) / flat.std[k] for k in NAMES)
        ztruth = (w - warp) / s
        rows.append({"seed": seed, "sightline_warp": w.tolist(), "sightline_std": s.tolist(), "mrcal_warp": wm.tolist(),
                     "delta_sigma": dw.tolist(), "intrinsics_delta_sigma_max": di, "flat_max_z": zflat,
                     "warp_z_vs_truth": ztruth.tolist(), "sightline_rms": ours.rms, "mrcal_rms": mr["rms_px"],
                     "mrcal_intrinsics": mr["intrinsics"], "sightline_intrinsics": [ours.model.get(k) for k in NAMES],
                     "sightline_peak_rss_mb": peak, "mrcal_peak_rss_mb": mr["peak_rss_mb"]})
        print(f"| {seed} | {w[0]:.4f} ± {s[0]:.4f} | {wm[0]:.4f} | {dw[0]:+.2g} | {w[1]:.4f} ± {s[1]:.4f} | "
              f"{wm[1]:.4f} | {dw[1]:+.2g} | {di:.2g} | {zflat:.1f} | {ztruth[0]:+.2f}, {ztruth[1]:+.2f} | {peak:.0f} / {mr['peak_rss_mb']:.0f} |", flush=True)
    worst = max(max(abs(x) for x in r["delta_sigma"]) for r in rows)
    print(f"\nlargest |mrcal − sightline| warp difference: {worst:.3g} σ (agreement within 1 σ: {worst <= 1})")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"machine": machine(), "truth": TRUTH, "warp": warp.tolist(), "runs": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
