"""Chessboard detection over image files → :class:`sightline.observations.Observations`."""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections import Counter
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from sightline.errors import ImageReadError, SightlineError, TargetNotFoundError
from sightline.observations import Observations
from sightline.targets import Checkerboard

from sightline.detect.chessboard import check_options, detect_chessboard

REASON_MISSING = "file not found"
REASON_FOLDER = "a folder, not an image file"
REASON_UNREADABLE = "unreadable or corrupt image"
REASON_NOT_FOUND = "target not found"


_STDERR = {"lock": threading.Lock(), "depth": 0, "saved": None}


def _stderr_off():
    """Point file descriptor 2 at /dev/null (nested and thread-safe: the first in saves, the last out restores)."""
    with _STDERR["lock"]:
        _STDERR["depth"] += 1
        if _STDERR["depth"] > 1:
            return
        try:
            sys.stderr.flush()
            saved = os.dup(2)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 2)
            os.close(devnull)
            _STDERR["saved"] = saved
        except (OSError, ValueError, AttributeError):
            _STDERR["saved"] = None


def _stderr_on():
    with _STDERR["lock"]:
        _STDERR["depth"] -= 1
        if _STDERR["depth"] == 0 and _STDERR["saved"] is not None:
            os.dup2(_STDERR["saved"], 2)
            os.close(_STDERR["saved"])
            _STDERR["saved"] = None


@contextlib.contextmanager
def _quiet_opencv():
    """Silence OpenCV's own log lines and the image libraries' stderr (``libpng error: ...``) for the block.

    The codecs write to file descriptor 2 directly, so it is pointed at ``/dev/null`` for the
    block; sightline reports the failure in its own one line.
    """
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    old = log.getLogLevel() if log is not None else None
    if log is not None:
        log.setLogLevel(log.LOG_LEVEL_SILENT)
    _stderr_off()
    try:
        yield
    finally:
        _stderr_on()
        if log is not None:
            log.setLogLevel(old)


def read_gray(path) -> np.ndarray:
    """Read an image file as grey, keeping 16-bit depth where the file has it.

    Returns
    -------
    ndarray (H, W)
        uint8 or uint16.

    Raises
    ------
    ImageReadError
        The file does not exist, cannot be read, or does not decode as an image.
    """
    p = Path(path)
    if p.is_dir():
        raise ImageReadError(f"{p}: {REASON_FOLDER}")
    if not p.is_file():
        raise ImageReadError(f"{p}: {REASON_MISSING}")
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except OSError as exc:
        raise ImageReadError(f"{p}: cannot read file ({exc.strerror or exc})") from None
    img = None
    if data.size:
        with _quiet_opencv():
            img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
    if img is None or img.ndim != 2 or img.size == 0:
        raise ImageReadError(f"{p}: {REASON_UNREADABLE}")
    return img


def rejection_reason(path: Path, exc: ImageReadError) -> str:
    """The reason listed in ``Observations.rejected`` for an image :func:`read_gray` refused (no path prefix)."""
    if path.is_dir():
        return REASON_FOLDER
    if not path.is_file():
        return REASON_MISSING
    return REASON_UNREADABLE if REASON_UNREADABLE in str(exc) else str(exc)


def _names(paths: list[Path]) -> list[str]:
    """View names: the file names, or the paths as given where file names repeat."""
    base = [p.name for p in paths]
    counts = Counter(base)
    return [b if counts[b] == 1 else str(p) for b, p in zip(base, paths)]


def detect_images(paths: Iterable[str | os.PathLike], target: Checkerboard, refine: str = "sightline",
                  progress: Callable[[int, int, str], None] | None = None, **options) -> Observations:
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
    target : Checkerboard
        The board.
    refine : {"sightline", "opencv", "none"}
        Sub-pixel method, see :func:`sightline.detect.detect_chessboard`.
    progress : callable(i, n, name), optional
        Called after each image with ``i`` images done out of ``n`` (``1 ≤ i ≤ n``) and the
        image's name, e.g. to advance a progress bar.
    **options
        Passed to :func:`detect_chessboard` (``window``, ``finder``).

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
        return detect_dot_images(paths, target, progress=progress, **options)
    check_options(target, refine, options.get("window"), options.get("finder", "auto"))
    unknown = set(options) - {"window", "finder"}
    if unknown:
        raise SightlineError(f"unknown detection option(s): {', '.join(sorted(unknown))}")
    return detect_each(paths, target, lambda img: detect_chessboard(img, target, refine, **options), progress,
                       f"chessboard with {target.cols}x{target.rows} inner corners not found in any of the "
                       "{n_read} readable images; check the target spec (inner corners, not squares)")


def detect_each(paths, target, detect_one, progress=None,
                not_found: str = "target not found in any of the {n_read} readable images") -> Observations:
    """Run a one-image detector over image files, collecting views and named rejections.

    ``detect_one(gray_image)`` returns a detection with ``to_view(name)`` or raises
    :class:`TargetNotFoundError` / :class:`SightlineError` (that image is then rejected with the
    reason). The image size is the most common size among the images where the target was found;
    images of another size are rejected. ``not_found`` is the message when no image has the target
    (``{n_read}`` is filled in).
    """
    if isinstance(paths, (str, bytes, os.PathLike)):  # one path, not its characters
        paths = [paths]
    if paths is None:
        raise ImageReadError("no images given")
    paths = [Path(os.fsdecode(p)) for p in paths]
    if not paths:
        raise ImageReadError("no images given")
    names = _names(paths)
    results: list[tuple[str, object]] = []  # (name, detection or rejection reason)
    sizes: dict[str, tuple[int, int]] = {}
    n_read = 0
    for i, (p, name) in enumerate(zip(paths, names), start=1):
        try:
            img = read_gray(p)
        except ImageReadError as exc:
            results.append((name, rejection_reason(p, exc)))
        else:
            n_read += 1
            try:
                det = detect_one(img)
            except TargetNotFoundError as exc:
                msg = str(exc)
                detail = msg.split("; ", 1)[1] if "; " in msg else ""
                results.append((name, REASON_NOT_FOUND + (f" ({detail})" if detail else "")))
            except SightlineError as exc:
                results.append((name, str(exc)))
            else:
                results.append((name, det))
                sizes[name] = (int(img.shape[1]), int(img.shape[0]))
        if progress is not None:
            progress(i, len(paths), name)

    if not sizes:
        if n_read == 0:
            raise ImageReadError(f"none of the {len(paths)} images could be read "
                                 f"(first: {results[0][0]}: {results[0][1]})")
        raise TargetNotFoundError(not_found.format(n_read=n_read))
    counts = Counter(sizes.values())
    top = max(counts.values())
    size = next(s for s in sizes.values() if counts[s] == top)
    views, rejected = [], []
    for name, r in results:
        if isinstance(r, str):
            rejected.append((name, r))
        elif sizes[name] != size:
            w, h = sizes[name]
            rejected.append((name, f"image size {w}x{h} differs from {size[0]}x{size[1]} of the other images"))
        else:
            views.append(r.to_view(name))
    return Observations(target, size, tuple(views), tuple(rejected))


def detect_dot_images(paths, target, progress=None, correct: bool = True):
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
    from sightline.detect.dots import detect_dots

    return detect_each(paths, target, lambda img: detect_dots(img, target, correct=correct), progress,
                       f"dot grid {target.cols}x{target.rows} not found in any of the {{n_read}} readable images")
