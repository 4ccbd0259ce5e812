"""Fringe capture sets on disk: the CAPTURE_DIR naming scheme, loading and writing.

Naming scheme
-------------
::

    CAPTURE_DIR/
      patterns.json              the pattern manifest ("schema": "sightline.patterns/1") that
                                 `sightline patterns` wrote next to the projector images
      <camera>/<frame>.<ext>     one image per camera and projected frame

``<camera>`` is the camera's name in the rig file (``cam0``, ``cam1``, … or whatever the rig calls
them); ``<frame>`` is a frame name of the manifest — ``white``, ``black``, ``phase_x_00`` …
``phase_x_{N-1}``, ``gray_x_00`` …, the same for ``y``, and ``gamma`` — i.e. exactly the file stem
of the projector image ``sightline patterns`` wrote for that frame. ``<ext>`` is one of ``png``,
``tif``, ``tiff``, ``bmp``, ``pgm`` (8 or 16 bit; colour images are converted to grey). A capture
taken without a manifest can name it with ``--patterns PATTERNS_DIR/patterns.json``.

Validation of the images themselves (sizes, saturated or black frames) is
:func:`sightline.detect.fringe.validate_frames`, which names the file of each problem; this module
reports missing files and unreadable images (:class:`sightline.errors.ImageReadError`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sightline.errors import FileFormatError, ImageReadError
from sightline.io._jsonfile import load_json
from sightline.io.atomic import atomic_write_bytes, atomic_write_json, provenance
from sightline.io.quiet import stderr_silenced

MANIFEST = "patterns.json"
EXTENSIONS = (".png", ".tif", ".tiff", ".bmp", ".pgm")


@dataclass
class Capture:
    """One capture set: the manifest and every camera's frames (name -> image) with their paths.

    Parameters
    ----------
    root : the capture folder.
    manifest : the pattern manifest.
    frames : camera -> {frame name -> (H, W) image}.
    paths : camera -> {frame name -> Path}.
    """

    root: Path
    manifest: dict
    frames: dict          #: camera -> {frame name -> (H, W) image}
    paths: dict           #: camera -> {frame name -> Path}


def read_manifest(path) -> dict:
    """The pattern manifest from ``patterns.json`` or a folder holding one.

    Parameters
    ----------
    path : the manifest file or its folder.

    Returns
    -------
    dict

    Raises
    ------
    FileFormatError : no manifest there, or not a manifest.
    """
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST
    if not p.exists():
        raise FileFormatError(f"pattern manifest {p} not found (write it with 'sightline patterns' and copy it into "
                              f"the capture folder, or pass --patterns)")
    d = load_json(p, "pattern manifest")
    if "frames" not in d:
        raise FileFormatError(f"{p} is not a pattern manifest (no 'frames' list)")
    return d


@contextlib.contextmanager
def _quiet_codecs():
    """File descriptor 2 pointed at /dev/null for the block (the image codecs print to it directly)."""
    with stderr_silenced():
        yield


def _read_image(path: Path) -> np.ndarray:
    import cv2

    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise ImageReadError(f"cannot read image {path} ({exc.strerror or exc})") from None
    img = None
    if data.size:
        with _quiet_codecs():                       # no "libpng error:" lines of our own reads on stderr
            try:
                img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
            except cv2.error:                       # e.g. a header claiming more pixels than OpenCV allows
                img = None
    if img is None:
        raise ImageReadError(f"cannot read image {path} (corrupt or unsupported format)")
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
    return img


def find_frame(folder: Path, name: str) -> Path | None:
    """The image file of a frame in a camera folder (the first of :data:`EXTENSIONS` present).

    Parameters
    ----------
    folder : a camera's folder.
    name : the frame name.

    Returns
    -------
    Path or None
    """
    for ext in EXTENSIONS:
        p = folder / f"{name}{ext}"
        if p.exists():
            return p
    return None


def load_capture(root, cameras, *, manifest=None, frames=None) -> Capture:
    """Load a capture set.

    Parameters
    ----------
    root : CAPTURE_DIR.
    cameras : camera names (sub-folders) to load.
    manifest : a manifest dict or path (default ``root/patterns.json``).
    frames : frame names to load (default all the manifest lists).

    Returns
    -------
    :class:`Capture`

    Raises
    ------
    ImageReadError
        A camera folder or a pattern image is missing (all missing files of a camera are named),
        or an image cannot be read.
    """
    root = Path(root)
    if not root.is_dir():
        raise ImageReadError(f"capture folder {root} not found")
    man = manifest if isinstance(manifest, dict) else read_manifest(root if manifest is None else manifest)
    names = list(frames) if frames is not None else list(man["frames"])
    out, paths = {}, {}
    for cam in cameras:
        folder = root / str(cam)
        if not folder.is_dir():
            raise ImageReadError(f"capture {root}: no folder for camera {cam!r} ({folder}); expected "
                                 f"{folder}/<frame>.png for each pattern frame")
        found = {n: find_frame(folder, n) for n in names}
        missing = [n for n, p in found.items() if p is None]
        if missing:
            shown = ", ".join(str(folder / f"{n}.png") for n in missing[:5]) + (" …" if len(missing) > 5 else "")
            raise ImageReadError(f"capture {root}: {len(missing)} pattern image(s) missing for camera {cam}: {shown}")
        out[cam] = {n: _read_image(p) for n, p in found.items()}
        paths[cam] = found
    return Capture(root, man, out, paths)


def write_capture(root, frames_by_camera: dict, manifest: dict) -> Path:
    """Write a capture set: ``root/patterns.json`` and ``root/<camera>/<frame>.png`` (8/16-bit PNG), atomically.

    Parameters
    ----------
    root : the capture folder.
    frames_by_camera : camera -> {frame name -> image} (float images are rounded to uint8).
    manifest : the pattern manifest (provenance added if absent).

    Returns
    -------
    Path : ``root``.

    Raises
    ------
    ImageReadError : an image that cannot be encoded.
    """
    import cv2

    root = Path(root)
    man = dict(manifest)
    man.setdefault("provenance", provenance())
    atomic_write_json(root / MANIFEST, man)
    for cam, frames in frames_by_camera.items():
        for name, img in frames.items():
            a = np.asarray(img)
            if a.dtype.kind == "f":
                a = np.clip(np.rint(a), 0, 255).astype(np.uint8)
            ok, buf = cv2.imencode(".png", a)
            if not ok:
                raise ImageReadError(f"cannot encode {name} of camera {cam} as PNG")
            atomic_write_bytes(root / str(cam) / f"{name}.png", buf.tobytes())
    return root


__all__ = ["MANIFEST", "EXTENSIONS", "Capture", "read_manifest", "load_capture", "write_capture", "find_frame"]
