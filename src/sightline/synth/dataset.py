"""Synthetic image sets with ground truth: ``view_NNN.png`` + ``truth.json``.

``truth.json`` (``"schema": "sightline.truth/1"``)::

    {"schema": "sightline.truth/1",
     "camera": CameraModel.to_dict(),
     "target": target.to_dict(),
     "render": {"noise": σ, "blur": σ_px, "supersample": s, "gradient": g, "seed": seed,
                "black": 0.1, "white": 0.9},
     "views": [{"name": "view_000.png", "rvec": [3], "tvec": [3], "ids": [n], "pixels": [[u, v], ...]}],
     "provenance": {...}}

``rvec``/``tvec`` are the view's ``cam_from_target`` pose (rotation vector, translation); ``pixels`` are the
exact projections of the visible features (pixel-center origin).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sightline.errors import FileFormatError, SightlineError
from sightline.geometry import Pose
from sightline.io._jsonfile import load_json
from sightline.io.atomic import atomic_write_bytes, atomic_write_json, provenance
from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.synth.render import render_target, true_pixels
from sightline.synth.views import random_views
from sightline.targets import Checkerboard, target_from_dict
from sightline.geometry.arrays import checked

SCHEMA = "sightline.truth/1"
TRUTH_NAME = "truth.json"


def default_camera() -> CameraModel:
    """The demo camera: 640×480 ``opencv5``, fx 600, fy 602, principal point a few px off center,
    barrel distortion k1 −0.25, k2 0.08, small tangential terms, k3 0."""
    return CameraModel.create("opencv5", (640, 480), fx=600.0, fy=602.0, cx=322.5, cy=236.0,
                              k1=-0.25, k2=0.08, p1=5e-4, p2=-3e-4, k3=0.0)


def default_target() -> Checkerboard:
    """The demo target: a 9×6 inner-corner checkerboard with 30 mm squares."""
    return Checkerboard(9, 6, 30.0)


@dataclass(frozen=True)
class TruthView:
    """Ground truth of one rendered view: pose and the exact pixels of its visible features.

    Parameters
    ----------
    name : str
        Image file name.
    cam_from_target : Pose
        The view's true pose (``p_cam = R p_target + t``, target unit).
    ids : (n,) int
        Feature ids of the visible features.
    pixels : (n, 2) float
        Their exact (u, v) pixels.
    """

    name: str
    cam_from_target: Pose
    ids: np.ndarray
    pixels: np.ndarray

    def to_view(self) -> View:
        """As an observation :class:`~sightline.observations.View` (noise-free detections)."""
        return View(self.name, self.ids, self.pixels)


@checked(model="model", target="target")
def truth_observations(model: CameraModel, target, views) -> Observations:
    """Noise-free :class:`Observations` from ground-truth views (for tests without detection)."""
    return Observations(target, model.image_size, tuple(v.to_view() for v in views))


@checked(model="model", target="target", poses="sequence", noise="nonnegative")
def synthetic_observations(model: CameraModel, target, poses, *, noise: float = 0.0, seed=None,
                           names=None) -> tuple[Observations, list[TruthView]]:
    """Observations straight from projection (no rendering, no detection), with optional pixel noise.

    Parameters
    ----------
    model, target : the true camera and target.
    poses : list of Pose (``cam_from_target``).
    noise : std (px) of isotropic Gaussian noise added to each detected pixel.
    seed : int, numpy Generator or None.
    names : optional view names (default ``view_000.png`` …).

    Returns
    -------
    observations : :class:`Observations` with the noisy pixels of the visible features.
    truth : list of :class:`TruthView` with the exact pixels and poses.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    obs, truth = [], []
    for i, pose in enumerate(poses):
        name = names[i] if names is not None else f"view_{i:03d}.png"
        ids, px = true_pixels(model, pose, target)
        truth.append(TruthView(name, pose, ids, px))
        obs.append(View(name, ids, px + (rng.normal(0.0, noise, px.shape) if noise > 0 else 0.0)))
    return Observations(target, model.image_size, tuple(obs)), truth


