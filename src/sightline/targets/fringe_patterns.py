"""The projector's target: fringe patterns (phase shifting + complementary Gray code) as functions.

A :class:`PatternSet` is what a fringe projector shows — the projector's calibration target, as a
dot grid is a camera's. For each projector direction ``d`` in ``("x", "y")``:

* ``phase_d_KK`` — N-step phase shifting (N ≥ 3), ``I_k = ½ + ½ cos(θ − δ_k)`` with
  ``θ = 2π (c + ½) / P``, ``δ_k = 2π k / N``, ``c`` the projector coordinate (px, pixel-center origin)
  and ``P`` the fringe period (px);
* ``gray_d_BB`` — complementary Gray code: ``n + 1`` bits (MSB first) of the Gray code of the
  half-period stripe index ``j = ⌊2 (c + ½) / P⌋``, ``n = ⌈log2 ⌈size / P⌉⌉``;

plus ``white``, ``black`` and optionally ``gamma`` (grey bands for the response check). Decoding is
in :mod:`sightline.detect.fringe`; the manifest file (``sightline.patterns/1``) is
:meth:`PatternSet.to_dict` / :meth:`PatternSet.from_dict`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sightline.errors import SightlineError

SCHEMA = "sightline.patterns/1"
DIRECTIONS = ("x", "y")


def gray_encode(j):
    """Gray code of non-negative integers.

    Parameters
    ----------
    j : array_like of non-negative integers.

    Returns
    -------
    int64 array, ``j ^ (j >> 1)``.
    """
    j = np.asarray(j, dtype=np.int64)
    return j ^ (j >> 1)


def gray_decode_bits(bits):
    """Integers from their Gray-code bits.

    Parameters
    ----------
    bits : sequence of equal-shape bool arrays, most significant bit first.

    Returns
    -------
    int32 array of the decoded integers.
    """
    b = None
    value = None
    for g in bits:
        g = np.asarray(g, dtype=bool)
        b = g if b is None else (b ^ g)
        value = b.astype(np.int32) if value is None else (value << 1) | b
    return value


@lru_cache(maxsize=32)
def gray_tables(nb: int):
    """Lookup tables of the complementary Gray code, for decoding.

    Parameters
    ----------
    nb : Gray bits of one direction (``PatternSet.gray_bits``).

    Returns
    -------
    jt : (2**nb,) int32, packed code (nb bits, MSB first) → half-period stripe index ``j``.
    k1t : (2**nb,) int32, packed code → period index ``k1`` (the first nb − 1 bits).
    """
    g = np.arange(1 << nb, dtype=np.int64)
    jt = gray_decode_bits([(g >> (nb - 1 - i)) & 1 for i in range(nb)]).astype(np.int32)
    k1t = gray_decode_bits([(g >> (nb - 1 - i)) & 1 for i in range(nb - 1)]).astype(np.int32)
    return jt, k1t


@dataclass(frozen=True)
class PatternSet:
    """The frames to project: phase shifting + complementary Gray code in both directions.

    Parameters
    ----------
    width, height : projector image size (px).
    steps : phase steps N (≥ 3).
    period : fringe period P (projector px, ≥ 4) — the same in both directions.
    directions : which projector coordinates to code, a subset of ``("x", "y")``.
    gamma_levels : number of grey bands of the response-check frame ``gamma`` (0: none).
    """

    width: int
    height: int
    steps: int = 4
    period: float = 16.0
    directions: tuple[str, ...] = DIRECTIONS
    gamma_levels: int = 16

    def __post_init__(self):
        if int(self.steps) < 3:
            raise SightlineError(f"phase shifting needs at least 3 steps, got {self.steps}")
        if not (self.width >= 8 and self.height >= 8):
            raise SightlineError(f"projector size must be at least 8x8, got {self.width}x{self.height}")
        if not self.period >= 4:
            raise SightlineError(f"fringe period must be at least 4 px, got {self.period}")
        dirs = tuple(self.directions)
        if not dirs or any(d not in DIRECTIONS for d in dirs) or len(set(dirs)) != len(dirs):
            raise SightlineError(f"directions must be a non-empty subset of x, y; got {dirs}")
        if self.gamma_levels < 0 or self.gamma_levels == 1:
            raise SightlineError(f"gamma_levels must be 0 or ≥ 2, got {self.gamma_levels}")
        object.__setattr__(self, "directions", dirs)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "steps", int(self.steps))
        object.__setattr__(self, "period", float(self.period))

    # ------------------------------------------------------------------ layout
    def size(self, d: str) -> int:
        """Projector size along a direction.

        Parameters
        ----------
        d : ``"x"`` (width) or ``"y"`` (height).

        Returns
        -------
        int : px.
        """
        return self.width if d == "x" else self.height

    def gray_bits(self, d: str) -> int:
        """Number of Gray frames in a direction.

        Parameters
        ----------
        d : ``"x"`` or ``"y"``.

        Returns
        -------
        int : n + 1 (n for the period index, one complementary).
        """
        n_periods = int(np.ceil(self.size(d) / self.period))
        return max(1, int(np.ceil(np.log2(max(n_periods, 2))))) + 1

    def deltas(self) -> np.ndarray:
        """The phase shifts.

        Returns
        -------
        (N,) ``δ_k = 2π k / N``.
        """
        return 2 * np.pi * np.arange(self.steps) / self.steps

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Every frame, in projection order: white, black, per direction the phase then the Gray frames, gamma."""
        names = ["white", "black"]
        for d in self.directions:
            names += [f"phase_{d}_{k:02d}" for k in range(self.steps)]
            names += [f"gray_{d}_{b:02d}" for b in range(self.gray_bits(d))]
        if self.gamma_levels:
            names.append("gamma")
        return tuple(names)

    def gamma_values(self) -> np.ndarray:
        """The grey levels of the response-check bands.

        Returns
        -------
        (gamma_levels,) levels 0..1, left to right.
        """
        return np.linspace(0.0, 1.0, self.gamma_levels) if self.gamma_levels else np.zeros(0)

    # ------------------------------------------------------------------ the patterns as functions
    def value(self, name: str, u, v) -> np.ndarray:
        """Projected intensity of a frame at continuous projector coordinates.

        This is the pattern itself (an ideal projector); :meth:`image` samples it at the pixel centers.

        Parameters
        ----------
        name : a frame of :attr:`frame_names`.
        u, v : projector coordinates (px), broadcastable arrays.

        Returns
        -------
        float64 array of intensities in 0..1.

        Raises
        ------
        SightlineError : an unknown frame.
        """
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        shape = np.broadcast_shapes(u.shape, v.shape)
        if name == "white":
            return np.ones(shape)
        if name == "black":
            return np.zeros(shape)
        if name == "gamma":
            if not self.gamma_levels:
                raise SightlineError("this pattern set has no gamma frame")
            band = np.clip(np.floor((u + 0.5) / self.width * self.gamma_levels), 0, self.gamma_levels - 1)
            return np.broadcast_to(self.gamma_values()[band.astype(int)], shape).copy()
        try:
            kind, d, idx = name.split("_")
            idx = int(idx)
        except ValueError:
            raise SightlineError(f"unknown pattern frame {name!r}; known: {', '.join(self.frame_names)}") from None
        if d not in self.directions or kind not in ("phase", "gray"):
            raise SightlineError(f"unknown pattern frame {name!r}; known: {', '.join(self.frame_names)}")
        c = np.broadcast_to(u if d == "x" else v, shape)
        if kind == "phase":
            if not 0 <= idx < self.steps:
                raise SightlineError(f"unknown pattern frame {name!r}")
            theta = 2 * np.pi * (c + 0.5) / self.period
            return 0.5 + 0.5 * np.cos(theta - self.deltas()[idx])
        nb = self.gray_bits(d)
        if not 0 <= idx < nb:
            raise SightlineError(f"unknown pattern frame {name!r}")
        j = np.floor(2.0 * (c + 0.5) / self.period).astype(np.int64)
        g = gray_encode(np.maximum(j, 0))
        return ((g >> (nb - 1 - idx)) & 1).astype(float)

    def image(self, name: str, dtype=np.uint8) -> np.ndarray:
        """A frame as an image sampled at the projector pixel centers.

        Parameters
        ----------
        name : a frame of :attr:`frame_names`.
        dtype : uint8 (0..255), uint16 (0..65535) or a float type (0..1).

        Returns
        -------
        (height, width) array.
        """
        u = np.arange(self.width, dtype=float)[None, :]
        v = np.arange(self.height, dtype=float)[:, None]
        val = self.value(name, u, v)
        dtype = np.dtype(dtype)
        if dtype == np.uint8:
            return np.rint(255 * val).astype(np.uint8)
        if dtype == np.uint16:
            return np.rint(65535 * val).astype(np.uint16)
        return val.astype(dtype)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """The pattern manifest (``sightline.patterns/1``).

        Returns
        -------
        dict
        """
        return {"schema": SCHEMA, "width": self.width, "height": self.height, "steps": self.steps,
                "period": self.period, "directions": list(self.directions), "gamma_levels": self.gamma_levels,
                "gray_bits": {d: self.gray_bits(d) for d in self.directions}, "frames": list(self.frame_names),
                "coding": "phase I_k = 1/2 + 1/2 cos(2 pi (c + 1/2)/period - 2 pi k/steps); complementary Gray "
                          "code of j = floor(2 (c + 1/2)/period), MSB first; pixel-center origin"}

    @classmethod
    def from_dict(cls, d: dict) -> "PatternSet":
        """Read a pattern manifest written by :meth:`to_dict`.

        Parameters
        ----------
        d : the manifest.

        Returns
        -------
        :class:`PatternSet`

        Raises
        ------
        FileFormatError : not a pattern manifest, or malformed.
        """
        from sightline.errors import FileFormatError

        if d.get("schema") != SCHEMA:
            raise FileFormatError(f"not a pattern manifest (schema {d.get('schema')!r}, expected {SCHEMA!r})")
        try:
            return cls(int(d["width"]), int(d["height"]), int(d["steps"]), float(d["period"]),
                       tuple(d.get("directions", DIRECTIONS)), int(d.get("gamma_levels", 0)))
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"malformed pattern manifest: {exc}") from None


__all__ = ["SCHEMA", "DIRECTIONS", "PatternSet", "gray_encode", "gray_decode_bits", "gray_tables"]
