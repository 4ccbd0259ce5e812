"""Helpers shared by the verb modules of :mod:`sightline.cli`.

Messages (:func:`warn`), progress bars (:func:`progress`), option parsing (:func:`parse_list`,
:func:`wxh`), output folders (:func:`make_output_dir`) and the files several verbs write or read
(:func:`write_calibration`, :func:`read_rig`, :func:`write_rig`). Only click and the standard
library are imported here at module level; the library is imported inside the functions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click


# ---------------------------------------------------------------------------------------- messages
def _err_console():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def warn(msg: str):
    """Print ``warning: MSG`` on stderr (the verb goes on).

    Parameters
    ----------
    msg : str
        The warning, e.g. ``"view_003.png: target not found; skipped"``.
    """
    click.echo(f"warning: {msg}", err=True)


def progress(total: int, label: str):
    """A progress callback ``cb(done, total[, name])`` drawing a bar on stderr when stderr is a terminal.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
        Text left of the bar.

    Returns
    -------
    cb : callable or None
        The callback to pass to the library (None when stderr is not a terminal or ``total <= 1``).
    stop : callable
        Call it when the work ends (it removes the bar).
    """
    if not sys.stderr.isatty() or total <= 1:
        return None, (lambda: None)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("{task.description}"), console=_err_console(), transient=True)
    prog.start()
    task = prog.add_task("", total=total)

    def cb(done, n, name=""):
        prog.update(task, completed=done, description=str(name))

    return cb, prog.stop


# ---------------------------------------------------------------------------------------- options, folders
def make_output_dir(path) -> Path:
    """Create an output folder now, so that an unwritable place fails before any work.

    Parameters
    ----------
    path : path-like
        The folder (parents are created).

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    OutputWriteError
        The folder cannot be created.
    """
    from sightline.errors import OutputWriteError

    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputWriteError(f"cannot create folder {p}: {exc.strerror or exc}") from None
    return p


def parse_list(text: str | None) -> list[str]:
    """The items of a comma-separated option value, stripped, empty items dropped.

    Parameters
    ----------
    text : str or None
        e.g. ``"k3, p1,p2"``.

    Returns
    -------
    list of str
        e.g. ``["k3", "p1", "p2"]``; ``[]`` for None or an empty string.
    """
    return [s.strip() for s in text.split(",") if s.strip()] if text else []


def wxh(text):
    """``(width, height)`` from ``WIDTHxHEIGHT`` (``"1280x800"``).

    Parameters
    ----------
    text : str
        The option value.

    Returns
    -------
    tuple of int
        ``(width, height)``.

    Raises
    ------
    SightlineError
        ``text`` is not two integers joined by ``x``.
    """
    from sightline.errors import SightlineError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SightlineError(f"expected WIDTHxHEIGHT, e.g. 1280x800; got {text!r}") from None
    return w, h


# ---------------------------------------------------------------------------------------- files
def write_calibration(path, cal, target):
    """Write a camera calibration result as a ``sightline.camera/1`` file (``calibrate``, ``demo``).

    Parameters
    ----------
    path : path-like
        The camera JSON to write.
    cal : CalibrationResult
        The result of :func:`sightline.calibrate.calibrate_camera`.
    target : target
        The target the views saw (recorded in the file).
    """
    from sightline.io import write_camera

    per_view = [{"name": n, "rvec": r.tolist(), "tvec": t.tolist(), "rms": float(e)}
                for n, r, t, e in zip(cal.view_names, cal.rvecs, cal.tvecs, cal.per_view_rms)]
    write_camera(path, cal.model, std=cal.std, rms=cal.rms, per_view=per_view,
                 covariance={"names": list(cal.covariance_names), "matrix": cal.covariance.tolist()},
                 extra={"target": target.to_dict(), "fixed": list(cal.fixed), "sigma_px": cal.sigma,
                        "rejected": [{"name": n, "reason": r} for n, r in cal.rejected],
                        "converged": cal.converged, "iterations": cal.iterations})


def read_rig(path):
    """(names, cameras [(model, rvec, tvec)], projector or None) from a ``sightline.rig/1`` file.

    The cameras come through :func:`sightline.io.rig_file.read_rig`; a calibrated projector is the
    optional top-level ``"projector"`` entry (``camera``, ``R_cam_world``, ``t_cam_world``: the pose
    ``R_proj_world``, ``t_proj_world``) that ``calibrate-projector`` adds.

    Parameters
    ----------
    path : path-like
        The rig file.

    Returns
    -------
    names : list of str
        The camera names.
    cameras : list of tuple
        ``(CameraModel, rvec (3,), tvec (3,))`` per camera, ``cam_from_world``.
    projector : tuple or None
        ``(CameraModel, rvec, tvec)`` of the projector (``proj_from_world``), if the file has one.

    Raises
    ------
    FileFormatError
        The file or its projector entry is malformed.
    """
    import json

    import numpy as np

    from sightline.errors import FileFormatError
    from sightline.geometry import rotvec_from_matrix
    from sightline.io.rig_file import read_rig as _read
    from sightline.models import CameraModel

    cams = _read(path)
    names = [c.name for c in cams]
    tuples = [(c.model, rotvec_from_matrix(c.R_cam_world), np.asarray(c.t_cam_world, float)) for c in cams]
    with open(path, encoding="utf-8") as fh:
        doc = json.load(fh)
    proj = None
    if doc.get("projector"):
        try:
            p = doc["projector"]
            proj = (CameraModel.from_dict(p["camera"]), rotvec_from_matrix(np.array(p["R_cam_world"], float)),
                    np.array(p["t_cam_world"], float).reshape(3))
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"{path}: malformed projector entry ({exc})") from None
    return names, tuples, proj


def write_rig(path, names, cameras, projector=None, extra=None):
    """Write cameras ``(model, rvec, tvec)`` (and a projector) with :func:`sightline.io.rig_file.write_rig`.

    Parameters
    ----------
    path : path-like
        The rig file to write.
    names : list of str
        Camera names.
    cameras : list of tuple
        ``(CameraModel, rvec, tvec)`` per camera, ``cam_from_world``.
    projector : tuple, optional
        ``(CameraModel, rvec, tvec)`` of the projector (``proj_from_world``).
    extra : dict, optional
        More top-level entries of the file.

    Returns
    -------
    Path
        The file written.
    """
    from types import SimpleNamespace

    import numpy as np

    from sightline.geometry import matrix_from_rotvec
    from sightline.io.rig_file import write_rig as _write

    cams = [SimpleNamespace(name=n, model=m, R_cam_world=matrix_from_rotvec(np.asarray(rv, float)),
                            tvec=np.asarray(tv, float)) for n, (m, rv, tv) in zip(names, cameras)]
    extra = dict(extra or {})
    if projector is not None:
        m, rv, tv = projector
        R = matrix_from_rotvec(np.asarray(rv, float))
        extra["projector"] = {"camera": m.to_dict(), "R_cam_world": R.tolist(),
                              "t_cam_world": np.asarray(tv, float).tolist(),
                              "center_world": (-R.T @ np.asarray(tv, float)).tolist(),
                              "note": "the projector as an inverse camera (pose R_proj_world, t_proj_world)"}
    return _write(path, SimpleNamespace(cameras=cams, target=None), extra=extra)
