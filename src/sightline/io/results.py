"""Writers of calibration results: a result object in, a ``sightline.camera/1`` file out.

The CLI verbs call these instead of assembling the file themselves, so that a script writes the
same file as ``sightline calibrate`` does. The functions read the result's attributes (the common
result shape of :mod:`sightline.calibrate.result`); io does not import calibrate.
"""

from __future__ import annotations

from pathlib import Path

from sightline._docs import fill
from sightline.io.camera_file import write_camera


def view_entries(result) -> list:
    """The per-view entries of a result with ``poses`` (each ``cam_from_target``), as ``write_camera`` takes them.

    Parameters
    ----------
    result : calibration result
        Has ``view_names``, ``poses`` (:class:`sightline.geometry.Pose`) and ``per_view_rms``.

    Returns
    -------
    list of dict
        ``{"name", "rvec", "tvec", "rms"}`` per view, in the result's order.
    """
    return [{"name": n, "rvec": p.rvec.tolist(), "tvec": p.t.tolist(), "rms": float(e)}
            for n, p, e in zip(result.view_names, result.poses, result.per_view_rms)]


def _rejected(result) -> list:
    return [{"name": n, "reason": r} for n, r in result.rejected]


@fill
def write_calibration(path, result, target, provenance=True, pose_covariance=None) -> Path:
    """Write the camera file of a single-camera calibration (:func:`sightline.calibrate.calibrate_camera`).

    %(camera_json_path)s
    result : CameraCalibration
        The calibration result.
    %(camera_json_target_provenance)s
    pose_covariance : dict, optional
        The block :func:`sightline.calibrate.uncertainty.pose_covariance_block` makes (what projection
        uncertainty needs of the view poses), written as the file's ``pose_covariance``.

    %(returns_path_written)s
    """
    return write_camera(path, result.model, std=result.std, rms=result.rms, per_view=view_entries(result),
                        covariance={"names": list(result.covariance_names), "matrix": result.covariance.tolist()},
                        pose_covariance=pose_covariance,
                        extra={"target": target.to_dict(), "fixed": list(result.fixed), "sigma_px": result.sigma,
                               "rejected": _rejected(result),
                               "converged": result.converged, "iterations": result.iterations}
                        | _board_warp(result),
                        provenance=provenance)


def _board_warp(result) -> dict:
    """The additive ``board_warp`` key of a camera file (``calibrate --board-warp``), or nothing."""
    w, s = getattr(result, "board_warp", None), getattr(result, "board_warp_std", None)
    if w is None:
        return {}
    return {"board_warp": {"x": float(w[0]), "y": float(w[1]), "std": {"x": float(s[0]), "y": float(s[1])}}}


#: the keys of a Scheimpflug result's ``to_dict()`` stored under ``"scheimpflug"`` in its camera file
SCHEIMPFLUG_KEYS = ("strategy", "correlations", "equivalent_pinhole", "steps", "initial")


@fill
def write_scheimpflug_calibration(path, result, target, provenance=True) -> Path:
    """Write the camera file of a Scheimpflug calibration (:func:`sightline.calibrate.scheimpflug.calibrate_scheimpflug`).

    %(camera_json_path)s
    result : ScheimpflugCalibration
        The calibration result.
    %(camera_json_target_provenance)s

    %(returns_path_written)s
    """
    summary = result.to_dict()
    return write_camera(path, result.model, std=result.std, rms=result.rms, per_view=view_entries(result),
                        extra={"target": target.to_dict(), "sigma_px": result.sigma,
                               "rejected": _rejected(result),
                               "scheimpflug": {k: summary[k] for k in SCHEIMPFLUG_KEYS}},
                        provenance=provenance)
