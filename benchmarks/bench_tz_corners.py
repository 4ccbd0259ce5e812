"""Corner accuracy on renders: the paper's 5×5 filter + 24×4 fit vs our X-junction fit vs cv2.cornerSubPix.

The paper's camera (strong radial distortion), a 10×7 board of 30 mm squares at 290 mm, three poses
(pan 0, pan 15°, board tilted 0.5 rad), supersample 4, noise 1 gray level, blur σ swept. Bias = norm
of the mean error vector, RMS = sqrt(mean |error|²), px, against the exact projected corners.

    python benchmarks/bench_tz_corners.py [--json OUT]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from sightline.detect.corners_tz import detect_chessboard_tz
from sightline.synth import true_pixels
from sightline.synth.stage_rig import StageRig, board_facing_camera
from sightline.targets import Checkerboard

from _peak import peak_rss_mb  # noqa: E402 (benchmarks/_peak.py, beside this script)

BLURS = (0.5, 1.0, 1.5, 2.0, 3.0)
METHODS = ("tz", "sightline", "opencv")


def run(seed: int = 0) -> dict:
    tg = Checkerboard(10, 7, 30.0)
    rig = StageRig(seed=seed)
    poses = [(board_facing_camera(tg, 290.0), 0.0), (board_facing_camera(tg, 290.0), np.radians(15)),
             (board_facing_camera(tg, 330.0, tilt=(0.5, 0, 0)), 0.0)]
    out = {}
    for blur in BLURS:
        errs = {m: [] for m in METHODS}
        for board, ang in poses:
            img = rig.render_board(tg, board, angle=ang, blur=blur)
            ids, px = true_pixels(rig.camera, rig.board_pose(board, ang), tg)
            truth = dict(zip(ids, px))
            for m in METHODS:
                try:
                    i, p, _ = detect_chessboard_tz(img, tg, refine=m)
                except Exception:
                    continue
                errs[m].append(p - np.array([truth[j] for j in i]))
        out[f"{blur:g}"] = {}
        for m in METHODS:
            if not errs[m]:
                out[f"{blur:g}"][m] = None
                continue
            e = np.concatenate(errs[m])
            out[f"{blur:g}"][m] = {"n": int(len(e)), "bias_px": float(np.linalg.norm(e.mean(0))),
                                   "rms_px": float(np.sqrt((e ** 2).sum(1).mean())),
                                   "max_px": float(np.linalg.norm(e, axis=1).max())}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    res = run(a.seed)
    print("| blur σ (px) | " + " | ".join(f"{m} bias / RMS (px)" for m in METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for b, row in res.items():
        cells = [("—" if row[m] is None else f"{row[m]['bias_px']:.3f} / {row[m]['rms_px']:.3f}") for m in METHODS]
        print(f"| {b} | " + " | ".join(cells) + " |")
    print(f"\npeak RSS of this run: {peak_rss_mb():.0f} MB")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
