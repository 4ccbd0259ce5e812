"""Parse target spec strings (CLI.md, "Target specs") and target dicts from files."""

from __future__ import annotations

import re

from sightline.errors import TargetSpecError
from sightline.targets.planar import Checkerboard, DotGrid
from sightline.targets.units import parse_length
from sightline.geometry.arrays import checked

__all__ = ["parse_length", "parse_target", "target_from_dict"]


def _grid(text: str, spec: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not m:
        raise TargetSpecError(f"expected COLSxROWS like 9x6 in target spec {spec!r}, got {text!r}")
    cols, rows = int(m.group(1)), int(m.group(2))
    if cols < 2 or rows < 2:
        raise TargetSpecError(f"a grid target needs at least 2x2 features, got {cols}x{rows} in {spec!r}")
    return cols, rows


def parse_target(spec: str):
    """Parse a target spec string, e.g. ``checkerboard:9x6:30`` or ``dots:5x5:5:2.5``.

    Lengths are returned in millimetres (the ``unit`` of the target is ``"mm"``).
    """
    if not isinstance(spec, str) or ":" not in spec:
        raise TargetSpecError(
            f"target spec {spec!r} is not of the form KIND:..., e.g. checkerboard:9x6:30 or dots:5x5:5:2.5")
    kind, *rest = spec.strip().split(":")
    kind = kind.lower()
    if kind in ("checkerboard", "chessboard"):
        if len(rest) != 2:
            raise TargetSpecError(f"checkerboard spec is checkerboard:COLSxROWS:SQUARE, got {spec!r}")
        cols, rows = _grid(rest[0], spec)
        return Checkerboard(cols, rows, parse_length(rest[1], "square size"))
    if kind == "dots":
        if len(rest) not in (2, 3):
            raise TargetSpecError(f"dot grid spec is dots:COLSxROWS:PITCH[:DIAMETER], got {spec!r}")
        cols, rows = _grid(rest[0], spec)
        pitch = parse_length(rest[1], "pitch")
        diameter = parse_length(rest[2], "diameter") if len(rest) == 3 else None
        if diameter is not None and diameter >= pitch:
            raise TargetSpecError(f"dot diameter {diameter:g} must be smaller than the pitch {pitch:g}")
        return DotGrid(cols, rows, pitch, diameter)
    # --- linegrid (Echigo's three-face line-grid object; grammar in sightline.targets.linegrid) ---
    if kind == "linegrid":
        from sightline.targets.linegrid import parse_linegrid

        return parse_linegrid(spec, rest)
    # --- end linegrid ---
    # --- concentric (Liu et al.'s concentric circles with orthogonal diameters; sightline.targets.concentric) ---
    if kind == "concentric":
        from sightline.targets.concentric import parse_concentric

        return parse_concentric(spec, rest)
    # --- end concentric ---
    # --- charuco (chessboard with ArUco markers; sightline.targets.charuco) ---
    if kind == "charuco":
        from sightline.targets.charuco import parse_charuco

        return parse_charuco(spec, rest, parse_length, _grid)
    # --- end charuco ---
    # --- circle grids (OpenCV's findCirclesGrid layouts; sightline.targets.circlegrid) ---
    if kind in ("circles", "acircles"):
        from sightline.targets.circlegrid import parse_circle_grid

        return parse_circle_grid(spec, kind, rest, parse_length, _grid)
    # --- end circle grids ---
    raise TargetSpecError(f"unknown target kind {kind!r} in {spec!r}; known: checkerboard, dots, linegrid, "
                          "concentric, charuco, circles, acircles")


@checked(d="dict")
def target_from_dict(d: dict):
    """Rebuild a target from its ``to_dict()`` form (as stored in observation files)."""
    try:
        kind = d["kind"]
        if kind == "checkerboard":
            return Checkerboard(int(d["cols"]), int(d["rows"]), float(d["square"]), d.get("unit", "mm"))
        if kind == "dots":
            return DotGrid(int(d["cols"]), int(d["rows"]), float(d["pitch"]),
                           float(d["diameter"]) if d.get("diameter") is not None else None, d.get("unit", "mm"))
        if kind == "charuco":
            from sightline.targets.charuco import charuco_from_dict

            return charuco_from_dict(d)
        if kind == "circlegrid":
            from sightline.targets.circlegrid import circle_grid_from_dict

            return circle_grid_from_dict(d)
        if kind == "concentric":
            from sightline.targets.concentric import ConcentricTarget

            return ConcentricTarget(tuple(float(r) for r in d["radii"]), d.get("width"), d.get("diameters"),
                                    d.get("unit", "mm"))
    except (KeyError, TypeError, ValueError) as exc:
        raise TargetSpecError(f"malformed target description {d!r}: {exc}") from None
    raise TargetSpecError(f"unknown target kind {d.get('kind')!r}")
