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

from sightline.experiments.liu import (LENS, LENS_METHODS, MAX_TRIALS, N_SEGMENTS, N_STRIPE, N_TARGET, _trial,
                                       corner_distortion_px, lens_camera, lens_study, summarize_lens)

#: :func:`summarize` and :func:`lens_study` live in :mod:`sightline.experiments.liu` (``reproduce`` runs them)
summarize = summarize_lens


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


__all__ = ["LENS", "LENS_METHODS", "lens_camera", "corner_distortion_px", "lens_trial", "summarize", "lens_study",
           "MAX_TRIALS", "N_SEGMENTS"]
