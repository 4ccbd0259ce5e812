"""The concentric-circle target of Liu et al. 2018: circles with one pair of orthogonal diameters.

Target frame: origin at the common center ``O``; ``x`` along the diameter ``AB`` (``A`` on +x),
``y`` along the diameter ``CD`` (``C`` on +y), ``z = x × y`` into the target (a camera that sees
the printed side has ``t_z > 0``, as for every planar target, docs/conventions.md). Lengths in the
target unit (mm).

Drawn dark (reflectance 0) on white (1): every circle of radius ``R_k`` as a ring of width ``width``
centred on the radius, and the two diameters as bars of the same width through ``O`` along ``x``
and ``y``, each reaching ``±diameters`` (default: the largest radius).

Features (ids, :meth:`ConcentricTarget.points`): id 0 is the center ``O``; circle ``k`` (radii in
increasing order, ``k = 0 … n−1``) has ids ``1 + 4k + j`` for ``j = 0 … 3`` at
``A_k = (R_k, 0)``, ``B_k = (−R_k, 0)``, ``C_k = (0, R_k)``, ``D_k = (0, −R_k)`` — the crossings of
the diameter centre lines with the ring centre lines.

The pattern is symmetric under rotations by 90° about ``O`` (and mirror images): an image alone
cannot tell ``A`` from ``C``. Detection picks the labelling whose +x axis points most nearly
along the image's +u (sightline.detect.concentric); every such labelling is a valid pose of the same
plane, which is all the light-plane calibration needs.

Spec (CLI.md)::

    concentric:R1,R2,...[:DIAMETERS][:width=W]

``R1,R2,...`` the radii (any order, distinct, positive); ``DIAMETERS`` the half-length of the
diameter bars (default the largest radius); ``width=W`` the drawn line width (default
``min(R1, min spacing) / 20``). Lengths take a unit suffix (default mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ConcentricTarget:
    """Concentric circles of ``radii`` with two orthogonal diameters (see the module docstring)."""

    radii: tuple[float, ...]
    width: float | None = None
    diameters: float | None = None
    unit: str = "mm"

    kind = "concentric"

    def __post_init__(self):
        r = tuple(sorted(float(x) for x in self.radii))
        object.__setattr__(self, "radii", r)
        from sightline.errors import TargetSpecError

        if len(r) < 1 or r[0] <= 0 or len(set(r)) != len(r):
            raise TargetSpecError(f"concentric target needs distinct positive radii, got {self.radii!r}")
        w = self.line_width
        gaps = np.diff((0.0,) + r)
        if w <= 0 or w >= gaps.min():
            raise TargetSpecError(f"line width {w:g} must be positive and below the smallest ring spacing "
                                  f"{gaps.min():g}")
        if self.diameters is not None and self.diameters < r[-1]:
            raise TargetSpecError(f"the diameters ({self.diameters:g}) must reach the largest circle ({r[-1]:g})")
        # store the resolved defaults, so equal targets compare equal however they were written
        object.__setattr__(self, "width", float(w))
        object.__setattr__(self, "diameters", float(self.diameters if self.diameters is not None else r[-1]))

    # ------------------------------------------------------------------ geometry
    @property
    def line_width(self) -> float:
        """Drawn line width (target unit)."""
        if self.width is not None:
            return float(self.width)
        r = np.asarray(self.radii)
        return float(min(r[0], np.diff(r).min() if len(r) > 1 else r[0]) / 20.0)

    @property
    def diameter_extent(self) -> float:
        """Half-length of the diameter bars (target unit)."""
        return float(self.diameters) if self.diameters is not None else float(self.radii[-1])

    @property
    def n_circles(self) -> int:
        return len(self.radii)

    @property
    def n_features(self) -> int:
        return 1 + 4 * self.n_circles

    @property
    def ids(self) -> np.ndarray:
        return np.arange(self.n_features)

    def points(self, ids=None) -> np.ndarray:
        """Target-frame points (N, 3) of the features ``ids`` (default all; see the module docstring)."""
        ids = self.ids if ids is None else np.asarray(ids, dtype=int)
        out = np.zeros((len(ids), 3))
        k, j = np.divmod(np.maximum(ids - 1, 0), 4)
        R = np.asarray(self.radii)[np.minimum(k, self.n_circles - 1)]
        dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        out[:, :2] = R[:, None] * dirs[j]
        out[ids == 0] = 0.0
        return out

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the printed area (a white margin of 10 % around the pattern)."""
        e = 1.1 * max(self.radii[-1], self.diameter_extent) + self.line_width
        return (-e, e, -e, e)

    def color(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reflectance (0 black, 1 white) at target-frame (x, y)."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        h = 0.5 * self.line_width
        rho = np.hypot(x, y)
        dark = np.zeros(np.broadcast(x, y).shape, bool)
        for R in self.radii:
            dark |= np.abs(rho - R) <= h
        L = self.diameter_extent
        dark |= (np.abs(y) <= h) & (np.abs(x) <= L)
        dark |= (np.abs(x) <= h) & (np.abs(y) <= L)
        return np.where(dark, 0.0, 1.0)

    # ------------------------------------------------------------------ description
    def to_dict(self) -> dict:
        return {"kind": "concentric", "radii": [float(r) for r in self.radii], "width": self.line_width,
                "diameters": self.diameter_extent, "unit": self.unit}

    def spec(self) -> str:
        radii = ",".join(f"{r:g}" for r in self.radii)
        return f"concentric:{radii}:{self.diameter_extent:g}:width={self.line_width:g}"


def parse_concentric(spec: str, rest: list[str]) -> ConcentricTarget:
    """Parse the part after ``concentric:`` (module docstring); raises TargetSpecError."""
    from sightline.errors import TargetSpecError
    from sightline.targets.units import parse_length

    usage = "concentric:R1,R2,...[:DIAMETERS][:width=W], e.g. concentric:20,40,60,80"
    if not rest or not rest[0].strip() or len(rest) > 3:
        raise TargetSpecError(f"concentric spec is {usage}; got {spec!r}")
    radii = [parse_length(r, "radius") for r in rest[0].split(",") if r.strip()]
    if not radii:
        raise TargetSpecError(f"concentric spec needs at least one radius: {usage}; got {spec!r}")
    diameters = width = None
    for part in rest[1:]:
        p = part.strip()
        if p.lower().startswith("width="):
            width = parse_length(p[6:], "line width")
        elif p:
            if diameters is not None:
                raise TargetSpecError(f"DIAMETERS given twice in {spec!r}; {usage}")
            diameters = parse_length(p, "diameter half-length")
    return ConcentricTarget(tuple(radii), width, diameters)
