"""SE(2) maths on (x, y, yaw) numpy arrays: the one implementation the product and the SLAM library share.

A pose is world-frame (x, y, yaw), yaw counter-clockwise from +x, wrapped to (-pi, pi]: `wrap` maps
an angle to ``mod(angle + pi, 2 pi) - pi`` and then -pi itself to +pi, so +-pi both come out as +pi.
A motion delta (dx, dy, dyaw) lives in the agent frame (x forward, y left) of the pose it starts from,
so ``compose(pose, delta)`` moves the agent and ``between(a, b)`` is the delta that takes a to b.
Inputs may be any array-likes; they are read as float64.
"""

from __future__ import annotations

import numpy as np


def wrap(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap angle(s) to (-pi, pi]; a scalar in gives a float out."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def as_pose(value, name: str = "pose") -> np.ndarray:
    """Validate and copy a (3,) finite SE(2) vector."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected shape (3,) as (x, y, yaw), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values {arr.tolist()}")
    return arr.copy()


def compose(pose, delta) -> np.ndarray:
    """pose ⊕ delta: apply an agent-frame motion to a world pose."""
    x, y, th = np.asarray(pose, dtype=float)
    dx, dy, dth = np.asarray(delta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy, wrap(th + dth)])


def inverse(pose: np.ndarray) -> np.ndarray:
    """The pose p^-1 with p ⊕ p^-1 = identity."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    return np.array([-c * x - s * y, s * x - c * y, wrap(-th)])


def between(a, b) -> np.ndarray:
    """a^-1 ⊕ b: pose b expressed in the frame of a (the odometry-style measurement a -> b)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    dx, dy = b[0] - a[0], b[1] - a[1]
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])])


def transform_points(pose, points_xy) -> np.ndarray:
    """Agent-frame points (..., 2) -> world frame, for an agent at `pose`."""
    x, y, th = np.asarray(pose, dtype=float)
    c, s = np.cos(th), np.sin(th)
    p = np.asarray(points_xy, dtype=float)
    return np.stack([x + c * p[..., 0] - s * p[..., 1], y + s * p[..., 0] + c * p[..., 1]], axis=-1)


def to_matrix(pose: np.ndarray) -> np.ndarray:
    """3x3 homogeneous matrix of a pose."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def from_matrix(matrix: np.ndarray) -> np.ndarray:
    """(x, y, yaw) from a 3x3 homogeneous matrix (or the planar part of a 4x4 one)."""
    m = np.asarray(matrix, dtype=float)
    if m.shape == (4, 4):
        return np.array([m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0])])
    return np.array([m[0, 2], m[1, 2], np.arctan2(m[1, 0], m[0, 0])])


def to_matrix3d(pose: np.ndarray) -> np.ndarray:
    """4x4 homogeneous matrix of a planar pose (rotation about z, no height)."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = [x, y]
    return m


def adjoint(pose: np.ndarray) -> np.ndarray:
    """3x3 adjoint of a pose in (x, y, theta) tangent order (GTSAM's Pose2 convention)."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s, y], [s, c, -x], [0.0, 0.0, 1.0]])
