"""Silencing what image codecs print on file descriptor 2 (``libpng error: ...``), so that only
sightline's own one-line message reaches the user.

The codecs write to the descriptor directly, past Python's ``sys.stderr``; :func:`stderr_silenced`
points descriptor 2 at ``/dev/null`` for a block. It nests and is thread-safe: the first block in
saves the real descriptor, the last one out restores it (one counter for the whole process, shared
by every reader that uses it). :func:`decode_image_file` reads and decodes an image file under it.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

_STATE = {"lock": threading.Lock(), "depth": 0, "saved": None}


def _off():
    with _STATE["lock"]:
        _STATE["depth"] += 1
        if _STATE["depth"] > 1:
            return
        try:
            sys.stderr.flush()
            saved = os.dup(2)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 2)
            os.close(devnull)
            _STATE["saved"] = saved
        except (OSError, ValueError, AttributeError):
            _STATE["saved"] = None


def _on():
    with _STATE["lock"]:
        _STATE["depth"] -= 1
        if _STATE["depth"] == 0 and _STATE["saved"] is not None:
            os.dup2(_STATE["saved"], 2)
            os.close(_STATE["saved"])
            _STATE["saved"] = None


@contextlib.contextmanager
def stderr_silenced():
    """File descriptor 2 pointed at ``/dev/null`` for the block (restored after it, also on error).

    Yields
    ------
    None
    """
    _off()
    try:
        yield
    finally:
        _on()


def decode_image_file(path, flags: int, silencer=stderr_silenced):
    """The image a file holds, decoded by ``cv2.imdecode`` with the codecs' stderr silenced.

    Parameters
    ----------
    path : str or os.PathLike
        The file (read with ``np.fromfile``, so any path OpenCV's ``imread`` might mangle works).
    flags : int
        ``cv2.IMREAD_*`` flags.
    silencer : callable, default :func:`stderr_silenced`
        The context manager the decoding runs in.

    Returns
    -------
    ndarray or None
        None for an empty file or one that does not decode.

    Raises
    ------
    OSError
        The file cannot be read.
    """
    import cv2
    import numpy as np

    data = np.fromfile(path, dtype=np.uint8)
    if not data.size:
        return None
    with silencer():
        try:
            return cv2.imdecode(data, flags)
        except cv2.error:                           # e.g. a header claiming more pixels than OpenCV allows
            return None
