"""Atomic file writes and provenance entries."""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from sightline.errors import OutputWriteError


def provenance() -> dict:
    """A provenance entry: sightline version, command line and UTC time.

    Returns
    -------
    dict
        ``{"software", "command", "time"}``.
    """
    from sightline import __version__

    return {
        "software": f"sightline {__version__}",
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]) if sys.argv and sys.argv[0] else "",
        "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Raises
    ------
    OutputWriteError
        The folder cannot be created or the file cannot be written (the message names ``path``,
        not the temporary file); nothing is left behind.

    Parameters
    ----------
    path : str or os.PathLike
        Missing folders are created.
    data : bytes

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputWriteError(f"cannot write {path}: a file is in the way of its folder") from None
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: cannot create its folder ({exc.strerror or exc})") from None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (:func:`atomic_write_bytes`).

    Parameters
    ----------
    path : str or os.PathLike
    text : str

    Returns
    -------
    Path
        The path written.
    """
    return atomic_write_bytes(path, text.encode("utf-8"))


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"cannot write {type(o).__name__} to JSON")


def atomic_write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON (numpy arrays become lists), atomically.

    Parameters
    ----------
    path : str or os.PathLike
    obj : JSON-serialisable object

    Returns
    -------
    Path
        The path written.
    """
    return atomic_write_text(path, json.dumps(obj, indent=2, default=_default) + "\n")
