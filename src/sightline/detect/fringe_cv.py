"""The OpenCV kernel of fringe decoding: uint8 frames with ≤ 8 Gray bits per direction.

:func:`sightline.detect.fringe.decode` sends such frames here (:func:`handles`); other frames
(uint16, float, more Gray bits) go through its numpy path. The two agree: masks and reason counts
identical, coordinates within ~1e-4 px (tests/test_fringe.py). Phase by ``cv2.phase`` plus one
Newton step (:func:`phase_cv`), Gray bits by uint8 compares against the offset, one ``cv2.LUT`` to
the stripe center, unwrapping by one rounding (docs/benchmarks_fringe.md).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sightline.targets.fringe_patterns import DIRECTIONS, PatternSet, gray_tables


def phase_cv(S, C, M=None) -> np.ndarray:
    """``atan2(S, C)`` (float32, ≈ [0, 2π)) by ``cv2.phase`` plus one Newton step (max error ≈ 3e-7 rad).

    ``cv2.phase`` alone is off by up to 1.7e-4 rad (4e-4 px at P = 16); the step adds
    ``ε = (S cos φ − C sin φ) / |(S, C)|`` with ``cos φ, sin φ`` from ``cv2.polarToCart``, so the
    error is ``ε³/3`` plus float32 rounding. The result may leave [0, 2π) by ~2e-4 rad (harmless for
    the unwrapping below). NaN where ``S = C = 0``.

    Parameters
    ----------
    S, C : float32 arrays of one shape.
    M : ``|(S, C)|`` if already computed.

    Returns
    -------
    float32 array of phases.
    """
    import cv2

    p = cv2.phase(C, S)
    if M is None:
        M = cv2.magnitude(C, S)
    cs, sn = cv2.polarToCart(None, p)
    cv2.multiply(cs, S, dst=cs)
    cv2.multiply(sn, C, dst=sn)
    cv2.subtract(cs, sn, dst=cs)
    with np.errstate(invalid="ignore", divide="ignore"):
        np.divide(cs, M, out=cs)
    cv2.add(p, cs, dst=p)
    return p


@lru_cache(maxsize=32)
def _gray_center_table(nb: int) -> np.ndarray:
    """256-entry float32 table: packed Gray code (nb ≤ 8 bits) → center of its half-period stripe, in periods.

    The stripe ``j`` covers ``c + ½ ∈ [j P/2, (j + 1) P/2)``; its center is ``(j + ½)/2`` periods.
    """
    jt, _ = gray_tables(nb)
    t = np.zeros(256, np.float32)
    t[:len(jt)] = (jt + 0.5) / 2
    return t


@lru_cache(maxsize=32)
def _phase_weights(N: int):
    """How ``S = Σ sin δ_k I_k`` and ``C = Σ cos δ_k I_k`` are formed for N steps (``δ_k = 2π k / N``).

    Per sum ``(True, (p, n))`` when the weights are +1 at ``p``, −1 at ``n`` and 0 elsewhere (one
    subtraction of two frames), else ``(False, ((k, w_k), …))`` over the non-zero weights (rounded to
    12 decimals, so 4 steps give exact ±1 and 0). Computed once per N instead of once per block.
    """
    deltas = 2 * np.pi * np.arange(N) / N
    out = []
    for w in (np.round(np.sin(deltas), 12), np.round(np.cos(deltas), 12)):
        pos = [k for k in range(N) if w[k] == 1]
        neg = [k for k in range(N) if w[k] == -1]
        if len(pos) == 1 and len(neg) == 1 and all(w[k] == 0 for k in range(N) if k not in pos + neg):
            out.append((True, (pos[0], neg[0])))
        else:
            out.append((False, tuple((k, float(w[k])) for k in range(N) if w[k] != 0)))
    return tuple(out)


def handles(frames, patterns: PatternSet, need) -> bool:
    """Whether :func:`decode_cv` takes these frames: uint8, ≤ 8 Gray bits per direction (any number of steps).

    Parameters
    ----------
    frames : frame name -> (H, W) image.
    patterns : the projected :class:`~sightline.targets.fringe_patterns.PatternSet`.
    need : the phase and Gray frame names.

    Returns
    -------
    bool
    """
    try:
        import cv2  # noqa: F401
    except ImportError:  # pragma: no cover - opencv is a dependency
        return False
    return (all(np.asarray(frames[n]).dtype == np.uint8 for n in need)
            and all(patterns.gray_bits(d) <= 8 for d in patterns.directions))


def _decode_direction_cv(frames, patterns: PatternSet, d: str, min_mod: float, min_contrast: float,
                         c_out=None, A_out=None, B_out=None):
    """One direction of a row block of uint8 frames with OpenCV kernels.

    Returns ``c`` (float32 projector coordinate), ``A`` (offset), ``B`` (modulation), the uint8 0/255
    masks ``low``, ``weak``, ``sat``, ``outside``; ``c``, ``A``, ``B`` are written into ``c_out``,
    ``A_out``, ``B_out`` where given (float32 blocks of the frames' shape: no copy afterwards).

    Unwrapping: the Gray stripe ``j`` (complementary code, n + 1 bits) gives the coordinate to within
    its stripe, center ``g = (j + ½)/2`` periods; the wrapped phase gives ``f = φ/2π`` modulo 1; the
    period count is ``n = rint(g − f)``, i.e. the unwrapped ``f + n`` closest to the stripe center.
    This is the k1/k2 rule of the module docstring written as one rounding: ``|f + n − g| ≤ ½``, so a
    Gray bit misread within ±P/4 of its edge (stripe center off by P/2) still gives the right period.
    """
    import cv2

    N = patterns.steps
    imgs = [np.asarray(frames[f"phase_{d}_{k:02d}"]) for k in range(N)]
    acc = []
    for pair, terms in _phase_weights(N):
        if pair:
            acc.append(cv2.subtract(imgs[terms[0]], imgs[terms[1]], dtype=cv2.CV_32F))
            continue
        a = None
        for k, wk in terms:
            f = imgs[k].astype(np.float32)
            if a is None:
                a = cv2.multiply(f, wk)
            else:
                cv2.scaleAdd(f, wk, a, dst=a)
        acc.append(a)
    S, C = acc
    tot = cv2.add(imgs[0], imgs[1], dtype=cv2.CV_32F)        # Σ I_k, exact in float32
    mx = cv2.max(imgs[0], imgs[1])
    for img in imgs[2:]:
        cv2.add(tot, img, dst=tot, dtype=cv2.CV_32F)
        cv2.max(mx, img, dst=mx)
    M = cv2.magnitude(C, S)                                  # B = (2/N) M
    phi = phase_cv(S, C, M)
    # Gray bit = frame > A = Σ/N  ⇔  frame > ⌊Σ/N⌋ (integers) = rint((Σ − (N − 1)/2)/N) (no ties): uint8
    thr = cv2.convertScaleAbs(tot, alpha=1.0 / N, beta=-(N - 1) / (2.0 * N))
    nb = patterns.gray_bits(d)
    code = None
    for b in range(nb):
        bit = cv2.compare(np.asarray(frames[f"gray_{d}_{b:02d}"]), thr, cv2.CMP_GT)
        cv2.bitwise_and(bit, 1 << (nb - 1 - b), dst=bit)
        code = bit if code is None else cv2.bitwise_or(code, bit, dst=code)
    g = cv2.LUT(code, _gray_center_table(nb))                # stripe center (periods)
    inv2pi = 1.0 / (2 * np.pi)
    cv2.scaleAdd(phi, -inv2pi, g, dst=g)                     # g − f
    np.rint(g, out=g)                                        # period count n
    P = patterns.period
    c = cv2.addWeighted(g, P, phi, P * inv2pi, -0.5, dst=c_out)   # (n + f) P − ½
    A = cv2.multiply(tot, 1.0 / N, dst=A_out)
    B = cv2.multiply(M, 2.0 / N, dst=B_out)
    low = cv2.compare(B, float(np.float32(min_mod)), cv2.CMP_LT)
    cv2.multiply(A, float(np.float32(min_contrast)), dst=tot)
    weak = cv2.compare(B, tot, cv2.CMP_LT)
    sat = cv2.compare(mx, 255, cv2.CMP_GE)
    outside = cv2.inRange(c, -0.5, patterns.size(d) - 0.5)
    cv2.bitwise_not(outside, dst=outside)
    return c, A, B, low, weak, sat, outside


def decode_cv(frames, patterns: PatternSet, need, H, W, min_modulation, min_contrast, noise_sigma):
    """Decode uint8 frames (see :func:`handles`) with OpenCV kernels, in row blocks.

    The same quantities as the numpy path of :func:`sightline.detect.fringe.decode` (masks and reason
    counts identical, coordinates within ~1e-4 px; see docs/benchmarks_fringe.md).

    Parameters
    ----------
    frames : frame name -> (H, W) uint8 image (validated by the caller).
    patterns : the projected pattern set.
    need : the phase and Gray frame names.
    H, W : image size.
    min_modulation, min_contrast, noise_sigma : see :func:`sightline.detect.fringe.decode`.

    Returns
    -------
    u, v, mask, offset, modulation, sigma_px, reasons : the fields of
    :class:`sightline.detect.fringe.FringeDecoding`.
    """
    import cv2

    nan = np.float32(np.nan)
    out = {d: np.empty((H, W), np.float32) for d in patterns.directions}
    mask = np.empty((H, W), np.uint8)
    A0 = np.empty((H, W), np.float32)
    Bmin = np.empty((H, W), np.float32)
    sig = np.empty((H, W), np.float32)
    sig_num = np.float32(patterns.period / (2 * np.pi) * np.sqrt(2.0 / patterns.steps) * noise_sigma)
    reasons = {}
    cnt = cv2.countNonZero
    rows = max(1, CV_BLOCK_PIXELS // max(W, 1))
    min_mod = min_modulation * 255.0
    nanblk = None
    for r0 in range(0, H, rows):
        sl = slice(r0, min(H, r0 + rows))
        blk = {n: frames[n][sl] for n in need}
        m_blk = None
        for i, d in enumerate(patterns.directions):
            first = i == 0                                   # the offset and modulation go straight to the outputs
            c, A, B, low, weak, sat, outside = _decode_direction_cv(
                blk, patterns, d, min_mod, min_contrast, out[d][sl], A0[sl] if first else None,
                Bmin[sl] if first else None)
            weak_only = cv2.bitwise_and(weak, cv2.bitwise_not(low))
            lw = cv2.bitwise_or(low, weak)
            bad = cv2.bitwise_or(lw, sat)
            unwrap = cv2.bitwise_and(outside, cv2.bitwise_not(lw))
            cv2.bitwise_or(bad, outside, dst=bad)
            for key, val in ((f"low_modulation_{d}", low), (f"low_contrast_{d}", weak_only),
                             (f"saturated_{d}", sat), (f"unwrap_{d}", unwrap)):
                reasons[key] = reasons.get(key, 0) + cnt(val)
            if first:
                m_blk = bad
            else:
                cv2.bitwise_or(m_blk, bad, dst=m_blk)
                cv2.min(Bmin[sl], B, dst=Bmin[sl])
        if nanblk is None or nanblk.shape != m_blk.shape:
            nanblk = np.full(m_blk.shape, nan, np.float32)
        for d in patterns.directions:
            cv2.copyTo(nanblk, m_blk, dst=out[d][sl])
        cv2.bitwise_not(m_blk, dst=m_blk)
        cv2.bitwise_and(m_blk, 1, dst=mask[sl])
        sb = np.maximum(Bmin[sl], np.float32(1e-6), out=sig[sl])   # the coordinate std, block by block
        np.divide(sig_num, sb, out=sb)
    mask = mask.view(bool)
    reasons["valid"] = int(np.count_nonzero(mask))
    for d in DIRECTIONS:
        if d not in out:
            out[d] = np.full((H, W), nan, np.float32)
    return out["x"], out["y"], mask, A0, Bmin, sig, reasons


#: pixels per row block of the OpenCV kernel
CV_BLOCK_PIXELS = 1 << 17


__all__ = ["phase_cv", "handles", "decode_cv", "CV_BLOCK_PIXELS"]
