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
    from sightline.calibrate.uncertainty import pose_covariance_block
    from sightline.io.results import write_calibration as _write

    return _write(path, cal, target, pose_covariance=pose_covariance_block(cal, target))


def read_rig(path):
    """Names, cameras and the optional projector of a ``sightline.rig/1`` file.

    The cameras come through :func:`sightline.io.rig_file.read_rig`, the optional calibrated
    projector through :func:`sightline.io.rig_file.read_projector`.

    Parameters
    ----------
    path : path-like
        The rig file.

    Returns
    -------
    names : list of str
        The camera names.
    cameras : list of PosedCamera
        Every camera with its ``cam_from_world`` pose.
    projector : PosedCamera or None
        The projector (pose ``proj_from_world``), if the file has one.

    Raises
    ------
    FileFormatError
        The file or its projector entry is malformed.
    """
    from sightline.io.rig_file import read_projector, read_rig as _read

    cams = _read(path)
    return [c.name for c in cams], cams, read_projector(path)


def write_rig(path, names, cameras, projector=None, extra=None):
    """Write posed cameras (renamed to ``names``) and a projector with :func:`sightline.io.rig_file.write_rig`.

    Parameters
    ----------
    path : path-like
        The rig file to write.
    names : list of str
        Camera names.
    cameras : list of PosedCamera
        The cameras, ``cam_from_world``.
    projector : PosedCamera, optional
        The projector (``proj_from_world``).
    extra : dict, optional
        More top-level entries of the file.

    Returns
    -------
    Path
        The file written.
    """
    from sightline.io.rig_file import write_rig as _write
    from sightline.models import PosedCamera

    cams = [PosedCamera(c.model, c.cam_from_world, n) for n, c in zip(names, cameras)]
    return _write(path, cams, extra=extra, projector=projector)
