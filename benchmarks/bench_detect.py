"""Chessboard corner benchmark: speed and accuracy of sightline's detector against OpenCV.

(a) Time per 640×480 image of ``sightline.detect.detect_chessboard`` (default: classic finder +
    our X-junction fit) against ``cv2.findChessboardCornersSB`` + ``cv2.cornerSubPix`` (11×11,
    EPS+COUNT 30/0.001) on the same rendered images; medians over images and repeats.
(b) Corner error against the exact truth over a blur × noise grid, for

    * ``sightline``   — our fit (``refine="sightline"``),
    * ``cSP 11``      — ``cv2.cornerSubPix`` 11×11 from the same start (``refine="opencv"``),
    * ``cSP 15``      — ``cv2.cornerSubPix`` 15×15 (half 7, our largest window),
    * ``SB``          — ``findChessboardCornersSB``'s own sub-pixel output,
    * ``SB+cSP 11``   — the reference pipeline timed in (a).

    bias = norm of the mean error vector (px), RMS = sqrt(mean |error|²) (px), over every
    corner of every view in the cell.

Images come from :mod:`sightline.synth` (the default demo camera: 640×480 ``opencv5`` with
barrel distortion, 9×6 board, random poses, supersample 8, gray 0.1–0.9 of 255): one noise-free
render per (view, blur), then per noise level Gaussian noise, clipping and 8-bit rounding (the
same photometry as ``render_target`` does).

Run ``python benchmarks/bench_detect.py [--quick] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from sightline.detect import detect_chessboard, order_grid
from sightline.detect.subpixel import refine_opencv
from sightline.errors import TargetNotFoundError
from sightline.synth import default_camera, default_target, random_views, render_target, true_pixels
from sightline.targets import Checkerboard

from _common import time_per_image  # noqa: E402 (benchmarks/_common.py, beside this script)
from _peak import peak_rss_mb  # noqa: E402 (benchmarks/_peak.py, beside this script)

REAL_DEFAULT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"

BLURS = (0.0, 0.5, 1.0, 1.5, 2.0)
NOISES = (0.0, 0.5, 1.0, 2.0, 4.0)
METHODS = ("sightline", "cSP 11", "cSP 15", "SB", "SB+cSP 11")


def _sb(gray, target):
    """findChessboardCornersSB (default flags) → corners in target id order, or None."""
    ok, c = cv2.findChessboardCornersSB(gray, (target.cols, target.rows))
    if not ok:
        return None
    return order_grid(c.reshape(-1, 2).astype(float), target.cols, target.rows, gray.astype(float))


def _reference_pipeline(gray, target):
    """The timed reference: findChessboardCornersSB + cornerSubPix 11×11."""
    ok, c = cv2.findChessboardCornersSB(gray, (target.cols, target.rows))
    if ok:
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
        c = cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), crit)
    return ok, c


def render_grid(n_views: int, seed: int, supersample: int):
    """Noise-free float renders: {blur: [(image, truth ids, truth pixels)]} over n_views poses."""
    cam, target = default_camera(), default_target()
    poses = random_views(cam, target, n_views, seed)
    out = {}
    for b in BLURS:
        out[b] = []
        for pose in poses:
            img = render_target(cam, pose, target, supersample=supersample, blur=b, noise=0.0,
                                dtype=np.float64)
            ids, px = true_pixels(cam, pose, target)
            out[b].append((img, ids, px))
    return target, out


def _noisy(img, noise, rng):
    noisy = img + rng.normal(0.0, noise, img.shape) if noise > 0 else img
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def accuracy(target, renders, seed: int):
    """Per (blur, noise): {method: (bias, rms, n corners, n failed views)}."""
    rng = np.random.default_rng(seed)
    table = {}
    for b in BLURS:
        for s in NOISES:
            errs = {m: [] for m in METHODS}
            fails = {m: 0 for m in METHODS}
            for img, ids, px in renders[b]:
                g = _noisy(img, s, rng)
                truth = dict(zip(ids.tolist(), px))
                try:
                    ours = detect_chessboard(g, target)
                    start = detect_chessboard(g, target, refine="none")
                except TargetNotFoundError:
                    for m in ("sightline", "cSP 11", "cSP 15"):
                        fails[m] += 1
                else:
                    errs["sightline"].append(ours.pixels - np.array([truth[i] for i in ours.ids]))
                    tp = np.array([truth[i] for i in start.ids])
                    errs["cSP 11"].append(refine_opencv(g, start.pixels, half=5) - tp)
                    errs["cSP 15"].append(refine_opencv(g, start.pixels, half=7) - tp)
                sb = _sb(g, target)
                if sb is None:
                    fails["SB"] += 1
                    fails["SB+cSP 11"] += 1
                else:
                    tp = np.array([truth[i] for i in range(len(sb))])
                    errs["SB"].append(sb - tp)
                    errs["SB+cSP 11"].append(refine_opencv(g, sb, half=5) - tp)
            cell = {}
            for m in METHODS:
                if errs[m]:
                    e = np.concatenate(errs[m])
                    cell[m] = {"bias": float(np.linalg.norm(e.mean(axis=0))),
                               "rms": float(np.sqrt(np.mean(np.sum(e * e, axis=1)))),
                               "n_corners": int(len(e)), "failed_views": fails[m]}
                else:
                    cell[m] = {"bias": None, "rms": None, "n_corners": 0, "failed_views": fails[m]}
            table[(b, s)] = cell
    return table


def _ours(target):
    def run(g):
        try:
            detect_chessboard(g, target)
            return True
        except TargetNotFoundError:
            return False
    return run


def timing(target, renders, repeats: int, seed: int):
    """Median seconds per image of ours and of the reference, over every grid image × repeats.

    Each method is timed after an untimed call of its own (``_common.time_per_image``).
    """
    rng = np.random.default_rng(seed + 1)
    images = [_noisy(img, s, rng) for b in BLURS for img, _, _ in renders[b] for s in NOISES]
    times = time_per_image(images, {"ours": _ours(target), "reference": lambda g: _reference_pipeline(g, target)},
                           repeats)
    t_ours, t_ref = times["ours"]["wall"].ravel(), times["reference"]["wall"].ravel()
    return {"n_images": len(images), "repeats": repeats, "ours_median_s": float(np.median(t_ours)),
            "reference_median_s": float(np.median(t_ref)), "ratio_of_medians": float(np.median(t_ours) / np.median(t_ref)),
            "median_of_ratios": float(np.median(t_ours / t_ref))}


def timing_real(directory: Path, target, repeats: int):
    """As :func:`timing`, on real images (``*.jpg``/``*.png`` in ``directory``); None if there are none."""
    files = sorted(directory.glob("*.jpg")) + sorted(directory.glob("*.png"))
    images = [g for g in (cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files) if g is not None]
    if not images:
        return None
    found = sum(_ours(target)(g) for g in images)
    times = time_per_image(images, {"ours": _ours(target), "reference": lambda g: _reference_pipeline(g, target)},
                           repeats)
    t_ours, t_ref = times["ours"]["wall"].ravel(), times["reference"]["wall"].ravel()
    return {"directory": str(directory), "n_images": len(images), "found": int(found),
            "ours_median_s": float(np.median(t_ours)), "reference_median_s": float(np.median(t_ref)),
            "ratio_of_medians": float(np.median(t_ours) / np.median(t_ref))}


def _fmt(x, digits=4):
    return "—" if x is None else f"{x:.{digits}f}"


def markdown(table, times, args, real=None) -> str:
    lines = [f"Chessboard corners: {args.views} views × {len(BLURS)} blurs × {len(NOISES)} noise levels, "
             f"supersample {args.supersample}, seed {args.seed}; OpenCV {cv2.__version__}, numpy {np.__version__}, "
             f"{platform.processor() or platform.machine()}, cv2 threads {cv2.getNumThreads()}.", ""]
    lines += ["**Time per 640×480 image** (median over images × repeats): "
              f"sightline {1e3 * times['ours_median_s']:.1f} ms, "
              f"findChessboardCornersSB + cornerSubPix {1e3 * times['reference_median_s']:.1f} ms, "
              f"ratio {times['ratio_of_medians']:.2f} (median of per-image ratios {times['median_of_ratios']:.2f}).", ""]
    if real:
        lines += [f"On the {real['n_images']} real 640×480 images in `{Path(real['directory']).name}` "
                  f"(board found in {real['found']}): sightline {1e3 * real['ours_median_s']:.1f} ms, "
                  f"reference {1e3 * real['reference_median_s']:.1f} ms, ratio {real['ratio_of_medians']:.2f}.", ""]
    for metric, title in (("rms", "RMS error (px)"), ("bias", "Bias: norm of the mean error vector (px)")):
        lines += [f"**{title}**", ""]
        lines.append("| blur σ (px) | noise σ (gray) | " + " | ".join(METHODS) + " |")
        lines.append("|---:|---:|" + "---:|" * len(METHODS))
        for (b, s), cell in table.items():
            vals = []
            for m in METHODS:
                v = _fmt(cell[m][metric])
                if cell[m]["failed_views"]:
                    v += f" ({cell[m]['failed_views']} failed)"
                vals.append(v)
            lines.append(f"| {b:g} | {s:g} | " + " | ".join(vals) + " |")
        lines.append("")
    wins = sum(1 for cell in table.values()
               if all(cell["sightline"][k] is not None and cell["cSP 11"][k] is not None
                      and cell["sightline"][k] < cell["cSP 11"][k] for k in ("rms", "bias")))
    lines.append(f"sightline beats cornerSubPix 11×11 in both bias and RMS in {wins} of {len(table)} cells.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 views, 1 timing repeat (about a minute)")
    ap.add_argument("--views", type=int, default=None, help="views per cell (default 6, quick 2)")
    ap.add_argument("--repeats", type=int, default=None, help="timing repeats (default 3, quick 1)")
    ap.add_argument("--supersample", type=int, default=8,
                    help="renderer sub-samples per pixel and axis (4 leaves ~0.02 px of rendering error)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    ap.add_argument("--real", metavar="DIR", default=str(REAL_DEFAULT) if REAL_DEFAULT.is_dir() else None,
                    help="also time on the real 9x6 board images in DIR (default: the shared OpenCV stereo set)")
    args = ap.parse_args(argv)
    args.views = args.views or (2 if args.quick else 6)
    args.repeats = args.repeats or (1 if args.quick else 3)

    t0 = time.perf_counter()
    target, renders = render_grid(args.views, args.seed, args.supersample)
    print(f"rendered {args.views * len(BLURS)} images in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    table = accuracy(target, renders, args.seed)
    times = timing(target, renders, args.repeats, args.seed)
    real = timing_real(Path(args.real), Checkerboard(9, 6, 30.0), args.repeats) if args.real else None
    print(markdown(table, times, args, real))
    print(f"\npeak RSS of this run (rendering included): {peak_rss_mb():.0f} MB")
    if args.json:
        data = {"settings": {"views": args.views, "repeats": args.repeats, "supersample": args.supersample,
                             "seed": args.seed, "blurs": BLURS, "noises": NOISES, "opencv": cv2.__version__},
                "timing": times, "timing_real": real,
                "accuracy": [{"blur": b, "noise": s, **{m: cell[m] for m in METHODS}} for (b, s), cell in table.items()]}
        with open(args.json, "w") as f:
            json.dump(data, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
