"""Fringe patterns for a projector and their decoding into projector coordinates per camera pixel.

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

uint8 frames with ≤ 8 Gray bits per direction go through an OpenCV kernel (:func:`_decode_cv`: the
same quantities, masks identical, coordinates within ~1e-4 px of the numpy path, ≈ 2.5× faster; see
docs/benchmarks_fringe.md); ``FAST_DECODE = False`` forces the numpy path.

Multi-frequency heterodyne unwrapping is not implemented (the Gray code does the unwrapping).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from sightline.errors import ImageReadError, SightlineError

SCHEMA = "sightline.patterns/1"
DIRECTIONS = ("x", "y")


class CaptureError(ImageReadError):
    """A capture set is incomplete or unusable (missing frames, mismatched sizes, saturated or black)."""


def gray_encode(j):
    """Gray code of non-negative integers ``j`` (array_like)."""
    j = np.asarray(j, dtype=np.int64)
    return j ^ (j >> 1)


def gray_decode_bits(bits):
    """Integers from their Gray-code bits (MSB first), ``bits`` a sequence of equal-shape bool arrays."""
    b = None
    value = None
    for g in bits:
        g = np.asarray(g, dtype=bool)
        b = g if b is None else (b ^ g)
        value = b.astype(np.int32) if value is None else (value << 1) | b
    return value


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
        return self.width if d == "x" else self.height

    def gray_bits(self, d: str) -> int:
        """Number of Gray frames in direction ``d`` (n + 1: n for the period index, one complementary)."""
        n_periods = int(np.ceil(self.size(d) / self.period))
        return max(1, int(np.ceil(np.log2(max(n_periods, 2))))) + 1

    def deltas(self) -> np.ndarray:
        return 2 * np.pi * np.arange(self.steps) / self.steps

    @property
    def frame_names(self) -> tuple[str, ...]:
        names = ["white", "black"]
        for d in self.directions:
            names += [f"phase_{d}_{k:02d}" for k in range(self.steps)]
            names += [f"gray_{d}_{b:02d}" for b in range(self.gray_bits(d))]
        if self.gamma_levels:
            names.append("gamma")
        return tuple(names)

    def gamma_values(self) -> np.ndarray:
        """The grey levels (0..1) of the response-check bands, left to right."""
        return np.linspace(0.0, 1.0, self.gamma_levels) if self.gamma_levels else np.zeros(0)

    # ------------------------------------------------------------------ the patterns as functions
    def value(self, name: str, u, v) -> np.ndarray:
        """Projected intensity (0..1) of frame ``name`` at continuous projector coordinates ``(u, v)`` (px).

        This is the pattern itself (an ideal projector); :meth:`image` samples it at the pixel centers.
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
        """Frame ``name`` as a (height, width) image sampled at the projector pixel centers."""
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
        return {"schema": SCHEMA, "width": self.width, "height": self.height, "steps": self.steps,
                "period": self.period, "directions": list(self.directions), "gamma_levels": self.gamma_levels,
                "gray_bits": {d: self.gray_bits(d) for d in self.directions}, "frames": list(self.frame_names),
                "coding": "phase I_k = 1/2 + 1/2 cos(2 pi (c + 1/2)/period - 2 pi k/steps); complementary Gray "
                          "code of j = floor(2 (c + 1/2)/period), MSB first; pixel-center origin"}

    @classmethod
    def from_dict(cls, d: dict) -> "PatternSet":
        from sightline.errors import FileFormatError

        if d.get("schema") != SCHEMA:
            raise FileFormatError(f"not a pattern manifest (schema {d.get('schema')!r}, expected {SCHEMA!r})")
        try:
            return cls(int(d["width"]), int(d["height"]), int(d["steps"]), float(d["period"]),
                       tuple(d.get("directions", DIRECTIONS)), int(d.get("gamma_levels", 0)))
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"malformed pattern manifest: {exc}") from None


# ====================================================================== capture validation
def full_scale(dtype) -> float:
    """The largest grey value of an image dtype (255, 65535; 255 for floats, our float convention)."""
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


