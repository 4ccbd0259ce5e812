"""Planar calibration targets: checkerboards and dot grids.

Target frame: origin at the first feature (inner corner / dot center with id 0), x along the
columns, y along the rows, z = 0 on the target plane, z pointing *into* the target (away from a
camera that sees the printed side, so poses have t_z > 0). Lengths in the target's unit.
Feature ids are row-major: ``id = row * cols + col``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import TargetSpecError


class _Grid:
    """Shared by the planar grids: ``cols × rows`` features at ``spacing``, row-major ids.

    Also the base of :class:`~sightline.targets.charuco.Charuco` and
    :class:`~sightline.targets.circlegrid.CircleGrid` (which bring their own ``__post_init__``); a grid whose
    rows are shifted overrides :meth:`_column_x`.
    """

    def __post_init__(self):
        # the same rules as the spec parser (targets/spec.py), so a target read from a file is checked too
        if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in (self.cols, self.rows)):
            raise TargetSpecError(f"{self.kind} cols and rows must be integers, got {self.cols!r}x{self.rows!r}")
        if self.cols < 2 or self.rows < 2:
            raise TargetSpecError(f"a grid target needs at least 2x2 features, got {self.cols}x{self.rows}")
        if isinstance(self.spacing, bool) or not isinstance(self.spacing, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(self.spacing) and self.spacing > 0):
            raise TargetSpecError(f"{self.kind} spacing must be a positive length, got {self.spacing!r}")

    @property
    def n_features(self) -> int:
        return self.cols * self.rows

    @property
    def ids(self) -> np.ndarray:
        return np.arange(self.n_features)

    def points(self, ids=None) -> np.ndarray:
        """3D target-frame feature points (inner corners / dot centers), shape (N, 3)."""
        ids = self.ids if ids is None else np.asarray(ids, dtype=int)
        r, c = np.divmod(ids, self.cols)
        return np.stack([self._column_x(r, c), r * self.spacing, np.zeros(len(ids))], axis=-1).astype(float)

    def _column_x(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Target-frame x of the features at rows ``r``, columns ``c`` (``c * spacing`` on a square grid)."""
        return c * self.spacing

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the printed area: one ``spacing`` beyond the outer features (a
        checkerboard's outer squares)."""
        s = self.spacing
        return (-s, self.cols * s, -s, self.rows * s)


@dataclass(frozen=True)
class Checkerboard(_Grid):
    """A checkerboard with ``cols × rows`` inner corners and square side ``square``."""

    cols: int
    rows: int
    square: float
    unit: str = "mm"

    kind = "checkerboard"

    @property
    def spacing(self) -> float:
        """Distance between neighbouring features (the square side)."""
        return self.square

    def color(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reflectance (0 black, 1 white) at target-frame (x, y); white outside the pattern.

        The square whose corner nearest the origin is (-square, -square) is black, so the
        pattern has (cols+1) × (rows+1) squares around the inner-corner grid.

        Parameters
        ----------
        x, y : array_like
            Target-frame coordinates (broadcast together).

        Returns
        -------
        ndarray
            0.0 or 1.0 at each point (white also for NaN and infinite coordinates).
        """
        s = self.square
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        k = np.divide(x, s, out=np.empty(x.shape))
        j = np.divide(y, s, out=np.empty(x.shape))
        with np.errstate(invalid="ignore"):           # inf - inf far off the board (white there)
            k = np.floor(k, out=k)
            k += np.floor(j, out=j)                 # i + j: small exact integers inside
            # white where i + j is odd: its parity (i + j) - 2 floor((i + j) / 2) is the reflectance
            j = np.floor(np.multiply(k, 0.5, out=j), out=j)
            k -= np.add(j, j, out=j)
        inside = x >= -s
        inside &= x < self.cols * s
        inside &= y >= -s
        inside &= y < self.rows * s
        np.copyto(k, 1.0, where=~inside)            # outside: white
        return k

    def to_dict(self) -> dict:
        return {"kind": "checkerboard", "cols": self.cols, "rows": self.rows,
                "square": float(self.square), "unit": self.unit}

    def spec(self) -> str:
        return f"checkerboard:{self.cols}x{self.rows}:{self.square:g}{self.unit}"


@dataclass(frozen=True)
class DotGrid(_Grid):
    """A grid of ``cols × rows`` circular dots at ``pitch``, of diameter ``diameter``."""

    cols: int
    rows: int
    pitch: float
    diameter: float | None = None
    unit: str = "mm"

    kind = "dots"

    @property
    def dot_diameter(self) -> float:
        return self.diameter if self.diameter is not None else 0.5 * self.pitch

    @property
    def spacing(self) -> float:
        """Distance between neighbouring features (the pitch)."""
        return self.pitch

    def color(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reflectance: black dots (0) on white (1).

        Parameters
        ----------
        x : array_like
            Target-frame x of the points.
        y : array_like
            Their y (broadcast with ``x``).

        Returns
        -------
        ndarray
            0.0 inside a dot, 1.0 elsewhere (and for NaN coordinates).
        """
        p = self.pitch
        # (x - c p)² + (y - r p)², c and r the nearest column and row, evaluated in place
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        d2 = None
        for v, n in ((x, self.cols), (y, self.rows)):
            d = np.divide(v, p, out=np.empty(v.shape))
            np.rint(d, out=d)
            np.clip(d, 0, n - 1, out=d)
            d *= p
            d = np.square(np.subtract(v, d, out=d), out=d)
            d2 = d if d2 is None else np.add(d2, d, out=d2)
        # white where not within the dot (NaN: white)
        return np.logical_not(d2 <= (0.5 * self.dot_diameter) ** 2).astype(float)

    def to_dict(self) -> dict:
        return {"kind": "dots", "cols": self.cols, "rows": self.rows, "pitch": float(self.pitch),
                "diameter": float(self.dot_diameter), "unit": self.unit}

    def spec(self) -> str:
        return f"dots:{self.cols}x{self.rows}:{self.pitch:g}:{self.dot_diameter:g}{self.unit}"
