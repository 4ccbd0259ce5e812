"""Checks of a fringe capture: frames complete, one size, neither saturated nor black; the response curve.

:func:`validate_frames` runs before decoding and raises :class:`CaptureError` naming the file;
:func:`response_curve` fits the projector–camera response ``level^γ`` from the ``gamma`` frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import ImageReadError, SightlineError
from sightline.targets.fringe_patterns import PatternSet


class CaptureError(ImageReadError):
    """A capture set is incomplete or unusable (missing frames, mismatched sizes, saturated or black).

    Parameters
    ----------
    message : one line naming the file and what is wrong with it.
    """


def full_scale(dtype) -> float:
    """The largest grey value of an image dtype.

    Parameters
    ----------
    dtype : a numpy dtype (or array dtype).

    Returns
    -------
    float : 255, 65535 … for integer types; 255 for floats (our float convention).
    """
    dtype = np.dtype(dtype)
    return float(np.iinfo(dtype).max) if dtype.kind in "ui" else 255.0


def validate_frames(frames: dict, patterns: PatternSet, *, labels: dict | None = None, camera: str = "",
                    saturated_fraction: float = 0.05, black_level: float = 0.03) -> tuple[int, int]:
    """Check one camera's frames before decoding; raise :class:`CaptureError` naming the file.

    Parameters
    ----------
    frames : frame name -> (H, W) image.
    patterns : the pattern set the frames should cover.
    labels : frame name -> what to call it in messages (its file path); default the frame name.
    camera : camera name for messages.
    saturated_fraction : a frame with more than this fraction of pixels at full scale is refused.
    black_level : a frame (other than ``black``) whose 99.5th percentile is below this fraction of
        full scale is refused as black (projector off, lens cap, wrong exposure).

    Returns
    -------
    (height, width) of the frames.
    """
    labels = labels or {}
    who = f"camera {camera}: " if camera else ""
    missing = [n for n in patterns.frame_names if n not in frames]
    if missing:
        shown = ", ".join(str(labels.get(n, n)) for n in missing[:6]) + (" …" if len(missing) > 6 else "")
        raise CaptureError(f"{who}{len(missing)} pattern image(s) missing: {shown}")
    ref = patterns.frame_names[0]
    shape = np.shape(frames[ref])
    if len(shape) != 2:
        raise CaptureError(f"{who}{labels.get(ref, ref)}: expected a single-channel image, got shape {shape}")
    for n in patterns.frame_names:
        img = frames[n]
        lab = labels.get(n, n)
        if np.shape(img) != shape:
            raise CaptureError(f"{who}{lab}: size {np.shape(img)[1::-1]} differs from {labels.get(ref, ref)} "
                               f"{shape[::-1]} (all pattern images of a camera must have one size)")
        fs = full_scale(np.asarray(img).dtype)
        sub = np.asarray(img)[::4, ::4]
        sat = float(np.mean(sub >= fs))
        if sat > saturated_fraction:
            raise CaptureError(f"{who}{lab}: saturated ({100 * sat:.0f}% of pixels at {fs:g}); reduce the exposure "
                               f"or the projector brightness")
        if n != "black" and float(np.percentile(sub, 99.5)) < black_level * fs:
            raise CaptureError(f"{who}{lab}: frame is black (99.5th percentile {np.percentile(sub, 99.5):.1f} < "
                               f"{black_level * fs:.1f}); is the projector on and the exposure right?")
    return shape


@dataclass(frozen=True)
class ResponseCurve:
    """Camera response to the projector's grey levels, measured with the ``gamma`` frame.

    Parameters
    ----------
    levels : (L,) projected grey levels 0..1.
    response : (L,) mean normalised response ``(I − black)/(white − black)``; NaN where unseen.
    counts : (L,) pixels per band.
    gamma : fitted exponent of ``response = level^gamma`` (1: linear).
    max_deviation : largest ``|response − level|`` (0: perfectly linear).
    """

    levels: np.ndarray      #: (L,) projected grey levels 0..1
    response: np.ndarray    #: (L,) mean normalised response (I − black)/(white − black); NaN where unseen
    counts: np.ndarray      #: (L,) pixels per band
    gamma: float            #: fitted exponent of response = level^gamma (1 = linear)
    max_deviation: float    #: largest |response − level| (0: perfectly linear)


def response_curve(gamma_frame, white, black, u, patterns: PatternSet, *, min_range: float = 10.0) -> ResponseCurve:
    """The projector→camera response from the ``gamma`` frame and a decoded projector x map.

    Parameters
    ----------
    gamma_frame, white, black : (H, W) images of the ``gamma``, ``white`` and ``black`` frames.
    u : (H, W) decoded projector x (NaN where invalid), e.g. ``FringeDecoding.u``.
    patterns : the pattern set (its ``gamma_levels`` bands).
    min_range : pixels with ``white − black`` below this (grey levels) are not used.

    Returns
    -------
    :class:`ResponseCurve`

    Raises
    ------
    SightlineError : no gamma frame, or too few grey bands seen.
    """
    if not patterns.gamma_levels:
        raise SightlineError("the pattern set has no gamma frame")
    g = np.asarray(gamma_frame, np.float32)
    w = np.asarray(white, np.float32)
    b = np.asarray(black, np.float32)
    rng_ = w - b
    ok = np.isfinite(u) & (rng_ > min_range)
    L = patterns.gamma_levels
    band = np.clip(np.floor((u[ok] + 0.5) / patterns.width * L), 0, L - 1).astype(np.int64)
    # stay away from band edges (blur, decoding noise): the central 60 % of each band
    frac = (u[ok] + 0.5) / patterns.width * L - band
    keep = (frac > 0.2) & (frac < 0.8)
    band = band[keep]
    resp = ((g - b)[ok] / rng_[ok])[keep]
    cnt = np.bincount(band, minlength=L)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(band, weights=resp, minlength=L) / cnt
    mean = np.where(cnt > 0, mean, np.nan)
    levels = patterns.gamma_values()
    use = (cnt > 0) & (levels > 0.05) & (levels < 0.95) & (mean > 1e-3)
    if use.sum() < 2:
        raise SightlineError("too few grey bands seen to fit the response (is the gamma frame in view?)")
    gamma = float(np.polyfit(np.log(levels[use]), np.log(mean[use]), 1)[0]) if use.sum() >= 2 else float("nan")
    dev = float(np.nanmax(np.abs(mean - levels)))
    return ResponseCurve(levels=levels, response=mean, counts=cnt, gamma=gamma, max_deviation=dev)


__all__ = ["CaptureError", "full_scale", "validate_frames", "ResponseCurve", "response_curve"]
