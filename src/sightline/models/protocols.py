"""The three stage protocols a camera model is composed of (projection, distortion, sensor).

A pixel is made from a camera-frame point ``q`` in four steps (docs/conventions.md)::

    q (3) --projection--> x (2) --distortion--> x_d (2) --sensor--> x_s (2) --intrinsics--> (u, v)

Any object with the methods below is a stage; :func:`sightline.models.registry.register` checks
them (``isinstance`` against these runtime-checkable protocols). Parameters ``p`` are (k,) arrays in
the order of the stage's ``names``; points carry any leading shape ``(...)``.

Jacobian layout: the Jacobian of a stage output (..., 2) with respect to an input (..., m) is
(..., 2, m); with respect to the stage's own k parameters it is (..., 2, k), columns in ``names``
order. A parameter-free stage has ``names == ()`` and returns (..., 2, 0).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from sightline._docs import fill


@runtime_checkable
class Projection(Protocol):
    """Camera points (..., 3) → normalized image coordinates (..., 2), and back to unit rays.

    Attributes
    ----------
    names : tuple of str
        The projection's own parameters (``()`` for the pinhole or the equidistant fisheye).
    """

    names: tuple[str, ...]

    @fill
    def forward(self, q, p):
        """Project camera points.

        %(projection_q_p)s

        Returns
        -------
        x : (..., 2) array
            Normalized coordinates (meaningless where :meth:`visible` is False).
        J_q : (..., 2, 3) array
            d x / d q.
        J_p : (..., 2, k) array
            d x / d p.
        """

    @fill
    def visible(self, q, p):
        """Where the projection is defined and one-to-one (the camera model sets NaN pixels elsewhere).

        %(projection_q_p)s

        Returns
        -------
        (...) bool array
        """

    def inverse(self, x, p):
        """Unit rays through normalized coordinates.

        Parameters
        ----------
        x : (..., 2) array
            Normalized image coordinates, as :meth:`forward` makes them.
        p : (k,) array
            The projection's parameters.

        Returns
        -------
        (..., 3) array
            Unit rays in the camera frame (any direction, also ``z ≤ 0`` for wide projections);
            NaN where ``x`` is the image of no ray.
        """


@runtime_checkable
class PlaneStage(Protocol):
    """A map of the normalized plane (..., 2) → (..., 2) with its inverse: distortion or sensor.

    Attributes
    ----------
    names : tuple of str
        The stage's parameters.
    """

    names: tuple[str, ...]

    def forward(self, x, p):
        """Apply the stage.

        Parameters
        ----------
        x : (..., 2) array
            Normalized coordinates entering the stage (ideal ones for a distortion, distorted ones for a sensor).
        p : (k,) array
            The stage's parameters.

        Returns
        -------
        y : (..., 2) array
            Output coordinates.
        J_x : (..., 2, 2) array
            d y / d x.
        J_p : (..., 2, k) array
            d y / d p.
        """

    def inverse(self, y, p):
        """Invert the stage (exactly or iteratively).

        Parameters
        ----------
        y : (..., 2) array
            Coordinates leaving the stage, as :meth:`forward` returns them.
        p : (k,) array
            The stage's parameters.

        Returns
        -------
        (..., 2) array
            The input coordinates; NaN where there is no admissible preimage.
        """


@runtime_checkable
class Distortion(PlaneStage, Protocol):
    """The distortion stage: ideal normalized coordinates → distorted ones (OpenCV's sense).

    Attributes
    ----------
    names : tuple of str
        The distortion coefficients.
    """


@runtime_checkable
class Sensor(PlaneStage, Protocol):
    """The sensor stage: distorted coordinates → sensor coordinates (identity, or a tilted sensor).

    Attributes
    ----------
    names : tuple of str
        The sensor's parameters (tilt angles).
    """
