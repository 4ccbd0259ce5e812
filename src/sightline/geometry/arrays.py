"""Validation of array arguments at the public edge: real, finite-typed numbers of a known shape.

:func:`real_array` turns what a caller passes (lists, tuples, numpy arrays) into a float array and
raises :class:`sightline.errors.ShapeError` for None, strings, objects, complex numbers and wrong
shapes, with the argument's name in the message (instead of numpy's IndexError, broadcast errors
or a ComplexWarning with silent truncation).
"""

from __future__ import annotations

import numpy as np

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
