"""Validation of array arguments at the public edge: real, finite-typed numbers of a known shape.

:func:`real_array` turns what a caller passes (lists, tuples, numpy arrays) into a float array and
raises :class:`sightline.errors.ShapeError` for None, strings, objects, complex numbers and wrong
shapes, with the argument's name in the message (instead of numpy's IndexError, broadcast errors
or a ComplexWarning with silent truncation).
"""

from __future__ import annotations

import numpy as np

from sightline._docs import fill
from sightline.errors import ShapeError


def real_array(x, name: str, last: int | None = None, shape: tuple | None = None) -> np.ndarray:
    """``x`` as a float array, checked.

    Parameters
    ----------
    x : array-like
        The argument.
    name : str
        Its name, for the message (``"points"``, ``"rvec"``).
    last : int, optional
        The required size of the last axis (``3`` for points ``(..., 3)``).
    shape : tuple, optional
        The exact shape required (``-1``: any size on that axis).

    Returns
    -------
    ndarray
        Float64.

    Raises
    ------
    ShapeError
        ``x`` is None, not numeric, complex, or of the wrong shape.
    """
    if x is None:
        raise ShapeError(f"{name} must be an array of numbers, got None")
    if isinstance(x, (str, bytes)):
        raise ShapeError(f"{name} must be an array of numbers, got a string {x!r:.40}")
    a = np.asarray(x)
    if np.iscomplexobj(a):
        raise ShapeError(f"{name} must be real numbers, got complex values")
    if a.dtype == object or a.dtype.kind not in "biuf":
        try:
            a = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise ShapeError(f"{name} must be an array of numbers, got {type(x).__name__}") from None
    a = a.astype(float, copy=False)
    if last is not None and (a.ndim == 0 or a.shape[-1] != last):
        raise ShapeError(f"{name} must be (..., {last}), got {a.shape}")
    if shape is not None:
        if a.ndim != len(shape) or any(s != -1 and s != d for s, d in zip(shape, a.shape)):
            want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise ShapeError(f"{name} must have shape {want}, got {a.shape}")
    return a


# ---------------------------------------------------------------------------------------- checks at a public entry
def _is_fast(x, last=None, ndim=None) -> bool:
    """A float64 ndarray of the right form: no further checks (the common case on hot paths)."""
    return (type(x) is np.ndarray and x.dtype == np.float64 and (last is None or (x.ndim and x.shape[-1] == last))
            and (ndim is None or x.ndim == ndim))


def check_array(x, name: str, last: int | None = None, shape: tuple | None = None, min_size: int = 0):
    """Check an array argument (as :func:`real_array`, without keeping the conversion).

    Parameters
    ----------
    x : array-like
        The argument.
    name : str
        Its name, for the message.
    last, shape : optional
        As :func:`real_array`.
    min_size : int
        The fewest elements allowed (``1``: not empty).

    Raises
    ------
    ShapeError
        As :func:`real_array`, or fewer than ``min_size`` elements.
    """
    if not (_is_fast(x, last, None if shape is None else len(shape)) and shape is None):
        x = real_array(x, name, last, shape)
    if x.size < min_size:
        raise ShapeError(f"{name} must not be empty, got shape {x.shape}")


