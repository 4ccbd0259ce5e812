"""Real-image detection benchmark (docs/benchmarks.md, "Real images"): the shared real sets.

Sets: the OpenCV / Bouguet stereo images (left and right, 9×6 inner corners, 30 mm, 640×480
JPEG) and the procam-graycode white-lit views (``capture_*/graycode_40.png``, 9×7, 1280×1024).

(a) Per image: which finder found the board and why the ones before it were rejected.
(b) Window study: calibration (``opencv5``, k3 fixed) from our corners with the default window
    and half-widths 3/5/7/10, and from ``cv2.cornerSubPix`` (half 5, 7) on the same grids;
    the movement of k1, cx, cy across our windows in units of their std, and the distance of
    ours (default) from cornerSubPix (half 7) in std.
(c) Time per image: ``detect_chessboard`` (default) vs ``findChessboardCornersSB`` +
    ``cornerSubPix`` (11×11) on the same images in the same run (medians of 3 repeats).
(e) Line-spread functions of the real edges facing the image centre, per radius (:func:`lsf_study`).
(d) Coma renders (``render_target(coma=0.6)``, the magnitude that reproduces (b)'s left-set
    difference): mean radial error at > 200 px from the centre for our fit (windows 3, 10,
    default) and cornerSubPix.

Run ``python benchmarks/bench_real_detect.py [--json OUT] [--sets left,right,procam]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from sightline.calibrate import calibrate_camera
from sightline.detect import detect_chessboard
from sightline.detect.chessboard import _edge_directions
from sightline.detect.subpixel import refine_opencv, refine_saddle
from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.synth import random_views, render_target, true_pixels
from sightline.targets import Checkerboard

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SETS = {
    "left": (lambda: sorted((DATA / "opencv-stereo-chessboard").glob("left*.jpg")), Checkerboard(9, 6, 30.0)),
    "right": (lambda: sorted((DATA / "opencv-stereo-chessboard").glob("right*.jpg")), Checkerboard(9, 6, 30.0)),
    "procam": (lambda: sorted((DATA / "procam-graycode").glob("capture_*/graycode_40.png")), Checkerboard(9, 7, 75.0)),
}
KEYS = ("fx", "cx", "cy", "k1")


def _calibrate(views, target, size):
    cal = calibrate_camera(Observations(target, size, tuple(views)), "opencv5", fix=("k3",))
    return {k: (float(cal.model.get(k)), float(cal.std[k])) for k in KEYS} | {"rms": float(cal.rms)}


def study_set(name: str) -> dict:
    files_fn, target = SETS[name]
    files = files_fn()
    imgs = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in files]
    labels = [p.parent.name + "/" + p.name if name == "procam" else p.name for p in files]
    size = imgs[0].shape[::-1]
    per_image, grids = [], []
    for g, lab in zip(imgs, labels):
        d = detect_chessboard(g, target)
        per_image.append({"image": lab, "finder": d.finder, "corners": len(d),
                          "rejected": [f"{f}: {r}" for f, r in d.finder_rejections]})
        grids.append(detect_chessboard(g, target, refine="none").pixels)
    table = {}
    for label, refine, window in [("sightline default", "sightline", None)] + \
            [(f"sightline w{w}", "sightline", w) for w in (3, 5, 7, 10)] + \
            [(f"cornerSubPix w{w}", "opencv", w) for w in (5, 7)]:
        views = [detect_chessboard(g, target, refine, window=window).to_view(lab) for g, lab in zip(imgs, labels)]
        table[label] = _calibrate(views, target, size)
    views = [View(lab, np.arange(target.n_features), px) for lab, px in zip(labels, grids)]
    table["finder positions"] = _calibrate(views, target, size)
    ours = [table[f"sightline w{w}"] for w in (3, 5, 7, 10)]
    move = {k: (max(o[k][0] for o in ours) - min(o[k][0] for o in ours)) / table["sightline default"][k][1]
            for k in KEYS}
    vs_cv = {k: abs(table["sightline default"][k][0] - table["cornerSubPix w7"][k][0])
             / table["sightline default"][k][1] for k in KEYS}
    # timing, same images, same run
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
    t_ours, t_ref = [], []
    for g in imgs:
        a, b = [], []
        for _ in range(3):
            t0 = time.perf_counter()
            detect_chessboard(g, target)
            a.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ok, c = cv2.findChessboardCornersSB(g, (target.cols, target.rows))
            if ok:
                cv2.cornerSubPix(g, c, (5, 5), (-1, -1), crit)
            b.append(time.perf_counter() - t0)
        t_ours.append(min(a))
        t_ref.append(min(b))
    timing = {"sightline_ms": 1e3 * float(np.median(t_ours)), "sb_cornersubpix_ms": 1e3 * float(np.median(t_ref))}
    timing["ratio"] = timing["sightline_ms"] / timing["sb_cornersubpix_ms"]
    return {"images": per_image, "calibration": table, "window_move_sigma": move, "vs_cornersubpix_sigma": vs_cv,
            "timing": timing}


def lsf_study(name: str = "left") -> list[dict]:
    """Line-spread function of the real edges whose normal is within 37° of the radial direction.

    For every corner (our fit), each edge is sampled across (±6 px, 0.25 px steps, bilinear)
    at 4 … 0.45 × spacing px along it on both sides of the corner, differentiated, oriented so
    that + points away from the image centre and averaged per edge; reported per radius bin:
    the mean LSF centroid offset from our edge, its width (std) and skewness (+ = tail outwards).
    """
    files_fn, target = SETS[name]
    u = np.arange(-6, 6.01, 0.25)
    rows = []
    for p in files_fn():
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).astype(np.float32)
        h, w = g.shape
        centre = np.array([(w - 1) / 2, (h - 1) / 2])
        grid = detect_chessboard(g.astype(np.uint8), target, refine="none").pixels
        du, dv = _edge_directions(grid.reshape(target.rows, target.cols, 2))
        spacing = float(np.median(np.linalg.norm(np.diff(grid.reshape(target.rows, target.cols, 2), axis=1), axis=-1)))
        fit, ok, info = refine_saddle(g, grid, du, dv, half=7)
        for k in np.flatnonzero(ok):
            rv = fit[k] - centre
            rad = float(np.linalg.norm(rv))
            ur = rv / max(rad, 1e-9)
            for phi in info["params"][k, 2:4]:
                n = np.array([np.cos(phi), np.sin(phi)])
                if abs(n @ ur) < 0.8:
                    continue
                n = n if n @ ur > 0 else -n
                t = np.array([-n[1], n[0]])
                prof = []
                for v in np.r_[-np.arange(4, 0.45 * spacing, 1.0), np.arange(4, 0.45 * spacing, 1.0)]:
                    pts = fit[k] + v * t + u[:, None] * n
                    val = cv2.remap(g, pts[:, 0].astype(np.float32)[None], pts[:, 1].astype(np.float32)[None],
                                    cv2.INTER_LINEAR)[0]
                    prof.append(np.gradient(val * np.sign(val[-4:].mean() - val[:4].mean()), u))
                lsf = np.clip(np.mean(prof, axis=0), 0, None)
                m0 = lsf.sum()
                mu = (lsf * u).sum() / m0
                var = (lsf * (u - mu) ** 2).sum() / m0
                rows.append((rad, mu, np.sqrt(var), (lsf * (u - mu) ** 3).sum() / m0 / var ** 1.5))
    a = np.array(rows)
    out = []
    for lo, hi in ((0, 100), (100, 200), (200, 300), (300, 450), (450, 900)):
        m = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if m.sum():
            out.append({"r": [lo, hi], "n": int(m.sum()), "centroid_px": float(a[m, 1].mean()),
                        "width_px": float(a[m, 2].mean()), "skew": float(a[m, 3].mean()),
                        "skew_err": float(a[m, 3].std() / np.sqrt(m.sum()))})
    return out


def coma_study(coma: float = 0.6, n_views: int = 6) -> dict:
    cam = CameraModel.create("opencv5", (640, 480), fx=533.0, fy=533.0, cx=320.0, cy=240.0, k1=-0.29, k2=0.1)
    target = Checkerboard(9, 6, 30.0)
    centre = np.array([319.5, 239.5])
    acc: dict = {}
    for k, pose in enumerate(random_views(cam, target, n_views, seed=5, fill=(0.5, 0.8), margin=10.0)):
        img = render_target(cam, pose, target, supersample=6, blur=0.8, noise=1.0, seed=k, coma=coma)
        ids, px = true_pixels(cam, pose, target)
        grid = detect_chessboard(img, target, refine="none").pixels
        du, dv = _edge_directions(grid.reshape(target.rows, target.cols, 2))
        est = {"fit w3 (no widening)": refine_saddle(img, grid, du, dv, half=3)[0],
               "fit w10": refine_saddle(img, grid, du, dv, half=10)[0],
               "default, window 3": detect_chessboard(img, target, window=3).pixels,
               "default": detect_chessboard(img, target).pixels,
               "default + skew, w7": refine_saddle(img, grid, du, dv, half=7, skew=True)[0],
               "cornerSubPix w7": refine_opencv(img, grid, half=7)}
        u = px - centre
        r = np.linalg.norm(u, axis=1)
        for name, p in est.items():
            e = p - px
            acc.setdefault(name, []).append((np.sum(e * u / r[:, None], axis=1)[r > 200], np.sum(e * e, axis=1)))
    return {name: {"radial_far_px": float(np.mean(np.concatenate([a for a, _ in v]))),
                   "rms_px": float(np.sqrt(np.mean(np.concatenate([b for _, b in v]))))} for name, v in acc.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--sets", default="left,right,procam")
    args = ap.parse_args(argv)
    out = {}
    for name in args.sets.split(","):
        res = study_set(name)
        out[name] = res
        print(f"\n== {name}")
        for im in res["images"]:
            rej = ("; rejected before: " + " | ".join(im["rejected"])) if im["rejected"] else ""
            print(f"  {im['image']}: {im['finder']}, {im['corners']} corners{rej}")
        print("  method               " + "  ".join(f"{k:>17s}" for k in KEYS) + "    rms")
        for label, row in res["calibration"].items():
            print(f"  {label:20s} " + "  ".join(f"{row[k][0]:9.4f}±{row[k][1]:7.4f}" for k in KEYS)
                  + f"  {row['rms']:.3f}")
        print("  movement across windows 3..10 (sigma): "
              + ", ".join(f"{k} {v:.2f}" for k, v in res["window_move_sigma"].items()))
        print("  default vs cornerSubPix w7 (sigma):    "
              + ", ".join(f"{k} {v:.2f}" for k, v in res["vs_cornersubpix_sigma"].items()))
        t = res["timing"]
        print(f"  time/image: sightline {t['sightline_ms']:.1f} ms, SB+cornerSubPix {t['sb_cornersubpix_ms']:.1f} ms, "
              f"ratio {t['ratio']:.2f}")
    for name in ("left", "procam"):
        out[f"lsf_{name}"] = lsf_study(name)
        print(f"\n== line-spread function of radial edges, {name}")
        for b in out[f"lsf_{name}"]:
            print(f"  r {b['r'][0]}-{b['r'][1]} px: n {b['n']}, centroid {b['centroid_px']:+.3f} px, width "
                  f"{b['width_px']:.3f} px, skew {b['skew']:+.3f} ± {b['skew_err']:.3f}")
    print("\n== coma renders (0.6 px at the corner): mean radial error beyond 200 px, rms")
    out["coma"] = coma_study()
    for name, v in out["coma"].items():
        print(f"  {name:22s} {v['radial_far_px']:+.3f} px   rms {v['rms_px']:.3f} px")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
