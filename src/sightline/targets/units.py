"""Lengths in target specs (``30``, ``30mm``, ``0.03m``), shared by every target's spec parser."""

from __future__ import annotations

import re

from sightline.errors import TargetSpecError
from sightline.geometry.arrays import checked

_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "um": 1e-3, "µm": 1e-3}
_LENGTH = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(mm|cm|m|um|µm)?\s*$")


@checked(text="str", what="str")
def parse_length(text: str, what: str) -> float:
    """Parse a length such as ``30``, ``30mm`` or ``0.03m`` into millimetres.

    Parameters
    ----------
    text : str
        The number, optionally followed by a unit: mm (default), cm, m, um or µm.
    what : str
        What the length is (``"square size"``), for the error message.

    Returns
    -------
    float
        The length in millimetres, > 0.

    Raises
    ------
    TargetSpecError
        ``text`` is not a positive length.
    """
    m = _LENGTH.match(text)
    if not m:
        raise TargetSpecError(f"{what} must be a positive length like 30, 30mm or 0.03m, got {text!r}")
    value = float(m.group(1)) * _UNITS[m.group(2) or "mm"]
    if value <= 0:
        raise TargetSpecError(f"{what} must be positive, got {text!r}")
    return value