def check_number(x, name: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
                 integer: bool = False) -> None:
    """Check a real, finite scalar argument (and its range).

    Parameters
    ----------
    x : number
        The argument.
    name : str
        Its name, for the message.
    lo, hi : float, optional
        Bounds (inclusive; ``lo_open``: ``x > lo``).
    lo_open : bool
        Exclude ``lo``.
    integer : bool
        Require a whole number (an ``int`` or a numpy integer; ``True``/``False`` refused).

    Raises
    ------
    ArgumentError
        Not a real number (None, a string, complex, an array); an ``ArgumentError`` is also a ``TypeError``.
    SightlineError
        Not finite, or out of range.
    """
    from sightline.errors import ArgumentError, SightlineError

    if isinstance(x, np.ndarray) and x.ndim == 0 and x.dtype.kind in "iuf":
        x = x[()]                                   # a 0-d array: its number
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise ArgumentError(f"{name} must be a real number, got {type(x).__name__} {x!r:.40}")
    if integer and not isinstance(x, (int, np.integer)):
        raise ArgumentError(f"{name} must be a whole number, got {x!r}")
    v = float(x)
    if not np.isfinite(v):
        raise SightlineError(f"{name} must be finite, got {v}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise SightlineError(f"{name} must be {'>' if lo_open else '>='} {lo:g}, got {x}")
    if hi is not None and v > hi:
        raise SightlineError(f"{name} must be <= {hi:g}, got {x}")


@fill
def check_path(x, name: str) -> None:
    """Check a path argument: a non-empty ``str`` or an ``os.PathLike`` (not None, a number or bytes).

    ``open`` would also take a number (a file descriptor) or bytes; as a path argument here those are mistakes.

    %(check_x_name)s

    Raises
    ------
    ArgumentError
        Not a ``str`` or ``os.PathLike``, or the empty string.
    """
    import os

    from sightline.errors import ArgumentError

    if not isinstance(x, (str, os.PathLike)) or (isinstance(x, str) and not x):
        raise ArgumentError(f"{name} must be a path (str or os.PathLike), got {type(x).__name__} {x!r:.40}")


@fill
def check_instance(x, name: str, kinds, what: str | None = None) -> None:
    """Check that an argument is an instance of ``kinds``.

    %(check_x_name)s
    kinds : type or tuple of types
        What it must be.
    what : str, optional
        How to name ``kinds`` in the message (default: the class names).

    Raises
    ------
    ArgumentError
        ``x`` is not one of ``kinds``.
    """
    from sightline.errors import ArgumentError

    if not isinstance(x, kinds):
        if what is None:
            what = " or ".join(k.__name__ for k in (kinds if isinstance(kinds, tuple) else (kinds,)))
        raise ArgumentError(f"{name} must be a {what}, got {type(x).__name__} {x!r:.40}")


@fill
def check_names(x, name: str) -> None:
    """Check a sequence of parameter names (each a ``str``).

    %(check_x_name)s

    Raises
    ------
    ArgumentError
        Not a list, tuple or array, or an item not a ``str``.
    """
    check_instance(x, name, (list, tuple, np.ndarray), "sequence of parameter names")
    for k, v in enumerate(x):
        check_instance(v, f"{name}[{k}]", str, "parameter name (str)")


@fill
def check_covariance_pair(x, name: str) -> None:
    """Check an optional ``(names, matrix)`` covariance pair (None passes).

    %(check_x_name)s

    Raises
    ------
    ArgumentError
        Not a pair, or names that are not strings.
    ShapeError
        Not two items, or a matrix that is not 2-D.
    """
    from sightline.errors import ShapeError

    if x is None:
        return
    check_instance(x, name, (list, tuple), "(names, matrix) pair")
    if len(x) != 2:
        raise ShapeError(f"{name} must be a (names, matrix) pair, got {len(x)} items")
    check_names(x[0], f"{name}[0]")
    check_array(x[1], f"{name}[1]", shape=(-1, -1))


#: the named checks :func:`checked` takes as strings
_SPECS = {
    "array": lambda x, n: check_array(x, n),
    "rows": lambda x, n: _check_rows(x, n),
    "image": lambda x, n: _check_image(x, n),
    "gray": lambda x, n: _check_image(x, n, (2,)),
    "nonempty": lambda x, n: check_array(x, n, min_size=1),
    "points2": lambda x, n: check_array(x, n, last=2),
    "points3": lambda x, n: check_array(x, n, last=3),
    "rows2": lambda x, n: check_array(x, n, shape=(-1, 2)),
    "rows3": lambda x, n: check_array(x, n, shape=(-1, 3)),
    "sequence": lambda x, n: _check_sequence(x, n),
    "vec2": lambda x, n: check_array(x, n, shape=(2,)),
    "vec3": lambda x, n: check_array(x, n, last=3),
    "mat3": lambda x, n: check_array(x, n, shape=(3, 3)),
    "mats3": lambda x, n: _check_mats3(x, n),
    "number": lambda x, n: check_number(x, n),
    "positive": lambda x, n: check_number(x, n, lo=0.0, lo_open=True),
    "nonnegative": lambda x, n: check_number(x, n, lo=0.0),
    "count": lambda x, n: check_number(x, n, lo=0, integer=True),
    "path": lambda x, n: check_path(x, n),
    "str": lambda x, n: check_instance(x, n, str, "string"),
    "dict": lambda x, n: check_instance(x, n, dict, "dict"),
    "bytes": lambda x, n: check_instance(x, n, (bytes, bytearray, memoryview), "bytes"),
    "model": lambda x, n: _check_has(x, n, ("project", "image_size"), "camera model (CameraModel)"),
    "target": lambda x, n: _check_has(x, n, ("points",), "calibration target (sightline.targets)"),
    "scene": lambda x, n: _check_has(x, n, (), "target or scene object"),
    "observations": lambda x, n: _check_has(x, n, ("views", "target"), "Observations"),
}


def has(*attrs, what: str):
    """A check for :func:`checked`: the argument has the attributes ``attrs`` (duck typing).

    Parameters
    ----------
    *attrs : str
        The attribute or method names it needs.
    what : str
        How to name what it should be, for the message.

    Returns
    -------
    callable
        ``check(value, name)``, raising :class:`~sightline.errors.ArgumentError`.
    """
    return lambda x, n: _check_has(x, n, attrs, what)


def _check_has(x, name, attrs, what):
    from sightline.errors import ArgumentError

    if x is None or isinstance(x, (str, bytes, int, float, complex, np.ndarray)) or \
            not all(hasattr(x, a) for a in attrs):
        raise ArgumentError(f"{name} must be a {what}, got {type(x).__name__} {x!r:.40}")


def _check_sequence(x, name):
    check_instance(x, name, (list, tuple, np.ndarray), "sequence (list or tuple)")
    if isinstance(x, np.ndarray):
        real_array(x, name)


def _check_image(x, name, ndims=(2, 3)):
    a = x if type(x) is np.ndarray and x.dtype.kind in "uif" else real_array(x, name)
    if a.ndim not in ndims or a.size == 0:
        want = "a grey image (H, W)" if ndims == (2,) else "an image (H, W) or (H, W, C)"
        raise ShapeError(f"{name} must be {want}, got shape {a.shape}")


def _check_rows(x, name):
    a = x if _is_fast(x) else real_array(x, name)
    if a.ndim < 1 or a.shape[-1] < 1:
        raise ShapeError(f"{name} must be (..., n) with n >= 1, got {a.shape}")


def _check_mats3(x, name):
    a = x if _is_fast(x) else real_array(x, name)
    if a.ndim < 2 or a.shape[-2:] != (3, 3):
        raise ShapeError(f"{name} must be (..., 3, 3), got {a.shape}")


def checked(**specs):
    """Decorator: check the named arguments when a public function is called, before its body runs.

    Each keyword names a parameter and its check: one of the strings ``"array"``, ``"nonempty"``,
    ``"rows"`` (at least one axis), ``"rows2"`` / ``"rows3"`` (``(N, 2)`` / ``(N, 3)``), ``"sequence"``, ``"image"``, ``"gray"``, ``"points2"``, ``"points3"``, ``"vec2"``, ``"vec3"``, ``"mat3"``, ``"mats3"``, ``"number"``,
    ``"positive"``, ``"nonnegative"``, ``"count"``, ``"path"``, ``"str"``, ``"dict"``, ``"bytes"``,
    ``"model"``, ``"target"``, ``"scene"`` (any object but None, a string, a number or an array), ``"observations"`` (duck-typed: the attributes they need); a type or tuple of types
    (an ``isinstance`` check); or a callable ``check(value, name)`` that raises. A parameter left
    at its default (not passed) is not checked, nor is an optional one passed as None when its
    spec ends in ``"?"`` (``"points3?"``). The function's behaviour for good arguments is unchanged
    (nothing is converted); bad ones raise :class:`~sightline.errors.ShapeError`,
    :class:`~sightline.errors.ArgumentError` or another :class:`~sightline.errors.SightlineError`
    naming the parameter, instead of numpy's IndexError, TypeError or broadcast errors.

    Parameters
    ----------
    **specs
        ``parameter=check``.

    Returns
    -------
    callable
        The decorator.
    """
    import functools
    import inspect

    def decorate(fn):
        names = list(inspect.signature(fn).parameters)
        plan = []
        for name, spec in specs.items():
            if name not in names:
                raise TypeError(f"{fn.__qualname__} has no parameter {name!r}")
            optional = isinstance(spec, str) and spec.endswith("?")
            if isinstance(spec, str):
                check = _SPECS[spec.rstrip("?")]
            elif isinstance(spec, (type, tuple)):
                check = functools.partial(_instance_check, kinds=spec)
            else:
                check = spec
            plan.append((names.index(name), name, check, optional))

        @functools.wraps(fn)
        def entry(*args, **kwargs):
            for i, name, check, optional in plan:
                if i < len(args):
                    value = args[i]
                elif name in kwargs:
                    value = kwargs[name]
                else:
                    continue
                if value is None and optional:
                    continue
                check(value, name)
            return fn(*args, **kwargs)

        return entry

    return decorate


def _instance_check(x, name, kinds):
    check_instance(x, name, kinds)
