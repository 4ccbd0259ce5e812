"""Atomic file writes and provenance entries.

Every write goes through :func:`sightline.io.outputs.write_bytes` (the output guard: inputs are
never overwritten, symlinks are written through, permissions follow the umask, temporary files
are cleaned up). JSON is written strictly: a non-finite float is written as ``null`` (the
convention of :func:`sightline.io._jsonfile.finite_or_none`), never as ``NaN`` or ``Infinity``.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

from sightline.io.outputs import write_bytes
from sightline.geometry.arrays import checked


def provenance() -> dict:
    """A provenance entry: sightline version, command line and UTC time.

    The time is ``SOURCE_DATE_EPOCH`` (seconds since 1970, UTC) when that environment variable
    is set to an integer (https://reproducible-builds.org/specs/source-date-epoch/), so that
    identical runs write identical bytes; the command line is recorded as given (two runs that
    differ only in their output path differ only there).

    Returns
    -------
    dict
        ``{"software", "command", "time"}``.
    """
    from sightline import __version__

    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    when = None
    if epoch:
        try:
            when = _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc)
        except (ValueError, OverflowError, OSError):
            when = None
    if when is None:
        when = _dt.datetime.now(_dt.timezone.utc)
    return {
        "software": f"sightline {__version__}",
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]) if sys.argv and sys.argv[0] else "",
        "time": when.isoformat(timespec="seconds"),
    }


@checked(path="path", data="bytes")
def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Parameters
    ----------
    path : path-like
        The output (a symlink is written through to its target).
    data : bytes
        The content.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputWriteError
        The folder cannot be created or the file cannot be written (the message names ``path``,
        not the temporary file); nothing is left behind.
    OutputIsInputError
        ``path`` is an input of the running command (:mod:`sightline.io.outputs`).
    """
    return write_bytes(path, data)


@checked(path="path", text="str")
def atomic_write_text(path, text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8.

    Parameters
    ----------
    path : path-like
        The output, as for :func:`atomic_write_bytes`.
    text : str
        The content.

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_bytes(path, text.encode("utf-8"))


def _default(o):
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, (np.floating, np.integer)):
        return _finite(o.item())
    raise TypeError(f"cannot write {type(o).__name__} to JSON")


def _finite(o):
    """``o`` with every non-finite float replaced by None (JSON has no NaN or infinity)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def json_text(obj) -> str:
    """Indented, strict JSON of ``obj`` (numpy values converted, non-finite floats as ``null``).

    Parameters
    ----------
    obj : object
        Dicts, lists, numbers, strings, numpy arrays and scalars.

    Returns
    -------
    str
        The text, ending with a newline.
    """
    try:
        return _indented(obj, "\n") + "\n"
    except _NotPlain:
        return json.dumps(_finite(obj), indent=2, default=_default, allow_nan=False) + "\n"


class _NotPlain(Exception):
    """A value :func:`_indented` leaves to :func:`json.dumps` (a dict key that is not a ``str``)."""


_NONFINITE = frozenset(("nan", "inf", "-inf"))
_quote = json.encoder.encode_basestring_ascii
_NUMBER = (float, int)
#: the characters of the repr of a list (or list of lists) of finite floats and ints
_NUMBER_CHARS = frozenset("0123456789.e-+[], ")
#: orjson writes the exponents -6 .. -9 with one digit (``1.5e-7``, Python: ``1.5e-07``) and the
#: decade of 1e-5 positionally (``0.000015``, Python: ``1.5e-05``); the digits are the same (both are
#: the shortest that reads back to the same float)
_ONE_DIGIT_EXPONENT = re.compile(r"e-(?=[0-9](?![0-9]))")          # e-7 -> e-07
_POSITIONAL_E5 = re.compile(r"([,\[-])0\.0000([1-9])([0-9]*)")                 # [0.000015 -> [1.5e-05


def _e5(m):
    before, lead, rest = m.groups()
    return before + lead + "." + rest + "e-05" if rest else before + lead + "e-05"


def _as_python_floats(text: str) -> str:
    """orjson's compact JSON of numbers with each float written as Python's ``repr`` (json's) writes it."""
    if "e-" in text:
        text = _ONE_DIGIT_EXPONENT.sub("e-0", text)
    if "0.0000" in text:
        text = _POSITIONAL_E5.sub(_e5, text)
    return text


#: floats orjson and Python write differently (before :func:`_as_python_floats`), and the usual ones
_PROBES = [1.5e-05, -1e-05, 9.999999999999999e-05, 1.2345e-06, 1e-07, 3.3e-08, 1e-09, 2.5e-10, 1e-300, 5e-324, 0.0001,
           0.1, 1.0, -0.0, 100.0, 1e15, 1e16, 1.2345678901234568e+17, 1.7976931348623157e+308, 123456789, -7]


def _orjson_numbers():
    """``orjson.dumps`` where orjson is installed and, with :func:`_as_python_floats`, writes
    :data:`_PROBES` as ``repr`` does (else None: the writer then takes the ``repr`` of each list)."""
    global _ORJSON_DUMPS
    if _ORJSON_DUMPS is False:
        _ORJSON_DUMPS = None
        try:
            import orjson
        except ImportError:
            return None
        try:
            if _as_python_floats(orjson.dumps(_PROBES).decode()) == repr(_PROBES).replace(", ", ","):
                _ORJSON_DUMPS = orjson.dumps
        except (TypeError, ValueError):
            pass
    return _ORJSON_DUMPS


_ORJSON_DUMPS = False


def _numbers_text(o: list, nl: str, inner: str) -> str | None:
    """The indented JSON of a list of numbers, or of a list of non-empty lists of numbers, or None
    for any other list (a non-finite float, a bool, None, a string, an empty row, deeper nesting).

    The compact text comes from orjson (its floats rewritten as Python's ``repr``, which is what
    json writes: :func:`_as_python_floats`), else from the list's ``repr`` (both at C speed; the
    repr of a float or an int is the one json writes)."""
    dumps = _orjson_numbers()
    if dumps is not None:
        try:
            r = dumps(o).decode()
        except (TypeError, ValueError):             # a type orjson does not write, an int beyond 64 bits
            return None
        # numbers only: no string ("), object ({), true (u), false (l), null (u, l: a non-finite float)
        if '"' in r or "{" in r or "u" in r or "l" in r:
            return None
        r = _as_python_floats(r)
        sep = ","
    else:
        r = repr(o)
        if not _NUMBER_CHARS.issuperset(r):
            return None
        sep = ", "
    n_open = r.count("[")
    if n_open == 1:                                        # [a, b, ...]
        return "[" + inner + r[1:-1].replace(sep, "," + inner) + nl + "]"
    if n_open == len(o) + 1 and r.startswith("[[") and "[]" not in r:   # [[a, b], [c, d], ...]
        inner2 = inner + "  "
        body = r[2:-2].replace(sep, "," + inner2).replace("]," + inner2 + "[", inner + "]," + inner + "[" + inner2)
        return "[" + inner + "[" + inner2 + body + inner + "]" + nl + "]"
    return None


def _indented(o, nl: str) -> str:
    """``json.dumps(_finite(o), indent=2, default=_default)`` of ``o``, character for character.

    json's indenting encoder is pure Python (a generator per value); this one joins whole lists of
    numbers at once, which is what a camera file's covariance and poses are (5-20x faster there).
    ``nl`` is the newline plus the indentation of the value's own line.
    """
    if o is None:
        return "null"
    if o is True:
        return "true"
    if o is False:
        return "false"
    t = type(o)
    if t is str:
        return _quote(o)
    if t is float:
        r = float.__repr__(o)
        return "null" if r in _NONFINITE else r
    if t is int:
        return int.__repr__(o)
    if t is list or t is tuple:
        if not o:
            return "[]"
        inner = nl + "  "
        first = o[0]
        if type(first) in _NUMBER or (type(first) is list and first and type(first[0]) in _NUMBER):
            text = _numbers_text(o, nl, inner)
            if text is not None:
                return text
        items = [_indented(v, inner) for v in o]
        return "[" + inner + ("," + inner).join(items) + nl + "]"
    if t is dict:
        if not o:
            return "{}"
        inner = nl + "  "
        for k in o:
            if type(k) is not str:
                raise _NotPlain
        return "{" + inner + ("," + inner).join(_quote(k) + ": " + _indented(v, inner) for k, v in o.items()) + nl + "}"
    if isinstance(o, np.ndarray):
        return _indented(o.tolist(), nl)
    if isinstance(o, str):
        return _quote(o)
    if isinstance(o, bool) or isinstance(o, np.bool_):
        return "true" if o else "false"
    if isinstance(o, float):
        return _indented(float(o), nl)
    if isinstance(o, int):
        return int.__repr__(o)
    if isinstance(o, (np.floating, np.integer)):
        return _indented(o.item(), nl)
    if isinstance(o, dict):
        return _indented(dict(o), nl)
    if isinstance(o, (list, tuple)):
        return _indented(list(o), nl)
    raise TypeError(f"cannot write {type(o).__name__} to JSON")


@checked(path="path")
def atomic_write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON (numpy arrays become lists, NaN/inf ``null``), atomically.

    Parameters
    ----------
    path : path-like
        The output.
    obj : object
        What to write (see :func:`json_text`).

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_text(path, json_text(obj))
