"""Liu et al. 2018 with a real lens (issue 14): the vanishing-point route against the standard route.

:mod:`sightline.experiments.liu` renders through a distortion-free pinhole, so the paper's claim
(vanishing points 0.17 % vs Zhang 0.34 %) is not tested there. Here the images are rendered through
the same camera with the radial and tangential distortion of a typical 16 mm C-mount lens on a
1280 × 1024 sensor (:data:`LENS`: ≈ 14 px at the image corners), noise 1 grey level as before
(the paper states neither its lens nor its noise: "for cameras with negligible lens distortion"), and
every route of the paper plus the standard one with a distortion model is calibrated on the same
renders:

* ``vanishing`` — the paper's linear vanishing-point intrinsics (pinhole: the paper's model);
* ``vanishing_refined`` — the same after bundle adjustment (pinhole);
* ``vanishing_refined_distortion`` — bundle adjustment with the ``opencv5`` distortion model;
* ``zhang_vanishing_plane`` — the paper's comparison: Zhang's intrinsics (pinhole), vanishing plane;
* ``standard`` — Zhang (pinhole) and a plane fitted to the stripe points;
* ``standard_distortion`` — Zhang with ``opencv5`` and a plane fitted to the stripe points.

:func:`lens_study` repeats the simulation over seeds and reports the mean relative length error of
each route, and the gap ``vanishing − standard`` (per seed, then mean ± standard error over seeds).
"""

from __future__ import annotations

import numpy as np

from sightline.experiments.liu import (LENS, LENS_METHODS, MAX_TRIALS, N_SEGMENTS, N_STRIPE, N_TARGET, _trial,
                                       corner_distortion_px, lens_camera)


def lens_trial(seed: int, progress=None, base: int = 0, total: int = 0, render=None) -> dict:
    """One simulation through the lens, every route of :data:`LENS_METHODS`.

    Parameters
    ----------
    seed : the trial's seed.
    progress : ``cb(done, total, label)`` or None.
    base, total : progress offset and total.
    render : overrides of :data:`sightline.experiments.liu.RENDER` (e.g. ``{"supersample": 2}``).

    Returns
    -------
    dict : route -> the per-route result of :func:`sightline.experiments.liu._trial`.
    """
    return _trial(seed, progress, base, total, cam=lens_camera(), methods=LENS_METHODS, render=render)


def _error_pct(route) -> float:
    """A route's mean relative error (%): a :class:`~sightline.experiments.liu.LiuMethodResult` or its dict."""
    return float(route["mean_relative_error_pct"] if isinstance(route, dict) else route.mean_relative_error_pct)


def summarize(trials: list) -> dict:
    """Mean relative errors per route and the vanishing − standard gap over trials.

    Parameters
    ----------
    trials : results of :func:`lens_trial`.

    Returns
    -------
    dict : ``routes`` (route -> mean, std, standard error over seeds, per-seed values, in %),
    ``gap_pct`` (``vanishing − standard`` and ``vanishing_refined − standard_distortion``: mean,
    standard error, per seed), ``seeds``.
    """
    n = len(trials)
    routes = {}
    for k in LENS_METHODS:
        v = np.array([_error_pct(t[k]) for t in trials])
        routes[k] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if n > 1 else 0.0,
                     "sem": float(v.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0, "per_seed": v.tolist()}
    gaps = {}
    for a, b in (("vanishing", "standard"), ("vanishing", "standard_distortion"),
                 ("vanishing_refined", "standard"), ("vanishing_refined_distortion", "standard_distortion")):
        d = np.array(routes[a]["per_seed"]) - np.array(routes[b]["per_seed"])
        gaps[f"{a}-{b}"] = {"mean": float(d.mean()), "sem": float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0,
                            "per_seed": d.tolist()}
    return {"routes": routes, "gap_pct": gaps, "seeds": n}


def lens_study(seeds: int = 10, seed: int = 0, progress=None, render=None, base: int = 0, total: int = 0) -> dict:
    """:func:`lens_trial` over ``seeds`` seeds (``seed + 1000 k``), summarised.

    Parameters
    ----------
    seeds : number of simulations (≥ 1).
    seed : base seed.
    progress : ``cb(done, total, label)`` or None.
    render : overrides of the rendering settings (:func:`lens_trial`).
    base, total : progress offset and total (default: this study's own).

    Returns
    -------
    dict : :func:`summarize` plus ``lens``, ``corner_distortion_px`` and the trials' routes (trial 0 in full).
    """
    per = N_TARGET + N_STRIPE + 2 * N_SEGMENTS + len(LENS_METHODS)
    total = total or base + int(seeds) * per
    trials = [lens_trial(seed + 1000 * k, progress, base + k * per, total, render) for k in range(int(seeds))]
    out = summarize(trials)
    out.update(lens=dict(LENS), corner_distortion_px=corner_distortion_px(), trial0=trials[0],
               note="pinhole routes cannot model the lens; *_distortion routes fit opencv5")
    return out


__all__ = ["LENS", "LENS_METHODS", "lens_camera", "corner_distortion_px", "lens_trial", "summarize", "lens_study",
           "MAX_TRIALS", "N_SEGMENTS"]