# ====================================================================== decoding
@dataclass
class FringeDecoding:
    """Projector coordinates per camera pixel.

    All maps are (H, W) float32 (``mask`` bool); coordinates are NaN where ``mask`` is False.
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


@lru_cache(maxsize=32)
def _gray_tables(nb: int):
    """Lookup tables packed Gray code (nb bits, MSB first) → stripe index j, and → period index k1 (first nb − 1 bits)."""
    g = np.arange(1 << nb, dtype=np.int64)
    jt = gray_decode_bits([(g >> (nb - 1 - i)) & 1 for i in range(nb)]).astype(np.int32)
    k1t = gray_decode_bits([(g >> (nb - 1 - i)) & 1 for i in range(nb - 1)]).astype(np.int32)
    return jt, k1t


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
    jt, k1t = _gray_tables(nb)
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


def phase_cv(S, C, M=None) -> np.ndarray:
    """``atan2(S, C)`` (float32, ≈ [0, 2π)) by ``cv2.phase`` plus one Newton step (max error ≈ 3e-7 rad).

    ``cv2.phase`` alone is off by up to 1.7e-4 rad (4e-4 px at P = 16); the step adds
    ``ε = (S cos φ − C sin φ) / |(S, C)|`` with ``cos φ, sin φ`` from ``cv2.polarToCart``, so the
    error is ``ε³/3`` plus float32 rounding. The result may leave [0, 2π) by ~2e-4 rad (harmless for
    the unwrapping below). ``M``: ``|(S, C)|`` if already computed. NaN where ``S = C = 0``.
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
    jt, _ = _gray_tables(nb)
    t = np.zeros(256, np.float32)
    t[:len(jt)] = (jt + 0.5) / 2
    return t


def _fast_path(frames, patterns: PatternSet, need) -> bool:
    """The OpenCV kernel handles uint8 frames with ≤ 8 Gray bits per direction (any number of steps)."""
    try:
        import cv2  # noqa: F401
    except ImportError:  # pragma: no cover - opencv is a dependency
        return False
    return (FAST_DECODE and all(np.asarray(frames[n]).dtype == np.uint8 for n in need)
            and all(patterns.gray_bits(d) <= 8 for d in patterns.directions))


def _decode_direction_cv(frames, patterns: PatternSet, d: str, min_mod: float, min_contrast: float):
    """One direction of a row block of uint8 frames with OpenCV kernels.

    Returns ``c`` (float32 projector coordinate), ``A`` (offset), ``B`` (modulation), the uint8 0/255
    masks ``low``, ``weak``, ``sat``, ``outside``.

    Unwrapping: the Gray stripe ``j`` (complementary code, n + 1 bits) gives the coordinate to within
    its stripe, center ``g = (j + ½)/2`` periods; the wrapped phase gives ``f = φ/2π`` modulo 1; the
    period count is ``n = rint(g − f)``, i.e. the unwrapped ``f + n`` closest to the stripe center.
    This is the k1/k2 rule of the module docstring written as one rounding: ``|f + n − g| ≤ ½``, so a
    Gray bit misread within ±P/4 of its edge (stripe center off by P/2) still gives the right period.
    """
    import cv2

    N = patterns.steps
    deltas = patterns.deltas()
    imgs = [np.asarray(frames[f"phase_{d}_{k:02d}"]) for k in range(N)]
    ws = np.round(np.sin(deltas), 12), np.round(np.cos(deltas), 12)
    acc = []
    for w in ws:
        pos = [k for k in range(N) if w[k] == 1]
        neg = [k for k in range(N) if w[k] == -1]
        if len(pos) == 1 and len(neg) == 1 and all(w[k] == 0 for k in range(N) if k not in pos + neg):
            acc.append(cv2.subtract(imgs[pos[0]], imgs[neg[0]], dtype=cv2.CV_32F))
            continue
        a = None
        for k in range(N):
            if w[k] == 0:
                continue
            f = imgs[k].astype(np.float32)
            if a is None:
                a = cv2.multiply(f, float(w[k]))
            else:
                cv2.scaleAdd(f, float(w[k]), a, dst=a)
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
    c = cv2.addWeighted(g, P, phi, P * inv2pi, -0.5)         # (n + f) P − ½
    A = cv2.multiply(tot, 1.0 / N)
    B = cv2.multiply(M, 2.0 / N)
    low = cv2.compare(B, float(np.float32(min_mod)), cv2.CMP_LT)
    cv2.multiply(A, float(np.float32(min_contrast)), dst=tot)
    weak = cv2.compare(B, tot, cv2.CMP_LT)
    sat = cv2.compare(mx, 255, cv2.CMP_GE)
    outside = cv2.inRange(c, -0.5, patterns.size(d) - 0.5)
    cv2.bitwise_not(outside, dst=outside)
    return c, A, B, low, weak, sat, outside


