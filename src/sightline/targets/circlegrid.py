"""Circle grids as OpenCV's ``findCirclesGrid`` knows them: symmetric and asymmetric.

Specs (CLI.md, "Target specs"): ``circles:COLSxROWS:PITCH[:DIAMETER]`` (symmetric: circle
(row, col) at ``(col · pitch, row · pitch)``, as :class:`~sightline.targets.planar.DotGrid`) and
``acircles:COLSxROWS:PITCH[:DIAMETER]`` (asymmetric, OpenCV's layout: circle (row, col) at
``((2 col + row mod 2) · pitch, row · pitch)``, so circles of one row are 2 pitch apart and
neighbouring rows are offset by one pitch). Ids are row-major, ``row * cols + col``, the order in
which ``findCirclesGrid`` returns the centres for ``patternSize = (cols, rows)``. Black circles on
white; the diameter defaults to half the nearest-neighbour distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import TargetSpecError
from sightline.targets.planar import DotGrid, _Grid


@dataclass(frozen=True)
class CircleGrid(_Grid):
    """A symmetric or asymmetric grid of ``cols × rows`` circles (module docstring).

    Parameters
    ----------
    cols, rows : int
        Circles per row and number of rows (at least 2 each).
    pitch : float
        The row spacing; circles of a row are ``pitch`` (symmetric) or ``2 pitch`` (asymmetric) apart.
    diameter : float, optional
        Circle diameter, below :attr:`nearest` (default: half of it).
    asymmetric : bool, default False
        OpenCV's asymmetric layout: every other row shifted by one pitch.
    unit : str, default "mm"
        The length unit of ``pitch`` and ``diameter``.
    """

    cols: int
    rows: int
    pitch: float
    diameter: float | None = None
    asymmetric: bool = False
    unit: str = "mm"

    kind = "circlegrid"

    def __post_init__(self):
        if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in (self.cols, self.rows)):
            raise TargetSpecError(f"circle grid cols and rows must be integers, got {self.cols!r}x{self.rows!r}")
        if self.cols < 2 or self.rows < 2:
            raise TargetSpecError(f"a circle grid needs at least 2x2 circles, got {self.cols}x{self.rows}")
        if not (np.isfinite(self.pitch) and self.pitch > 0):
            raise TargetSpecError(f"circle grid pitch must be a positive length, got {self.pitch!r}")
        if self.diameter is not None and not (np.isfinite(self.diameter) and 0 < self.diameter < self.nearest):
            raise TargetSpecError(f"circle diameter {self.diameter!r} must be positive and below the distance between "
                                  f"neighbouring circles ({self.nearest:g})")
        object.__setattr__(self, "asymmetric", bool(self.asymmetric))

    @property
    def nearest(self) -> float:
        """Distance between neighbouring circle centres."""
        return float(self.pitch * (np.sqrt(2.0) if self.asymmetric else 1.0))

    @property
    def dot_diameter(self) -> float:
        return float(self.diameter) if self.diameter is not None else 0.5 * self.nearest

    @property
    def spacing(self) -> float:
        return float(self.pitch)

    def _column_x(self, r, c):
        """Circle centre x: ``(2 col + row mod 2) · pitch`` on the asymmetric grid (module docstring)."""
        return (2 * c + r % 2) * self.pitch if self.asymmetric else c * self.pitch

    @property
    def extent(self) -> tuple[float, float, float, float]:
        p = self.pitch
        xmax = (2 * (self.cols - 1) + 1) * p if self.asymmetric else (self.cols - 1) * p
        return (-p, xmax + p, -p, (self.rows - 1) * p + p)

    def color(self, x, y) -> np.ndarray:
        """Reflectance: black circles (0) on white (1).

        Parameters
        ----------
        x, y : array_like
            Target coordinates (broadcast together).

        Returns
        -------
        ndarray
            0.0 within a circle of the nearest grid circles (the row of ``y`` and, asymmetric, its neighbours),
            1.0 elsewhere (and at NaN).
        """
        if not self.asymmetric:                  # the symmetric grid is a dot grid
            return np.asarray(DotGrid.color(self, x, y))
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        p = self.pitch
        inside = None
        r0 = np.round(y / p)
        xp = x / p
        lim = (0.5 * self.dot_diameter) ** 2
        for dr in (-1, 0, 1):                    # in place: the renderer calls it on big arrays
            r = np.asarray(r0 + dr)
            np.clip(r, 0, self.rows - 1, out=r)
            odd = r % 2
            cx = np.asarray(xp - odd)
            cx /= 2
            np.round(cx, out=cx)
            np.clip(cx, 0, self.cols - 1, out=cx)
            cx *= 2
            cx += odd
            cx *= p
            np.subtract(x, cx, out=cx)
            np.square(cx, out=cx)
            r *= p
            np.subtract(y, r, out=r)
            np.square(r, out=r)
            d2 = cx + r if cx.shape != r.shape else np.add(cx, r, out=cx)
            near = d2 <= lim                       # the nearest circle is within the radius: any candidate is
            inside = near if inside is None else inside | near
        return np.where(np.broadcast_to(inside, np.broadcast(x, y).shape), 0.0, 1.0)

    def to_dict(self) -> dict:
        return {"kind": "circlegrid", "cols": self.cols, "rows": self.rows, "pitch": float(self.pitch),
                "diameter": float(self.dot_diameter), "asymmetric": self.asymmetric, "unit": self.unit}

    def spec(self) -> str:
        name = "acircles" if self.asymmetric else "circles"
        return f"{name}:{self.cols}x{self.rows}:{self.pitch:g}:{self.dot_diameter:g}{self.unit}"


def parse_circle_grid(spec: str, kind: str, rest: list[str], parse_length, grid) -> CircleGrid:
    """Parse the fields after ``circles:`` / ``acircles:`` (module docstring)."""
    if len(rest) not in (2, 3):
        raise TargetSpecError(f"circle grid spec is {kind}:COLSxROWS:PITCH[:DIAMETER], got {spec!r}")
    cols, rows = grid(rest[0], spec)
    pitch = parse_length(rest[1], "pitch")
    diameter = parse_length(rest[2], "diameter") if len(rest) == 3 else None
    return CircleGrid(cols, rows, pitch, diameter, kind == "acircles")


def circle_grid_from_dict(d: dict) -> CircleGrid:
    """Rebuild a :class:`CircleGrid` from :meth:`CircleGrid.to_dict`."""
    return CircleGrid(int(d["cols"]), int(d["rows"]), float(d["pitch"]),
                      float(d["diameter"]) if d.get("diameter") is not None else None,
                      bool(d.get("asymmetric", False)), d.get("unit", "mm"))
