"""calibrate-procam against truth on the simulated camera + projector unit (sightline.synth.procam), issue 18.

Per seed: the unit's six poses rendered and decoded, ``calibrate_procam`` as on real data, then the
z-score (error / reported std) of every free intrinsic of both devices and of the projector's pose
(8 + 8 + 6 per seed). The corner-level check of the std the solve is weighted by: per projector
corner its error against the true projection / its std (z), the correlation of neighbouring corners'
errors (along a board row and a column), and the correlation between a corner's camera error and
its projector error (the projector point is the local homography at the *detected* camera corner).
Peak memory: each seed's row gives this process's peak resident size over that seed (render, decode,
calibrate; the peak reset before each seed), the summary the whole run's (``peak_rss_mb``).

    PYTHONPATH=src python benchmarks/bench_procam_sim.py [N_SEEDS] [--correlated] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peak import peak_rss_mb, reset_peak  # noqa: E402 (benchmarks/_peak.py, beside this script)
from sightline.calibrate.procam import calibrate_procam
from sightline.detect.graycode import decode_graycode
from sightline.synth.procam import ProcamUnit, simulate_procam


def z_scores(res, unit: ProcamUnit):
    """Errors / std of every free intrinsic of both devices and of the projector's pose."""
    z = []
    for d, truth in zip(res.stereo.devices, (unit.camera, unit.projector)):
        z += [(d.model.get(k) - truth.get(k)) / d.std[k] for k in truth.param_names if d.std[k] > 0]
    p = res.stereo.poses[1]
    return np.array(z + list((p.pose.vector - unit.projector_from_camera.vector) / p.std))


def corner_errors(res, truth, unit: ProcamUnit):
    """Per pose: camera and projector corner errors (n, 2), projector std (n,), and the board grid indices."""
    out = []
    cols = unit.board.cols
    cv = {v.name: v for v in res.observations.camera.views}
    pv = {v.name: v for v in res.observations.projector.views}
    for t in truth:
        c, p = cv[t.name], pv[t.name]
        ec = dict(zip(c.ids.tolist(), c.pixels - t.camera_corners[c.ids]))
        ep = p.pixels - t.projector_corners[p.ids]
        sp = np.asarray(res.observations.projector_std[t.name], float)
        out.append((p.ids, np.array([ec[i] for i in p.ids.tolist()]), ep, sp, cols))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("n", nargs="?", type=int, default=10)
    ap.add_argument("--json", default=None)
    ap.add_argument("--correlated", action="store_true", help="the joint 4x4 corner covariance (calibrate_procam)")
    ap.add_argument("--supersample", type=int, default=None, help="render sub-samples per pixel and axis (default: simulate_procam's, 8)")
    a = ap.parse_args(argv)
    unit = ProcamUnit()
    rows, zs, zc, pairs_r, pairs_c, cp = [], [], [], [], [], []
    run_peak = peak_rss_mb()
    for s in range(a.n):
        run_peak = max(run_peak, peak_rss_mb())
        reset_peak()
        caps, truth = simulate_procam(unit, seed=s, **({} if a.supersample is None else {"supersample": a.supersample}))
        dec = [(n, decode_graycode(f, unit.projector_size, source=n)) for n, f in caps]
        res = calibrate_procam(dec, unit.board, unit.projector_size, correlated=a.correlated)
        z = z_scores(res, unit)
        zs.append(z)
        for ids, ec, ep, sp, cols in corner_errors(res, truth, unit):
            zc.append(ep / sp[:, None])
            e = dict(zip(ids.tolist(), ep))
            for i in ids.tolist():
                if i + 1 in e and (i + 1) % cols:
                    pairs_r.append((e[i], e[i + 1]))
                if i + cols in e:
                    pairs_c.append((e[i], e[i + cols]))
            cp.append(np.c_[ec, ep])
        rows.append({"seed": s, "rms_px": res.rms, "sigma": res.stereo.sigma, "camera_sigma_px": res.camera_sigma_px,
                     "max_abs_z": float(np.abs(z).max()), "peak_rss_mb": round(peak_rss_mb(), 1)})
        print(rows[-1], flush=True)
    z = np.concatenate(zs)
    zc = np.concatenate(zc)
    corr = lambda pairs, k: float(np.corrcoef(np.array([p[0][k] for p in pairs]), np.array([p[1][k] for p in pairs]))[0, 1])
    cpa = np.concatenate(cp)
    summary = {"n_z": int(z.size), "z_std": float(z.std()), "z_rms": float(np.sqrt(np.mean(z**2))), "within_3": float(np.mean(np.abs(z) <= 3)),
               "max_abs_z": float(np.abs(z).max()), "n_outside_3": int(np.sum(np.abs(z) > 3)),
               "corner_z_std_xy": zc.std(0).tolist(), "corner_z_within_3": float(np.mean(np.abs(zc) <= 3)),
               "neighbour_corr_row_xy": [corr(pairs_r, 0), corr(pairs_r, 1)],
               "neighbour_corr_col_xy": [corr(pairs_c, 0), corr(pairs_c, 1)],
               "camera_vs_projector_error_corr_xy": [float(np.corrcoef(cpa[:, 0], cpa[:, 2])[0, 1]),
                                                     float(np.corrcoef(cpa[:, 1], cpa[:, 3])[0, 1])],
               "camera_corner_error_rms_px": float(np.sqrt(np.mean(cpa[:, :2] ** 2))),
               "projector_corner_error_rms_px": float(np.sqrt(np.mean(cpa[:, 2:] ** 2))),
               "peak_rss_mb": round(max(run_peak, peak_rss_mb()), 1)}
    print(json.dumps(summary, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps({"seeds": rows, "summary": summary, "z": z.tolist()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