def _decode_cv(frames, patterns: PatternSet, need, H, W, min_modulation, min_contrast, noise_sigma):
    import cv2

    nan = np.float32(np.nan)
    out = {d: np.empty((H, W), np.float32) for d in patterns.directions}
    mask = np.empty((H, W), np.uint8)
    A0 = np.empty((H, W), np.float32)
    Bmin = np.empty((H, W), np.float32)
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
            c, A, B, low, weak, sat, outside = _decode_direction_cv(blk, patterns, d, min_mod, min_contrast)
            weak_only = cv2.bitwise_and(weak, cv2.bitwise_not(low))
            lw = cv2.bitwise_or(low, weak)
            bad = cv2.bitwise_or(lw, sat)
            unwrap = cv2.bitwise_and(outside, cv2.bitwise_not(lw))
            cv2.bitwise_or(bad, outside, dst=bad)
            for key, val in ((f"low_modulation_{d}", low), (f"low_contrast_{d}", weak_only),
                             (f"saturated_{d}", sat), (f"unwrap_{d}", unwrap)):
                reasons[key] = reasons.get(key, 0) + cnt(val)
            if i == 0:
                m_blk = bad
                A0[sl] = A
                Bmin[sl] = B
            else:
                cv2.bitwise_or(m_blk, bad, dst=m_blk)
                cv2.min(Bmin[sl], B, dst=Bmin[sl])
            out[d][sl] = c
        if nanblk is None or nanblk.shape != m_blk.shape:
            nanblk = np.full(m_blk.shape, nan, np.float32)
        for d in patterns.directions:
            cv2.copyTo(nanblk, m_blk, dst=out[d][sl])
        cv2.bitwise_not(m_blk, dst=m_blk)
        cv2.bitwise_and(m_blk, 1, dst=mask[sl])
    mask = mask.view(bool)
    sig = np.maximum(Bmin, np.float32(1e-6))
    np.divide(np.float32(patterns.period / (2 * np.pi) * np.sqrt(2.0 / patterns.steps) * noise_sigma), sig, out=sig)
    reasons["valid"] = int(np.count_nonzero(mask))
    for d in DIRECTIONS:
        if d not in out:
            out[d] = np.full((H, W), nan, np.float32)
    return FringeDecoding(u=out["x"], v=out["y"], mask=mask, offset=A0, modulation=Bmin, sigma_px=sig,
                          reasons=reasons)


#: decode uint8 frames with the OpenCV kernel (:func:`_decode_cv`); False: always the numpy path
FAST_DECODE = True

#: pixels per row block of the OpenCV kernel
CV_BLOCK_PIXELS = 1 << 17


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
    if _fast_path(frames, patterns, need):
        return _decode_cv(frames, patterns, need, H, W, min_modulation, min_contrast, noise_sigma)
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


# ====================================================================== response (gamma) check
@dataclass(frozen=True)
class ResponseCurve:
    """Camera response to the projector's grey levels, measured with the ``gamma`` frame."""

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


__all__ = ["SCHEMA", "PatternSet", "FringeDecoding", "CaptureError", "decode", "validate_frames", "gray_encode",
           "gray_decode_bits", "full_scale", "phase_2pi", "ResponseCurve", "response_curve"]
