"""ChArUco boards: a chessboard with ArUco markers in its white squares (OpenCV's ``CharucoBoard``).

Spec (CLI.md, "Target specs"): ``charuco:CxR:SQUARE:MARKER:DICT[:legacy]`` — ``C × R`` squares,
the square and marker side lengths, an OpenCV ArUco dictionary name (``DICT_4X4_50``, the
``DICT_`` prefix optional, any case) and ``legacy`` for boards printed with OpenCV's pre-4.6
pattern (``CharucoBoard.setLegacyPattern``).

Features are the ``(C - 1) × (R - 1)`` inner chessboard corners, with OpenCV's ids: row by row
of the board image, ``id = row * (C - 1) + col``. Target frame as for the other planar targets
(:mod:`sightline.targets.planar`): origin at corner 0, x along the columns, y along the rows
(down the board image), z into the board, spacing = the square size. OpenCV's own board frame
has its origin at the board's outer top-left corner, one square before corner 0 in x and y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import TargetSpecError
from sightline.targets.planar import _Grid

#: OpenCV's predefined ArUco dictionaries, by name (``cv2.aruco.DICT_*``)
DICTIONARIES = ("DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000", "DICT_5X5_50", "DICT_5X5_100",
                "DICT_5X5_250", "DICT_5X5_1000", "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
                "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000", "DICT_ARUCO_ORIGINAL",
                "DICT_APRILTAG_16H5", "DICT_APRILTAG_25H9", "DICT_APRILTAG_36H10", "DICT_APRILTAG_36H11",
                "DICT_ARUCO_MIP_36H12")


def dictionary_name(text: str) -> str:
    """Canonical OpenCV dictionary name (``"4x4_50"`` → ``"DICT_4X4_50"``).

    Raises
    ------
    TargetSpecError
        Not one of :data:`DICTIONARIES`.
    """
    name = str(text).strip().upper()
    if not name.startswith("DICT_"):
        name = "DICT_" + name
    if name not in DICTIONARIES:
        raise TargetSpecError(f"unknown ArUco dictionary {text!r}; known: {', '.join(DICTIONARIES)}")
    return name


def _dictionary_size(name: str) -> int:
    """Number of markers in a dictionary (the trailing number, or the fixed size of the named ones)."""
    fixed = {"DICT_ARUCO_ORIGINAL": 1024, "DICT_APRILTAG_16H5": 30, "DICT_APRILTAG_25H9": 35,
             "DICT_APRILTAG_36H10": 2320, "DICT_APRILTAG_36H11": 587, "DICT_ARUCO_MIP_36H12": 250}
    return fixed.get(name) or int(name.rsplit("_", 1)[1])


@dataclass(frozen=True)
class Charuco(_Grid):
    """A ChArUco board of ``squares_x × squares_y`` squares (module docstring).

    Parameters
    ----------
    squares_x, squares_y : int
        Squares along the board's x (columns) and y (rows); at least 3 each.
    square, marker : float
        Side lengths of a square and of a marker (``0 < marker < square``), in ``unit``.
    dictionary : str
        OpenCV ArUco dictionary name (:data:`DICTIONARIES`).
    legacy : bool
        OpenCV's pre-4.6 pattern (``setLegacyPattern(True)``).
    unit : str
        Length unit.
    """

    squares_x: int
    squares_y: int
    square: float
    marker: float
    dictionary: str = "DICT_4X4_50"
    legacy: bool = False
    unit: str = "mm"

    kind = "charuco"

    def __post_init__(self):
        if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool)
                   for n in (self.squares_x, self.squares_y)):
            raise TargetSpecError(f"charuco squares must be whole numbers, got {self.squares_x!r}x{self.squares_y!r}")
        if self.squares_x < 3 or self.squares_y < 3:
            raise TargetSpecError(f"a ChArUco board needs at least 3x3 squares, got {self.squares_x}x{self.squares_y}")
        for what, v in (("square size", self.square), ("marker size", self.marker)):
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
                raise TargetSpecError(f"charuco {what} must be a positive length, got {v!r}")
        if self.marker >= self.square:
            raise TargetSpecError(f"charuco marker size {self.marker:g} must be smaller than the square size "
                                  f"{self.square:g}")
        object.__setattr__(self, "dictionary", dictionary_name(self.dictionary))
        object.__setattr__(self, "legacy", bool(self.legacy))
        need = (self.squares_x * self.squares_y) // 2
        if need > _dictionary_size(self.dictionary):
            raise TargetSpecError(f"a {self.squares_x}x{self.squares_y} ChArUco board needs {need} markers; "
                                  f"{self.dictionary} has {_dictionary_size(self.dictionary)}")

    @property
    def cols(self) -> int:
        """Inner corners along x (``squares_x - 1``)."""
        return self.squares_x - 1

    @property
    def rows(self) -> int:
        """Inner corners along y (``squares_y - 1``)."""
        return self.squares_y - 1

    @property
    def spacing(self) -> float:
        """Distance between neighbouring corners (the square side)."""
        return float(self.square)

    def opencv_board(self):
        """The equivalent ``cv2.aruco.CharucoBoard`` (lengths in this target's unit)."""
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard((int(self.squares_x), int(self.squares_y)), float(self.square),
                                       float(self.marker), d)
        board.setLegacyPattern(self.legacy)
        return board

    def color(self, x, y) -> np.ndarray:
        """Reflectance of the chessboard squares only (markers not drawn), white outside.

        The square colours follow OpenCV's board image; :mod:`sightline.synth` renders the full
        board (markers included) from OpenCV's ``generateImage``.
        """
        from sightline.targets.planar import Checkerboard

        cb = Checkerboard(self.cols, self.rows, self.square, self.unit)
        # OpenCV's non-legacy board has a black top-left square; so has Checkerboard's pattern
        return cb.color(np.asarray(x, float), np.asarray(y, float))

    def to_dict(self) -> dict:
        return {"kind": "charuco", "squares": [int(self.squares_x), int(self.squares_y)],
                "square": float(self.square), "marker": float(self.marker), "dictionary": self.dictionary,
                "legacy": self.legacy, "unit": self.unit}

    def spec(self) -> str:
        tail = ":legacy" if self.legacy else ""
        return (f"charuco:{self.squares_x}x{self.squares_y}:{self.square:g}{self.unit}:{self.marker:g}{self.unit}:"
                f"{self.dictionary}{tail}")


def parse_charuco(spec: str, rest: list[str], parse_length, grid) -> Charuco:
    """Parse the fields after ``charuco:`` (module docstring); ``parse_length``/``grid`` from targets.spec."""
    if len(rest) not in (4, 5):
        raise TargetSpecError(f"ChArUco spec is charuco:COLSxROWS:SQUARE:MARKER:DICT[:legacy] (squares, not inner "
                              f"corners), got {spec!r}")
    sx, sy = grid(rest[0], spec)
    square = parse_length(rest[1], "square size")
    marker = parse_length(rest[2], "marker size")
    legacy = False
    if len(rest) == 5:
        if rest[4].strip().lower() != "legacy":
            raise TargetSpecError(f"the last field of a ChArUco spec may only be 'legacy', got {rest[4]!r} in {spec!r}")
        legacy = True
    return Charuco(sx, sy, square, marker, dictionary_name(rest[3]), legacy)


def charuco_from_dict(d: dict) -> Charuco:
    """Rebuild a :class:`Charuco` from :meth:`Charuco.to_dict`."""
    sx, sy = d["squares"]
    return Charuco(int(sx), int(sy), float(d["square"]), float(d["marker"]), str(d["dictionary"]),
                   bool(d.get("legacy", False)), d.get("unit", "mm"))
