"""The test oracle: render targets through any camera model with exact ground truth.

* :func:`render_target` — anti-aliased, optionally blurred, noisy image of a planar target;
  :func:`true_pixels` — the exact pixels of its visible features.
* :func:`random_views` / :func:`fronto_parallel_views` — board poses (spread, or degenerate).
* :func:`render_dataset` / :func:`load_truth` — ``view_NNN.png`` + ``truth.json`` sets;
  :func:`synthetic_observations` — noisy observations without rendering.
* :func:`default_camera` / :func:`default_target` — the demo's camera and checkerboard.

No estimator imports this package (DESIGN.md): synth may use geometry, models, targets,
observations, io.atomic and errors only.
"""

from sightline.synth.dataset import (SCHEMA, TruthView, default_camera, default_target, load_truth, render_dataset,
                                     synthetic_observations, truth_observations)
from sightline.synth.render import render_coverage, render_target, sample_offsets, true_pixels
from sightline.synth.views import board_in_view, fronto_parallel_views, random_views

__all__ = [
    "SCHEMA", "TruthView", "default_camera", "default_target", "load_truth", "render_dataset",
    "synthetic_observations", "truth_observations", "render_coverage", "render_target", "sample_offsets",
    "true_pixels", "board_in_view", "fronto_parallel_views", "random_views",
]
