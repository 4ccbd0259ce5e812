"""Observations: what detection produces and calibration consumes.

A view is one image: the ids of the target features found in it and their pixel positions
(pixel-center origin, x right, y down; see docs/conventions.md). ``Observations`` adds the target,
the image size and the images that were rejected (with the reason). The file form is
``sightline.observations/1`` (CLI.md); :mod:`sightline.io` reads and writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import chain

import numpy as np

from sightline.errors import FileFormatError, ShapeError
from sightline.targets import target_from_dict

SCHEMA = "sightline.observations/1"


@dataclass(frozen=True)
class View:
    """Features found in one image: ``ids`` (n,) int and ``pixels`` (n, 2) float.

    ``weights`` (n,) > 0, optional: the relative weight of each feature in calibration (e.g. a
    detector's confidence, or 1 / σ² of its position; its residual counts ``sqrt(w)`` times);
    None means every feature weighs 1.

    ``detection`` (optional, not compared): how the detector found the target in this image, e.g.
    ``{"finder": "sb", "refine": "sightline", "finder_rejections": [{"finder": "classic",
    "reason": ...}]}``; written to and read from the file's view entry as is.
    """

    name: str
    ids: np.ndarray
    pixels: np.ndarray
    weights: np.ndarray | None = None
    detection: dict | None = field(default=None, compare=False)

    def __post_init__(self):
        ids = np.asarray(self.ids, dtype=int).reshape(-1)
        px = np.asarray(self.pixels, dtype=float)
        if px.size == 0:
            px = px.reshape(0, 2)
        if px.ndim != 2 or px.shape[1] != 2 or px.shape[0] != ids.shape[0]:
            raise ShapeError(f"view {self.name!r}: pixels must be (n, 2) for {ids.shape[0]} ids, got {px.shape}")
        if len(np.unique(ids)) != len(ids):
            raise ShapeError(f"view {self.name!r}: feature ids repeat")
        if not np.all(np.isfinite(px)):
            raise ShapeError(f"view {self.name!r}: pixels must be finite numbers (NaN or infinity found)")
        ids.setflags(write=False)
        px = px.copy()
        px.setflags(write=False)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "pixels", px)
        if self.weights is not None:
            try:
                w = np.array(self.weights, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ShapeError(f"view {self.name!r}: weights must be numbers") from None
            if w.shape != ids.shape:
                raise ShapeError(f"view {self.name!r}: {w.size} weights for {ids.size} features (need one each)")
            if not np.all(np.isfinite(w) & (w > 0)):
                raise ShapeError(f"view {self.name!r}: weights must be finite and > 0")
            w.setflags(write=False)
            object.__setattr__(self, "weights", w)

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def _checked(cls, name, ids: np.ndarray, pixels: np.ndarray) -> "View":
        """A view from arrays already checked as ``__post_init__`` checks them (read-only int ids, (n, 2) float)."""
        v = object.__new__(cls)
        object.__setattr__(v, "name", name)
        object.__setattr__(v, "ids", ids)
        object.__setattr__(v, "pixels", pixels)
        return v


@dataclass(frozen=True)
class Observations:
    """Detections over a set of images of one planar target."""

    target: object
    image_size: tuple[int, int]
    views: tuple[View, ...]
    rejected: tuple[tuple[str, str], ...] = field(default_factory=tuple)

    def __post_init__(self):
        size = tuple(self.image_size) if isinstance(self.image_size, (tuple, list, np.ndarray)) else ()
        if (len(size) != 2 or not all(isinstance(s, (int, float, np.integer, np.floating)) and not isinstance(s, bool)
                                      and float(s).is_integer() and s > 0 for s in size)):
            raise ShapeError(f"image_size must be [width, height], two positive whole numbers of pixels, "
                             f"got {self.image_size!r}")
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        views = tuple(self.views)
        n = getattr(self.target, "n_features", None)
        w, h = self.image_size
        # one vectorised check over all views; the per-view loop below runs only to name the first bad view
        ids = np.concatenate([v.ids for v in views]) if views else np.zeros(0, int)
        px = np.concatenate([v.pixels for v in views]).astype(float, copy=False) if views else np.zeros((0, 2))
        bad_id = ((ids < 0) | (ids >= n)).any() if n is not None else False
        # pixel centers are at integer coordinates: the image spans [-0.5, w - 0.5]
        bad_px = ((px[:, 0] < -1.0) | (px[:, 0] > w) | (px[:, 1] < -1.0) | (px[:, 1] > h)).any()
        if bad_id:
            for v in views:
                bad = v.ids[(v.ids < 0) | (v.ids >= n)]
                if bad.size:
                    raise ShapeError(f"view {v.name!r}: feature id(s) {bad[:5].tolist()} outside the target's "
                                     f"0..{n - 1} (is the target right?)")
        if bad_px:
            for v in views:
                px = np.asarray(v.pixels, float)
                out = (px[:, 0] < -1.0) | (px[:, 0] > w) | (px[:, 1] < -1.0) | (px[:, 1] > h)
                if out.any():
                    u, q = px[np.argmax(out)]
                    raise ShapeError(f"view {v.name!r}: {int(out.sum())} pixel(s) outside the {w}x{h} image, e.g. "
                                     f"({u:.1f}, {q:.1f}) (is image_size right?)")
        object.__setattr__(self, "views", views)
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

    def stacked_weights(self):
        """The per-feature weights (N,) in :meth:`stacked` order, or None when no view has weights."""
        if not any(v.weights is not None for v in self.views):
            return None
        return np.concatenate([np.ones(len(v)) if v.weights is None else v.weights for v in self.views])

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "target": self.target.to_dict(),
            "image_size": list(self.image_size),
            "views": [{"name": v.name, "ids": v.ids.tolist(), "pixels": v.pixels.tolist(),
                       **({} if v.weights is None else {"weights": v.weights.tolist()}),
                       **({"detection": v.detection} if v.detection else {})} for v in self.views],
            "rejected": [{"name": n, "reason": r} for n, r in self.rejected],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Observations":
        """Observations from their ``sightline.observations/1`` document (:meth:`to_dict`'s form).

        Parameters
        ----------
        d : dict
            The decoded JSON document (``schema``, ``target``, ``image_size``, ``views``, optionally ``rejected``).

        Returns
        -------
        Observations

        Raises
        ------
        FileFormatError
            Another schema, a missing key or a malformed value.
        ShapeError
            Ids or pixels that do not fit the target or the image (as :class:`View` and the
            constructor check them).
        """
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            got = d.get("schema") if isinstance(d, dict) else type(d).__name__
            raise FileFormatError(f"not a {SCHEMA} file (schema: {got!r})")
        try:
            target = target_from_dict(d["target"])
            views = _views_fast(d["views"])
            if views is None:       # something unusual: the per-view path gives the same views or the same error
                views = [View(v["name"], _whole_numbers(v["ids"], f"view {v['name']!r} ids"),
                              np.asarray(v["pixels"], float), weights=v.get("weights"),
                              detection=v.get("detection") if isinstance(v.get("detection"), dict) else None)
                         for v in d["views"]]
            rejected = [(r["name"], r["reason"]) for r in d.get("rejected", [])]
            return cls(target, d["image_size"], tuple(views), tuple(rejected))
        except KeyError as exc:
            raise FileFormatError(f"malformed observations file: missing key {exc}") from None
        except (TypeError, ValueError, IndexError) as exc:
            if isinstance(exc, FileFormatError):
                raise
            raise FileFormatError(f"malformed observations file: {exc}") from None


def _views_fast(vs) -> list | None:
    """The views of a decoded document, checked with one numpy pass over all of them.

    Handles the ordinary form only: a list of ``{"name", "ids", "pixels"}`` objects (no ``weights``,
    no ``detection``) whose ids are
    a flat list of numbers and whose pixels a list of ``[x, y]`` number pairs, one per id. For
    that form the result equals what :class:`View` builds view by view; anything else (and any
    bad value: fractional or repeated ids, non-finite pixels) returns None, so that the per-view
    path builds the views or raises its usual error.

    Parameters
    ----------
    vs : object
        The document's ``"views"`` entry.

    Returns
    -------
    list of View or None
    """
    if type(vs) is not list or not vs or not all(type(v) is dict for v in vs):
        return None
    if any("weights" in v or "detection" in v for v in vs):      # the per-view path reads those
        return None
    try:
        names = [v["name"] for v in vs]
        id_lists = [v["ids"] for v in vs]
        px_lists = [v["pixels"] for v in vs]
    except KeyError:
        return None
    if not all(type(x) is list for x in chain(id_lists, px_lists)):
        return None
    counts = np.fromiter(map(len, id_lists), dtype=np.int64, count=len(vs))
    if not np.array_equal(counts, np.fromiter(map(len, px_lists), dtype=np.int64, count=len(vs))):
        return None
    pairs = list(chain.from_iterable(px_lists))
    if not set(map(type, pairs)) <= {list} or not set(map(len, pairs)) <= {2}:
        return None
    total = int(counts.sum())
    try:        # numpy converts each number as np.asarray(..., float) does (the same conversion, value by value)
        a = np.fromiter(chain.from_iterable(id_lists), dtype=float, count=total)
        px = np.fromiter(chain.from_iterable(pairs), dtype=float, count=2 * total).reshape(total, 2)
    except (TypeError, ValueError):
        return None
    if not (np.all(np.isfinite(a) & (a == np.round(a))) and np.all(np.isfinite(px))):
        return None
    ids = a.astype(int)
    if _repeats_within_views(ids, counts):
        return None                                     # an id repeats within a view
    ids.setflags(write=False)
    px.setflags(write=False)
    ends = np.cumsum(counts)
    return [View._checked(name, ids[e - c:e], px[e - c:e]) for name, c, e in zip(names, counts.tolist(), ends.tolist())]


def _repeats_within_views(ids, counts) -> bool:
    """Whether an id repeats within a view (``ids`` of all views in a row, ``counts`` per view)."""
    if len(counts) and np.all(counts == counts[0]) and counts[0] > 1:
        # equal counts (a whole board seen in every view): views whose ids increase (as detectors write
        # them) cannot repeat one; only the others are sorted
        ids2 = ids.reshape(len(counts), -1)
        rising = np.all(ids2[:, 1:] > ids2[:, :-1], axis=1)
        if rising.all():
            return False
        rest = np.sort(ids2[~rising], axis=1)
        return bool(np.any(rest[:, 1:] == rest[:, :-1]))
    view_of = np.repeat(np.arange(len(counts)), counts)
    order = np.lexsort((ids, view_of))
    return bool(np.any((np.diff(ids[order]) == 0) & (np.diff(view_of[order]) == 0)))


def _whole_numbers(x, what: str) -> np.ndarray:
    """``x`` as an int array, refusing fractional values (``int(0.5)`` would silently be feature 0)."""
    a = np.asarray(x, dtype=float).reshape(-1)
    if not np.all(np.isfinite(a) & (a == np.round(a))):
        raise ShapeError(f"{what} must be whole numbers")
    return a.astype(int)
