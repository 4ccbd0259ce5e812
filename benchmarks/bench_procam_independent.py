"""An independent camera–projector calibration of ../shared/data/procam-graycode with OpenCV-contrib, beside sightline's.

Not part of sightline and not one of its dependencies: run it with a separate environment that has
``opencv-contrib-python-headless`` (for ``cv2.structured_light``)::

    python3 -m venv /tmp/cvcontrib && /tmp/cvcontrib/bin/pip install numpy opencv-contrib-python-headless
    PYTHONPATH=src python -m sightline.cli calibrate-procam ../shared/data/procam-graycode/capture_{0,1,2,3,4} \\
        --target checkerboard:9x7:75 --projector 1024x768 --layout opencv-graycode -o /tmp/procam.json
    /tmp/cvcontrib/bin/python benchmarks/bench_procam_independent.py --sightline /tmp/procam.json

The pipeline (it imports nothing from sightline): per pose, ``cv2.findChessboardCorners`` +
``cornerSubPix`` (11 × 11) on the white frame; per corner, every pixel of the 41 × 41 window around it
that is lit (white − black > 40) and decodes (``GrayCodePattern.getProjPixel``, white threshold 5) gives
a camera → projector pair; ``cv2.findHomography(RANSAC, 1.5 px)`` of the pairs maps the corner into
the projector. Then ``cv2.calibrateCameraExtended`` per device (k3 fixed; its std), and
``cv2.stereoCalibrate`` with the intrinsics fixed and jointly (intrinsics as the start, k3 fixed).
Printed: both rms, every intrinsic of both pipelines and the difference in units of sightline's
std (and of the two std combined).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peak import peak_rss_mb  # noqa: E402 (benchmarks/_peak.py, beside this script)

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "procam-graycode"
PW, PH = 1024, 768
COLS, ROWS, SQUARE = 9, 7, 75.0
NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def pose_pairs(folder, window=41, black_thr=40, white_thr=5):
    files = sorted(Path(folder).glob("graycode_*.png"))
    imgs = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    pats, white, black = imgs[:-2], imgs[-2], imgs[-1]
    gc = cv2.structured_light.GrayCodePattern.create(PW, PH)
    gc.setBlackThreshold(black_thr)
    gc.setWhiteThreshold(white_thr)
    ok, corners = cv2.findChessboardCorners(white, (COLS, ROWS))
    if not ok:
        return None
    corners = cv2.cornerSubPix(white, corners, (11, 11), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)).reshape(-1, 2)
    lit = white.astype(int) - black.astype(int) > black_thr
    h = window // 2
    cam, proj = [], []
    for c in corners:
        x0, y0 = int(round(c[0])), int(round(c[1]))
        src, dst = [], []
        for y in range(max(0, y0 - h), min(white.shape[0], y0 + h + 1)):
            for x in range(max(0, x0 - h), min(white.shape[1], x0 + h + 1)):
                if not lit[y, x]:
                    continue
                err, p = gc.getProjPixel(pats, x, y)
                if not err:
                    src.append((x, y))
                    dst.append(p)
        if len(src) < 40:
            continue
        H, _ = cv2.findHomography(np.float64(src), np.float64(dst), cv2.RANSAC, 1.5)
        q = H @ np.r_[c, 1.0]
        cam.append(c)
        proj.append(q[:2] / q[2])
    return np.float32(cam), np.float32(proj), len(corners)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--sightline", default=None, help="sightline calibrate-procam output to compare with")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    board = np.zeros((ROWS * COLS, 3), np.float32)
    board[:, :2] = np.mgrid[0:COLS, 0:ROWS].T.reshape(-1, 2) * SQUARE
    obj, ci, pi = [], [], []
    t0 = time.perf_counter()
    size = None
    for i in range(5):
        r = pose_pairs(Path(a.data) / f"capture_{i}")
        if r is None:
            print(f"capture_{i}: no board", file=sys.stderr)
            continue
        cam, proj, n = r
        if len(cam) != n:
            print(f"capture_{i}: {n - len(cam)} corners without a homography, pose dropped", file=sys.stderr)
            continue
        obj.append(board)
        ci.append(cam.reshape(-1, 1, 2))
        pi.append(proj.reshape(-1, 1, 2))
        size = size or cv2.imread(str(Path(a.data) / f"capture_{i}" / "graycode_40.png"), 0).shape[::-1]
    t_dec = time.perf_counter() - t0
    flags = cv2.CALIB_FIX_K3
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rc, Kc, Dc, _, _, sdc, _, _ = cv2.calibrateCameraExtended(obj, ci, size, None, None, flags=flags, criteria=crit)
    rp, Kp, Dp, _, _, sdp, _, _ = cv2.calibrateCameraExtended(obj, pi, (PW, PH), None, None, flags=flags,
                                                               criteria=crit)
    fixed = cv2.stereoCalibrate(obj, ci, pi, Kc, Dc, Kp, Dp, size, flags=cv2.CALIB_FIX_INTRINSIC, criteria=crit)
    joint = cv2.stereoCalibrate(obj, ci, pi, Kc.copy(), Dc.copy(), Kp.copy(), Dp.copy(), size,
                                flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3, criteria=crit)
    rms_j, Kc2, Dc2, Kp2, Dp2, R, T = joint[:7]

    def params(K, D):
        d = np.ravel(D)
        return dict(zip(NAMES, [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d[:5]]))

    def stds(sd):
        s = np.ravel(sd)
        return dict(zip(NAMES, [s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8]]))

    out = {"decode_and_homographies_s": t_dec, "single_rms_px": {"camera": rc, "projector": rp},
           "stereo_rms_fixed_intrinsics_px": fixed[0], "stereo_rms_joint_px": rms_j,
           "camera": params(Kc2, Dc2), "projector": params(Kp2, Dp2),
           "camera_single": params(Kc, Dc), "projector_single": params(Kp, Dp),
           "camera_single_std": stds(sdc), "projector_single_std": stds(sdp),
           "R": R.tolist(), "T": np.ravel(T).tolist(), "rvec": np.ravel(cv2.Rodrigues(R)[0]).tolist(),
           "peak_rss_mb": peak_rss_mb()}
    print(f"opencv-contrib: stereo rms {fixed[0]:.4f} px (intrinsics fixed), {rms_j:.4f} px joint; "
          f"decode + homographies {t_dec:.1f} s; peak RSS {out['peak_rss_mb']:.0f} MB")
    if a.sightline:
        s = json.loads(Path(a.sightline).read_text())
        devs = {d["name"]: d for d in s["devices"]}
        out["sightline_rms_px"] = s["rms_px"]
        print(f"sightline: rms {s['rms_px']:.4f} px")
        print(f"{'':10s} {'sightline':>12s} {'±std':>9s} {'opencv':>12s} {'±std(1dev)':>10s} {'Δ/σ_sl':>7s} {'Δ/σ_both':>8s}")
        cmp_ = {}
        for dev in ("camera", "projector"):
            d = devs[dev]
            for k in NAMES:
                if k not in d["parameters"]:
                    continue
                v, sd = float(d["parameters"][k]), d["std"].get(k)
                o, so = out[dev][k], out[dev + "_single_std"][k]
                if not sd:
                    print(f"{dev[:4]} {k:5s} {v:12.4f} {'fixed':>9s} {o:12.4f}")
                    continue
                z1 = (o - v) / sd
                z2 = (o - v) / np.hypot(sd, so)
                cmp_[f"{dev}.{k}"] = {"sightline": v, "std": sd, "opencv": o, "opencv_std": so, "z": z1, "z_both": z2}
                print(f"{dev[:4]} {k:5s} {v:12.4f} {sd:9.4f} {o:12.4f} {so:10.4f} {z1:7.2f} {z2:8.2f}")
        pose = next(p for p in s["poses"] if p["name"] == "projector")
        print(f"pose t sightline {np.round(pose['t'], 2).tolist()} ± {np.round(pose['std'][3:], 2).tolist()}, "
              f"opencv {np.round(np.ravel(T), 2).tolist()}")
        out["comparison"] = cmp_
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
