"""Shared helpers for reading sightline's text and JSON files with clear errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

from sightline.errors import FileFormatError


def read_text(path, what: str) -> str:
    """The UTF-8 text of ``path``; :class:`FileFormatError` naming ``what`` and the file otherwise.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file is (for the message).

    Returns
    -------
    str
    """
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileFormatError(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise FileFormatError(f"{what} {path} is a folder, not a file") from None
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise FileFormatError(f"cannot read {what} {path}: {exc.strerror or exc}") from None


def load_json(path, what: str) -> dict:
    """Read a JSON object from ``path``; :class:`FileFormatError` with a clear message otherwise.

    Parameters
    ----------
    path : str or os.PathLike
        The file to read.
    what : str
        What the file should be ("camera file", "observations file"), for the messages.

    Returns
    -------
    dict
        The decoded top-level JSON object.
    """
    path = Path(path)
    text = read_text(path, what)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path} is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    if not isinstance(d, dict):
        raise FileFormatError(f"{path}: expected a JSON object at the top level, got a {type(d).__name__}")
    return d


def finite_or_none(x):
    """``float(x)`` where finite, else ``None`` (JSON has no NaN or infinity).

    Parameters
    ----------
    x : float

    Returns
    -------
    float or None
    """
    x = float(x)
    return x if math.isfinite(x) else None


def none_to_nan(x) -> float:
    """Inverse of :func:`finite_or_none`: ``None`` reads back as NaN.

    Parameters
    ----------
    x : float or None

    Returns
    -------
    float
    """
    return math.nan if x is None else float(x)
