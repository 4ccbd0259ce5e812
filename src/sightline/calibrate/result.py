"""The one shape every calibration result has.

Each calibration routine returns a frozen dataclass that satisfies :class:`CalibrationResult`:
what was estimated (``model``, or ``models`` for several cameras), its uncertainty (``std``,
``covariance``), how well it fits (``rms``, ``per_view_rms``), what was left out (``rejected``),
the engine's own result (``engine``; ``None`` where no engine solve ran, e.g. a closed form) and a
JSON-ready ``to_dict()``. Routines that estimate per-view poses add
``poses: tuple[Pose, ...]``, each ``cam_from_target`` (see docs/conventions.md).

The protocol is structural (``typing.Protocol``): a result needs no base class, and
``isinstance(r, CalibrationResult)`` checks the attributes are there.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class CalibrationResult(Protocol):
    """What every calibration result offers.

    Attributes
    ----------
    model : object
        What was calibrated (a :class:`sightline.models.CameraModel`, a light plane, a Tsai camera
        ...). A multi-camera result offers ``models`` instead (a dict name -> model).
    std : dict
        1-sigma standard deviation of each estimated parameter, by name (0 for fixed ones).
    covariance : ndarray or None
        Covariance of the free parameters (``None`` where it was not computed).
    rms : float
        Root-mean-square residual of the fit, in the result's residual unit (px unless stated).
    per_view_rms : ndarray
        (V,) rms of each used view (a single value for single-view methods).
    rejected : tuple
        What was left out, and why (views, lines, ... as the method's entries).
    engine : EngineResult or None
        The engine's result of the final solve (``None`` for closed forms).
    """

    std: dict
    covariance: Any
    rms: float
    per_view_rms: Any
    rejected: tuple
    engine: Any

    def to_dict(self) -> dict:
        """A JSON-ready summary of the result.

        Returns
        -------
        dict
            Plain Python values (numbers, lists, dicts, strings).
        """
        ...


class EngineCovariance:
    """Base of a result whose ``covariance`` is its engine's: that of the free parameters of the final solve."""

    @property
    def covariance(self):
        """The engine's covariance of the free parameters (None without an engine solve)."""
        return None if self.engine is None else self.engine.covariance


def conforms(result) -> bool:
    """Whether ``result`` has the common result shape (and a ``model`` or ``models``).

    Parameters
    ----------
    result : object
        Any calibration result.

    Returns
    -------
    bool
        True when it satisfies :class:`CalibrationResult` and has ``model`` or ``models``.
    """
    return isinstance(result, CalibrationResult) and (hasattr(result, "model") or hasattr(result, "models"))


def poses_from_vectors(vectors) -> tuple:
    """Per-view poses from the engine's ``(V, 6)`` pose block.

    Parameters
    ----------
    vectors : (V, 6) array_like
        Rows ``(r_x, r_y, r_z, t_x, t_y, t_z)``, each ``cam_from_target``.

    Returns
    -------
    tuple of Pose
        One :class:`sightline.geometry.Pose` per row.
    """
    import numpy as np

    from sightline.geometry import Pose

    return Pose.from_vectors(np.asarray(vectors, float).reshape(-1, 6))


def pose_vectors(poses):
    """The ``(V, 6)`` array of pose vectors (``Pose.vector`` rows); the inverse of :func:`poses_from_vectors`.

    Parameters
    ----------
    poses : sequence of Pose

    Returns
    -------
    ndarray
        (V, 6) rows ``(r_x, r_y, r_z, t_x, t_y, t_z)``.
    """
    import numpy as np

    return np.array([p.vector for p in poses], float).reshape(-1, 6)
