"""Rotation-stage centering (Tomasi & Zhang): misalignment model, edge measurement, procedures.

* :mod:`~sightline.stage.model` — the paper's misalignment (law-of-cosines form for D → ∞, the
  exact two-ray angle for finite D) and the signed model in our frame.
* :mod:`~sightline.stage.measure` — sub-pixel near/far transitions and their signed misalignment.
* :mod:`~sightline.stage.procedure` — the :class:`Rig` interface, binary-search and least-squares
  centering, the eccentricity fit, the axis from calibrated poses.

Never imports synth, report, experiments or cli (DESIGN.md): a real rig or the simulator plugs in
through :class:`Rig`.
"""

from sightline.stage.measure import (EdgeTrace, Misalignment, MisalignmentMeter, focal_from_far_edge,
                                     trace_edge)
from sightline.stage.model import (aligned_near_edge, center_at, misalignment, paper_misalignment,
                                   paper_misalignment_atan, rotate_topview, sensitivity)
from sightline.stage.procedure import (AxisFromPoses, CenteringRun, EccentricityFit, Rig, axis_from_poses,
                                       center_binary, center_least_squares, fit_eccentricity)

__all__ = [
    "EdgeTrace", "Misalignment", "MisalignmentMeter", "focal_from_far_edge", "trace_edge",
    "aligned_near_edge", "center_at", "misalignment", "paper_misalignment", "paper_misalignment_atan",
    "rotate_topview", "sensitivity",
    "AxisFromPoses", "CenteringRun", "EccentricityFit", "Rig", "axis_from_poses", "center_binary",
    "center_least_squares", "fit_eccentricity",
]
