"""The projector–camera intensity response and the phase error it causes in N-step phase shifting.

A projector driven with grey level ``x`` (0..1) sends light whose camera reading, normalised between
the black and the white frame, is ``g(x)``: ``(I − I_black) / (I_white − I_black) = g(x)``, with
``g(0) = 0``, ``g(1) = 1`` and ``g`` increasing. A linear unit has ``g(x) = x``; a consumer projector
is close to ``g(x) = x^γ`` with γ ≈ 2.2. :class:`ProjectorResponse` holds ``g`` as measured samples,
interpolated by a monotone cubic (PCHIP), and its inverse.

Phase error. N-step phase shifting projects ``x_k = ½ + ½ cos(θ − δ_k)``, ``δ_k = 2πk/N`` and decodes
``φ = atan2(Σ I_k sin δ_k, Σ I_k cos δ_k)``. With ``I_k = a + b g(x_k)`` the offset ``a`` and the gain
``b`` cancel, so the decoded phase ``φ(θ)`` depends on ``g`` and N alone: the harmonics ``jN ± 1`` of
``g(x(θ))`` alias onto the fundamental, an error ``Δ(θ) = φ − θ`` periodic with period ``2π/N``.
:meth:`ProjectorResponse.phase_table` tabulates it; :meth:`ProjectorResponse.correct_coordinate`
removes it from a decoded projector coordinate (the *phase-error look-up table* compensation). The
other compensation, *pre-distortion*, drives the projector with ``g⁻¹(x_k)`` so that the light is
the sinusoid itself (:meth:`ProjectorResponse.inverse`).

The look-up table assumes the camera sees ``g(x_k)`` unblurred: defocus (camera or projector) damps
the harmonics ``jN ± 1`` of the fringe more than the fundamental, so with strong blur the table
over-corrects; pre-distortion is exact whatever the blur (docs/fringe.md measures both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import SightlineError

SCHEMA = "sightline.response/1"


@dataclass(frozen=True)
class ProjectorResponse:
    """A monotone projector–camera response ``g`` on 0..1, from samples.

    Parameters
    ----------
    levels : (L,) projected grey levels 0..1 (sorted on construction; 0 and 1 are added if absent).
    response : (L,) normalised camera response at those levels (made non-decreasing, clipped to 0..1).
    source : where the samples came from (``"gamma frame"``, ``"flat frames"``, ``"gamma=2.2"`` …).
    """

    levels: np.ndarray
    response: np.ndarray
    source: str = ""

    def __post_init__(self):
        x = np.asarray(self.levels, float).ravel()
        y = np.asarray(self.response, float).ravel()
        if x.shape != y.shape:
            raise SightlineError(f"response: {x.size} levels but {y.size} responses")
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        if np.any((x < 0) | (x > 1)):
            raise SightlineError("response: levels must lie in 0..1")
        keep = (x > 0) & (x < 1)
        x = np.concatenate([[0.0], x[keep], [1.0]])
        y = np.concatenate([[0.0], np.clip(y[keep], 0.0, 1.0), [1.0]])
        o = np.argsort(x, kind="stable")
        x, y = x[o], y[o]
        x, idx = np.unique(x, return_index=True)
        y = np.maximum.accumulate(y[idx])
        if x.size < 3:
            raise SightlineError("response: need at least one sample strictly between 0 and 1")
        object.__setattr__(self, "levels", x)
        object.__setattr__(self, "response", y)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_gamma(cls, gamma: float, n: int = 257) -> "ProjectorResponse":
        """The power law ``g(x) = x^γ`` sampled at ``n`` levels.

        Parameters
        ----------
        gamma : the exponent (> 0).
        n : samples.

        Returns
        -------
        ProjectorResponse
        """
        if not (np.isfinite(gamma) and gamma > 0):
            raise SightlineError(f"gamma must be positive, got {gamma!r}")
        x = np.linspace(0.0, 1.0, int(n))
        return cls(x, x ** float(gamma), f"gamma={gamma:g}")

    # ------------------------------------------------------------------ evaluation
    def _interp(self, xp, fp, x):
        from scipy.interpolate import PchipInterpolator

        return np.clip(PchipInterpolator(xp, fp, extrapolate=True)(np.clip(x, 0.0, 1.0)), 0.0, 1.0)

    def __call__(self, x) -> np.ndarray:
        """``g(x)``.

        Parameters
        ----------
        x : array_like
            Drive levels, 0..1 (values outside are clipped).

        Returns
        -------
        ndarray
            The normalised responses ``g(x)``, shaped like ``x``.
        """
        return self._interp(self.levels, self.response, np.asarray(x, float))

    def inverse(self, y) -> np.ndarray:
        """``g⁻¹(y)``: the drive level giving the normalised response ``y`` (pre-distortion).

        Parameters
        ----------
        y : array_like
            Normalised responses, 0..1.

        Returns
        -------
        ndarray
            Drive levels in 0..1, shaped like ``y``.
        """
        yy, idx = np.unique(self.response, return_index=True)
        return self._interp(yy, self.levels[idx], np.asarray(y, float))

    @property
    def gamma(self) -> float:
        """The exponent of the power law ``x^γ`` closest to the samples (least squares on the response
        itself, not in log–log: dark levels, where quantisation dominates, weigh little)."""
        from scipy.optimize import minimize_scalar

        x, y = self.levels, self.response
        lx = np.log(np.maximum(x, 1e-12))
        res = minimize_scalar(lambda g: float(np.sum((np.exp(g * lx) * (x > 0) - y) ** 2)), bounds=(0.05, 20.0),
                              method="bounded", options={"xatol": 1e-6})
        return float(res.x)

    @property
    def max_deviation(self) -> float:
        """The largest ``|g(x) − x|`` over the samples (0: linear)."""
        return float(np.max(np.abs(self.response - self.levels)))

    # ------------------------------------------------------------------ phase error
    def phase_table(self, steps: int, n: int = 4096):
        """The decoded phase of an N-step sequence through this response, on a grid of true phases.

        Parameters
        ----------
        steps : N (≥ 3).
        n : grid size over one period.

        Returns
        -------
        theta : (n,) true phases in [0, 2π).
        delta : (n,) phase error ``φ(θ) − θ`` wrapped to (−π, π] (rad).
        """
        if int(steps) < 3:
            raise SightlineError(f"phase shifting needs at least 3 steps, got {steps}")
        theta = 2 * np.pi * np.arange(int(n)) / int(n)
        d = 2 * np.pi * np.arange(int(steps)) / int(steps)
        I = self(0.5 + 0.5 * np.cos(theta[:, None] - d[None, :]))
        phi = np.arctan2(I @ np.sin(d), I @ np.cos(d))
        delta = np.angle(np.exp(1j * (phi - theta)))
        return theta, delta

    def max_phase_error(self, steps: int) -> float:
        """The largest phase error ``|Δ|`` (rad) this response causes with N steps (0 for a linear unit).

        Parameters
        ----------
        steps : N.

        Returns
        -------
        float, rad.
        """
        return float(np.max(np.abs(self.phase_table(steps)[1])))

    def correct_coordinate(self, c, period: float, steps: int) -> np.ndarray:
        """Remove the response's phase error from decoded projector coordinates (look-up table).

        ``φ = 2π (c + ½) / P`` is the decoded (erroneous) phase; the table maps it back to the true
        phase ``θ`` with ``φ(θ) = φ``, and the coordinate moves by ``−P Δ / 2π``.

        Parameters
        ----------
        c : array_like of decoded projector coordinates (px; NaN passes through).
        period : fringe period P (px).
        steps : N.

        Returns
        -------
        ndarray, float32 if ``c`` is float32, the corrected coordinates.
        """
        c = np.asarray(c)
        theta, delta = self.phase_table(steps)
        phi = np.mod(theta + delta, 2 * np.pi)
        o = np.argsort(phi)
        phase = np.mod(2 * np.pi * (c.astype(np.float64) + 0.5) / period, 2 * np.pi)
        err = np.interp(phase, phi[o], delta[o], period=2 * np.pi)
        return (c - period / (2 * np.pi) * err).astype(c.dtype if c.dtype.kind == "f" else np.float64)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """The response file (``sightline.response/1``).

        Returns
        -------
        dict
        """
        return {"schema": SCHEMA, "levels": self.levels.tolist(), "response": self.response.tolist(),
                "source": self.source, "gamma": self.gamma, "max_deviation": self.max_deviation}

    @classmethod
    def from_dict(cls, d: dict) -> "ProjectorResponse":
        """Read a response written by :meth:`to_dict`.

        Parameters
        ----------
        d : dict
            The ``sightline.response/1`` document: ``schema``, ``levels``, ``response``, optionally ``source``.

        Returns
        -------
        ProjectorResponse

        Raises
        ------
        FileFormatError : not a response file, or malformed.
        """
        from sightline.errors import FileFormatError

        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            raise FileFormatError(f"not a response file (schema {d.get('schema') if isinstance(d, dict) else None!r}, "
                                  f"expected {SCHEMA!r})")
        try:
            return cls(np.asarray(d["levels"], float), np.asarray(d["response"], float), str(d.get("source", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"malformed response file: {exc}") from None


__all__ = ["SCHEMA", "ProjectorResponse"]
