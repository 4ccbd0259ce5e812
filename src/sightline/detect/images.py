"""Chessboard detection over image files → :class:`sightline.observations.Observations`."""

from __future__ import annotations

import functools
import os
from typing import Callable, Iterable

from sightline.detect.chessboard import check_options, detect_chessboard
from sightline.detect.each import (REASON_FOLDER, REASON_MISSING, REASON_NOT_FOUND, REASON_UNREADABLE,  # noqa: F401
                                   detect_each, read_gray, rejection_reason, resolve_jobs)
from sightline.errors import SightlineError
from sightline.observations import Observations
from sightline.targets import Checkerboard


def detect_images(paths: Iterable[str | os.PathLike], target: Checkerboard, refine: str = "sightline",
                  progress: Callable[[int, int, str], None] | None = None, jobs: int | None = 1,
                  **options) -> Observations:
    """Detect a chessboard in every image file.

    Images that cannot be used are skipped and listed in ``Observations.rejected`` with the
    reason: ``"file not found"``, ``"unreadable or corrupt image"``, ``"target not found"``
    (with OpenCV's partial count where it has one), or an image size that differs from the
    others. The image size is the most common size among the images where the board was found
    (ties: the first such image).

    Parameters
    ----------
    paths : iterable of path-like
        Image files (anything OpenCV decodes; read as grey, 8 or 16 bit).
    target : Checkerboard, Charuco, CircleGrid or DotGrid
        The board; ChArUco boards go to :func:`sightline.detect.charuco.detect_charuco`, OpenCV
        circle grids to :func:`sightline.detect.circlegrid.detect_circle_grid`, dot grids to
        :mod:`sightline.detect.dots`.
    refine : {"sightline", "opencv", "none"}
        Sub-pixel method, see :func:`sightline.detect.detect_chessboard` (chessboards, ChArUco).
    progress : callable(i, n, name), optional
        Called after each image with ``i`` images done out of ``n`` (``1 ≤ i ≤ n``) and the
        image's name, e.g. to advance a progress bar. With ``jobs > 1`` the calls come in the
        order the images finish (``i`` still counts up).
    jobs : int or None, default 1
        Worker processes; ``None`` = the machine's core count. The result is the same as with
        one (each image is detected on its own; views keep the order of ``paths``).
    **options
        Passed to :func:`detect_chessboard` (``window``, ``finder``, ``spread``).

    Returns
    -------
    Observations
        One view per usable image (named by file name), in the order given.

    Raises
    ------
    ImageReadError
        No paths were given, or none of the images could be read.
    SightlineError, TargetSpecError
        Bad options or target (before any image is read).
    TargetNotFoundError
        Images were read but the board was found in none of them.
    """
    if isinstance(paths, (str, bytes, os.PathLike)):  # one path, not its characters
        paths = [paths]
    if getattr(target, "kind", None) == "dots":      # circular dot grids: sightline.detect.dots
        return detect_dot_images(paths, target, progress=progress, jobs=jobs, **options)
    if getattr(target, "kind", None) == "circlegrid":   # OpenCV circle grids: sightline.detect.circlegrid
        from sightline.detect.circlegrid import detect_circle_grid_images

        return detect_circle_grid_images(paths, target, progress=progress, jobs=jobs, **options)
    if getattr(target, "kind", None) == "charuco":   # ChArUco boards: sightline.detect.charuco
        from sightline.detect.charuco import detect_charuco_images

        return detect_charuco_images(paths, target, refine=refine, progress=progress, jobs=jobs, **options)
    check_options(target, refine, options.get("window"), options.get("finder", "auto"))
    unknown = set(options) - {"window", "finder", "spread"}
    if unknown:
        raise SightlineError(f"unknown detection option(s): {', '.join(sorted(unknown))}")
    return detect_each(paths, target, functools.partial(detect_chessboard, target=target, refine=refine, **options),
                       progress, f"chessboard with {target.cols}x{target.rows} inner corners not found in any of the "
                       "{n_read} readable images; check the target spec (inner corners, not squares)", jobs=jobs)


def detect_dot_images(paths, target, progress=None, correct: bool = True, jobs: int | None = 1):
    """:func:`sightline.detect.dots.detect_dots` over image files (rejections named as for chessboards).

    Parameters
    ----------
    paths : iterable of path-like
        Image files.
    target : DotGrid
        The dot grid.
    progress : callable(i, n, name), optional
        Called after each image, as for :func:`detect_images`.
    correct : bool
        Correct the perspective bias of the dot centers.
    jobs : int or None, default 1
        Detection processes, as for :func:`detect_images`.

    Returns
    -------
    Observations
        One view per usable image, in the order given.

    Raises
    ------
    ImageReadError
        No paths, or none readable.
    TargetNotFoundError
        The grid was found in none of the readable images.
    """
    import functools

    from sightline.detect.dots import detect_dots

    return detect_each(paths, target, functools.partial(detect_dots, target=target, correct=correct), progress,
                       f"dot grid {target.cols}x{target.rows} not found in any of the {{n_read}} readable images",
                       jobs=jobs)
