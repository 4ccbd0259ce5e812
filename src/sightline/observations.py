"""Observations: what detection produces and calibration consumes.

A view is one image: the ids of the target features found in it and their pixel positions
(pixel-center origin, x right, y down; see docs/conventions.md). ``Observations`` adds the target,
the image size and the images that were rejected (with the reason). The file form is
``sightline.observations/1`` (CLI.md); :mod:`sightline.io` reads and writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.errors import FileFormatError, ShapeError
from sightline.targets import target_from_dict

SCHEMA = "sightline.observations/1"


@dataclass(frozen=True)
class View:
    """Features found in one image: ``ids`` (n,) int and ``pixels`` (n, 2) float."""

    name: str
    ids: np.ndarray
    pixels: np.ndarray

    def __post_init__(self):
        ids = np.asarray(self.ids, dtype=int).reshape(-1)
        px = np.asarray(self.pixels, dtype=float)
        if px.ndim != 2 or px.shape[1] != 2 or px.shape[0] != ids.shape[0]:
            raise ShapeError(f"view {self.name!r}: pixels must be (n, 2) for {ids.shape[0]} ids, got {px.shape}")
        if len(np.unique(ids)) != len(ids):
            raise ShapeError(f"view {self.name!r}: feature ids repeat")
        ids.setflags(write=False)
        px = px.copy()
        px.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "pixels", px)

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Observations:
    """Detections over a set of images of one planar target."""

    target: object
    image_size: tuple[int, int]
    views: tuple[View, ...]
    rejected: tuple[tuple[str, str], ...] = field(default_factory=tuple)

    def __post_init__(self):
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        object.__setattr__(self, "views", tuple(self.views))
        object.__setattr__(self, "rejected", tuple((str(n), str(r)) for n, r in self.rejected))

    @property
    def n_views(self) -> int:
        return len(self.views)

    def stacked(self):
        """All views at once: (view index (N,), target points (N, 3), pixels (N, 2))."""
        idx = np.concatenate([np.full(len(v), i) for i, v in enumerate(self.views)]) if self.views else np.zeros(0, int)
        pts = np.concatenate([self.target.points(v.ids) for v in self.views]) if self.views else np.zeros((0, 3))
        px = np.concatenate([v.pixels for v in self.views]) if self.views else np.zeros((0, 2))
        return idx.astype(int), pts, px

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "target": self.target.to_dict(),
            "image_size": list(self.image_size),
            "views": [{"name": v.name, "ids": v.ids.tolist(), "pixels": v.pixels.tolist()} for v in self.views],
            "rejected": [{"name": n, "reason": r} for n, r in self.rejected],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Observations":
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            got = d.get("schema") if isinstance(d, dict) else type(d).__name__
            raise FileFormatError(f"not a {SCHEMA} file (schema: {got!r})")
        try:
            target = target_from_dict(d["target"])
            views = [View(v["name"], v["ids"], np.asarray(v["pixels"], float).reshape(-1, 2)) for v in d["views"]]
            rejected = [(r["name"], r["reason"]) for r in d.get("rejected", [])]
            return cls(target, tuple(d["image_size"]), tuple(views), tuple(rejected))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, FileFormatError):
                raise
            raise FileFormatError(f"malformed observations file: {exc}") from None
