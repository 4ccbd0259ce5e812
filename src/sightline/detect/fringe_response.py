"""Calibrating the projector–camera response from a capture, the linearity check, phase compensation.

Two measurements of the response ``g`` (:class:`sightline.models.response.ProjectorResponse`):

* the ``gamma`` frame that ``sightline patterns`` writes (``gamma_levels`` vertical grey bands across
  the projector), decoded with the capture's own fringes to know which band each pixel sees
  (:func:`response_from_gamma_frame`, through :func:`sightline.detect.fringe_capture.response_curve`);
* a capture of flat grey levels: one frame per projected level, named ``flat_<level>`` with the level
  in 0..1 (``flat_0.25.png``) or in grey levels 0..255 (``flat_064.png``), normalised by the frames of
  levels 0 and 1 (or by ``black`` / ``white``) (:func:`response_from_flat_frames`).

Compensation of a decoding (:func:`compensate_decoding`) is the phase-error look-up table of
:meth:`ProjectorResponse.correct_coordinate`; the other route, pre-distorting the projected
patterns with ``g⁻¹``, is ``sightline patterns --response``. :func:`linearity_check` says whether a
unit needs either.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

from sightline.detect.fringe import FringeDecoding, decode
from sightline.detect.fringe_capture import response_curve
from sightline.errors import SightlineError
from sightline.models.response import ProjectorResponse
from sightline.targets.fringe_patterns import PatternSet

#: ``flat_<level>`` frame names of a flat-grey capture
FLAT_RE = re.compile(r"^flat_(\d+(?:\.\d*)?)$")
#: largest gap between seen grey bands (0..1) for interpolating the gamma frame's samples; above it,
#: the power law fitted to the seen bands
MAX_GAP = 0.2
#: default tolerance of the linearity check: predicted largest coordinate error (projector px)
TOLERANCE_PX = 0.02


def response_from_gamma_frame(frames: dict, patterns: PatternSet, decoding: FringeDecoding | None = None, *,
                              min_range: float = 10.0) -> ProjectorResponse:
    """The response from a capture's ``gamma``, ``white`` and ``black`` frames.

    Parameters
    ----------
    frames : frame name -> (H, W) image of one camera (the full pattern set with its ``gamma`` frame).
    patterns : the projected pattern set.
    decoding : the capture's decoding (default: decoded here), to know each pixel's grey band.
    min_range : pixels with ``white − black`` below this (grey levels) are not used.

    Returns
    -------
    ProjectorResponse
        The bands' samples (monotone cubic between them) when the seen bands leave no gap above
        :data:`MAX_GAP`; otherwise the power law ``x^γ`` fitted to the seen bands (its ``source`` says so).

    Raises
    ------
    SightlineError : no gamma frame, or too few bands seen.
    """
    for n in ("gamma", "white", "black"):
        if n not in frames:
            raise SightlineError(f"the capture has no {n!r} frame (write the patterns with --gamma-levels > 0)")
    dec = decoding if decoding is not None else decode(frames, patterns)
    rc = response_curve(frames["gamma"], frames["white"], frames["black"], dec.u, patterns, min_range=min_range)
    r = ProjectorResponse(rc.levels, rc.response, "gamma frame")
    seen = np.isfinite(rc.response) & (rc.counts > 0)
    gap = float(np.max(np.diff(np.unique(np.concatenate([[0.0, 1.0], rc.levels[seen]])))))
    if gap > MAX_GAP:
        # a camera seeing part of the projector sees only some bands: interpolating across the gap is
        # unreliable, the power law fitted to the bands it sees is not
        g = ProjectorResponse.from_gamma(r.gamma)
        return ProjectorResponse(g.levels, g.response, f"gamma frame, {int(seen.sum())} of {len(seen)} bands seen: "
                                                       f"power law gamma={r.gamma:.4g}")
    return r


def flat_level(name: str) -> float | None:
    """The projected level of a ``flat_<level>`` frame name (0..1), or None for other names.

    Parameters
    ----------
    name : a frame's file stem.

    Returns
    -------
    float or None. A level with a decimal point, or ≤ 1, is read as 0..1; otherwise as 0..255.
    """
    m = FLAT_RE.match(name)
    if not m:
        return None
    s = m.group(1)
    x = float(s)
    if "." not in s and x > 1:
        x /= 255.0
    if not 0 <= x <= 1:
        raise SightlineError(f"flat frame {name!r}: level {s} outside 0..1 (or 0..255)")
    return x


def response_from_flat_frames(frames: dict, *, min_range: float = 10.0, roi: float = 0.5) -> ProjectorResponse:
    """The response from frames of flat grey levels.

    Parameters
    ----------
    frames : frame name -> (H, W) image; the ``flat_<level>`` frames are used, and ``black`` /
        ``white`` where no flat frame has level 0 / 1.
    min_range : pixels with ``white − black`` below this (grey levels) are not used.
    roi : the central fraction of the image (each axis) that is averaged (the projector's cone).

    Returns
    -------
    ProjectorResponse

    Raises
    ------
    SightlineError : fewer than one level between 0 and 1, no black/white reference, or no usable pixel.
    """
    flats = {}
    for n, img in frames.items():
        x = flat_level(n)
        if x is not None:
            flats[x] = np.asarray(img, np.float64)
    black = flats.get(0.0, frames.get("black"))
    white = flats.get(1.0, frames.get("white"))
    if black is None or white is None:
        raise SightlineError("flat frames need a black and a white reference (flat_0 / flat_1, or black / white)")
    black = np.asarray(black, np.float64)
    white = np.asarray(white, np.float64)
    inner = sorted(x for x in flats if 0 < x < 1)
    if not inner:
        raise SightlineError("no flat frame with a level strictly between 0 and 1")
    H, W = black.shape
    r0, c0 = int(H * (1 - roi) / 2), int(W * (1 - roi) / 2)
    sl = (slice(r0, H - r0), slice(c0, W - c0))
    rng_ = (white - black)[sl]
    ok = rng_ > min_range
    if not ok.any():
        raise SightlineError(f"no pixel with white − black > {min_range} grey levels in the central region")
    resp = [float(np.median(((flats[x] - black)[sl])[ok] / rng_[ok])) for x in inner]
    return ProjectorResponse(np.array(inner), np.array(resp), "flat frames")


def compensate_decoding(decoding: FringeDecoding, response: ProjectorResponse,
                        patterns: PatternSet) -> FringeDecoding:
    """A decoding with the response's phase error removed (look-up table on the wrapped phase).

    Parameters
    ----------
    decoding : from :func:`sightline.detect.fringe.decode` of patterns that were *not* pre-distorted.
    response : the unit's response.
    patterns : the projected pattern set (its period and steps).

    Returns
    -------
    FringeDecoding with corrected ``u`` and ``v`` (mask, modulation and the rest unchanged).
    """
    u = response.correct_coordinate(decoding.u, patterns.period, patterns.steps)
    v = response.correct_coordinate(decoding.v, patterns.period, patterns.steps)
    return replace(decoding, u=u.astype(np.float32), v=v.astype(np.float32))


def linearity_check(response: ProjectorResponse, patterns: PatternSet, *, tolerance_px: float = TOLERANCE_PX) -> dict:
    """Does the unit need response compensation? The phase error its response causes.

    Parameters
    ----------
    response : the measured response.
    patterns : the pattern set (period, steps).
    tolerance_px : largest acceptable coordinate error (projector px).

    Returns
    -------
    dict: ``gamma``, ``max_deviation`` (of ``g`` from linear), ``max_phase_error_rad``,
    ``max_coordinate_error_px`` (``P/2π`` times it), ``tolerance_px`` and ``needs_compensation``.
    """
    e = response.max_phase_error(patterns.steps)
    px = patterns.period / (2 * np.pi) * e
    return {"gamma": response.gamma, "max_deviation": response.max_deviation, "max_phase_error_rad": e,
            "max_coordinate_error_px": px, "tolerance_px": float(tolerance_px),
            "needs_compensation": bool(px > tolerance_px)}


__all__ = ["FLAT_RE", "TOLERANCE_PX", "response_from_gamma_frame", "flat_level", "response_from_flat_frames",
           "compensate_decoding", "linearity_check"]
