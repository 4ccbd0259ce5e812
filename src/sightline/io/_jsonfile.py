"""Shared helpers for reading sightline's text and JSON files with clear errors."""

from __future__ import annotations

import contextlib
import gc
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
    with reading(path, what):
        return path.read_text(encoding="utf-8")


@contextlib.contextmanager
def reading(path, what: str):
    """Turn the errors of reading ``path`` in the block into :class:`FileFormatError` naming ``what`` and the file.

    Parameters
    ----------
    path : str or os.PathLike
        The file read in the block.
    what : str
        What the file is (for the message).

    Yields
    ------
    None

    Raises
    ------
    FileFormatError
        The file is missing, a folder, not UTF-8 text (a ``UnicodeDecodeError``) or unreadable.
    """
    try:
        yield
    except FileNotFoundError:
        raise FileFormatError(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise FileFormatError(f"{what} {path} is a folder, not a file") from None
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise FileFormatError(f"cannot read {what} {path}: {exc.strerror or exc}") from None


@contextlib.contextmanager
def collector_paused():
    """Pause the cycle collector for the block (as it was before, after it).

    For building or decoding documents of many small lists and dicts that hold no reference cycles:
    the collector would otherwise scan them again and again while they are made (0.1 s at 100 k
    points), and reference counting frees them anyway.

    Yields
    ------
    None
    """
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()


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
    with reading(path, what):
        data = path.read_bytes()
    try:
        with collector_paused():            # a decoded document holds no reference cycles
            try:
                # orjson reads the bytes (checking their UTF-8 itself): no decoded copy of the text
                d = _fast_loads(data)
            except ValueError:  # orjson refuses what json reads (NaN, 1e400), or the text is bad: json decides, as before
                d = None
            if d is None:
                with reading(path, what):                       # not UTF-8: the error read_text gives
                    # newlines as read_text's text mode reads them (json's line and column numbers)
                    text = data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
                d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path} is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    if not isinstance(d, dict):
        raise FileFormatError(f"{path}: expected a JSON object at the top level, got a {type(d).__name__}")
    return d


def _orjson_loads():
    """``orjson.loads`` where orjson is installed, else None (it parses 100 k points in half json's time)."""
    global _ORJSON
    if _ORJSON is False:
        try:
            import orjson
        except ImportError:
            _ORJSON = None
        else:
            _ORJSON = orjson.loads
    return _ORJSON


_ORJSON = False


def _fast_loads(text):
    """Decode ``text`` (str or UTF-8 bytes) with orjson where installed, else return None (the caller then uses json).

    orjson gives the same objects as :func:`json.loads` for every document json and orjson both
    accept, except integers beyond 64 bits, which orjson reads as floats. What orjson refuses
    (``NaN``, ``Infinity``, ``1e400``, invalid JSON) raises ``ValueError`` here, so that json decides.
    """
    loads = _orjson_loads()
    return None if loads is None else loads(text)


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


def finite_rows(a) -> list:
    """A 2-D array as nested lists of Python floats, ``None`` where not finite (:func:`finite_or_none` of each).

    Parameters
    ----------
    a : (R, C) array_like of real numbers

    Returns
    -------
    list of list of (float or None)
    """
    import numpy as np

    a = np.asarray(a, dtype=float)
    if np.isfinite(a).all():
        return a.tolist()
    return [[finite_or_none(x) for x in row] for row in a]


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
