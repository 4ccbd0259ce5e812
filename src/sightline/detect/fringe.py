"""Decoding fringe captures into projector coordinates per camera pixel.

The projector's coding scheme (:class:`PatternSet`, the Gray code) is the projector's target and
lives in :mod:`sightline.targets.fringe_patterns`; it is re-exported here.

Patterns (:class:`PatternSet`)
------------------------------
For each projector direction ``d`` in ``("x", "y")``:

* ``phase_d_KK`` — N-step phase shifting (N ≥ 3), ``I_k = ½ + ½ cos(θ − δ_k)`` with
  ``θ = 2π (c + ½) / P``, ``δ_k = 2π k / N``, ``c`` the projector coordinate (px, pixel-center origin,
  so θ = 0 on the left/top edge of the projector image) and ``P`` the fringe period (px);
* ``gray_d_BB`` — complementary Gray code: ``n + 1`` bits (MSB first) of the Gray code of the
  half-period stripe index ``j = ⌊2 (c + ½) / P⌋``, ``n = ⌈log2 ⌈size / P⌉⌉``. The first ``n`` bits
  are the Gray code of the period index ``k1 = j >> 1``; all ``n + 1`` give ``k2 = (j + 1) >> 1``,
  whose stripe edges fall in the middle of the periods. Unwrapping takes ``k2`` where the wrapped
  phase is within a quarter period of a period edge and ``k1`` elsewhere, so a Gray bit that is
  misread within ±P/4 of its edge (blur, defocus) never causes a period jump.

plus ``white`` and ``black`` (full on / off: the capture checks and the response normalisation) and
optionally ``gamma``: ``gamma_levels`` vertical bands of constant grey levels
``0 … 1`` across the projector width (the response check, :func:`response_curve`).

Decoding (:func:`decode`)
-------------------------
Per camera pixel, vectorised in float32 (frames are consumed one at a time; no loops over pixels):
wrapped phase ``φ = atan2(Σ I_k sin δ_k, Σ I_k cos δ_k)``, offset ``A = mean I_k``, modulation
``B = (2/N) |Σ I_k e^{iδ_k}|``; the Gray bits are thresholded against ``A``; the mask drops pixels
with low modulation (shadows, dark surface), low contrast ``B/A``, saturation in any phase frame,
and projector coordinates outside the projector (``unwrap_*``; a Gray/phase disagreement of more than
¾ period, also tested, cannot occur: the unwrapping keeps it ≤ P/2). Quality per pixel: ``sigma_px``, the predicted
standard deviation of the projector coordinate, ``P/(2π) · √(2/N) · σ_I / B`` for an image noise
``σ_I`` (grey levels).

uint8 frames with ≤ 8 Gray bits per direction go through the OpenCV kernel of
:mod:`sightline.detect.fringe_cv` (the same quantities, masks identical, coordinates within ~1e-4 px
of the numpy path here, ≈ 2.5× faster; see docs/benchmarks_fringe.md); other frames (uint16, float,
more Gray bits) through the numpy path. Capture validation and the response check are in
:mod:`sightline.detect.fringe_capture`.

Multi-frequency heterodyne unwrapping is not implemented (the Gray code does the unwrapping).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.detect.fringe_capture import CaptureError, ResponseCurve, full_scale, response_curve, validate_frames
from sightline.detect.fringe_cv import decode_cv, handles, phase_cv
from sightline.targets.fringe_patterns import (DIRECTIONS, SCHEMA, PatternSet, gray_decode_bits, gray_encode,
                                               gray_tables)

# ====================================================================== decoding
@dataclass
class FringeDecoding:
    """Projector coordinates per camera pixel.

    All maps are (H, W) float32 (``mask`` bool); coordinates are NaN where ``mask`` is False.

    Parameters
    ----------
    u, v : projector x, y (px, pixel-center origin).
    mask : valid pixels.
    offset : A, the mean of the phase frames (grey levels).
    modulation : B, the smaller of the directions' modulations (grey levels).
    sigma_px : predicted std of the projector coordinate (px), the larger of the directions.
    reasons : why pixels were masked: reason -> count (and ``valid``).
    """

    u: np.ndarray            #: projector x (px, pixel-center origin)
    v: np.ndarray            #: projector y (px)
    mask: np.ndarray         #: valid pixels
    offset: np.ndarray       #: A, mean of the phase frames (grey levels)
    modulation: np.ndarray   #: B, the smaller of the two directions' modulations (grey levels)
    sigma_px: np.ndarray     #: predicted std of the projector coordinate (px), larger of the two directions
    reasons: dict = field(default_factory=dict)  #: why pixels were masked: reason -> count

    @property
    def coords(self) -> np.ndarray:
        """(H, W, 2) projector coordinates (u, v)."""
        return np.stack([self.u, self.v], axis=-1)


def _accumulate(acc, I, w):
    """acc + w·I without multiplications for the weights 0 and ±1 (4-step: all of them)."""
    if abs(w) < 1e-9:
        return np.zeros_like(I) if acc is None else acc
    if abs(abs(w) - 1) < 1e-9:
        if acc is None:
            return I.copy() if w > 0 else -I
        if w > 0:
            acc += I
        else:
            acc -= I
        return acc
    if acc is None:
        return np.float32(w) * I
    acc += np.float32(w) * I
    return acc


#: pixels decoded at once (row blocks): block temporaries stay in the CPU cache (≈ 2× faster than whole frames)
BLOCK_PIXELS = 1 << 16

#: odd least-squares polynomial for atan(t), t in [0, 1]: max error 2.7e-7 rad (7e-7 px at P = 16)
_ATAN_COEFFS = tuple(np.float32(c) for c in (0.99999663, -0.33318301, 0.198132, -0.13247467, 0.07981017,
                                              -0.03372501, 0.00684231))


def phase_2pi(S, C) -> np.ndarray:
    """``atan2(S, C)`` mapped to [0, 2π), float32, by an octant-reduced polynomial (max error 3e-7 rad).

    numpy's float32 ``arctan2`` is scalar (~40–90 ns per element here); this is ~15 vectorised
    operations, in place.

    Parameters
    ----------
    S, C : arrays of one shape (the sine and cosine sums).

    Returns
    -------
    float32 array of phases in [0, 2π).
    """
    S = np.asarray(S, np.float32)
    C = np.asarray(C, np.float32)
    ax = np.abs(C)
    ay = np.abs(S)
    swap = ay > ax
    t = np.minimum(ax, ay)
    np.maximum(ax, ay, out=ax)
    np.maximum(ax, np.float32(1e-30), out=ax)
    t /= ax                                     # t in [0, 1]
    s = t * t
    p = np.full_like(t, _ATAN_COEFFS[-1])
    for c in _ATAN_COEFFS[-2::-1]:
        p *= s
        p += c
    p *= t                                      # atan(t) in [0, π/4]
    half = np.float32(0.5 * np.pi)
    np.subtract(half, p, out=p, where=swap)     # octant → [0, π/2]
    np.subtract(np.float32(np.pi), p, out=p, where=C < 0)
    np.subtract(np.float32(2 * np.pi), p, out=p, where=S < 0)
    return p


def _decode_direction(frames, patterns: PatternSet, d: str):
    N = patterns.steps
    deltas = patterns.deltas()
    S = C = A = None
    sat = None
    isum = None
    first = np.asarray(frames[f"phase_{d}_00"])
    integer = first.dtype.kind in "ui"
    for k in range(N):
        img = np.asarray(frames[f"phase_{d}_{k:02d}"])
        fs = full_scale(img.dtype)
        I = img.astype(np.float32)
        s, c = np.sin(deltas[k]), np.cos(deltas[k])
        if A is None:
            A = I.copy()
        else:
            A += I
        S = _accumulate(S, I, s)
        C = _accumulate(C, I, c)
        s_k = (img >= fs) if integer else (I >= fs)
        sat = s_k if sat is None else np.logical_or(sat, s_k, out=sat)
        if integer:
            isum = img.astype(np.int32) if isum is None else (isum + img)
    A *= np.float32(1.0 / N)
    B = np.sqrt(S * S + C * C)
    B *= np.float32(2.0 / N)
    phi = phase_2pi(S, C)
    del S, C
    nb = patterns.gray_bits(d)
    # Gray bit = frame > A. For integer images, I > Σ/N  ⇔  I > ⌊Σ/N⌋ exactly: compare in the image dtype
    if integer:
        thr = (isum // N).astype(first.dtype)
        del isum
        bits = [np.asarray(frames[f"gray_{d}_{b:02d}"]) > thr for b in range(nb)]
    else:
        bits = [np.asarray(frames[f"gray_{d}_{b:02d}"], dtype=np.float32) > A for b in range(nb)]
    # Gray → binary via a lookup table on the packed code (n + 1 ≤ 16 bits)
    code = np.zeros(A.shape, np.uint16 if nb <= 16 else np.int64)
    for b in bits:
        code <<= 1
        code |= b
    del bits
    jt, k1t = gray_tables(nb)
    j = jt[code]
    k1 = k1t[code]
    del code
    k2 = (j + 1) >> 1
    q = np.float32(0.5 * np.pi)
    k = np.where(phi < q, k2, np.where(phi > 3 * q, k2 - 1, k1))
    P = np.float32(patterns.period)
    c = phi
    c *= np.float32(1 / (2 * np.pi))
    c += k
    c *= P
    c -= np.float32(0.5)
    # Gray / phase agreement: c must lie within ¾ period of the Gray stripe's center
    gray_center = (j.astype(np.float32) + np.float32(0.5)) * (P * np.float32(0.5)) - np.float32(0.5)
    gray_center -= c
    consistent = np.abs(gray_center) <= np.float32(0.75) * P
    inside = (c >= -0.5) & (c <= patterns.size(d) - 0.5)
    return c, A, B, sat, consistent & inside


def decode(frames: dict, patterns: PatternSet, *, min_modulation: float = 0.03, min_contrast: float = 0.1,
           noise_sigma: float = 1.0) -> FringeDecoding:
    """Decode one camera's frames into projector coordinates per pixel.

    Parameters
    ----------
    frames : frame name -> (H, W) image (uint8, uint16 or float on the 0..255 scale); at least the
        phase and Gray frames of ``patterns`` (``white``/``black``/``gamma`` are not needed here).
    patterns : the projected :class:`PatternSet`.
    min_modulation : mask pixels whose modulation B is below this fraction of full scale (shadows,
        dark or absorbing surface).
    min_contrast : mask pixels with ``B / A`` below this (ambient light swamping the fringes).
    noise_sigma : image noise (grey levels) used for ``sigma_px``.

    Returns
    -------
    :class:`FringeDecoding`.
    """
    need = [n for n in patterns.frame_names if n.startswith(("phase_", "gray_"))]
    missing = [n for n in need if n not in frames]
    if missing:
        raise CaptureError(f"{len(missing)} pattern frame(s) missing for decoding: {', '.join(missing[:6])}")
    fs = full_scale(np.asarray(frames[need[0]]).dtype)
    shape = np.shape(frames[need[0]])
    if len(shape) != 2:
        raise CaptureError(f"expected single-channel (H, W) frames, got shape {shape}")
    H, W = shape
    for n in need:
        if np.shape(frames[n]) != shape:
            raise CaptureError(f"frame {n}: size {np.shape(frames[n])[1::-1]} differs from {need[0]} {shape[::-1]}")
    if handles(frames, patterns, need):
        u, v, mask, A0, Bmin, sig, reasons = decode_cv(frames, patterns, need, H, W, min_modulation, min_contrast,
                                                       noise_sigma)
        return FringeDecoding(u=u, v=v, mask=mask, offset=A0, modulation=Bmin, sigma_px=sig, reasons=reasons)
    return _decode_numpy(frames, patterns, need, H, W, fs, min_modulation, min_contrast, noise_sigma)


def _decode_numpy(frames, patterns: PatternSet, need, H, W, fs, min_modulation, min_contrast, noise_sigma):
    """The numpy path of :func:`decode` (any frame dtype), in row blocks of :data:`BLOCK_PIXELS`."""
    nan = np.float32(np.nan)
    u = np.full((H, W), nan, np.float32)
    v = np.full((H, W), nan, np.float32)
    mask = np.empty((H, W), bool)
    A0 = np.empty((H, W), np.float32)
    Bmin = np.empty((H, W), np.float32)
    reasons = {}
    out = {"x": u, "y": v}
    # row blocks of ~BLOCK_PIXELS: every operation is per pixel, and block-sized temporaries stay in cache
    rows = max(1, BLOCK_PIXELS // max(W, 1))
    for r0 in range(0, H, rows):
        sl = slice(r0, min(H, r0 + rows))
        blk = {n: frames[n][sl] for n in need}
        m_blk = None
        for i, d in enumerate(patterns.directions):
            c, A, B, sat, ok = _decode_direction(blk, patterns, d)
            low = B < np.float32(min_modulation * fs)
            weak = B < np.float32(min_contrast) * A
            good = ~(low | weak | sat) & ok
            for key, val in ((f"low_modulation_{d}", low), (f"low_contrast_{d}", weak & ~low),
                             (f"saturated_{d}", sat), (f"unwrap_{d}", ~ok & ~low & ~weak)):
                reasons[key] = reasons.get(key, 0) + int(np.count_nonzero(val))
            if i == 0:
                m_blk = good
                A0[sl] = A
                Bmin[sl] = B
            else:
                m_blk &= good
                np.minimum(Bmin[sl], B, out=Bmin[sl])
            out[d][sl] = c
        mask[sl] = m_blk
        for d in patterns.directions:
            out[d][sl][~m_blk] = nan
    sig = np.maximum(Bmin, np.float32(1e-6))
    np.divide(np.float32(patterns.period / (2 * np.pi) * np.sqrt(2.0 / patterns.steps) * noise_sigma), sig, out=sig)
    reasons["valid"] = int(np.count_nonzero(mask))
    return FringeDecoding(u=u, v=v, mask=mask, offset=A0, modulation=Bmin, sigma_px=sig, reasons=reasons)


__all__ = ["FringeDecoding", "decode", "phase_2pi",
           # re-exported from targets.fringe_patterns, detect.fringe_capture, detect.fringe_cv (older import paths)
           "SCHEMA", "DIRECTIONS", "PatternSet", "gray_encode", "gray_decode_bits", "CaptureError", "validate_frames",
           "full_scale", "ResponseCurve", "response_curve", "phase_cv"]
