"""Rigid transforms that know their frames.

``T_a_b`` maps points in frame ``b`` to frame ``a``: ``p_a = T_a_b @ p_b`` and
``T_a_c = T_a_b @ T_b_c``. Composing transforms whose inner frames differ raises
:class:`~probescan.errors.FrameMismatchError` at once, so a mix-up of frames cannot
silently produce a wrong number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.errors import FrameMismatchError

_ORTHONORMAL_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class RigidTransform:
    """A rotation and a translation from frame ``src`` to frame ``dst``.

    Parameters
    ----------
    R : ndarray of shape (3, 3), float64
        Rotation matrix, orthonormal with determinant +1.
    t : ndarray of shape (3,), float64, mm
        Translation: the origin of ``src`` expressed in ``dst``.
    dst : str
        The frame points are mapped to (the ``a`` of ``T_a_b``).
    src : str
        The frame points are mapped from (the ``b`` of ``T_a_b``).

    Examples
    --------
    >>> import numpy as np
    >>> from probescan.geometry import RigidTransform
    >>> T_world_part = RigidTransform.from_rt([0, 0, np.pi / 2, 10, 0, 0], "world", "part")
    >>> T_world_part.apply([1.0, 0.0, 0.0]).round(12)
    array([10.,  1.,  0.])
    >>> T_part_part = T_world_part.inverse() @ T_world_part  # frames must chain
    >>> T_part_part.apply([[1.0, 2.0, 3.0]]).round(12)
    array([[1., 2., 3.]])
    """

    R: np.ndarray
    t: np.ndarray
    dst: str
    src: str

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=np.float64).reshape(3, 3)
        t = np.array(self.t, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise ValueError(f"T_{self.dst}_{self.src}: non-finite rotation or translation")
        if np.abs(R.T @ R - np.eye(3)).max() > _ORTHONORMAL_TOL or np.linalg.det(R) < 0:
            raise ValueError(f"T_{self.dst}_{self.src}: R is not a proper rotation matrix")
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    # construction -------------------------------------------------------------
    @classmethod
    def identity(cls, dst: str, src: str) -> RigidTransform:
        """The identity between two frames that coincide."""
        return cls(np.eye(3), np.zeros(3), dst, src)

    @classmethod
    def from_rt(cls, rt: np.ndarray, dst: str, src: str) -> RigidTransform:
        """From ``rt`` of shape (6,): a Rodrigues rotation vector (rad) then t (mm)."""
        rt = np.asarray(rt, dtype=np.float64).reshape(6)
        return cls(Rotation.from_rotvec(rt[:3]).as_matrix(), rt[3:], dst, src)

    @classmethod
    def from_matrix(cls, T: np.ndarray, dst: str, src: str) -> RigidTransform:
        """From a homogeneous matrix of shape (4, 4) whose last row is (0, 0, 0, 1)."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError(f"T_{dst}_{src}: expected a 4x4 matrix with last row 0 0 0 1")
        return cls(T[:3, :3], T[:3, 3], dst, src)

    # conversion ---------------------------------------------------------------
    def as_rt(self) -> np.ndarray:
        """``rt`` of shape (6,): Rodrigues rotation vector (rad), then t (mm)."""
        return np.concatenate([Rotation.from_matrix(self.R).as_rotvec(), self.t])

    def as_matrix(self) -> np.ndarray:
        """Homogeneous matrix of shape (4, 4)."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    @property
    def name(self) -> str:
        """The transform's name in the project's convention, e.g. ``T_world_flag``."""
        return f"T_{self.dst}_{self.src}"

    @property
    def angle_rad(self) -> float:
        """The rotation angle, in [0, pi]."""
        return float(np.linalg.norm(Rotation.from_matrix(self.R).as_rotvec()))

    # algebra ------------------------------------------------------------------
    def inverse(self) -> RigidTransform:
        """``T_b_a`` from ``T_a_b``."""
        return RigidTransform(self.R.T, -self.R.T @ self.t, self.src, self.dst)

    def apply(self, p: np.ndarray) -> np.ndarray:
        """Map points from ``src`` to ``dst``.

        Parameters
        ----------
        p : ndarray of shape (N, 3) or (3,), mm
            Points in frame ``src``.

        Returns
        -------
        ndarray of the same shape, mm
            The points in frame ``dst``.
        """
        p = np.asarray(p, dtype=np.float64)
        return p @ self.R.T + self.t

    def rotate(self, v: np.ndarray) -> np.ndarray:
        """Rotate directions (N, 3) or (3,) from ``src`` to ``dst`` (no translation)."""
        return np.asarray(v, dtype=np.float64) @ self.R.T

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        if not isinstance(other, RigidTransform):
            return NotImplemented
        if self.src != other.dst:
            raise FrameMismatchError(
                f"cannot compose {self.name} @ {other.name}: "
                f"frame '{self.src}' does not match '{other.dst}'"
            )
        return RigidTransform(self.R @ other.R, self.R @ other.t + self.t, self.dst, other.src)

    def relabel(self, dst: str, src: str) -> RigidTransform:
        """The same motion under other frame names (for example after a file import)."""
        return RigidTransform(self.R, self.t, dst, src)

    def distance_to(self, other: RigidTransform) -> tuple[float, float]:
        """Rotation angle (rad) and translation distance (mm) between two same-frame transforms."""
        if (self.dst, self.src) != (other.dst, other.src):
            raise FrameMismatchError(f"cannot compare {self.name} with {other.name}")
        dR = Rotation.from_matrix(self.R.T @ other.R).magnitude()
        return float(dR), float(np.linalg.norm(self.t - other.t))

    def __repr__(self) -> str:
        rt = self.as_rt()
        return (
            f"{self.name}(rotvec_rad={np.array2string(rt[:3], precision=6)}, "
            f"t_mm={np.array2string(rt[3:], precision=4)})"
        )
