"""The multi-plane line-grid object of Echigo's method (three faces carrying parallel lines).

World frame = target frame. The object is a box corner: up to three square plates lying in the
coordinate planes through the origin,

=====  =====================  ===================  ==========================================
face   plane                  in-plane coords      lines drawn on it
=====  =====================  ===================  ==========================================
``xy``  ``Z = 0``              ``(X, Y)``           parallel to X at ``Y = p``, parallel to Y at ``X = p``
``yz``  ``X = 0``              ``(Y, Z)``           parallel to Y at ``Z = p``, parallel to Z at ``Y = p``
``xz``  ``Y = 0``              ``(X, Z)``           parallel to X at ``Z = p``, parallel to Z at ``X = p``
=====  =====================  ===================  ==========================================

where ``p`` runs over the face's line positions. Each plate is the square ``[0, size]²`` of its
plane; every line spans the whole plate. The lines parallel to one world axis form one *family*
(the lines parallel to Y on the ``xy`` and the ``yz`` face are one family: same vanishing point).
Lines are drawn dark (reflectance 0) on white (1), ``width`` wide.

Spec (CLI.md)::

    linegrid:FACE=PITCHxN[+OFFSET][,FACE=...][:SIZE][:WIDTH]

``FACE`` is ``xy``, ``yz`` or ``xz``; its lines sit at ``OFFSET + PITCH·k`` for ``k = 1 … N``
(``OFFSET`` default 0); ``SIZE`` (default: last line + ``PITCH``, per face) is the plate side;
``WIDTH`` (default ``PITCH / 10``) the drawn line width. Lengths take a unit suffix (default mm).
The paper's simulation object is ``linegrid:xy=10x5,yz=10x5`` (lines at 10 … 50 mm, plates 60 mm).

A symmetric object (both faces with the same positions) cannot tell its X from its Z family in an
image (a half turn about the axis ``(1, 0, 1)`` maps it onto itself); give the faces different
offsets (``yz=10x5+5``) when the families are to be found from an image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: world direction of each family
AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
#: face -> (its two in-plane axes, the axis of its normal)
FACE_AXES = {"xy": ("x", "y", "z"), "yz": ("y", "z", "x"), "xz": ("x", "z", "y")}
_INDEX = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Face:
    """One plate: ``name`` in ``xy``, ``yz``, ``xz``; line ``positions`` (mm); plate ``size`` (mm)."""

    name: str
    positions: tuple[float, ...]
    size: float

    @property
    def axes(self) -> tuple[str, str]:
        a, b, _ = FACE_AXES[self.name]
        return a, b

    @property
    def normal_axis(self) -> str:
        return FACE_AXES[self.name][2]

    @property
    def normal(self) -> np.ndarray:
        return AXES[self.normal_axis].copy()

    def to_world(self, a, b) -> np.ndarray:
        """World points (..., 3) of in-plane coordinates (a, b) (the face's first and second axis)."""
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        P = np.zeros(np.broadcast_shapes(a.shape, b.shape) + (3,))
        ia, ib = (_INDEX[k] for k in self.axes)
        P[..., ia] = a
        P[..., ib] = b
        return P


@dataclass(frozen=True)
class GridLine:
    """One drawn line: its id, family (world axis it is parallel to), face, position, endpoints."""

    id: int
    family: str
    face: str
    position: float        #: the coordinate fixed along the line (the other in-plane axis)
    p0: np.ndarray         #: world endpoint at the plate edge (coordinate 0 along the line)
    p1: np.ndarray         #: world endpoint at coordinate ``size`` along the line

    @property
    def direction(self) -> np.ndarray:
        return AXES[self.family].copy()


@dataclass(frozen=True)
class LineGrid:
    """The line-grid object: one to three faces, line width ``width`` (mm)."""

    faces: tuple[Face, ...]
    width: float
    unit: str = "mm"

    kind = "linegrid"

    def __post_init__(self):
        names = [f.name for f in self.faces]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate faces in {names}")

    # -------------------------------------------------------------- structure
    def face(self, name: str) -> Face:
        for f in self.faces:
            if f.name == name:
                return f
        raise KeyError(name)

    @property
    def families(self) -> tuple[str, ...]:
        """World axes with lines parallel to them, in x, y, z order."""
        fam = {a for f in self.faces for a in f.axes}
        return tuple(k for k in "xyz" if k in fam)

    def lines(self) -> tuple[GridLine, ...]:
        """Every drawn line. Ids run face by face, first family then second, by position."""
        out = []
        for f in self.faces:
            a, b = f.axes
            for fam, other in ((a, b), (b, a)):
                for p in f.positions:
                    # a line parallel to `fam` at `other = p`
                    if fam == a:
                        p0, p1 = f.to_world(0.0, p), f.to_world(f.size, p)
                    else:
                        p0, p1 = f.to_world(p, 0.0), f.to_world(p, f.size)
                    out.append(GridLine(len(out), fam, f.name, float(p), p0, p1))
        return tuple(out)

    def intersections(self):
        """Grid intersections on every face: (points (N, 3), line id pairs (N, 2), face names (N,))."""
        lines = self.lines()
        pts, pairs, faces = [], [], []
        for f in self.faces:
            a, b = f.axes
            la = [l for l in lines if l.face == f.name and l.family == a]   # parallel to a, at b = pos
            lb = [l for l in lines if l.face == f.name and l.family == b]   # parallel to b, at a = pos
            for l1 in la:
                for l2 in lb:
                    pts.append(f.to_world(l2.position, l1.position))
                    pairs.append((l1.id, l2.id))
                    faces.append(f.name)
        return np.array(pts).reshape(-1, 3), np.array(pairs, int).reshape(-1, 2), tuple(faces)

    # -------------------------------------------------------------- rendering
    def color_on_face(self, name: str, a, b) -> np.ndarray:
        """Reflectance (0 line, 1 plate) at in-plane coordinates (a, b) of a face; NaN off the plate."""
        f = self.face(name)
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        on = (a >= 0) & (a <= f.size) & (b >= 0) & (b <= f.size)
        pos = np.asarray(f.positions, float)
        h = 0.5 * self.width
        dark = np.zeros(a.shape, bool)
        for p in pos:
            dark |= (np.abs(a - p) <= h) | (np.abs(b - p) <= h)
        return np.where(on, np.where(dark, 0.0, 1.0), np.nan)

    # -------------------------------------------------------------- files
    def to_dict(self) -> dict:
        return {"kind": "linegrid", "width": float(self.width), "unit": self.unit,
                "faces": [{"name": f.name, "positions": [float(p) for p in f.positions], "size": float(f.size)}
                          for f in self.faces]}

    @classmethod
    def from_dict(cls, d: dict) -> "LineGrid":
        return cls(tuple(Face(str(f["name"]), tuple(float(p) for p in f["positions"]), float(f["size"]))
                         for f in d["faces"]), float(d["width"]), d.get("unit", "mm"))

    def spec(self) -> str:
        parts = []
        for f in self.faces:
            p = np.asarray(f.positions)
            pitch = p[1] - p[0] if len(p) > 1 else p[0]
            off = p[0] - pitch
            regular = len(p) >= 1 and np.allclose(p, off + pitch * np.arange(1, len(p) + 1))
            if not regular:
                raise ValueError("irregular line positions have no spec string; use to_dict()")
            parts.append(f"{f.name}={pitch:g}x{len(p)}" + (f"+{off:g}" if abs(off) > 0 else ""))
        defaults = all(abs(f.size - (2 * f.positions[-1] - f.positions[-2])) < 1e-9 for f in self.faces)
        sizes = {round(f.size, 9) for f in self.faces}
        if defaults:
            size = ""
        elif len(sizes) == 1:
            size = f"{sizes.pop():g}"
        else:
            raise ValueError("faces of different non-default sizes have no spec string; use to_dict()")
        return "linegrid:" + ",".join(parts) + f":{size}:{self.width:g}"


def parse_linegrid(spec: str, rest: list[str]) -> LineGrid:
    """Parse the part after ``linegrid:`` (see the module docstring); raises TargetSpecError."""
    import re

    from sightline.errors import TargetSpecError
    from sightline.targets.units import parse_length

    usage = "linegrid:FACE=PITCHxN[+OFFSET][,FACE=...][:SIZE][:WIDTH], e.g. linegrid:xy=10x5,yz=10x5"
    if not rest or not rest[0].strip() or len(rest) > 3:
        raise TargetSpecError(f"line-grid spec is {usage}; got {spec!r}")
    faces = []
    pitches = []
    for part in rest[0].split(","):
        m = re.fullmatch(r"\s*(xy|yz|xz)\s*=\s*([^x×]+)\s*[x×]\s*(\d+)\s*(?:\+\s*(.+?))?\s*", part.lower())
        if not m:
            raise TargetSpecError(f"bad face {part!r} in {spec!r}; expected FACE=PITCHxN[+OFFSET] with FACE "
                                  f"xy, yz or xz, e.g. xy=10x5")
        name, pitch, n = m.group(1), parse_length(m.group(2), "line pitch"), int(m.group(3))
        off = parse_length(m.group(4), "line offset") if m.group(4) else 0.0
        if n < 2:
            raise TargetSpecError(f"face {name} needs at least 2 lines per family, got {n} in {spec!r}")
        faces.append((name, tuple(off + pitch * k for k in range(1, n + 1)), pitch))
        pitches.append(pitch)
    names = [f[0] for f in faces]
    if len(set(names)) != len(names):
        raise TargetSpecError(f"face given twice in {spec!r}")
    size = parse_length(rest[1], "plate size") if len(rest) >= 2 and rest[1].strip() else None
    width = parse_length(rest[2], "line width") if len(rest) == 3 and rest[2].strip() else min(pitches) / 10
    out = []
    for name, pos, pitch in faces:
        s = size if size is not None else pos[-1] + pitch
        if pos[-1] + width / 2 >= s:
            raise TargetSpecError(f"face {name}: lines up to {pos[-1]:g} do not fit on a {s:g} plate in {spec!r}")
        out.append(Face(name, pos, s))
    if width >= min(pitches):
        raise TargetSpecError(f"line width {width:g} must be smaller than the pitch in {spec!r}")
    fams = {a for f in out for a in f.axes}
    if len(fams) < 3:
        raise TargetSpecError(f"{spec!r} has line families {sorted(fams)} only; Echigo's method needs all three "
                              "(use two or three faces, e.g. xy and yz)")
    order = {"xy": 0, "yz": 1, "xz": 2}
    return LineGrid(tuple(sorted(out, key=lambda f: order[f.name])), width)
