"""Benchmark and study of camera–projector calibration on ../shared/data/procam-graycode (issue 18).

Prints: per pose decode time and fractions, the whole calibration's time, the joint result (both
devices' intrinsics with std, the pose), the rms with the intrinsics of the joint solve held fixed
(poses only), unweighted vs weighted, and the profile of the joint rms against a projector focal
length held fixed (fx and fy scaled together). Run from the repository root:

    PYTHONPATH=src python benchmarks/bench_procam.py [--profile]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _peak import peak_rss_mb  # noqa: E402 (benchmarks/_peak.py, beside this script)
from sightline.calibrate.procam import calibrate_procam, procam_observations  # noqa: E402
from sightline.detect.graycode import decode_capture  # noqa: E402
from sightline.targets import Checkerboard  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "procam-graycode"
PROJECTOR = (1024, 768)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--profile", action="store_true", help="also the rms-vs-projector-fx profile")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    t_all = time.perf_counter()
    caps, dec = [], []
    for i in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        m = decode_capture(Path(a.data) / f"capture_{i}", "opencv-graycode", PROJECTOR)
        dec.append({"pose": f"capture_{i}", "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                    "counts": m.counts()})
        caps.append((f"capture_{i}", m))
    target = Checkerboard(9, 7, 75.0)
    t0 = time.perf_counter()
    obs = procam_observations(caps, target, PROJECTOR, camera_sigma=0.0)
    res = calibrate_procam(caps, target, PROJECTOR, observations=obs)
    t_cal = time.perf_counter() - t0
    t_total = time.perf_counter() - t_all
    s = res.stereo
    out = {"decode": dec, "calibrate_s": t_cal, "total_s": t_total, "result": res.to_dict()}
    print(f"decode per pose: wall {np.mean([d['wall_s'] for d in dec]):.3f} s, cpu {np.mean([d['cpu_s'] for d in dec]):.3f} s")
    for p in res.observations.poses:
        print(f"  {p.name}: board decoded {p.board_decoded_fraction:.3f}, corners {p.n_projector}/{p.n_corners}, "
              f"projector corner std median {p.median_std_px:.3f} px, homography fit rms {p.fit_rms_px:.3f} px")
    out["peak_rss_mb"] = peak_rss_mb()
    print(f"corners + calibration {t_cal:.2f} s; whole {t_total:.2f} s; peak RSS {out['peak_rss_mb']:.0f} MB")
    print(f"joint rms {res.rms:.4f} px (camera {s.devices[0].rms:.4f}, projector {s.devices[1].rms:.4f}); "
          f"sigma {s.sigma:.3f}; camera corner std {res.camera_sigma_px:.3f} px")
    for d in s.devices:
        print("  " + d.name + ": " + ", ".join(f"{k} {d.model.get(k):.5g} ± {d.std[k]:.2g}" for k in d.model.param_names
                                               if k not in d.fixed))
    p = s.poses[1]
    print(f"  projector_from_camera t {np.round(p.pose.t, 2)} ± {np.round(p.std[3:], 2)}, rvec {np.round(p.pose.rvec, 5)}"
          f" ± {np.round(p.std[:3], 5)}")
    # the intrinsics held at the joint solution: rms with the poses alone
    fixed = calibrate_procam(caps, target, PROJECTOR, observations=obs,
                             intrinsics=(s.devices[0].model, s.devices[1].model), weighted=False)
    unw = calibrate_procam(caps, target, PROJECTOR, observations=obs, weighted=False)
    out["rms_intrinsics_fixed_unweighted"] = fixed.rms
    out["unweighted"] = unw.to_dict()
    print(f"rms with the joint intrinsics fixed (poses only, unweighted) {fixed.rms:.4f} px; joint unweighted "
          f"{unw.rms:.4f} px, projector fx {unw.stereo.devices[1].model.get('fx'):.1f}")
    if a.profile:
        proj = s.devices[1].model
        prof = []
        for f in (1600, 1700, 1800, 1850, 1890, 1950, 2000, 2200, 2600, 3000, 3500, 3950):
            k = f / proj.get("fx")
            start = proj.replace(fx=proj.get("fx") * k, fy=proj.get("fy") * k)
            r = calibrate_procam(caps, target, PROJECTOR, observations=obs, initial=(None, start),
                                 projector_fix=("k3", "fx", "fy"))
            prof.append({"fx": f, "rms_px": r.rms, "projector_rms_px": r.stereo.devices[1].rms,
                         "cy": r.stereo.devices[1].model.get("cy"), "k1": r.stereo.devices[1].model.get("k1")})
            print(f"  projector fx held at {f:5.0f}: joint rms {r.rms:.4f} px (projector {r.stereo.devices[1].rms:.4f}), "
                  f"cy {prof[-1]['cy']:.1f}")
        out["profile"] = prof
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
