"""Benchmark: calibrate-response on a simulated γ = 2.2 projector, and the phase error it removes.

Run::

    python benchmarks/bench_response.py [--quick] [--json OUT]

Set-up: camera 0 of :func:`sightline.synth.fringe.demo_unit` (480 × 480 px over ≈ 19 mm, 0.04 mm/px,
like the 1 MP unit's pixels) and its projector (1280 × 800, 0.05 mm/px), a plane at z = 0,
complementary Gray code + N-step phase shifting in x and y, period 16 px, the ``gamma`` frame with 16
bands; projector response ``x^2.2`` (``render_fringe(gamma=2.2)``).

1. The response is calibrated from the capture's own ``gamma``/``white``/``black`` frames
   (:func:`sightline.detect.fringe_response.response_from_gamma_frame`, as ``sightline
   calibrate-response`` does) and, separately, from 9 flat grey frames.
2. Phase error = decoded projector ``u`` minus the exact truth, over the valid pixels, in projector
   px, at least 8 px inside the valid region: ``rms`` (all of it, noise included) and ``systematic`` (RMS over 64 bins of the true wrapped
   phase of the mean error in the bin: the response's periodic error, noise averaged out).
3. Routes: ``none`` (decode as is), ``lut`` (phase-error look-up table from the calibrated
   response, :func:`~sightline.detect.fringe_response.compensate_decoding` = ``scan --response``),
   ``predistort`` (projector driven with ``g⁻¹`` of the calibrated response quantised to 8 bits =
   ``patterns --response``), and ``linear`` (a γ = 1 projector: the floor of the set-up).

Conditions: ``ideal`` (float images, no noise, no blur: the pure systematic error) and ``camera``
(uint8, noise 1 grey level, camera blur 1 px), for N = 3 and N = 4.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _peak import peak_rss_mb  # noqa: E402 (benchmarks/_peak.py, beside this script)
from sightline.detect.fringe import decode  # noqa: E402
from sightline.detect.fringe_response import (compensate_decoding, linearity_check,  # noqa: E402
                                              response_from_flat_frames, response_from_gamma_frame)
from sightline.synth import fringe as sf  # noqa: E402
from sightline.targets.fringe_patterns import PatternSet  # noqa: E402

GAMMA = 2.2
#: pixels left out along the image border and the edges of the valid region
MARGIN_PX = 8


def _errors(dec, truth, period):
    from scipy.ndimage import binary_erosion

    # away from the image border and the lit region's edges (blur mixes in the dark there)
    ok = binary_erosion(dec.mask & np.isfinite(truth.u), iterations=MARGIN_PX, border_value=0)
    e = (dec.u - truth.u)[ok].astype(np.float64)
    ph = np.mod(2 * np.pi * (truth.u[ok] + 0.5) / period, 2 * np.pi)
    b = np.minimum((ph / (2 * np.pi) * 64).astype(int), 63)
    cnt = np.bincount(b, minlength=64)
    mean = np.bincount(b, weights=e, minlength=64) / np.maximum(cnt, 1)
    return {"rms": float(np.sqrt(np.mean(e ** 2))), "systematic": float(np.sqrt(np.mean(mean[cnt > 0] ** 2))),
            "pixels": int(ok.sum())}


def run(quick: bool = False) -> dict:
    size = (240, 240) if quick else (480, 480)
    unit = sf.demo_unit(size, (1280, 800), field_mm=0.04 * size[0])
    scene = sf.plane_scene()
    out = {"gamma_true": GAMMA, "camera_px": list(size), "conditions": {}}
    for steps in ((4,) if quick else (3, 4)):
        ps = PatternSet(1280, 800, steps, 16.0, ("x", "y"), 16)
        for cond, kw in (("ideal", dict(dtype=np.float32, noise=0.0, blur=0.0)),
                         ("camera", dict(dtype=np.uint8, noise=1.0, blur=1.0))):
            t0 = time.perf_counter()
            r = sf.render_fringe(unit, scene, ps, gamma=GAMMA, cameras=[0], seed=1, **kw)
            frames, truth = r.images[0], r.truth[0]
            dec = decode(frames, ps)
            resp = response_from_gamma_frame(frames, ps, dec)
            flat_ps = {f"flat_{x:.3f}": None for x in np.linspace(0, 1, 9)}
            fr = sf.render_fringe(unit, scene, ps, gamma=GAMMA, cameras=[0], seed=2, frames=["white", "black"], **kw)
            flats = {"white": fr.images[0]["white"], "black": fr.images[0]["black"]}
            for name in flat_ps:
                lvl = float(name.split("_")[1])
                flats[name] = sf.render_fringe(unit, scene, ps, gamma=GAMMA, cameras=[0], seed=3, frames=["white"],
                                               drive=lambda p, lvl=lvl: np.full_like(p, lvl), **kw).images[0]["white"]
            resp_flat = response_from_flat_frames(flats)
            routes = {"none": _errors(dec, truth, ps.period),
                      "lut": _errors(compensate_decoding(dec, resp, ps), truth, ps.period),
                      "lut_flat": _errors(compensate_decoding(dec, resp_flat, ps), truth, ps.period)}
            q = 255.0

            def drive(p, resp=resp):
                return np.rint(q * resp.inverse(p)) / q

            rp = sf.render_fringe(unit, scene, ps, gamma=GAMMA, cameras=[0], seed=1, drive=drive, **kw)
            routes["predistort"] = _errors(decode(rp.images[0], ps), rp.truth[0], ps.period)
            rl = sf.render_fringe(unit, scene, ps, gamma=1.0, cameras=[0], seed=1, **kw)
            routes["linear"] = _errors(decode(rl.images[0], ps), rl.truth[0], ps.period)
            base = routes["none"]["systematic"]
            out["conditions"][f"{cond}_N{steps}"] = {
                "routes_px": routes,
                "gain_systematic": {k: base / max(v["systematic"], 1e-12) for k, v in routes.items() if k != "none"},
                "gamma_fitted": {"gamma_frame": resp.gamma, "flat_frames": resp_flat.gamma},
                "check": linearity_check(resp, ps), "seconds": time.perf_counter() - t0}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="240 px camera, N = 4 only")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    res = run(a.quick)
    for name, c in res["conditions"].items():
        print(f"{name}: fitted gamma {c['gamma_fitted']['gamma_frame']:.3f} (gamma frame), "
              f"{c['gamma_fitted']['flat_frames']:.3f} (flat frames); check says "
              f"{'needs' if c['check']['needs_compensation'] else 'no'} compensation "
              f"(predicted {c['check']['max_coordinate_error_px']:.4f} px)")
        for k, v in c["routes_px"].items():
            g = c["gain_systematic"].get(k)
            print(f"  {k:<11} rms {v['rms']:.5f} px  systematic {v['systematic']:.5f} px"
                  + (f"  ({g:.1f}x less)" if g else ""))
    res["peak_rss_mb"] = peak_rss_mb()
    print(f"\npeak RSS of this run: {res['peak_rss_mb']:.0f} MB")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
