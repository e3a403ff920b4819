"""Rigid-body geometry shared by tasks, controllers and baselines (pure numpy).

Conventions (used everywhere in ResBench):

- Quaternions are **wxyz** (scalar first), unit norm. PyBullet's xyzw is converted at the engine
  boundary (``tasks/sim/pybullet_engine.py``) and nowhere else.
- A pose is ``(p, q)``: position ``p`` (3,) in metres and orientation ``q`` (4,) wxyz, mapping
  points of the child frame into the parent frame: ``x_parent = R(q) x_child + p``.
- Rotation vectors ``r`` (3,) are axis * angle in radians (``exp``/``log`` below).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def _floats(v):
    """A float64 array's items as Python floats (the same IEEE doubles; scalar arithmetic on
    them is several times faster than on numpy scalars); anything else as it is."""
    return v.tolist() if isinstance(v, np.ndarray) and v.dtype == np.float64 else v


def cross3(a, b) -> np.ndarray:
    """a × b of two 3-vectors: ``np.cross``'s formula and bits, without its axis handling
    (≈ 100 µs a call, on the engines' velocity reads at every policy step)."""
    ax, ay, az = _floats(np.asarray(a, dtype=float))
    bx, by, bz = _floats(np.asarray(b, dtype=float))
    return np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with non-negative scalar part (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    n = math.sqrt(q.dot(q)) if q.ndim == 1 else np.linalg.norm(q)   # norm's own formula
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalise quaternion {q}: its norm is {n}")
    q = q / n
    return -q if q[0] < 0 else q


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ∘ b (wxyz): rotate by b first, then by a."""
    aw, ax, ay, az = _floats(a)
    bw, bx, by, bz = _floats(b)
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate = inverse for a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit wxyz quaternion."""
    w, x, y, z = _floats(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit wxyz quaternion of a rotation matrix (Shepperd's method, numerically stable)."""
    m = np.asarray(m, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_exp(r: np.ndarray) -> np.ndarray:
    """Unit quaternion of rotation vector r: exp(r) = [cos(|r|/2), sin(|r|/2) r/|r|]."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r)
    if angle < 1e-12:
        return np.array([1.0, 0.5 * r[0], 0.5 * r[1], 0.5 * r[2]]) / np.sqrt(1 + 0.25 * angle**2)
    axis = r / angle
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion, angle in [0, pi] (inverse of ``quat_exp``)."""
    q = quat_normalize(q)
    v = q[1:]
    s = np.linalg.norm(v)
    if s < 1e-12:
        return 2.0 * v  # first-order: log(q) ≈ 2 v for small angles
    angle = 2.0 * np.arctan2(s, q[0])
    return angle * v / s


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Geodesic angle (rad) between two orientations: 2 acos(|<a, b>|)."""
    d = abs(float(np.dot(a, b))) / (np.linalg.norm(a) * np.linalg.norm(b))
    return 2.0 * float(np.arccos(min(1.0, d)))


def quat_slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Spherical linear interpolation from unit quaternion ``a`` (s = 0) to ``b`` (s = 1) along
    the shorter arc: ``(sin((1−s)ω) a + sin(sω) b) / sin ω``, ``cos ω = |a·b|`` (Shoemake 1985);
    normalised linear interpolation when the two are within ~2° (``a·b > 0.9995``)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if np.dot(a, b) < 0:
        b = -b
    d = float(np.clip(np.dot(a, b), -1.0, 1.0))
    if d > 0.9995:
        return quat_normalize(a + s * (b - a))
    w = float(np.arccos(d))
    return (np.sin((1 - s) * w) * a + np.sin(s * w) * b) / np.sin(w)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v."""
    return quat_to_matrix(q) @ np.asarray(v, dtype=float)


def axis_rotation(axis: int, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) by ``angle`` radians about the x (0), y (1) or z (2) axis."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def yaw_quat(yaw: float) -> np.ndarray:
    """Rotation by ``yaw`` radians about +z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position ``p`` (3,) metres, orientation ``q`` (4,) wxyz."""

    p: np.ndarray
    q: np.ndarray

    @staticmethod
    def identity() -> "Pose":
        return Pose(np.zeros(3), IDENTITY_QUAT.copy())

    @staticmethod
    def from_array(a) -> "Pose":
        """From ``[x, y, z, qw, qx, qy, qz]``."""
        a = np.asarray(a, dtype=float)
        return Pose(a[:3].copy(), quat_normalize(a[3:7]))

    def to_array(self) -> np.ndarray:
        return np.concatenate([self.p, self.q])

    def __mul__(self, other: "Pose") -> "Pose":
        """Composition: (self * other) maps other's child frame into self's parent frame."""
        return Pose(self.p + quat_rotate(self.q, other.p), quat_normalize(quat_mul(self.q, other.q)))

    def inv(self) -> "Pose":
        qi = quat_conj(self.q)
        return Pose(-quat_rotate(qi, self.p), qi)

    def transform_point(self, x: np.ndarray) -> np.ndarray:
        return self.p + quat_rotate(self.q, x)
