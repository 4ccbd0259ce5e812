"""One camera + projector scans of ../shared/data/procam-graycode: is the board a plane? (issue 18 item 4)

Calibrates the unit from the five poses (``calibrate_procam``, as ``sightline calibrate-procam``),
then scans every pose with the camera and the calibrated projector (``procam_cloud``, as
``sightline scan PROCAM.json CAPTURE --min-cameras 1``) in both modes — two rays (decoded column and
row: the projector pixel's ray) and the column surface (columns only) — and, over the points whose
camera pixel lies inside the board's inner-corner outline, prints the least-squares plane's rms, the
rms after dropping points beyond 5 × the robust σ (MAD), and the mean / rms distance to the board
plane of the calibration's own board pose. Units: the board's (75 per square, as the authors passed).
Peak memory: per pose the peak resident size of this process while it scans that pose (both modes;
the peak reset before each pose), and the whole run's peak at the end.

    PYTHONPATH=src python benchmarks/bench_procam_scan.py [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peak import peak_rss_mb, reset_peak  # noqa: E402 (benchmarks/_peak.py, beside this script)
from sightline.calibrate.procam import _board_region, calibrate_procam
from sightline.detect.graycode import decode_capture
from sightline.geometry import Pose
from sightline.measure.triangulate import fit_plane, procam_cloud
from sightline.models import PosedCamera
from sightline.targets import Checkerboard

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "procam-graycode"
PROJECTOR = (1024, 768)


def plane_stats(points, board_pose: Pose):
    """Plane-fit figures of a board's scan points (see the module docstring)."""
    nrm, off, dist, rms = fit_plane(points)
    mad = 1.4826 * np.median(np.abs(dist - np.median(dist)))
    inl = np.abs(dist) <= 5 * mad
    _, _, _, rms_in = fit_plane(points[inl])
    n_b = board_pose.R[:, 2]
    d_b = (points - board_pose.t) @ n_b
    return {"n": int(len(points)), "plane_rms": rms, "robust_sigma": float(mad), "inliers": float(inl.mean()),
            "plane_rms_inliers": rms_in, "to_board_mean": float(d_b.mean()), "to_board_rms": float(np.sqrt(np.mean(d_b ** 2))),
            "angle_to_board_deg": float(np.degrees(np.arccos(min(1.0, abs(nrm @ n_b)))))}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    caps = [(f"capture_{i}", decode_capture(Path(a.data) / f"capture_{i}", "opencv-graycode", PROJECTOR))
            for i in range(5)]
    res = calibrate_procam(caps, Checkerboard(9, 7, 75.0), PROJECTOR)
    st = res.stereo
    cam_dev, proj_dev = st.devices
    cam = PosedCamera(cam_dev.model, Pose.identity(), "camera")
    proj = PosedCamera(proj_dev.model, st.poses[1].pose, "projector")
    views = {v.name: v for v in res.observations.camera.views}
    out = []
    run_peak = peak_rss_mb()
    for (name, maps), bp in zip(caps, st.board_poses):
        run_peak = max(run_peak, peak_rss_mb())
        reset_peak()
        region = _board_region(maps.column.shape, views[name].pixels)
        row = {"pose": name}
        for mode, rows in (("two_ray", maps.row), ("columns", None)):
            cloud, corr = procam_cloud((maps.column, rows), cam, proj)
            px = np.rint(corr.pixels[:, 0]).astype(int)
            inside = region[px[:, 1].clip(0, region.shape[0] - 1), px[:, 0].clip(0, region.shape[1] - 1)]
            row[mode] = plane_stats(cloud.points[inside], bp)
            if mode == "two_ray":
                row[mode]["mean_residual"] = float(cloud.residual[inside].mean())
        row["peak_rss_mb"] = peak_rss_mb()
        out.append(row)
        print(f"{name}: two-ray {row['two_ray']['n']} pts plane rms {row['two_ray']['plane_rms']:.4f} "
              f"(inliers {100 * row['two_ray']['inliers']:.1f} %: {row['two_ray']['plane_rms_inliers']:.4f}), "
              f"to board {row['two_ray']['to_board_mean']:+.4f}; columns {row['columns']['n']} pts plane rms "
              f"{row['columns']['plane_rms']:.4f} (inliers {row['columns']['plane_rms_inliers']:.4f}), "
              f"to board {row['columns']['to_board_mean']:+.4f}, tilt {row['columns']['angle_to_board_deg']:.3f}°; peak RSS {row['peak_rss_mb']:.0f} MB")
    run_peak = max(run_peak, peak_rss_mb())
    print(f"peak RSS of this run: {run_peak:.0f} MB")
    if a.json:
        Path(a.json).write_text(json.dumps({"poses": out, "rms_px": res.rms, "peak_rss_mb": run_peak}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
