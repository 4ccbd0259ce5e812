"""Parameter error vs the reported uncertainty and the Cramér–Rao bound, over seeded calibrations.

A fixed true camera (opencv5 640 × 480, k3 = 0 and held fixed, skew 0 fixed) sees a 9 × 6
checkerboard (30 mm) in ``--views`` random well-spread poses (new poses every trial; see
``_common.py``), with i.i.d. Gaussian noise ``--sigma`` px on every observed corner coordinate.
Each trial calibrates with ``calibrate_camera(obs, "opencv5", fix=("k3",))`` and records

* ``err = estimate − truth`` and the reported std (``σ̂ √diag (JᵀJ)⁻¹`` at the estimate, σ̂ from the
  residuals);
* the true CRB of that trial: ``σ² (JᵀJ)⁻¹`` with the TRUE σ and J at the TRUE parameters and
  poses (intrinsics and all poses free, as in the calibration), from a dense Jacobian built with
  ``CameraModel.project`` — independent of the engine's Schur-complement covariance.

Per parameter it reports the RMS error, the mean reported std, their ratio (≈ 1 if the reported
std is honest), the RMS of ``z = err/std`` (≈ 1), the RMS CRB std and RMS error / CRB (≈ 1 for an
efficient, unbiased estimator), and the bias (mean error in units of its standard error). With
N trials a ratio of RMS values has a sampling uncertainty of about ``1/√(2N)`` (7 % at 100).

Usage::

    python benchmarks/bench_crb.py --trials 100 --seed 7 --json crb.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import TRUE_PARAMS, machine, synthetic_observations, true_camera  # noqa: E402
from sightline.calibrate import calibrate_camera  # noqa: E402
from sightline.errors import SightlineError  # noqa: E402
from _peak import peak_rss_mb  # noqa: E402

FREE = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")
REPORT = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")


def crb_std(cam, obs, rvecs, tvecs, sigma):
    """√diag of σ² (JᵀJ)⁻¹ for the FREE intrinsics, J at the truth (intrinsics + every pose free)."""
    vi, P, _ = obs.stacked()
    _, J = cam.project(P, rvecs[vi], tvecs[vi], jacobians=True)
    Ji = J.intrinsics[..., [cam.param_names.index(k) for k in FREE]].reshape(-1, len(FREE))
    V = len(rvecs)
    Jp = np.zeros((Ji.shape[0], 6 * V))
    rows = np.repeat(vi, 2)
    Jpose = J.pose.reshape(-1, 6)
    for k in range(6):
        Jp[np.arange(len(rows)), 6 * rows + k] = Jpose[:, k]
    A = np.concatenate([Ji, Jp], axis=1)
    # scale columns for a well-conditioned inverse
    s = np.linalg.norm(A, axis=0)
    An = A / s
    C = np.linalg.inv(An.T @ An)[: len(FREE), : len(FREE)] / np.outer(s[: len(FREE)], s[: len(FREE)])
    return sigma * np.sqrt(np.diag(C))


def run(trials, seed, views, sigma, log=print):
    cam = true_camera()
    truth = np.array([TRUE_PARAMS[k] for k in FREE])
    errs, stds, crbs, sig_hat, rms, iters = [], [], [], [], [], []
    failed = []
    for t in range(trials):
        s = seed * 100003 + t
        obs, rv, tv, _ = synthetic_observations(s, views, sigma, cam=cam)
        try:
            r = calibrate_camera(obs, "opencv5", fix=("k3",))
        except SightlineError as exc:
            failed.append((s, str(exc)))
            continue
        est = np.array([r.model.get(k) for k in FREE])
        errs.append(est - truth)
        stds.append([r.std[k] for k in FREE])
        crbs.append(crb_std(cam, obs, rv, tv, sigma))
        sig_hat.append(r.sigma)
        rms.append(r.rms)
        iters.append(r.iterations)
        if (t + 1) % 25 == 0:
            log(f"  {t + 1}/{trials} trials")
    E, S, C = np.array(errs), np.array(stds), np.array(crbs)
    n = len(E)
    res = {}
    for j, k in enumerate(FREE):
        e, sd, cr = E[:, j], S[:, j], C[:, j]
        rms_err = float(np.sqrt(np.mean(e**2)))
        mean_std = float(np.mean(sd))
        crb = float(np.sqrt(np.mean(cr**2)))
        res[k] = {
            "rms_err": rms_err, "mean_std": mean_std, "ratio_err_std": rms_err / mean_std,
            "rms_z": float(np.sqrt(np.mean((e / sd) ** 2))), "crb_std": crb, "ratio_err_crb": rms_err / crb,
            "ratio_std_crb": mean_std / crb, "mean_err": float(np.mean(e)),
            "bias_z": float(np.mean(e) / (np.std(e, ddof=1) / np.sqrt(n))),
            "rms_z_crb": float(np.sqrt(np.mean((e / cr) ** 2))),
        }
    return {"n_ok": n, "failed": failed, "params": res, "sigma_hat_mean": float(np.mean(sig_hat)),
            "sigma_hat_rms_ratio": float(np.sqrt(np.mean(np.array(sig_hat) ** 2)) / sigma),
            "rms_mean": float(np.mean(rms)), "iterations_median": float(np.median(iters)),
            "sampling_rel_se": 1 / np.sqrt(2 * n),
            "trials": {"free": FREE, "err": E.tolist(), "std": S.tolist(), "crb": C.tolist()}}


def table(out, keys=REPORT) -> str:
    P = out["params"]
    lines = ["| param | RMS error | mean reported std | RMS err / std | RMS z | CRB std (truth, true σ) "
             "| RMS err / CRB | std / CRB | mean err (bias/SE) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for k in keys:
        p = P[k]
        lines.append(f"| {k} | {p['rms_err']:.4g} | {p['mean_std']:.4g} | **{p['ratio_err_std']:.3f}** "
                     f"| {p['rms_z']:.3f} | {p['crb_std']:.4g} | {p['ratio_err_crb']:.3f} | {p['ratio_std_crb']:.3f} "
                     f"| {p['mean_err']:+.3g} ({p['bias_z']:+.2f}) |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--sigma", type=float, default=0.3, help="pixel noise, px")
    ap.add_argument("--json", metavar="OUT")
    a = ap.parse_args(argv)
    info = machine()
    print(f"# CRB benchmark: opencv5 (k3 fixed), {a.views} views/trial, sigma {a.sigma} px, "
          f"{a.trials} trials, seed {a.seed}")
    print(f"# {info['cpu']}, nproc {info['nproc']}")
    t0 = time.perf_counter()
    out = run(a.trials, a.seed, a.views, a.sigma)
    total = time.perf_counter() - t0
    print()
    print(table(out))
    print(f"\npeak RSS of this run: {peak_rss_mb():.0f} MB")
    print()
    print(f"{out['n_ok']} trials calibrated ({len(out['failed'])} failed); sigma-hat mean {out['sigma_hat_mean']:.4f} px "
          f"(true {a.sigma}); median iterations {out['iterations_median']:.0f}; "
          f"sampling uncertainty of a ratio ~ {100 * out['sampling_rel_se']:.1f} % (1/sqrt(2N)); "
          f"{total:.1f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"benchmark": "crb", "args": vars(a), "machine": info, "total_s": total, **out},
                      f, indent=1, default=float)
    return out


if __name__ == "__main__":
    main()