def _imwrite_atomic(path: Path, image: np.ndarray) -> None:
    ok, buf = cv2.imencode(path.suffix, image)
    if not ok:
        raise SightlineError(f"could not encode image {path}")
    atomic_write_bytes(path, buf.tobytes())


@checked(out_dir="path", model="model", target="target", n_views="count")
def render_dataset(out_dir, model: CameraModel, target, n_views: int, seed: int, *, noise: float, blur: float,
                   supersample: int = 4, gradient: float = 0.0, progress=None, black: float = 0.1,
                   white: float = 0.9, views=None) -> Path:
    """Render ``n_views`` images of ``target`` through ``model`` and write their ground truth.

    Parameters
    ----------
    out_dir : folder (created if needed) for ``view_000.png …`` and ``truth.json``.
    model : CameraModel
    target : planar target.
    n_views : number of images.
    seed : int; poses (:func:`random_views`) and per-view noise/gradient derive from it.
    noise : Gaussian noise std, gray levels of 255.
    blur : Gaussian blur std, px.
    supersample, gradient, black, white : see :func:`render_target`.
    progress : optional callable ``progress(done, total)`` called after each image.
    views : optional list of Pose (``cam_from_target``) to render instead of random ones (``n_views`` ignored).

    Returns
    -------
    Path of the written ``truth.json`` (:func:`load_truth` reads it, or its folder).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seed = int(seed)
    poses = random_views(model, target, n_views, np.random.default_rng([seed, 0])) if views is None else list(views)
    noise_seeds = np.random.SeedSequence([seed, 1]).spawn(len(poses))
    entries = []
    for i, pose in enumerate(poses):
        name = f"view_{i:03d}.png"
        img = render_target(model, pose, target, supersample=supersample, blur=blur, noise=noise,
                            gradient=gradient, black=black, white=white,
                            seed=np.random.default_rng(noise_seeds[i]))
        _imwrite_atomic(out / name, img)
        ids, px = true_pixels(model, pose, target)
        entries.append({"name": name, "rvec": pose.rvec.tolist(), "tvec": pose.t.tolist(),
                        "ids": ids.tolist(), "pixels": px.tolist()})
        if progress is not None:
            progress(i + 1, len(poses))
    truth = {
        "schema": SCHEMA,
        "camera": model.to_dict(),
        "target": target.to_dict(),
        "render": {"noise": float(noise), "blur": float(blur), "supersample": int(supersample),
                   "gradient": float(gradient), "seed": seed, "black": float(black), "white": float(white)},
        "views": entries,
        "provenance": provenance(),
    }
    return atomic_write_json(out / TRUTH_NAME, truth)


@checked(path="path")
def load_truth(path):
    """Read a ``truth.json`` (or the folder holding it).

    Returns
    -------
    model : CameraModel
    target : the target (``target_from_dict``)
    views : list of :class:`TruthView`

    Raises
    ------
    FileFormatError
        If the file is missing, not a ``sightline.truth/1`` file, or malformed.
    """
    p = Path(path)
    if p.is_dir():
        p = p / TRUTH_NAME
    if not p.exists():
        raise FileFormatError(f"no ground-truth file at {p}")
    d = load_json(p, "ground-truth file")
    if d.get("schema") != SCHEMA:
        got = d.get("schema")
        raise FileFormatError(f"{p} is not a {SCHEMA} file (schema: {got!r})")
    try:
        model = CameraModel.from_dict(d["camera"])
        target = target_from_dict(d["target"])
        views = []
        for v in d["views"]:
            px = np.asarray(v["pixels"], float).reshape(-1, 2)
            ids = np.asarray(v["ids"], int).reshape(-1)
            if len(ids) != len(px):
                raise ValueError(f"view {v['name']!r}: {len(ids)} ids but {len(px)} pixels")
            try:
                pose = Pose.from_dict(v, rotation_keys=("rvec",), translation_keys=("tvec",))
            except SightlineError as exc:
                raise FileFormatError(f"malformed ground truth {p}: view {v['name']!r}: {exc}") from None
            views.append(TruthView(str(v["name"]), pose, ids, px))
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, SightlineError):
            raise
        raise FileFormatError(f"malformed ground truth {p}: {exc}") from None
    return model, target, views
