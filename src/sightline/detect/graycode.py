"""Decoding real Gray-code captures: projector column and row per camera pixel, with why a pixel is masked.

Layouts of a capture folder (:data:`LAYOUTS`):

* ``opencv-graycode`` — what OpenCV's structured-light module projects
  (``cv2.structured_light.GrayCodePattern.create(W, H).generate()``): ``nc = ⌈log2 W⌉`` column bits
  then ``nr = ⌈log2 H⌉`` row bits, most significant first, each as the pattern and its inverse,
  followed by the projector all white and all black: ``2 (nc + nr) + 2`` images, taken in the
  natural sort order of their file names (``graycode_00.png`` … ``graycode_41.png`` for 1024×768).
  A bit is 1 where the pattern is brighter than its inverse. As OpenCV decides: a pixel is *not lit*
  where ``white − black ≤ black_threshold``; a bit is *unreliable* where ``|pattern − inverse| <
  white_threshold``; the code is *out of range* where it names a column ≥ W or a row ≥ H.
  sightline adds *saturated*: the white frame at the image's full scale (an edge seen there is
  clipped and shifted).
* ``sightline`` — our own ``sightline patterns`` output (phase shifting + complementary Gray code),
  captured as ``CAPTURE_DIR/patterns.json`` + ``CAPTURE_DIR/<camera>/<frame>.png``
  (:mod:`sightline.io.capture`); decoded by :func:`sightline.detect.fringe.decode`, sub-pixel.

The result, :class:`GrayCodeMaps`, holds ``column`` and ``row`` (float32, NaN where masked), the
``reason`` code per pixel (:data:`REASONS`), the white and black frames, and writes itself as
``.npz`` and quick-look PNGs.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sightline.errors import ImageReadError, SightlineError

LAYOUTS = ("opencv-graycode", "sightline")
#: reason code -> meaning (0 = decoded)
REASONS = {0: "decoded", 1: "not lit", 2: "saturated", 3: "unreliable bit", 4: "code out of range"}
VALID, NOT_LIT, SATURATED, UNRELIABLE, OUT_OF_RANGE = 0, 1, 2, 3, 4
IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".bmp", ".pgm", ".jpg", ".jpeg")


class CaptureLayoutError(SightlineError):
    """A capture folder does not hold what its layout needs (frame count, sizes, projector size)."""


def graycode_bits(projector_size) -> tuple[int, int]:
    """Column and row bits of OpenCV's Gray code for a ``(width, height)`` projector: ``⌈log2 W⌉, ⌈log2 H⌉``.

    Parameters
    ----------
    projector_size : (width, height) in projector pixels.

    Returns
    -------
    (nc, nr)

    Raises
    ------
    CaptureLayoutError : a size that is not two positive whole numbers ≥ 2.
    """
    try:
        w, h = (int(s) for s in projector_size)
        ok = all(float(s) == int(s) for s in projector_size) and w >= 2 and h >= 2
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise CaptureLayoutError(f"projector size must be two whole numbers >= 2 (WxH), got {projector_size!r}")
    return int(np.ceil(np.log2(w))), int(np.ceil(np.log2(h)))


def graycode_frame_count(projector_size) -> int:
    """Images of an ``opencv-graycode`` capture: ``2 (nc + nr) + 2`` (patterns and inverses, white, black).

    Parameters
    ----------
    projector_size : (width, height).

    Returns
    -------
    int
    """
    nc, nr = graycode_bits(projector_size)
    return 2 * (nc + nr) + 2


def graycode_patterns(projector_size, dtype=np.uint8) -> np.ndarray:
    """The ``opencv-graycode`` frames to project (the same images as OpenCV's ``generate()``, plus white, black).

    Parameters
    ----------
    projector_size : (width, height).
    dtype : image type (full scale = its maximum).

    Returns
    -------
    (F, H, W) array.
    """
    w, h = (int(s) for s in projector_size)
    nc, nr = graycode_bits(projector_size)
    full = np.iinfo(dtype).max if np.issubdtype(dtype, np.integer) else 1.0
    out = np.zeros((2 * (nc + nr) + 2, h, w), dtype)
    gc = np.arange(w) ^ (np.arange(w) >> 1)
    gr = np.arange(h) ^ (np.arange(h) >> 1)
    for j in range(nc):
        bit = ((gc >> (nc - 1 - j)) & 1).astype(bool)
        out[2 * j, :, bit] = full
        out[2 * j + 1, :, ~bit] = full
    for j in range(nr):
        bit = ((gr >> (nr - 1 - j)) & 1).astype(bool)
        out[2 * (nc + j), bit, :] = full
        out[2 * (nc + j) + 1, ~bit, :] = full
    out[-2] = full
    return out


@dataclass(frozen=True)
class GrayCodeMaps:
    """Projector coordinates per camera pixel.

    Parameters
    ----------
    column, row : (H, W) float32 projector column and row (px, pixel-center origin); NaN where masked.
    reason : (H, W) uint8, :data:`REASONS` code (0 = decoded).
    white, black : (H, W) the all-white and all-black frames (the board image is ``white``).
    projector_size : (width, height).
    layout : the capture layout.
    source : the capture folder.
    """

    column: np.ndarray
    row: np.ndarray
    reason: np.ndarray
    white: np.ndarray
    black: np.ndarray
    projector_size: tuple
    layout: str = "opencv-graycode"
    source: str = ""
    settings: dict = field(default_factory=dict)

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: decoded pixels."""
        return self.reason == VALID

    def counts(self) -> dict:
        """reason name -> number of pixels."""
        c = np.bincount(self.reason.ravel(), minlength=len(REASONS))
        return {REASONS[k]: int(c[k]) for k in REASONS}

    def fraction(self, region=None) -> float:
        """Fraction of decoded pixels, over the image or over a boolean ``region`` (H, W).

        Parameters
        ----------
        region : optional (H, W) bool mask, e.g. the board's outline.

        Returns
        -------
        float
        """
        m = self.mask
        if region is None:
            return float(m.mean())
        region = np.asarray(region, bool)
        return float(m[region].mean()) if region.any() else float("nan")

    def to_npz_bytes(self) -> bytes:
        """The ``.npz`` file content: ``column row reason white black projector_size layout reasons``."""
        import io
        import json

        buf = io.BytesIO()
        np.savez_compressed(buf, column=self.column, row=self.row, reason=self.reason, white=self.white,
                            black=self.black, projector_size=np.array(self.projector_size), layout=self.layout,
                            reasons=json.dumps(REASONS), settings=json.dumps(self.settings), source=self.source)
        return buf.getvalue()

    def quicklook(self) -> dict:
        """Quick-look images (name -> uint8 BGR array): ``column``, ``row`` (colour-mapped, black where masked)
        and ``mask`` (decoded white; not lit black; saturated red; unreliable yellow; out of range blue)."""
        import cv2

        out = {}
        for name, a, n in (("column", self.column, self.projector_size[0]), ("row", self.row, self.projector_size[1])):
            v = np.nan_to_num(a / max(n - 1, 1) * 255, nan=0).clip(0, 255).astype(np.uint8)
            img = cv2.applyColorMap(v, cv2.COLORMAP_JET)
            img[~self.mask] = 0
            out[name] = img
        colours = np.array([[255, 255, 255], [0, 0, 0], [0, 0, 255], [0, 255, 255], [255, 0, 0]], np.uint8)
        out["mask"] = colours[self.reason]
        return out


def _natural(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def capture_images(folder) -> list[Path]:
    """The image files of a capture folder, in natural name order.

    Parameters
    ----------
    folder : the capture folder.

    Returns
    -------
    list of Path

    Raises
    ------
    ImageReadError : the folder does not exist or holds no images.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ImageReadError(f"capture folder {folder} not found")
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()),
                   key=lambda p: _natural(p.name))
    if not files:
        raise ImageReadError(f"capture folder {folder} holds no images ({', '.join(IMAGE_EXTENSIONS)})")
    return files


def check_thresholds(black_threshold, white_threshold, full_scale: float = 255.0) -> None:
    """Refuse thresholds outside ``0 ≤ t < full scale``.

    Raises
    ------
    SightlineError : a threshold out of range.
    """
    for name, t in (("black threshold", black_threshold), ("white threshold", white_threshold)):
        if not (np.isfinite(t) and 0 <= t < full_scale):
            raise SightlineError(f"{name} must be in [0, {full_scale:g}) grey levels, got {t}")


def decode_graycode(frames, projector_size, black_threshold: float = 40, white_threshold: float = 5,
                    source: str = "") -> GrayCodeMaps:
    """Decode an ``opencv-graycode`` frame stack.

    Parameters
    ----------
    frames : (F, H, W) uint8 / uint16 images, or a sequence of (H, W) images, in the layout's order
        (F = :func:`graycode_frame_count`).
    projector_size : (width, height) of the projector.
    black_threshold : a pixel is lit when ``white − black > black_threshold`` (grey levels of the image's scale).
    white_threshold : a bit is reliable when ``|pattern − inverse| ≥ white_threshold``.
    source : a name for messages and the file.

    Returns
    -------
    GrayCodeMaps

    Raises
    ------
    CaptureLayoutError : wrong frame count or frames of different sizes.
    SightlineError : thresholds out of range.
    """
    nc, nr = graycode_bits(projector_size)
    n = 2 * (nc + nr) + 2
    if isinstance(frames, np.ndarray) and frames.ndim == 3:
        stack = frames
    else:
        frames = list(frames)
        sizes = {f.shape for f in frames}
        if len(sizes) > 1:
            raise CaptureLayoutError(f"{source or 'capture'}: the frames differ in size "
                                     f"({', '.join(f'{s[1]}x{s[0]}' for s in sorted(sizes))})")
        stack = np.stack(frames) if frames else np.zeros((0, 1, 1), np.uint8)
    if stack.shape[0] != n:
        W, H = (int(s) for s in projector_size)
        raise CaptureLayoutError(f"{source or 'capture'}: {stack.shape[0]} frames, but the opencv-graycode layout for "
                                 f"a {W}x{H} projector has {n} ({nc} column and {nr} row bits, each with its inverse, "
                                 "then white and black)")
    full = float(np.iinfo(stack.dtype).max) if np.issubdtype(stack.dtype, np.integer) else 255.0
    check_thresholds(black_threshold, white_threshold, full)
    work = np.int32 if stack.dtype.itemsize >= 2 else np.int16
    white, black = stack[-2], stack[-1]
    H, W = white.shape
    reason = np.zeros((H, W), np.uint8)
    bad = np.zeros((H, W), bool)
    coords = []
    for off, nb in ((0, nc), (2 * nc, nr)):
        b = np.zeros((H, W), bool)
        val = np.zeros((H, W), np.int32)
        for j in range(nb):
            d = stack[off + 2 * j].astype(work) - stack[off + 2 * j + 1]
            bad |= np.abs(d) < white_threshold
            b ^= d > 0                              # Gray → binary: running XOR of the bits, MSB first
            val = (val << 1) | b
        coords.append(val)
    col, row = coords
    out = (col >= int(projector_size[0])) | (row >= int(projector_size[1]))
    reason[out] = OUT_OF_RANGE
    reason[bad] = UNRELIABLE
    reason[white >= full] = SATURATED
    reason[(white.astype(work) - black) <= black_threshold] = NOT_LIT
    m = reason == VALID
    column = np.where(m, col, np.nan).astype(np.float32)
    rowf = np.where(m, row, np.nan).astype(np.float32)
    return GrayCodeMaps(column, rowf, reason, white, black, (int(projector_size[0]), int(projector_size[1])),
                        "opencv-graycode", str(source),
                        {"black_threshold": float(black_threshold), "white_threshold": float(white_threshold)})


def decode_capture(folder, layout: str, projector_size, black_threshold: float = 40, white_threshold: float = 5,
                   camera: str | None = None) -> GrayCodeMaps:
    """Load and decode one capture folder.

    Parameters
    ----------
    folder : the capture folder.
    layout : ``opencv-graycode`` or ``sightline`` (see the module docstring).
    projector_size : (width, height).
    black_threshold, white_threshold : see :func:`decode_graycode` (for ``sightline``: ``black_threshold`` is
        the minimum modulation in grey levels).
    camera : ``sightline`` layout: the camera sub-folder (default: the only one).

    Returns
    -------
    GrayCodeMaps

    Raises
    ------
    ImageReadError : missing folder or unreadable images.
    CaptureLayoutError : a folder that does not fit the layout.
    """
    from sightline.detect.images import read_gray

    if layout not in LAYOUTS:
        raise SightlineError(f"unknown capture layout {layout!r}; known: {', '.join(LAYOUTS)}")
    graycode_bits(projector_size)
    if layout == "opencv-graycode":
        files = capture_images(folder)
        n = graycode_frame_count(projector_size)
        if len(files) != n:
            W, H = (int(s) for s in projector_size)
            raise CaptureLayoutError(f"{folder}: {len(files)} images, but the opencv-graycode layout for a {W}x{H} "
                                     f"projector needs {n} (patterns and inverses, then white, black)")
        check_thresholds(black_threshold, white_threshold, 65535.0)
        frames = [read_gray(p) for p in files]
        sizes = {(f.shape[1], f.shape[0]) for f in frames}
        if len(sizes) > 1:
            first = frames[0].shape
            odd = [p.name for p, f in zip(files, frames) if f.shape != first]
            raise CaptureLayoutError(f"{folder}: the images differ in size ({', '.join(f'{w}x{h}' for w, h in sorted(sizes))}"
                                     f"; e.g. {', '.join(odd[:3])} differ from {files[0].name})")
        return decode_graycode(frames, projector_size, black_threshold, white_threshold, source=str(folder))
    return _decode_sightline(Path(folder), projector_size, black_threshold, white_threshold, camera)


def _decode_sightline(folder, projector_size, black_threshold, white_threshold, camera):
    from sightline.detect.fringe import PatternSet, decode, full_scale, validate_frames
    from sightline.io.capture import load_capture, read_manifest

    if not folder.is_dir():
        raise ImageReadError(f"capture folder {folder} not found")
    patterns = PatternSet.from_dict(read_manifest(folder))
    if (patterns.size("x"), patterns.size("y")) != tuple(int(s) for s in projector_size):
        raise CaptureLayoutError(f"{folder}: patterns.json is for a {patterns.size('x')}x{patterns.size('y')} projector, "
                                 f"not {projector_size[0]}x{projector_size[1]}")
    if camera is None:
        subs = sorted(p.name for p in folder.iterdir() if p.is_dir())
        if len(subs) != 1:
            raise CaptureLayoutError(f"{folder}: the sightline layout needs one camera sub-folder (or name it), "
                                     f"found {len(subs)}: {', '.join(subs[:5])}")
        camera = subs[0]
    cap = load_capture(folder, [camera])
    frames = cap.frames[camera]
    validate_frames(frames, patterns, camera=camera)
    white = frames.get("white")
    black = frames.get("black")
    if white is None or black is None:
        raise CaptureLayoutError(f"{folder}: the sightline layout needs white and black frames")
    fs = full_scale(white.dtype)
    check_thresholds(black_threshold, white_threshold, fs)
    dec = decode(frames, patterns, min_modulation=float(black_threshold) / fs / 2)
    reason = np.where(dec.mask, VALID, UNRELIABLE).astype(np.uint8)
    reason[white >= fs] = SATURATED
    reason[(white.astype(np.int32) - black) <= black_threshold] = NOT_LIT
    m = reason == VALID
    return GrayCodeMaps(np.where(m, dec.u, np.nan).astype(np.float32), np.where(m, dec.v, np.nan).astype(np.float32),
                        reason, white, black, (int(projector_size[0]), int(projector_size[1])), "sightline",
                        str(folder), {"black_threshold": float(black_threshold),
                                      "white_threshold": float(white_threshold), "camera": camera})
