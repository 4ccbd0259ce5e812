"""Rigid poses: one immutable value type, named target ← source.

A :class:`Pose` is the rigid transform that maps points of a *source* frame into a *target* frame,
``p_target = R @ p_source + t``. A variable holding one is named ``target_from_source`` (COLMAP's
``cam_from_world``), so composition reads like a chain of frame names::

    cam_from_world = cam_from_rig @ rig_from_world     # (a ← b) @ (b ← c) = (a ← c)
    world_from_cam = cam_from_world.inverse()

In files and parameter vectors the rotation is a rotation vector (axis × angle, radians) and the
translation is in the target spec's unit (mm by default); see docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.geometry.arrays import real_array
from sightline.geometry.errors import ShapeError, SightlineError

#: the names of the six components of :attr:`Pose.vector`, as the engine's pose blocks name their columns
POSE_COLUMNS = ("rx", "ry", "rz", "tx", "ty", "tz")

#: how far from orthonormal (max |RᵀR − I|, |det R − 1|) a rotation matrix read from outside may be
ROTATION_TOLERANCE = 1e-6


def _frozen(a, shape, what: str) -> np.ndarray:
    arr = np.array(real_array(a, f"Pose: {what}"))             # None, strings, complex: a ShapeError
    if arr.shape != shape:
        try:
            arr = arr.reshape(shape)
        except ValueError:
            raise ShapeError(f"Pose: {what} must have shape {shape}, got {np.shape(a)}") from None
    if not np.all(np.isfinite(arr)):
        raise SightlineError(f"Pose: {what} must be finite")
    arr.setflags(write=False)
    return arr


def _three_vectors(a, what: str) -> np.ndarray:
    """``a`` as a float array (..., 3); ShapeError naming ``what`` if its last axis is not 3."""
    arr = real_array(a, what)
    if arr.shape[-1:] != (3,):
        raise ShapeError(f"{what} must be (..., 3), got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Pose:
    """The rigid transform ``p_target = R @ p_source + t`` (a value; name it ``target_from_source``).

    Parameters
    ----------
    R : (3, 3) rotation matrix (orthonormal, det +1; checked to :data:`ROTATION_TOLERANCE`).
    t : (3,) translation, in the target frame's unit.
    """

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self):
        R = _frozen(self.R, (3, 3), "R")
        if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOLERANCE or abs(np.linalg.det(R) - 1) > ROTATION_TOLERANCE:
            raise SightlineError("Pose: R is not a rotation matrix (orthonormal with determinant +1)")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _frozen(self.t, (3,), "t"))

    # ------------------------------------------------------------------ construction
    @classmethod
    def identity(cls) -> "Pose":
        """The identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_rvec(cls, rvec, t) -> "Pose":
        """A pose from a rotation vector (3,) (radians) and a translation (3,).

        The rotation vector is kept: :attr:`rvec` returns it exactly (not re-derived from ``R``), so
        code that passes ``(rvec, t)`` on to a model's ``project`` sees the numbers it was given.

        Parameters
        ----------
        rvec : array_like, shape (3,)
            Rotation vector target ← source (radians).
        t : array_like, shape (3,)
            Translation target ← source (the unit of the points it maps).

        Returns
        -------
        Pose
            With :attr:`R` the rotation matrix of ``rvec``.

        Raises
        ------
        ShapeError
            If ``rvec`` or ``t`` is not a 3-vector.
        """
        from sightline.geometry.rotations import matrix_from_rotvec

        r = _frozen(rvec, (3,), "rvec")
        pose = cls(matrix_from_rotvec(np.array(r)), t)
        object.__setattr__(pose, "_rvec", r)
        return pose

    @classmethod
    def from_vector(cls, v) -> "Pose":
        """A pose from the 6-vector ``(r_x, r_y, r_z, t_x, t_y, t_z)`` used in parameter vectors.

        Parameters
        ----------
        v : array_like, shape (6,)
            Rotation vector (radians) then translation.

        Returns
        -------
        Pose
            Built by :meth:`from_rvec`, so its :attr:`rvec` is ``v[:3]`` exactly and :attr:`vector` is ``v``.

        Raises
        ------
        ShapeError
            If ``v`` is not a 6-vector.
        """
        v = _frozen(v, (6,), "pose vector")
        return cls.from_rvec(v[:3], v[3:])

    @classmethod
    def from_vectors(cls, vectors) -> tuple:
        """Poses from the rows of a ``(K, 6)`` array, as :meth:`from_vector` of each row, batched.

        The rotation matrices come from one :func:`~sightline.geometry.rotations.matrix_from_rotvec`
        call (the same numbers as row by row); their orthonormality, which holds by construction,
        is not re-checked, so hundreds of poses cost ~1/30 of building them one at a time.

        Parameters
        ----------
        vectors : array_like, shape (K, 6)
            Rows ``(r_x, r_y, r_z, t_x, t_y, t_z)``.

        Returns
        -------
        tuple of Pose
            Each with :attr:`rvec` ``vectors[k, :3]`` exactly, as :meth:`from_vector`.

        Raises
        ------
        ShapeError
            If ``vectors`` is not (K, 6).
        SightlineError
            If a value is not finite.
        """
        from sightline.geometry.rotations import matrix_from_rotvec

        v = np.array(real_array(vectors, "Pose.from_vectors: vectors"), dtype=float)
        if v.ndim != 2 or v.shape[1] != 6:
            raise ShapeError(f"Pose.from_vectors: vectors must be (K, 6), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise SightlineError("Pose: pose vector must be finite")
        R = matrix_from_rotvec(v[:, :3]) if len(v) else np.zeros((0, 3, 3))
        R.setflags(write=False)                  # each pose's R, t and rvec are read-only views
        v.setflags(write=False)
        poses = []
        for k in range(len(v)):
            pose = object.__new__(cls)
            object.__setattr__(pose, "R", R[k])
            object.__setattr__(pose, "t", v[k, 3:])
            object.__setattr__(pose, "_rvec", v[k, :3])
            poses.append(pose)
        return tuple(poses)

    @classmethod
    def from_matrix(cls, T) -> "Pose":
        """A pose from a 4×4 (or 3×4) homogeneous matrix ``[R | t]``.

        Parameters
        ----------
        T : array_like, shape (4, 4) or (3, 4)
            Homogeneous transform target ← source; the last row of a 4×4 is not read.

        Returns
        -------
        Pose
            ``R = T[:3, :3]``, ``t = T[:3, 3]``.

        Raises
        ------
        ShapeError
            If ``T`` is neither 4×4 nor 3×4.
        SightlineError
            If its 3×3 block is not a rotation.
        """
        T = real_array(T, "Pose.from_matrix: T")
        if T.shape not in ((4, 4), (3, 4)):
            raise ShapeError(f"Pose.from_matrix: need a 4x4 or 3x4 matrix, got {T.shape}")
        return cls(T[:3, :3], T[:3, 3])

    @classmethod
    def from_center(cls, R, center) -> "Pose":
        """The pose ``target_from_source`` whose inverse puts the target origin at ``center`` (source frame).

        For a camera: ``Pose.from_center(R_cam_world, C_world)`` is ``cam_from_world`` with ``t = −R C``.

        Parameters
        ----------
        R : array_like, shape (3, 3)
            Rotation target ← source.
        center : array_like, shape (3,)
            The target frame's origin in source coordinates (a camera center in world units).

        Returns
        -------
        Pose
        """
        R = _frozen(R, (3, 3), "R")
        return cls(R, -R @ _frozen(center, (3,), "center"))

    # ------------------------------------------------------------------ views
    @property
    def rvec(self) -> np.ndarray:
        """The rotation as a rotation vector (3,), radians (the one given to :meth:`from_rvec`, if so built)."""
        from sightline.geometry.rotations import rotvec_from_matrix

        r = self.__dict__.get("_rvec")
        return np.array(r) if r is not None else rotvec_from_matrix(np.array(self.R))

    @property
    def vector(self) -> np.ndarray:
        """``(r_x, r_y, r_z, t_x, t_y, t_z)``: the 6-vector of parameter vectors and Jacobian columns."""
        return np.concatenate([self.rvec, self.t])

    @property
    def center(self) -> np.ndarray:
        """Where the target frame's origin lies in the source frame, ``−Rᵀ t`` (a camera's center in the world)."""
        return -self.R.T @ self.t

    @property
    def matrix(self) -> np.ndarray:
        """The 4×4 homogeneous matrix."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    # ------------------------------------------------------------------ algebra
    def compose(self, other: "Pose") -> "Pose":
        """``self ∘ other``: for ``a_from_b.compose(b_from_c)`` the pose ``a_from_c``; also ``a_from_b @ b_from_c``.

        Parameters
        ----------
        other : Pose
            The pose applied first (``b_from_c``).

        Returns
        -------
        Pose
            ``a_from_c``.

        Raises
        ------
        SightlineError
            If ``other`` is not a :class:`Pose`.
        """
        if not isinstance(other, Pose):
            raise SightlineError(f"Pose.compose needs a Pose, got {type(other).__name__}")
        return Pose(self.R @ other.R, self.R @ other.t + self.t)

    def __matmul__(self, other):
        if isinstance(other, Pose):
            return self.compose(other)
        return NotImplemented

    def inverse(self) -> "Pose":
        """``source_from_target``."""
        return Pose(self.R.T, -self.R.T @ self.t)

    def apply(self, points) -> np.ndarray:
        """Map points (..., 3) of the source frame into the target frame.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            Points in the source frame.

        Returns
        -------
        ndarray, shape (..., 3)
            ``R p + t``, in the target frame (same unit).

        Raises
        ------
        ShapeError
            If the last axis of ``points`` is not 3.
        """
        out = _three_vectors(points, "Pose.apply: points") @ self.R.T
        # per column, the same sums: faster than broadcasting over rows of 3 on large arrays
        # (70 → 46 ms at 480 k points), slower by microseconds on a few points
        for k in range(3):
            out[..., k] += self.t[k]
        return out

    def rotate(self, vectors) -> np.ndarray:
        """Rotate direction vectors (..., 3) of the source frame into the target frame (no translation).

        Parameters
        ----------
        vectors : array_like, shape (..., 3)
            Directions (or normals, or ray directions) in the source frame; lengths are kept.

        Returns
        -------
        ndarray, shape (..., 3)
            ``R v``: the same directions in the target frame, without ``t``.

        Raises
        ------
        ShapeError
            If the last axis of ``vectors`` is not 3.
        """
        return _three_vectors(vectors, "Pose.rotate: vectors") @ self.R.T

    def angle_to(self, other: "Pose") -> float:
        """The rotation angle (radians) between this pose's rotation and ``other``'s.

        Parameters
        ----------
        other : Pose
            The pose to compare with.

        Returns
        -------
        float
            The angle of ``Rᵀ R_other``, in radians, in [0, π].
        """
        c = (np.trace(self.R.T @ other.R) - 1.0) / 2.0
        return float(np.arccos(np.clip(c, -1.0, 1.0)))

    # ------------------------------------------------------------------ file forms
    def to_dict(self, rotation: str = "rvec") -> dict:
        """``{"rvec": [3], "t": [3]}`` (``rotation="rvec"``) or ``{"R": [[3]×3], "t": [3]}`` (``"matrix"``).

        Parameters
        ----------
        rotation : {"rvec", "matrix"}, optional
            How the rotation is written.

        Returns
        -------
        dict
            JSON-ready plain floats.

        Raises
        ------
        SightlineError
            If ``rotation`` is neither ``"rvec"`` nor ``"matrix"``.
        """
        if rotation == "rvec":
            return {"rvec": [float(x) for x in self.rvec], "t": [float(x) for x in self.t]}
        if rotation == "matrix":
            return {"R": self.R.tolist(), "t": [float(x) for x in self.t]}
        raise SightlineError(f"Pose.to_dict: rotation must be 'rvec' or 'matrix', got {rotation!r}")

    @classmethod
    def from_dict(cls, d: dict, *, rotation_keys=("rvec", "R"), translation_keys=("t", "tvec")) -> "Pose":
        """Read a pose written by :meth:`to_dict`, or under other key names (older files).

        The first of ``rotation_keys`` present is used: a 3-vector is a rotation vector, a 3×3
        nested list a matrix. The first of ``translation_keys`` present is the translation.

        Parameters
        ----------
        d : dict
            The file form.
        rotation_keys : tuple of str, optional
            Keys tried in order for the rotation (rotation vector in radians, or 3×3 matrix).
        translation_keys : tuple of str, optional
            Keys tried in order for the translation.

        Returns
        -------
        Pose

        Raises
        ------
        SightlineError
            If ``d`` is not a dict, lacks a rotation or translation key, or the rotation is not numeric.
        ShapeError
            If the rotation is neither a 3-vector nor 3×3.
        """
        if not isinstance(d, dict):
            raise SightlineError(f"a pose must be an object with a rotation and a translation, got {type(d).__name__}")
        rk = next((k for k in rotation_keys if k in d), None)
        tk = next((k for k in translation_keys if k in d), None)
        if rk is None or tk is None:
            raise SightlineError(f"a pose needs one of {list(rotation_keys)} and one of {list(translation_keys)}; "
                                 f"it has {sorted(d)}")
        try:
            r = np.asarray(d[rk], dtype=float)
        except (TypeError, ValueError):
            raise SightlineError(f"pose {rk!r} is not numeric") from None
        if r.shape == (3,):
            return cls.from_rvec(r, d[tk])
        if r.shape == (3, 3):
            return cls(r, d[tk])
        raise ShapeError(f"pose {rk!r} must be a rotation vector (3) or a 3x3 matrix, got shape {r.shape}")

    # ------------------------------------------------------------------ value semantics
    def allclose(self, other: "Pose", atol: float = 1e-9) -> bool:
        """Whether both R and t agree to ``atol``.

        Parameters
        ----------
        other : Pose
            The pose to compare with.
        atol : float, optional
            Absolute tolerance on every element of R and t (t in its own unit).

        Returns
        -------
        bool
        """
        return bool(np.allclose(self.R, other.R, atol=atol) and np.allclose(self.t, other.t, atol=atol))

    def __eq__(self, other):
        return isinstance(other, Pose) and np.array_equal(self.R, other.R) and np.array_equal(self.t, other.t)

    def __hash__(self):
        return hash((self.R.tobytes(), self.t.tobytes()))

    def __repr__(self):
        r = ", ".join(f"{x:.6g}" for x in self.rvec)
        t = ", ".join(f"{x:.6g}" for x in self.t)
        return f"Pose(rvec=[{r}], t=[{t}])"
